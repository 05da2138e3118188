"""One survey split among several copters: altitude bands, coverage, makespan, homes, replan assignment."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from gcs.survey.camera import SITL_CAMERA, survey_geometry
from gcs.survey.corridor import CorridorParams, build_corridor
from gcs.survey.fleet import (
    Aircraft,
    AircraftState,
    FleetParams,
    assign_replan,
    fleet_altitudes,
    flight_time_s,
    make_fleet,
    split_survey,
)
from gcs.survey.planner import SurveyParams, plan_survey
from gcs.survey.roadnet import parse_geojson_roads
from tests.survey.footprints import covered

# a long ladder: two east-west roads 0.002 deg (~222 m) apart, 0.03 deg (~2.2 km) long, a rung every 0.005 deg
LON0, LAT0, LENGTH_DEG = 10.0, 48.0, 0.03
ROADS = [[[LON0, LAT0], [LON0 + LENGTH_DEG, LAT0]], [[LON0, LAT0 + 0.002], [LON0 + LENGTH_DEG, LAT0 + 0.002]]]
ROADS += [[[LON0 + x, LAT0], [LON0 + x, LAT0 + 0.002]] for x in np.arange(0.0, LENGTH_DEG + 1e-9, 0.005).tolist()]
START_LL, GOAL_LL = (LON0, LAT0), (LON0 + LENGTH_DEG, LAT0 + 0.002)
PARAMS = SurveyParams(corridor=CorridorParams(corridor_m=150.0), global_tour=False)
OVERLAP, SIDELAP, SPEED = 0.5, 0.3, 8.0


@pytest.fixture(scope="module")
def ladder():
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": i}, "geometry": {"type": "LineString", "coordinates": c}}
        for i, c in enumerate(ROADS)]}
    return parse_geojson_roads(json.dumps(fc))


def _ends(net):
    return net.to_xy(*START_LL), net.to_xy(*GOAL_LL)


def _fleet(homes_ll, base_alt_m=60.0):
    return make_fleet(homes_ll, SITL_CAMERA, base_alt_m=base_alt_m, overlap=OVERLAP, sidelap=SIDELAP,
                      speed_m_s=SPEED)


def _cover_radius(alt_m):
    """The sim camera's cover radius, from its datasheet numbers (6.17 x 4.6275 mm, f 4.5 mm, landscape)."""
    across, along = 6.17 * alt_m / 4.5, 4.6275 * alt_m / 4.5
    return 0.5 * (min(across, along) - along * (1.0 - OVERLAP))


def _dist_to_polyline(points, line):
    p = np.asarray(points, float)[:, None, :]
    a, b = line[:-1][None], line[1:][None]
    ab = b - a
    t = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    return np.hypot(*(p - (a + t[..., None] * ab)).transpose(2, 0, 1)).min(axis=1)


def _makespan(plans, fleet):
    return max(flight_time_s(p, a) for p, a in zip(plans, fleet))


# ----------------------------------------------------------------------------- altitudes, aircraft


def test_altitudes_are_distinct_bands_ten_metres_apart():
    assert fleet_altitudes(1, 60.0) == (60.0,)
    assert fleet_altitudes(3, 60.0) == (60.0, 70.0, 80.0)
    assert fleet_altitudes(2, 45.0, step_m=12.5) == (45.0, 57.5)


@pytest.mark.parametrize("n, base, step", [(0, 60.0, 10.0), (2, 0.0, 10.0), (2, 60.0, 5.0), (1.5, 60.0, 10.0)])
def test_altitudes_refuse_no_copter_no_height_or_a_step_inside_one_band(n, base, step):
    with pytest.raises(ValueError):
        fleet_altitudes(n, base, step_m=step)


def test_each_copter_triggers_from_its_own_altitude():
    fleet = _fleet([(LON0, LAT0), (LON0 + 0.001, LAT0)])
    assert [a.alt_m for a in fleet] == [60.0, 70.0]
    # trigger = along-track footprint (4.6275 mm * H / 4.5 mm) * (1 - overlap)
    for a in fleet:
        assert a.geometry.trigger_distance_m == pytest.approx(4.6275 * a.alt_m / 4.5 * 0.5)
    with pytest.raises(ValueError, match="geometry"):
        Aircraft("x", (LON0, LAT0), 70.0, SPEED, fleet[0].geometry)


def test_two_copters_in_one_band_are_refused(ladder):
    s, g = _ends(ladder)
    geo = survey_geometry(SITL_CAMERA, alt_m=60.0, speed_m_s=SPEED)
    geo2 = survey_geometry(SITL_CAMERA, alt_m=65.0, speed_m_s=SPEED)
    pair = (Aircraft("a", START_LL, 60.0, SPEED, geo), Aircraft("b", GOAL_LL, 65.0, SPEED, geo2))
    with pytest.raises(ValueError, match="altitude band"):
        split_survey(ladder, s, g, pair, PARAMS)
    with pytest.raises(ValueError):
        split_survey(ladder, s, g, (), PARAMS)


# ----------------------------------------------------------------------------- split


@pytest.mark.slow
def test_one_aircraft_flies_what_plan_survey_plans(ladder):
    s, g = _ends(ladder)
    (a,) = _fleet([(LON0 + 0.01, LAT0)])
    for params in (PARAMS, SurveyParams()):
        (plan,) = split_survey(ladder, s, g, [a], params)
        ref = plan_survey(ladder, s, g, a.geometry, params=params)
        np.testing.assert_array_equal(plan.waypoints_xy_m, ref.waypoints_xy_m)
        assert plan.length_m == ref.length_m


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3])
def test_shares_image_every_corridor_point(ladder, n):
    s, g = _ends(ladder)
    fleet = _fleet([(LON0 + 0.0005 * k, LAT0 - 0.0005) for k in range(n)])
    plans = split_survey(ladder, s, g, fleet, PARAMS)
    assert len(plans) == n
    corridor = build_corridor(ladder, s, g, params=PARAMS.corridor).points_xy_m
    shares = [p.corridor.points_xy_m for p in plans]
    union = np.vstack(shares)
    assert union.shape == corridor.shape  # each corridor point in exactly one share
    assert {tuple(np.round(p, 6)) for p in union} == {tuple(np.round(p, 6)) for p in corridor}
    for plan, a, pts in zip(plans, fleet, shares):
        assert len(plan.waypoints_xy_m) > 1, f"{a.name} has nothing to fly"
        line = plan.waypoints_xy_m  # as flown after the leg from home
        assert _dist_to_polyline(pts, line).max() <= _cover_radius(a.alt_m) + 1e-6
        g_ = a.geometry
        ok = covered(pts, line, trigger_m=g_.trigger_distance_m, across_m=g_.footprint_across_m,
                     along_m=g_.footprint_along_m)
        assert ok.all(), f"{a.name}: {(~ok).sum()} of {len(pts)} points never in a picture"


@pytest.mark.slow
def test_two_copters_finish_a_long_corridor_much_sooner_than_one(ladder):
    s, g = _ends(ladder)
    homes = [(LON0 - 0.0005, LAT0 - 0.0005), (LON0 - 0.0005 + 0.00054, LAT0 - 0.0005)]  # ~40 m apart
    one = _fleet(homes[:1])
    two = _fleet(homes)
    t1 = _makespan(split_survey(ladder, s, g, one, PARAMS), one)
    t2 = _makespan(split_survey(ladder, s, g, two, PARAMS), two)
    assert t2 < 0.65 * t1, (t1, t2)


@pytest.mark.slow
def test_homes_at_opposite_ends_each_take_their_own_end(ladder):
    s, g = _ends(ladder)
    west, east = (LON0 - 0.0005, LAT0 - 0.0005), (LON0 + LENGTH_DEG + 0.0005, LAT0 - 0.0005)
    west_x, east_x = float(ladder.to_xy(*west)[0]), float(ladder.to_xy(*east)[0])
    for flip in (False, True):
        fleet = _fleet([east, west] if flip else [west, east])
        plans = split_survey(ladder, s, g, fleet, PARAMS)
        w_plan, e_plan = (plans[1], plans[0]) if flip else (plans[0], plans[1])
        w_x, e_x = w_plan.corridor.points_xy_m[:, 0], e_plan.corridor.points_xy_m[:, 0]
        assert w_x.max() < e_x.min() + 50.0  # two sectors, the west one west of the east one
        assert w_x.max() - west_x > 500.0 and east_x - e_x.min() > 500.0  # each a good part of the ladder
        assert abs(w_plan.waypoints_xy_m[0, 0] - west_x) < 100.0  # each tour starts at its own end
        assert abs(e_plan.waypoints_xy_m[0, 0] - east_x) < 100.0


@pytest.mark.slow
def test_the_copter_nearest_the_rover_takes_the_rover_s_ground_and_starts_over_it(ladder):
    s, g = _ends(ladder)
    far, near = (LON0 + 0.012, LAT0 - 0.0005), (LON0 + 0.001, LAT0 - 0.0005)
    fleet = _fleet([far, near])
    plans = split_survey(ladder, s, g, fleet, PARAMS)
    near_plan = plans[1]
    assert np.hypot(*(near_plan.corridor.points_xy_m - s).T).min() < 1.0  # the rover's own spot is its
    np.testing.assert_allclose(near_plan.waypoints_xy_m[0], s, atol=1.0)  # and it starts there


@pytest.mark.slow
def test_rover_first_starts_the_rover_s_share_at_the_rover_even_from_a_far_home(ladder):
    s, g = _ends(ladder)
    mid, east = (LON0 + LENGTH_DEG / 2, LAT0 - 0.0005), (LON0 + LENGTH_DEG + 0.0005, LAT0 - 0.0005)
    fleet = _fleet([east, mid])  # the middle copter is over the rover first, from 1.1 km off
    free = split_survey(ladder, s, g, fleet, PARAMS)
    forced = split_survey(ladder, s, g, fleet, PARAMS, fleet=FleetParams(rover_first=True))
    for plans in (free, forced):
        assert np.hypot(*(plans[1].corridor.points_xy_m - s).T).min() < 1.0  # the rover's sector is the middle's
    assert np.hypot(*(free[1].waypoints_xy_m[0] - s)) > 300.0  # left alone, it starts on its home's side
    np.testing.assert_allclose(forced[1].waypoints_xy_m[0], s, atol=1.0)


@pytest.mark.slow
def test_two_rovers_corridors_are_both_imaged(ladder):
    starts = np.array([ladder.to_xy(*START_LL), ladder.to_xy(LON0, LAT0 + 0.002)])
    goals = np.array([ladder.to_xy(LON0 + 0.012, LAT0), ladder.to_xy(LON0 + LENGTH_DEG, LAT0 + 0.002)])
    fleet = _fleet([(LON0, LAT0 - 0.0005), (LON0 + 0.00054, LAT0 - 0.0005)])
    plans = split_survey(ladder, starts, goals, fleet, PARAMS)
    union = np.vstack([p.corridor.points_xy_m for p in plans])
    for st, go in zip(starts, goals):
        pts = build_corridor(ladder, st, go, params=PARAMS.corridor).points_xy_m
        d = np.hypot(*(pts[:, None, :] - union[None]).transpose(2, 0, 1)).min(axis=1)
        assert d.max() <= 1.0  # every point of both corridors is in some share (up to the dedupe)
    for plan, a in zip(plans, fleet):
        assert _dist_to_polyline(plan.corridor.points_xy_m, plan.waypoints_xy_m).max() <= _cover_radius(a.alt_m)


@pytest.mark.slow
def test_the_one_tour_comparison_leaves_the_shares_as_they_are(ladder):
    s, g = _ends(ladder)
    fleet = _fleet([(LON0, LAT0 - 0.0005), (LON0 + 0.00054, LAT0 - 0.0005)])
    plain = split_survey(ladder, s, g, fleet, PARAMS)
    compared = split_survey(ladder, s, g, fleet, dataclasses.replace(PARAMS, global_tour=True))
    for a, b in zip(plain, compared):
        np.testing.assert_array_equal(a.waypoints_xy_m, b.waypoints_xy_m)
        assert a.summary()["global_tour_m"] is None and b.summary()["global_tour_m"] > 0


def test_mismatched_rovers_are_refused(ladder):
    s, g = _ends(ladder)
    fleet = _fleet([START_LL, GOAL_LL])
    with pytest.raises(ValueError, match="goals"):
        split_survey(ladder, np.array([s, s]), np.array([g, g, g]), fleet, PARAMS)
    with pytest.raises(ValueError, match="rovers"):
        split_survey(ladder, s, g, fleet, PARAMS, rovers_xy_m=np.array([s, g]))


def test_a_share_with_no_ground_is_an_empty_plan(ladder):
    """More copters than the corridor needs: the extra one stays home with an empty plan."""
    s = ladder.to_xy(*START_LL)
    g = ladder.to_xy(LON0 + 0.0002, LAT0)  # a 15 m corridor along the first road
    small = dataclasses.replace(PARAMS, corridor=CorridorParams(corridor_m=1.0))
    fleet = _fleet([(LON0, LAT0 - 0.0001), (LON0 + 0.01, LAT0 - 0.01), (LON0 + 0.02, LAT0 - 0.02)])
    plans = split_survey(ladder, s, g, fleet, small)
    assert len(plans) == 3
    assert sum(len(p.corridor.points_xy_m) for p in plans) == len(build_corridor(
        ladder, s, g, params=small.corridor).points_xy_m)
    assert len(plans[0].waypoints_xy_m) > 0
    assert any(p.waypoints_xy_m.size == 0 for p in plans[1:])
    assert [flight_time_s(p, a) for p, a in zip(plans, fleet) if p.waypoints_xy_m.size == 0] == [0.0] * sum(
        p.waypoints_xy_m.size == 0 for p in plans)


# ----------------------------------------------------------------------------- replan assignment


def test_replan_goes_to_the_nearer_idle_copter():
    states = [AircraftState((1000.0, 0.0), 0.0, True), AircraftState((100.0, 0.0), 0.0, True)]
    assert assign_replan(states, (0.0, 0.0), 8.0) == 1
    assert assign_replan(states[::-1], (0.0, 0.0), 8.0) == 0


def test_replan_skips_a_busy_copter_when_a_free_one_gets_there_first():
    # the busy one is over the target but needs 200 s more; the free one is 800 m (100 s) away
    states = [((0.0, 0.0), 200.0, True), ((800.0, 0.0), 0.0, True)]
    assert assign_replan(states, (0.0, 0.0), 8.0) == 1
    # with 50 s left the busy one is there first
    assert assign_replan([((0.0, 0.0), 50.0, True), ((800.0, 0.0), 0.0, True)], (0.0, 0.0), 8.0) == 0


def test_replan_ignores_unavailable_copters_and_uses_each_speed():
    states = [((10.0, 0.0), 0.0, False), ((500.0, 0.0), 0.0, True), ((900.0, 0.0), 0.0, True)]
    assert assign_replan(states, (0.0, 0.0), 8.0) == 1
    assert assign_replan(states, (0.0, 0.0), [8.0, 4.0, 12.0]) == 2  # 125 s against 75 s
    assert assign_replan([((0.0, 0.0), 0.0, False)], (0.0, 0.0), 8.0) is None
    assert assign_replan([], (0.0, 0.0), 8.0) is None
    with pytest.raises(ValueError):
        assign_replan(states, (0.0, 0.0), [8.0, 8.0])
    with pytest.raises(ValueError):
        assign_replan([((0.0, 0.0), -1.0, True)], (0.0, 0.0), 8.0)
