"""The route pushed is the route driven, and it stays on the road (issue 21).

Each scene has true roads (centrelines with widths) and the map the GCS would hold of them
(passable corridors, the detector's road pixels off the network, the known area). The rover
drives straight legs ``rover -> item 1 -> item 2 ...``; the check is geometric, against the true
centrelines (``roadscene.excursion_m``), not against the rasters the code routes on.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gcs.daemon.route_plan import plan_rover_route
from gcs.settings import Settings
from tests.routing.roadscene import GSD_M, Scene, arc, excursion_m

SETTINGS = Settings(route_planner="astar", rover_width_m=1.0, route_corner_margin_m=0.5)


def _drive(scene: Scene, plan) -> np.ndarray:
    """The polyline the rover drives: its position (the mission's home), then every item."""
    assert plan.ok and plan.refused is None, (plan.status, plan.reason, plan.refused)
    return scene.px(plan.waypoints_lonlat)


def _curve_scene(*, yards: bool = True, known_to_x: int | None = None) -> tuple[Scene, np.ndarray]:
    """A 6 m road curving round a block of houses (a half circle of radius 60 m), the detector's
    road pixels on it and, with ``yards``, on the grey roofs and paved yards inside the curve too."""
    h, w = 500, 800
    road = arc(400, 470, 300, 178, 2)
    detected = np.zeros((h, w), np.uint8)
    cv2.polylines(detected, [np.round(road).astype(np.int32).reshape(-1, 1, 2)], False, 1, int(6 / GSD_M))
    if yards:  # houses, roofs and yards inside the curve read as road, touching it
        cv2.rectangle(detected, (130, 200), (670, 470), 1, -1)
    known = None
    if known_to_x is not None:
        known = np.zeros((h, w), bool)
        known[:, :known_to_x] = True
    return Scene([(road, 6.0)], (h, w), detected=detected.astype(bool), known=known), road


def test_a_curved_road_with_houses_inside_the_curve_is_driven_on_the_road():
    scene, road = _curve_scene()
    start, goal = scene.lonlat(road[0]), scene.lonlat(road[-1])
    plan = plan_rover_route(scene.snapshot(), start, goal, SETTINGS)
    assert plan.status == "exact" and plan.planner == "network"
    assert excursion_m(scene, scene.lines, _drive(scene, plan)) <= 0.05


def test_a_repush_while_the_rover_is_mid_curve_starts_on_the_road():
    scene, road = _curve_scene()
    mid = road[25]
    inward = (np.array([400.0, 470.0]) - mid) / np.hypot(*(np.array([400.0, 470.0]) - mid))
    rover = mid + inward * (1.5 / GSD_M)  # 1.5 m inside the centreline, on the inner lane
    plan = plan_rover_route(scene.snapshot(), scene.lonlat(rover), scene.lonlat(road[-1]), SETTINGS)
    drive = _drive(scene, plan)
    assert np.allclose(drive[0], rover, atol=0.05)
    assert excursion_m(scene, scene.lines, drive) <= 0.05
    # the first item lies ahead on the road, not back at the nearest centreline point
    ahead = np.dot(drive[1] - rover, road[26] - road[24]) > 0
    assert ahead


def test_a_detected_track_across_a_lawn_between_two_roads_is_not_driven():
    h, w = 520, 900
    south, north = np.array([[40.0, 450.0], [860.0, 450.0]]), np.array([[40.0, 100.0], [860.0, 100.0]])
    east = np.array([[860.0, 100.0], [860.0, 450.0]])
    lines = [(south, 6.0), (north, 6.0), (east, 6.0)]
    detected = np.zeros((h, w), np.uint8)
    for p, wd in lines:
        cv2.polylines(detected, [p.astype(np.int32).reshape(-1, 1, 2)], False, 1, int(wd / GSD_M))
    # a lawn between the two roads that the detector reads as road: 3 m wide at one end, 20 m at the other
    lawn = np.array([[90, 450], [105, 450], [205, 100], [105, 100]], np.int32)
    cv2.fillPoly(detected, [lawn], 1)
    scene = Scene(lines, (h, w), detected=detected.astype(bool))
    start, goal = scene.lonlat((60.0, 450.0)), scene.lonlat((60.0, 100.0))
    plan = plan_rover_route(scene.snapshot(), start, goal, SETTINGS)
    drive = _drive(scene, plan)
    assert excursion_m(scene, lines, drive) <= 0.05
    assert plan.length_m > 2 * (860 - 60) * GSD_M  # round by the east road
    # a real track in the same place, a consistent 4 m wide, is taken: the lawn was refused for its shape
    track = np.zeros((h, w), np.uint8)
    for p, wd in lines:
        cv2.polylines(track, [p.astype(np.int32).reshape(-1, 1, 2)], False, 1, int(wd / GSD_M))
    cv2.line(track, (100, 450), (100, 100), 1, int(4 / GSD_M))
    short = plan_rover_route(Scene(lines, (h, w), detected=track.astype(bool)).snapshot(), start, goal, SETTINGS)
    assert short.length_m < plan.length_m / 2 and excursion_m(scene, lines + [(np.array([[100.0, 450.0], [
        100.0, 100.0]]), 4.0)], _drive(scene, short)) <= 0.05


def test_an_approximate_route_towards_an_unmapped_area_stays_on_the_road():
    scene, road = _curve_scene(known_to_x=560)  # the east end of the curve is not mapped yet
    plan = plan_rover_route(scene.snapshot(), scene.lonlat(road[0]), scene.lonlat(road[-1]), SETTINGS)
    assert plan.status == "approximate"
    drive = _drive(scene, plan)
    assert excursion_m(scene, scene.lines, drive) <= 0.05
    assert drive[-1][0] < 560  # it stops inside the mapped area, on the road


def test_a_route_through_a_neck_narrower_than_the_rover_is_refused():
    h, w = 200, 400
    line = np.array([[20.0, 100.0], [380.0, 100.0]])
    detected = np.zeros((h, w), bool)
    detected[97:104, 20:380] = True
    scene = Scene([(line, 1.4)], (h, w), detected=detected)  # a 1.4 m track: its corridor is 2.5 m
    snap = scene.snapshot()
    narrow = Settings(route_planner="astar", rover_width_m=3.0)
    plan = plan_rover_route(snap, scene.lonlat((30, 100)), scene.lonlat((370, 100)), narrow)
    assert plan.refused and "no passable road wide enough for the rover" in plan.refused
    fits = plan_rover_route(snap, scene.lonlat((30, 100)), scene.lonlat((370, 100)), SETTINGS)
    assert fits.refused is None and fits.ok


@pytest.mark.parametrize("planner", ["rrt", "astar"])
def test_the_raster_fallback_also_gives_items_on_the_road(planner):
    scene, road = _curve_scene(yards=False)
    settings = Settings(route_planner=planner, rover_width_m=1.0, route_corner_margin_m=0.5)
    plan = plan_rover_route(scene.snapshot(network=False), scene.lonlat(road[0]), scene.lonlat(road[-1]), settings)
    assert plan.planner == planner
    assert excursion_m(scene, scene.lines, _drive(scene, plan)) <= 0.05


def test_a_held_rover_starts_at_the_item_it_can_reach_on_the_road_from_where_it_stands():
    from gcs.daemon.route_plan import resume_item

    scene, road = _curve_scene(yards=False)
    snap = scene.snapshot()
    plan = plan_rover_route(snap, scene.lonlat(road[0]), scene.lonlat(road[-1]), SETTINGS)
    items = plan.waypoints_lonlat[1:]
    assert resume_item(snap, scene.lonlat(road[0]), items, SETTINGS) == (1, "")
    # planned from the start, uploaded when the rover stands half-way round: not back to item 1
    seq, why = resume_item(snap, scene.lonlat(road[30]), items, SETTINGS)
    ahead = scene.px(items)[seq - 1]
    assert seq > 1 and why == "" and excursion_m(scene, scene.lines, np.vstack([road[30], ahead])) <= 0.05
    assert np.dot(ahead - road[30], road[31] - road[29]) > 0
    # a rover that stands in a yard far from the road has no leg to take
    seq, why = resume_item(snap, scene.lonlat((400.0, 300.0)), items, SETTINGS)
    assert seq is None and "no item the rover can drive to" in why
