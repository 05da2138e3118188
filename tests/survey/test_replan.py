"""Replanning from the rover's position: blocked roads go out of the network, mapped areas out of the survey."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import shapely

from gcs.survey.camera import SITL_CAMERA, survey_geometry
from gcs.survey.corridor import CorridorParams, segment_distance
from gcs.survey.planner import SurveyParams, plan_survey
from gcs.survey.replan import replan_survey
from gcs.survey.roadnet import parse_geojson_roads

# a ladder: two parallel east-west roads 0.004 deg (~445 m) apart joined by three rungs
LON0, LAT0 = 10.0, 48.0
ROADS = [
    [[LON0, LAT0], [LON0 + 0.012, LAT0]],
    [[LON0, LAT0 + 0.004], [LON0 + 0.012, LAT0 + 0.004]],
    [[LON0, LAT0], [LON0, LAT0 + 0.004]],
    [[LON0 + 0.006, LAT0], [LON0 + 0.006, LAT0 + 0.004]],
    [[LON0 + 0.012, LAT0], [LON0 + 0.012, LAT0 + 0.004]],
]
GEO = survey_geometry(SITL_CAMERA, alt_m=60.0)
PARAMS = SurveyParams(corridor=CorridorParams(corridor_m=60.0), global_tour=False)


@pytest.fixture(scope="module")
def ladder():
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": i}, "geometry": {"type": "LineString", "coordinates": c}}
        for i, c in enumerate(ROADS)]}
    return parse_geojson_roads(json.dumps(fc))


def test_blocked_road_moves_the_path_round_it(ladder):
    start, goal = (LON0, LAT0), (LON0 + 0.012, LAT0)
    base = plan_survey(ladder, ladder.to_xy(*start), ladder.to_xy(*goal), GEO, params=PARAMS)
    assert base.corridor.path_length_m == pytest.approx(0.012 * 111320 * np.cos(np.radians(48)), rel=0.01)
    block = shapely.Point(LON0 + 0.009, LAT0)
    plan = replan_survey(ladder, current_lonlat=start, goal_lonlat=goal, geometry=GEO, blocked_lonlat=[block],
                         params=PARAMS)
    assert plan.blocked_edges >= 1 and plan.corridor.connected
    assert plan.corridor.path_length_m > base.corridor.path_length_m + 800  # up the rung and along the top road
    bxy = ladder.to_xy(*block.coords[0])
    path = plan.corridor.path_xy_m
    assert min(segment_distance(bxy, a, b)[0] for a, b in zip(path[:-1], path[1:])) > 15.0
    # the detour's far road is now in the survey: the flight line passes over it
    top = ladder.to_xy(LON0 + 0.009, LAT0 + 0.004)
    flight = np.vstack((plan.start_xy_m, plan.waypoints_xy_m))
    assert min(segment_distance(top, a, b)[0] for a, b in zip(flight[:-1], flight[1:])) <= GEO.cover_radius_m


def test_cut_network_keeps_the_box_and_says_not_connected(ladder):
    blocks = [shapely.Point(LON0 + 0.006, LAT0 + 0.002), shapely.Point(LON0 + 0.009, LAT0),
              shapely.Point(LON0 + 0.009, LAT0 + 0.004)]
    plan = replan_survey(ladder, current_lonlat=(LON0 + 0.001, LAT0), goal_lonlat=(LON0 + 0.012, LAT0), geometry=GEO,
                         blocked_lonlat=blocks, params=PARAMS)
    assert not plan.corridor.connected and plan.summary()["connected"] is False
    assert plan.waypoints_xy_m.shape[0] > 0


def test_a_rover_cut_off_on_a_spur_has_no_path_from_a_road_elsewhere():
    """A blockage that cuts the rover's dead-end spur off: the replan has no path (the first survey's
    fallback, snapping a start on a stray fragment to the main network, must not pretend one from the
    road 110 m away: its corridor would be mapped already and the daemon say "nothing left")."""
    spur = [[LON0, LAT0], [LON0, LAT0 - 0.001]]  # south from the ladder's corner
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": i}, "geometry": {"type": "LineString", "coordinates": c}}
        for i, c in enumerate([*ROADS, spur])]}
    net = parse_geojson_roads(json.dumps(fc))
    rover, goal = (LON0, LAT0 - 0.001), (LON0 + 0.012, LAT0)
    free = replan_survey(net, current_lonlat=rover, goal_lonlat=goal, geometry=GEO, params=PARAMS)
    assert free.corridor.connected  # up the spur and along the bottom road
    cut = replan_survey(net, current_lonlat=rover, goal_lonlat=goal, geometry=GEO, params=PARAMS,
                        blocked_lonlat=[shapely.Point(LON0, LAT0 - 0.0003)])
    assert cut.blocked_edges >= 1
    assert not cut.corridor.connected and cut.summary()["connected"] is False
    assert cut.corridor.start_snap.distance_m < 1.0  # planned from the rover, not from the bottom road
    # the first survey keeps its fallback: a start on a stray fragment is snapped to the main network
    first = plan_survey(net.without_edges(np.asarray(
        [bool(segment_distance(net.to_xy(LON0, LAT0 - 0.0003), net.xy_m[a], net.xy_m[b])[0] < 3.0)
         for a, b in net.edges])), net.to_xy(*rover), net.to_xy(*goal), GEO, params=PARAMS)
    assert first.corridor.connected


def test_mapped_area_is_left_out_and_the_wave_starts_at_the_rover(ladder):
    mapped = shapely.box(LON0 - 0.001, LAT0 - 0.001, LON0 + 0.0055, LAT0 + 0.001)
    rover = (LON0 + 0.005, LAT0)
    plan = replan_survey(ladder, current_lonlat=rover, goal_lonlat=(LON0 + 0.012, LAT0), geometry=GEO,
                         mapped_lonlat=mapped, params=PARAMS)
    assert plan.excluded_points > 0
    ll = np.asarray(plan.waypoints_lonlat())
    # the aircraft comes from its own home: it flies to the rover first, then only over unmapped roads
    np.testing.assert_allclose(ll[0], rover, atol=1e-6)
    assert len(ll) > 1 and not np.any(shapely.contains_xy(mapped, ll[1:, 0], ll[1:, 1]))
    np.testing.assert_allclose(plan.start_xy_m, ladder.to_xy(*rover), atol=0.5)
    assert np.all(np.diff(plan.band_of) >= 0)


@pytest.mark.slow
def test_world_blockages_push_the_path_off_the_blocked_road(world_roads):
    from shapely.geometry import shape

    from gcs.survey.roadnet import load_road_network

    path, meta = world_roads
    net = load_road_network(path)
    blocks = [shape(f["geometry"]) for f in json.loads((path.parent / "blockages.geojson").read_text())["features"]]
    start = (meta["rover_start"]["lon_deg"], meta["rover_start"]["lat_deg"])
    goal = (meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    plan = replan_survey(net, current_lonlat=start, goal_lonlat=goal, geometry=GEO, blocked_lonlat=blocks)
    assert plan.blocked_edges > 0 and plan.corridor.connected
    # the world's own routes (world.json): prior graph shortest path, and the truth once blocked
    assert plan.corridor.path_length_m > meta["rover_route"]["graph_prior_m"] * 1.05
    from gcs.survey.replan import project_geometry

    blocked_xy = project_geometry(net, shapely.union_all(blocks))
    assert shapely.distance(shapely.LineString(plan.corridor.path_xy_m), blocked_xy) > 10.0


@pytest.mark.parametrize("look_margin_m", [0.0, 10.6])
def test_a_revisit_point_covered_only_by_the_leg_from_the_rover_is_flown_over(ladder, look_margin_m):
    """The planner's path starts at the rover, and its pruning counts points near that first leg as
    covered; the aircraft comes from elsewhere (its home), so the mission must fly that leg too."""
    mapped = shapely.box(LON0 - 0.001, LAT0 - 0.001, LON0 + 0.013, LAT0 + 0.005)   # all of it mapped
    rover = (LON0 + 0.004, LAT0)
    look = (LON0 + 0.0042, LAT0)          # an unknown stretch beside the rover, looked at again
    far = (LON0 + 0.009, LAT0)            # and one farther on
    geo = dataclasses.replace(GEO, look_margin_m=look_margin_m)  # a pitched camera's frames land off the aircraft
    assert geo.cover_radius_m == pytest.approx(GEO.cover_radius_m - look_margin_m)
    plan = replan_survey(ladder, current_lonlat=rover, goal_lonlat=(LON0 + 0.012, LAT0), geometry=geo,
                         mapped_lonlat=mapped, revisit_lonlat=[look, far], params=PARAMS)
    wp = np.asarray(plan.waypoints_lonlat())
    path = shapely.LineString(np.asarray(ladder.to_xy(wp[:, 0], wp[:, 1])).reshape(-1, 2))  # as flown
    for ll in (look, far):
        assert path.distance(shapely.Point(ladder.to_xy(*ll))) <= geo.cover_radius_m


def test_the_deciding_stretches_are_the_doubtful_ones_on_the_way_round_the_blocked_ones(ladder):
    """Nothing left to fly: of the stretches still unknown after every look, the ones the shortest way
    round the blocked stretches runs over are named, with that way's length; none when the blockages
    alone cut the rover off, or when the doubtful ones lie off that way."""
    from pyproj import Geod

    from gcs.survey.replan import Deciding, ReplanParams, deciding_stretches

    start, goal = (LON0 + 0.001, LAT0), (LON0 + 0.012, LAT0)
    blocked = [(LON0 + 0.009, LAT0)]  # on the bottom road, east of the rover
    on_way = (LON0, LAT0 + 0.002)  # the west rung: the way round climbs it (the ladder's roads meet at their ends)
    off_way = (LON0 + 0.006, LAT0 + 0.002)  # the middle rung, not on that way
    found = deciding_stretches(ladder, current_lonlat=start, goal_lonlat=goal, blocked_lonlat=blocked,
                               doubt_lonlat=[off_way, on_way], replan=ReplanParams(blocked_radius_m=3.0))
    assert found.lonlat == (on_way,)
    g = Geod(ellps="WGS84")
    legs = [(start, (LON0, LAT0)), ((LON0, LAT0), (LON0, LAT0 + 0.004)),
            ((LON0, LAT0 + 0.004), (LON0 + 0.012, LAT0 + 0.004)), ((LON0 + 0.012, LAT0 + 0.004), goal)]
    expected = sum(g.inv(a[0], a[1], b[0], b[1])[2] for a, b in legs)
    assert found.length_m == pytest.approx(expected, rel=0.01)
    # the east rung blocked too: no way is left, even over the doubtful stretches
    walls = blocked + [(LON0 + 0.012, LAT0 + 0.001)]
    assert deciding_stretches(ladder, current_lonlat=start, goal_lonlat=goal, blocked_lonlat=walls,
                              doubt_lonlat=[on_way, off_way], replan=ReplanParams(blocked_radius_m=3.0)) == Deciding()
    # nothing doubtful on the way: nothing to decide
    assert deciding_stretches(ladder, current_lonlat=start, goal_lonlat=goal, blocked_lonlat=blocked,
                              doubt_lonlat=[off_way], replan=ReplanParams(blocked_radius_m=3.0)) == Deciding()
    # the area of operations leaves the west rung out: a stretch past it has no picture to judge it by
    # and no route would take it, so there is nothing to decide there
    area = [(LON0 + 0.0005, LAT0 - 0.001), (LON0 + 0.013, LAT0 - 0.001), (LON0 + 0.013, LAT0 + 0.005),
            (LON0 + 0.0005, LAT0 + 0.005)]
    assert deciding_stretches(ladder, current_lonlat=start, goal_lonlat=goal, blocked_lonlat=blocked,
                              doubt_lonlat=[on_way], area_lonlat=area,
                              replan=ReplanParams(blocked_radius_m=3.0)) == Deciding()
    wide = [(LON0 - 0.001, LAT0 - 0.001), (LON0 + 0.013, LAT0 - 0.001), (LON0 + 0.013, LAT0 + 0.005),
            (LON0 - 0.001, LAT0 + 0.005)]
    assert deciding_stretches(ladder, current_lonlat=start, goal_lonlat=goal, blocked_lonlat=blocked,
                              doubt_lonlat=[on_way], area_lonlat=wide,
                              replan=ReplanParams(blocked_radius_m=3.0)).lonlat == (on_way,)
