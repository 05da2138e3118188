"""Traveling-wave planner properties and image coverage on real road networks."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.survey.camera import SITL_CAMERA, survey_geometry
from gcs.survey.planner import SurveyParams, plan_survey
from gcs.survey.roadnet import load_road_network
from gcs.survey.tsp import distance_matrix, open_tour, tour_length
from gcs.survey.wave import band_edges, path_length, plan_lawnmower, plan_wave
from tests.conftest import shared_path
from tests.survey.footprints import covered

# rover start and goal inside the pyrosm test extract (SE Finland)
START_LONLAT, GOAL_LONLAT = (26.935, 60.525), (26.965, 60.537)


def _random_points(n, seed=0):
    return np.random.default_rng(seed).uniform(-1000, 1000, (n, 2))


@pytest.mark.parametrize("solver, lookahead", [("elkai", True), ("elkai", False), ("numpy", True)])
def test_bands_are_flown_nearest_first_from_a_fixed_start(solver, lookahead):
    pts = _random_points(150)
    start = np.array([-1000.0, -1000.0])
    plan = plan_wave(pts, start, bands=6, solver=solver, lookahead=lookahead)
    assert sorted(plan.order.tolist()) == list(range(150))
    assert np.all(np.diff(plan.band_of) >= 0)
    np.testing.assert_array_equal(plan.path_xy_m[0], start)
    dist = np.hypot(*(pts[plan.order] - start).T)
    for b in range(6):
        inside = dist[plan.band_of == b]
        assert np.all((inside >= plan.edges_m[b] - 1e-9) & (inside <= plan.edges_m[b + 1] + 1e-9))
    assert plan.length_m == pytest.approx(path_length(plan.path_xy_m))
    assert plan.length_m == pytest.approx(sum(plan.band_lengths_m))
    assert plan.global_tour_m <= plan.length_m + 1e-6  # prioritising costs length, never saves it here


def test_one_band_is_the_plain_fixed_start_open_tour():
    pts = _random_points(60, seed=3)
    start = np.zeros(2)
    plan = plan_wave(pts, start, bands=1)
    D = distance_matrix(np.vstack((start, pts)))
    assert plan.length_m == pytest.approx(tour_length(D, open_tour(D, start=0)), rel=1e-9)


def test_band_width_option():
    assert band_edges([0.0, 95.0], band_width_m=40.0).tolist() == [0.0, 40.0, 80.0, 120.0]
    plan = plan_wave(_random_points(80), np.zeros(2), band_width_m=300.0)
    assert np.all(np.diff(plan.edges_m) == 300.0)
    assert np.all(np.diff(plan.band_of) >= 0)


@pytest.fixture(scope="module")
def finland():
    net = load_road_network(shared_path("osm", "pyrosm_test.osm.pbf"))
    geo = survey_geometry(SITL_CAMERA, alt_m=60.0, overlap=0.5, sidelap=0.3, speed_m_s=8.0)
    return net, net.to_xy(*START_LONLAT), net.to_xy(*GOAL_LONLAT), geo


@pytest.mark.parametrize("pattern", ["wave", "lawnmower"])
def test_every_corridor_point_is_imaged_after_pruning(finland, pattern):
    net, s, g, geo = finland
    plan = plan_survey(net, s, g, geo, params=SurveyParams(pattern=pattern, corridor=_cp(), global_tour=False))
    assert plan.pattern == pattern
    pts = plan.corridor.points_xy_m
    if pattern == "wave":
        assert len(plan.waypoints_xy_m) < 0.6 * len(pts)  # pruning removed points ...
        assert len(plan.waypoints_xy_m) < len(plan.candidates_xy_m)  # ... and the flight line made some redundant
    path = np.vstack((plan.start_xy_m, plan.waypoints_xy_m))
    ok = covered(pts, path, trigger_m=geo.trigger_distance_m, across_m=geo.footprint_across_m,
                 along_m=geo.footprint_along_m)
    assert ok.all(), f"{(~ok).sum()} of {len(pts)} corridor points never imaged"  # ... without losing coverage


def _cp():
    from gcs.survey.corridor import CorridorParams

    return CorridorParams(corridor_m=120.0)


def test_auto_picks_the_shorter_flight(finland):
    net, s, g, geo = finland
    plan = plan_survey(net, s, g, geo, params=SurveyParams(pattern="auto", corridor=_cp(), global_tour=False))
    assert plan.wave is not None and plan.lawnmower is not None
    assert plan.length_m == pytest.approx(min(plan.wave.length_m, plan.lawnmower.length_m))


def test_corridor_keeps_the_shortest_path_and_the_box(finland):
    net, s, g, geo = finland
    plan = plan_survey(net, s, g, geo, params=SurveyParams(corridor=_cp(), global_tour=False))
    cor = plan.corridor
    assert cor.connected and cor.path_length_m >= np.hypot(*(cor.goal_xy_m - cor.start_xy_m))
    from gcs.survey.corridor import segment_distance

    d = segment_distance(cor.points_xy_m, cor.start_xy_m, cor.goal_xy_m)
    assert np.all((d <= 120.0 + 1e-6) | cor.on_path)
    assert cor.on_path.sum() >= cor.path_length_m / 10.0  # path densified every 10 m


def test_lawnmower_lanes_cover_a_rectangle():
    import shapely

    poly = shapely.box(0, -50, 400, 50)
    plan = plan_lawnmower(poly, (0.0, 0.0), (400.0, 0.0), lane_spacing_m=40.0)
    assert len(plan.lanes) == 10
    xs = sorted({round(float(a[0]), 6) for a, _ in plan.lanes})
    assert xs == [20.0 + 40.0 * k for k in range(10)]
    grid = np.stack(np.meshgrid(np.linspace(0, 400, 41), np.linspace(-50, 50, 11)), -1).reshape(-1, 2)
    ok = covered(grid, plan.path_xy_m, trigger_m=20.0, across_m=50.0, along_m=40.0)
    assert ok.all()
