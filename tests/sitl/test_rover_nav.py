"""Pure parts of the rover model: track profiles, the corner bounds, the world's obstacle map."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from sitl.autopilot.geo import ne_m
from sitl.autopilot.rover.nav import (
    CUT_MARGIN_M,
    NavParams,
    max_corner_cut_m,
    max_corner_overshoot_m,
)
from sitl.autopilot.rover.path import Leg, Limits, advance_target, half_brake_distance_m, plan
from sitl.autopilot.rover.world import ObstacleMap
from sitl.world import generate_world
from sitl.world.geo import Georef, transformer, utm_epsg

LIM = Limits(speed=2.0, accel=1.0, jerk=1.0)  # WP_SPEED 2, ATC_ACCEL_MAX 1, WP_JERK 0 (= accel)


def test_a_leg_profile_reaches_its_end_at_rest_within_the_speed_and_accel_limits():
    p = plan(50.0, LIM)
    ts = np.linspace(0.0, p.duration, 2000)
    s, v, a = zip(*(p.state(t) for t in ts))
    assert s[-1] == pytest.approx(50.0) and v[-1] == pytest.approx(0.0, abs=1e-9)
    assert max(v) == pytest.approx(2.0) and max(abs(x) for x in a) <= 1.0 + 1e-9
    assert p.accel_end == pytest.approx(3.0) and p.decel_start == pytest.approx(p.duration - 3.0)
    short = plan(3.0, LIM)  # too short for 2 m/s: peaks lower
    assert short.speed < 2.0 and short.state(short.duration)[0] == pytest.approx(3.0)
    # the second half (in time) of braking covers half_brake_distance_m
    half = p.state(p.duration)[0] - p.state(p.duration - (p.duration - p.decel_start) / 2)[0]
    assert half == pytest.approx(half_brake_distance_m(2.0, LIM)) == pytest.approx(0.5417, abs=1e-4)


def _apex(wp_radius: float) -> tuple[float, Leg]:
    """Closest approach of the target to the corner (30, 0) of a 90 deg turn."""
    this = Leg.between((0.0, 0.0), (30.0, 0.0), LIM)
    nxt = Leg.between((30.0, 0.0), (30.0, 30.0), LIM)
    apex, steps = math.inf, 0
    while steps < 100:
        pos, _, _, finished = advance_target(None, this, nxt, wp_radius, 5.9, True, 0.02)
        apex = min(apex, math.dist(pos, (30.0, 0.0)))
        steps += finished
    return apex, nxt


def test_the_blend_rounds_a_corner_only_within_the_waypoint_radius():
    apex, nxt = _apex(3.0)
    assert nxt.t > 0.0  # the target went on round the corner onto the next leg
    assert apex == pytest.approx(2 * half_brake_distance_m(2.0, LIM) * math.sin(math.radians(45)), abs=0.01)
    apex, _ = _apex(0.3)  # a smaller radius delays the blend until the turn's mid point is that close
    assert 0.2 < apex < 0.31  # (one 20 ms step of the target beyond it at most)


def test_corner_cut_bound_formula_and_defaults():
    d = half_brake_distance_m(2.0, LIM)
    assert max_corner_cut_m(2.0, 90.0) == pytest.approx(2 * d * math.sin(math.radians(45)) + CUT_MARGIN_M)
    assert max_corner_cut_m(2.0, 90.0) == pytest.approx(1.016, abs=1e-3)
    assert max_corner_cut_m(2.0, 0.0) == 0.0
    assert max_corner_cut_m(2.0, -90.0) == max_corner_cut_m(2.0, 90.0)  # either way round
    assert max_corner_cut_m(5.0, 90.0) == pytest.approx(3.0 + CUT_MARGIN_M)  # WP_RADIUS 3 caps it
    assert max_corner_cut_m(5.0, 90.0, {"WP_RADIUS": 1.0}) == pytest.approx(1.0 + CUT_MARGIN_M)
    assert max_corner_cut_m(5.0, 90.0, {"WP_RADIUS": 0.5}) == pytest.approx(0.9 + CUT_MARGIN_M)  # TURN_RADIUS
    skid = {"SERVO1_FUNCTION": 73, "SERVO3_FUNCTION": 74}
    assert max_corner_cut_m(2.0, 90.0, skid) == CUT_MARGIN_M  # over WP_PIVOT_ANGLE: stop and pivot
    assert max_corner_cut_m(2.0, 45.0, skid) == pytest.approx(max_corner_cut_m(2.0, 45.0))
    p = NavParams(speed=2.0)
    assert max_corner_overshoot_m(2.0, 90.0, p) == pytest.approx(0.9 + 0.35 + 0.05)
    assert max_corner_overshoot_m(2.0, 30.0, p) < max_corner_overshoot_m(2.0, 60.0, p)


def test_obstacle_map_finds_a_building_where_the_world_has_it(tmp_path):
    lat0, lon0 = -35.363261, 149.165230
    epsg = utm_epsg(lon0, lat0)
    e, n = transformer(4326, epsg).transform(lon0, lat0)
    geo = Georef.north_up(epsg, west_m=e - 50.0, north_m=n + 50.0, gsd_m=0.5)
    grid = np.zeros((400, 400), np.uint8)  # 0.25 m cells over 100 x 100 m
    grid[80:120, 240:260] = 1               # a 5 x 10 m building, x 60-65 m, y 20-30 m from NW
    cv2.imwrite(str(tmp_path / "obstacles.png"), grid)
    (tmp_path / "world.json").write_text(json.dumps({
        "epsg": epsg, "gsd_m": 0.5, "ortho_px_to_crs": [list(r) for r in geo.px_to_crs],
        "obstacles_gsd_m": 0.25, "obstacle_classes": {"1": "building"}}))
    home = (lat0 - 0.0001, lon0 + 0.0002)  # the vehicle's frame is centred elsewhere
    world = ObstacleMap.load(tmp_path, *home)

    def local(x_m: float, y_m: float) -> tuple[float, float]:
        lon, lat = geo.pixel_to_lonlat(x_m / 0.5 - 0.5, y_m / 0.5 - 0.5)
        return ne_m(home[0], home[1], float(lat), float(lon))

    assert world.kind_at(*local(62.5, 25.0)) == "building"
    assert world.kind_at(*local(65.2, 25.0)) is None       # 0.2 m east of its wall
    assert world.hit(*local(65.4, 25.0)) == "building"     # the 0.5 m footprint touches it
    assert world.hit(*local(65.6, 25.0)) is None
    assert world.kind_at(*local(62.5, 19.8)) is None and world.kind_at(*local(62.5, 20.2)) == "building"


def test_a_footprint_meets_exactly_the_obstacles_its_25_samples_land_on(tmp_path):
    """ObstacleMap.hit answers in one lookup far from any obstacle; near one (and everywhere) it names
    what the footprint's samples (centre, 12 at half radius, 12 on the rim) land on, worked out here
    from the grid and the affine alone, on a generated world under a rotated, scaled local frame."""
    meta = generate_world(tmp_path, seed=4, size_m=(150.0, 120.0), gsd_m=0.25, blockages=1)
    grid = cv2.imread(str(tmp_path / meta["files"]["obstacles"]), cv2.IMREAD_UNCHANGED)
    names = {int(k): v for k, v in meta["obstacle_classes"].items()}
    th = math.radians(17.0)
    a = np.array([[3.9 * math.cos(th), -3.9 * math.sin(th), 250.0], [3.9 * math.sin(th), 3.9 * math.cos(th), 230.0]])
    world = ObstacleMap(grid, a, names)
    order = ("building", "water", "debris", "fallen_trees", "trees")
    ring = [(math.cos(t), math.sin(t)) for t in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    rng = np.random.default_rng(5)
    rows, cols = np.nonzero(grid)
    pick = rng.integers(0, len(rows), 3000)  # points 0.3-0.7 m from obstacle cells: the footprint's rim
    inv = np.linalg.inv(np.vstack([a, [0, 0, 1]]))
    near = (inv @ np.vstack([cols[pick] + 0.5, rows[pick] + 0.5, np.ones(len(pick))]))[:2].T
    ang = rng.uniform(0, 2 * math.pi, len(pick))
    near += rng.uniform(0.3, 0.7, len(pick))[:, None] * np.column_stack([np.cos(ang), np.sin(ang)])
    hits = 0
    for n, e in np.vstack([rng.uniform(-80.0, 80.0, size=(2000, 2)), near]):
        found = set()
        for dn, de in [(0.0, 0.0)] + [(0.25 * c, 0.25 * s) for c, s in ring] + [(0.5 * c, 0.5 * s) for c, s in ring]:
            col = math.floor(a[0, 0] * (n + dn) + a[0, 1] * (e + de) + a[0, 2])
            row = math.floor(a[1, 0] * (n + dn) + a[1, 1] * (e + de) + a[1, 2])
            if 0 <= col < grid.shape[1] and 0 <= row < grid.shape[0] and grid[row, col]:
                found.add(names.get(int(grid[row, col]), "obstacle"))
        want = min(found, key=lambda k: (order.index(k) if k in order else len(order), k)) if found else None
        assert world.hit(n, e) == want, (n, e)
        hits += want is not None
    assert 200 < hits < 4800  # both kinds of point were asked about


def test_generated_world_has_an_obstacle_layer_clear_of_passable_roads(tmp_path):
    meta = generate_world(tmp_path, seed=4, size_m=(150.0, 120.0), gsd_m=0.25, blockages=1)
    grid = cv2.imread(str(tmp_path / meta["files"]["obstacles"]), cv2.IMREAD_UNCHANGED)
    assert grid.shape == (480, 600) and meta["obstacles_gsd_m"] == 0.25
    names = {meta["obstacle_classes"][str(k)] for k in np.unique(grid) if k}
    assert {"building", "trees"} <= names
    truth = cv2.imread(str(tmp_path / "roads_truth.png"), cv2.IMREAD_GRAYSCALE) > 127
    truth = cv2.resize(truth.astype(np.uint8), grid.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0
    assert not (truth & np.isin(grid, [1, 2])).any()  # no building or tree on a passable road
