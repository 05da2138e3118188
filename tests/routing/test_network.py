"""The prior network as a routing graph (gcs.routing.network) and the guard before a push (gcs.routing.guard)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from gcs.routing.guard import check_route, route_items
from gcs.routing.network import NetworkParams, RoadGraph, plan_on_network
from tests.routing.onroad import offroad_samples


def _raster(lines, shape, width_px=9):
    m = np.zeros(shape, np.uint8)
    for p in lines:
        cv2.polylines(m, [np.round(np.asarray(p)).astype(np.int32).reshape(-1, 1, 2)], False, 1, width_px)
    return m.astype(bool)


def test_crossings_t_junctions_and_shared_ends_are_nodes():
    # a cross (two lines crossing mid-way), a T whose stem stops 2 px short of the bar, a shared end
    lines = [np.array([[0.0, 50.0], [100.0, 50.0]]), np.array([[50.0, 0.0], [50.0, 100.0]]),
             np.array([[150.0, 0.0], [150.0, 100.0]]), np.array([[100.0, 50.0], [148.0, 50.0]]),
             np.array([[150.0, 100.0], [200.0, 120.0]])]
    g = RoadGraph.build(lines, NetworkParams(node_spacing_px=1000.0, junction_tol_px=3.0))
    def node_at(x, y):
        d = np.hypot(*(g.xy - [x, y]).T)
        return int(np.argmin(d)), float(d.min())
    deg = np.bincount(g.edges.ravel(), minlength=len(g.xy))
    for (x, y), want in (((50, 50), 4), ((150, 50), 3), ((100, 50), 2), ((150, 100), 2)):
        n, d = node_at(x, y)
        assert d <= 2.0 and deg[n] == want, ((x, y), d, deg[n])
    ok = np.ones((130, 210), bool)
    r = plan_on_network(g, ok, (2.0, 50.0), (198.0, 119.0))
    assert r.status.value == "exact"
    assert r.length_px == pytest.approx(148 + 50 + np.hypot(48, 19), abs=3.0)


def test_an_edge_is_usable_only_where_all_of_its_centreline_is_on_the_raster():
    line = np.array([[0.0, 20.0], [200.0, 20.0]])
    g = RoadGraph.build([line], NetworkParams(node_spacing_px=10.0))
    ok = _raster([line], (40, 220))
    ok[:, 101:104] = False  # a blockage across the road between x 101 and 103
    use = g.usable(ok)
    mids = g.segments[:, [0, 2]].mean(1)
    assert not use[(mids > 95) & (mids < 110)].any() and use[(mids < 95) | (mids > 110)].all()


def test_a_route_never_ends_at_a_blockage_but_at_the_frontier_into_unmapped_ground():
    # a loop: the short way east is blocked, the long way round leaves the mapped area
    a, b = np.array([[20.0, 100.0], [300.0, 100.0]]), np.array([[20.0, 100.0], [20.0, 20.0], [300.0, 20.0]])
    shape = (130, 360)
    ok = _raster([a, b], shape)
    ok[:, 150:155] &= ~(np.arange(shape[0]) > 60)[:, None]  # blocked on the lower road only
    known = np.ones(shape, bool)
    known[:, 250:] = False  # beyond x 250 nothing is mapped
    g = RoadGraph.build([a, b])
    r = plan_on_network(g, ok, (100.0, 100.0), (330.0, 100.0), known=known)
    assert r.status.value == "approximate"
    assert r.goal[1] == pytest.approx(20.0, abs=1.0) and 240 <= r.goal[0] < 250  # the upper road's frontier
    assert not offroad_samples(ok & known, r.path)
    # with the upper road blocked as well, there is no frontier to drive to
    ok[:60, 150:155] = False
    assert plan_on_network(g, ok, (100.0, 100.0), (330.0, 100.0), known=known).status.value == "unreachable"


def test_the_frontier_driven_to_is_the_one_with_the_shortest_way_on_to_the_goal_not_the_nearest():
    # the goal lies at the end of the lower road, whose unmapped rest is blocked further on (the map
    # knows the blockage); the frontier nearest the goal is on that road, a dead end: the rover is to
    # drive to the upper road's frontier, from where the way round is open
    a = np.array([[20.0, 100.0], [300.0, 100.0]])
    b = np.array([[20.0, 100.0], [20.0, 20.0], [300.0, 20.0], [300.0, 100.0]])
    shape = (130, 340)
    road = _raster([a, b], shape)
    known = np.zeros(shape, bool)
    known[:, :150] = True  # mapped: everything west of x 150 ...
    known[60:, 195:215] = True  # ... and the blockage on the lower road at x 200
    ok = road & known
    ok[60:, 195:215] = False
    g = RoadGraph.build([a, b])
    goal = (300.0, 100.0)
    blind = plan_on_network(g, ok, (40.0, 100.0), goal, known=known)
    assert blind.status.value == "approximate" and blind.goal[1] == pytest.approx(100.0, abs=1.0)  # no blockage known
    r = plan_on_network(g, ok, (40.0, 100.0), goal, known=known, blocked_px=[(205.0, 100.0)], block_r_px=8.0)
    assert r.status.value == "approximate" and r.stats["frontier_choice"] == "optimistic way to the goal"
    assert r.goal[1] == pytest.approx(20.0, abs=1.0) and 140 <= r.goal[0] < 150  # the upper road's frontier
    assert not offroad_samples(ok, r.path)
    # with both ways on closed, the rover still goes to the frontier nearest the goal
    both = plan_on_network(g, ok, (40.0, 100.0), goal, known=known, blocked_px=[(205.0, 100.0), (200.0, 20.0)],
                           block_r_px=8.0)
    assert both.stats["frontier_choice"] == "nearest the goal" and both.goal[1] == pytest.approx(100.0, abs=1.0)


def test_a_start_far_from_the_usable_network_is_not_snapped():
    line = np.array([[0.0, 20.0], [200.0, 20.0]])
    g = RoadGraph.build([line])
    r = plan_on_network(g, _raster([line], (100, 220)), (50.0, 90.0), (190.0, 20.0), snap_px=30.0)
    assert r.status.value == "unreachable" and "not within 30 px" in r.stats["reason"]


def _curve(n=40):
    a = np.radians(np.linspace(180, 0, n))
    return np.column_stack([200 + 150 * np.cos(a), 190 - 150 * np.sin(a)])


def test_the_guard_refuses_a_chord_across_a_curve_and_accepts_dense_items():
    road = _curve()
    allowed = _raster([road], (220, 400), width_px=15)
    chord = [road[20], road[-1]]  # item 1 at the top of the curve, item 2 straight down the inside
    v = check_route(allowed, tuple(road[0]), chord)
    assert not v.ok and v.leg >= 0 and v.worst_px > 20 and "leaves passable road" in v.reason
    items = route_items(allowed, tuple(road[0]), road, corner_margin_px=2.0)
    assert check_route(allowed, tuple(road[0]), items).ok
    assert 3 <= len(items) < len(road)  # thinned, but dense enough for the curve
    assert not offroad_samples(allowed, np.vstack([road[0], items]))


def test_the_first_leg_may_come_back_to_the_road_but_not_go_further_from_it():
    line = np.array([[0.0, 50.0], [300.0, 50.0]])
    allowed = _raster([line], (120, 320), width_px=9)
    rover = (100.0, 62.0)  # 8 px off the road (a rover that ended up on the verge)
    assert check_route(allowed, rover, [(130.0, 50.0), (290.0, 50.0)]).ok  # back onto the road, ahead
    away = check_route(allowed, rover, [(150.0, 90.0), (290.0, 50.0)])
    assert not away.ok and away.leg == 0 and "from the rover to item 1" in away.reason


def test_a_rover_inside_a_stretch_extension_is_not_sent_across_the_corner_it_stands_near():
    # sweep world 7309: the rover stopped short of a blockage on a diagonal road, the map then drew the
    # blockage's extension round it, and the exact route back west was pushed as one 210 m leg from
    # where it stood: that leg passed south of the junction, through the wood beside it
    a = np.array([[20.0, 100.0], [200.0, 100.0]])
    b = np.array([[200.0, 100.0], [300.0, 160.0]])
    allowed = _raster([a, b], (220, 340), width_px=9)
    rover = (280.0, 148.0)
    yy, xx = np.mgrid[:220, :340]
    allowed &= np.hypot(xx - rover[0], yy - rover[1]) > 45  # the extension round the rover
    chord = check_route(allowed, rover, [(30.0, 100.0)])
    assert not chord.ok and chord.leg == 0 and "from the rover to item 1" in chord.reason
    road = _raster([a, b], (220, 340), width_px=9)
    assert offroad_samples(road, [rover, (30.0, 100.0)])  # the chord leaves the road
    items = route_items(allowed, rover, [b[0], (30.0, 100.0)])  # back to the junction, then west
    assert check_route(allowed, rover, items).ok
    assert not offroad_samples(road, np.vstack([rover, items]))


def test_a_corner_is_pushed_only_where_the_rover_can_round_it_on_the_road():
    from gcs.routing.guard import bad_corners
    from gcs.routing.rover_turns import RoverTurnParams, corner_cut_m

    res = 0.2  # m/px
    bend = np.vstack([np.column_stack([np.linspace(20, 200, 19), np.full(19, 100.0)]),
                      np.column_stack([np.full(12, 200.0), np.linspace(100, 220, 13)[1:]])])
    road = _raster([bend], (240, 360), width_px=31)  # a 6 m road turning through 90 degrees
    allowed = _raster([bend], (240, 360), width_px=21)
    turns = RoverTurnParams()
    rounded = route_items(allowed, tuple(bend[0]), bend, corner_margin_px=2.5, turns=turns, res_m_px=res,
                          road=road)
    drive = np.vstack([bend[0], rounded])
    assert not bad_corners(drive, allowed, road, turns, res)
    v = check_route(allowed, tuple(bend[0]), rounded, turns=turns, res_m_px=res, road=road)
    assert v.ok and not v.cautions
    assert corner_cut_m(90.0, turns) == pytest.approx(1.02, abs=0.01)
    # on a track too narrow for the cut the guard says so: a caution (the turn is made at one point)
    tight = _raster([bend], (240, 360), width_px=5)
    on_tight = route_items(tight, tuple(bend[0]), bend)
    assert check_route(tight, tuple(bend[0]), on_tight).ok
    v = check_route(tight, tuple(bend[0]), on_tight, turns=turns, res_m_px=res, road=tight)
    assert v.ok and v.cautions and "a turn the rover may round off the mapped road" in v.cautions[0]


def test_a_corner_at_the_edge_of_the_route_is_judged_on_the_map_round_it():
    # the route's own bounding box ends at the corner: its outside point lies beyond that box
    from gcs.routing.rover_turns import RoverTurnParams

    res = 0.15
    route = np.array([[20.0, 100.0], [200.0, 100.0], [100.0, 20.0]])  # a hairpin at the box's east end
    road = _raster([route], (240, 300), width_px=61)  # a wide square
    allowed = _raster([route], (240, 300), width_px=51)
    v = check_route(allowed, tuple(route[0]), route[1:], turns=RoverTurnParams(), res_m_px=res, road=road)
    assert v.ok and not v.cautions


def test_a_rover_on_the_verge_drives_back_onto_the_road_ahead_not_to_its_side():
    # the rover stands off the shrunk area (inside the allowed one); its projection is 10 px to its side
    line = np.array([[0.0, 50.0], [300.0, 50.0]])
    allowed = _raster([line], (120, 320), width_px=21)
    rover = (100.0, 60.0)
    path = np.array([[100.0, 50.0], [150.0, 50.0], [200.0, 50.0], [290.0, 50.0]])
    items = route_items(allowed, rover, path, corner_margin_px=2.0)
    assert items[0][0] > 140.0  # not the point beside it, from which a car must turn on the spot
    assert check_route(allowed, rover, items).ok
