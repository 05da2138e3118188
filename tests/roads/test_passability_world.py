"""Passability on a generated world with known blockages (seed 21: debris, flood and fallen trees).

The world, its ground truth and the camera come from ``sitl``; the road mapper is the live one
with the packaged stretch model. Checked against the world's ``blockages.geojson``:

* every blockage gets a *blocked* verdict from positive evidence, and the rover's raster has
  no drivable pixel inside any blockage;
* stretches far from every blockage are (almost) never called blocked;
* a blockage darkened as under a tree's shadow is still not drivable;
* a blockage the survey saw only from the edge of its frames is not drivable;
* the route the rover gets on the resulting map never enters a blockage.
"""

from __future__ import annotations

import json
import pathlib
import shutil

import cv2
import numpy as np
import pytest
import shapely

from gcs.geo.georef import GeoReference
from gcs.roads.passability import PassabilityMap
from gcs.roads.prior import prior_lines_from_geojson
from gcs.roads.roadmap import RoadMapper
from gcs.roads.stretches import ACROSS

SEED = 21
SIZE_M = (400.0, 300.0)


class World:
    def __init__(self, path: pathlib.Path):
        from sitl.world import load_world

        self.path = path
        self.w = load_world(path)
        meta = self.w.meta
        self.gsd = float(meta["gsd_m"])
        self.georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
        self.lines = []
        for lonlat, width in prior_lines_from_geojson(json.loads((path / "prior_roads.geojson").read_text())):
            c, r = self.georef.lonlat_to_pixel(lonlat[:, 0], lonlat[:, 1])
            self.lines.append((np.column_stack([c, r]), width))
        self.blocks = []
        for f in json.loads((path / "blockages.geojson").read_text())["features"]:
            ring = np.asarray(f["geometry"]["coordinates"][0], float)
            c, r = self.georef.lonlat_to_pixel(ring[:, 0], ring[:, 1])
            self.blocks.append((f["properties"]["kind"], shapely.Polygon(np.column_stack([c, r]))))

    def lonlat(self, col: float, row: float) -> tuple[float, float]:
        lon, lat = self.georef.pixel_to_lonlat(np.array([col]), np.array([row]))
        return float(lon[0]), float(lat[0])


def _lawnmower(world: World, line_m: float = 40.0) -> list[tuple[float, float]]:
    w, h = world.w.meta["size_px"]
    m = 20.0 / world.gsd
    pts = []
    for k, y in enumerate(np.arange(m, h - m + 1e-6, line_m / world.gsd)):
        xs = (m, w - m) if k % 2 == 0 else (w - m, m)
        pts += [world.lonlat(xs[0], y)[::-1], world.lonlat(xs[1], y)[::-1]]
    return pts


def _map(world: World, flight: pathlib.Path) -> RoadMapper:
    mapper = RoadMapper(rng=0)
    mapper.set_prior_px(world.lines, world.gsd)
    for tj in sorted((flight / "truth").glob("*.json")):
        t = json.loads(tj.read_text())
        img = cv2.imread(str(flight / "images" / t["image"]), cv2.IMREAD_COLOR)
        mapper.add_frame(img, np.linalg.inv(np.asarray(t["H_ortho_to_image"], float)))
    return mapper


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> World:
    from sitl.world import generate_world

    path = tmp_path_factory.mktemp("pass_world") / "world"
    generate_world(path, seed=SEED, size_m=SIZE_M, gsd_m=0.15, blockages=3)
    w = World(path)
    assert sorted(k for k, _ in w.blocks) == ["debris", "flood", "trees"]
    return w


@pytest.fixture(scope="module")
def surveyed(world, tmp_path_factory) -> tuple[World, RoadMapper]:
    from sitl.camera import render_sequence

    flight = tmp_path_factory.mktemp("pass_flight")
    render_sequence(world.path, _lawnmower(world), flight, spacing_m=18.0, altitude_m=60.0, seed=SEED)
    return world, _map(world, flight)


def _drivable_inside(world: World, mapper: RoadMapper, poly: shapely.Polygon) -> int:
    """Pixels of the rover's raster (road and known) inside the blockage polygon."""
    h, w = world.w.roads_truth.shape
    road, known = mapper.routable((0, 0, w, h))
    inside = np.zeros((h, w), np.uint8)
    cv2.fillPoly(inside, [np.round(np.asarray(poly.exterior.coords)).astype(np.int32)], 1)
    return int((road & known & inside.astype(bool)).sum())


def _coverage(pm: PassabilityMap, poly: shapely.Polygon) -> np.ndarray:
    c = pm.grid.grid[:, :, ACROSS // 2]
    return shapely.contains_xy(poly, c[..., 0], c[..., 1]).mean(1)


@pytest.mark.slow
def test_every_blockage_is_blocked_and_never_passable(surveyed) -> None:
    world, mapper = surveyed
    pm = mapper.passability
    codes = pm.state_codes()
    for kind, poly in world.blocks:
        cov = _coverage(pm, poly)
        assert (codes[cov > 0] == -1).any(), (f"{kind}: no blocked stretch (coverage {cov[cov > 0].round(2)}, "
                                                f"codes {codes[cov > 0]}, frames {pm.frames[cov > 0]}, "
                                                f"log-odds {pm.logodds[cov > 0].round(1)})")
        assert (pm.block_votes[codes == -1] >= pm.params.min_block_votes).all()  # positive evidence
        assert _drivable_inside(world, mapper, poly) == 0, f"{kind}: drivable road inside the blockage"


def test_far_from_blockages_almost_nothing_is_blocked(surveyed) -> None:
    world, mapper = surveyed
    pm = mapper.passability
    codes = pm.state_codes()
    centres = np.array([s.centre_px for s in pm.stretches])
    far = np.ones(len(pm), bool)
    for _, poly in world.blocks:
        far &= ~shapely.dwithin(poly, shapely.points(centres), 15.0 / world.gsd)
    seen = far & (pm.frames > 0)
    assert seen.sum() > 200
    assert (codes[seen] == -1).mean() <= 0.02
    print("far from blockages:", {k: float((codes[seen] == c).mean()) for k, c in (("passable", 1), ("unknown", 0))})
    assert (codes[seen] == 1).mean() >= 0.7  # the survey saw most of the network well (this world is half forest)


def _shadowed_world(world: World, dst: pathlib.Path, strength: float = 0.45) -> World:
    """A copy of the world with a tree's shadow over its fallen-trees blockage and 25 m around it."""
    from sitl.world.world import _write_rasters

    shutil.copytree(world.path, dst)
    ortho = world.w.ortho.copy()
    _, poly = next(b for b in world.blocks if b[0] == "trees")
    mask = np.zeros(ortho.shape[:2], np.uint8)
    ring = np.asarray(poly.buffer(25.0 / world.gsd).exterior.coords, np.int32)
    cv2.fillPoly(mask, [ring], 1)
    ortho[mask > 0] = (ortho[mask > 0] * (1.0 - strength)).astype(np.uint8)
    _write_rasters(dst, ortho, world.w.roads_truth.astype(np.uint8) * 255, world.w.georef)
    return World(dst)


@pytest.mark.slow
def test_blockage_in_tree_shadow_is_not_passable(world, tmp_path) -> None:
    from sitl.camera import render_sequence

    dark = _shadowed_world(world, tmp_path / "dark")
    _, poly = next(b for b in dark.blocks if b[0] == "trees")
    c = poly.centroid
    # two passes over the blockage
    route = [dark.lonlat(c.x - 700, c.y)[::-1], dark.lonlat(c.x + 700, c.y)[::-1],
             dark.lonlat(c.x + 700, c.y + 120)[::-1], dark.lonlat(c.x - 700, c.y + 120)[::-1]]
    render_sequence(dark.path, route, tmp_path / "flight", spacing_m=15.0, altitude_m=60.0, seed=3)
    mapper = _map(dark, tmp_path / "flight")
    pm = mapper.passability
    cov = _coverage(pm, poly)
    assert (pm.frames[cov > 0.3] > 0).any(), "the flight did not see the blockage"
    assert _drivable_inside(dark, mapper, poly) == 0, f"shadowed fallen trees drivable: {pm.state_codes()[cov > 0]}"


@pytest.mark.slow
def test_blockage_seen_only_from_the_frame_edge_is_not_passable(world, tmp_path) -> None:
    from sitl.camera import render_sequence

    _, poly = next(b for b in world.blocks if b[0] == "debris")
    c = poly.centroid
    off = 37.0 / world.gsd  # the footprint reaches ~41 m to each side of the track
    for name, dy in (("north", -off), ("south", off)):
        route = [world.lonlat(c.x - 500, c.y + dy)[::-1], world.lonlat(c.x + 500, c.y + dy)[::-1]]
        flight = tmp_path / name
        render_sequence(world.path, route, flight, spacing_m=15.0, altitude_m=60.0, seed=4)
        mapper = _map(world, flight)
        assert _drivable_inside(world, mapper, poly) == 0, f"{name}: edge-seen debris drivable"


@pytest.mark.slow
def test_route_on_the_map_never_enters_a_blockage(surveyed) -> None:
    from gcs.routing.frontier import RouteParams, plan_route

    world, mapper = surveyed
    h, w = world.w.roads_truth.shape
    canvas = (0, 0, w, h)
    road, known = mapper.routable(canvas)
    pm = mapper.passability
    codes = pm.state_codes()
    for kind, poly in world.blocks:
        cov = _coverage(pm, poly)
        inside = [pm.stretches[i] for i in np.flatnonzero(cov > 0.3)]
        road_id = inside[0].road
        ends = [s for s in pm.stretches if s.road == road_id and s.layer == 0 and codes[s.id] == 1]
        if len(ends) < 2:
            continue
        # from one end of the blocked road to the other: the route must go round (or be impossible)
        a, b = ends[0].centre_px, ends[-1].centre_px
        res = plan_route(road, tuple(a), tuple(b), known=known, params=RouteParams(planner="astar"), rng=0)
        if res.ok and len(res.array) >= 2:
            line = shapely.LineString(np.asarray(res.array, float))
            assert not line.intersects(poly), f"{kind}: route through the blockage"
