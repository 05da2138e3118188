"""Traffic control of several rovers: simple road geometries, rovers stepped in time along what the
controller allows (tests/routing/traffic_sim.py), the gap between their bodies measured at every step."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.routing.traffic import RoverPlan, TrafficController, TrafficParams, TrafficStatus, ZoneKind
from gcs.routing.traffic_geom import raster_half_width
from tests.routing.traffic_sim import SimRover, simulate

GAP_M = 3.0


def one_lane_between_wide(xy: np.ndarray) -> np.ndarray:
    """Free half-width of a road along x: 12 m wide for x < 40 and x > 80, 3 m wide in between."""
    x = np.asarray(xy, float)[:, 0]
    return np.where((x > 40.0) & (x < 80.0), 1.5, 6.0)


# going east keeps to y = -3.5 in the wide parts, going west to y = +3.5; the one lane is y = 0
EAST = np.array([[5.0, -3.5], [36.0, -3.5], [40.0, 0.0], [80.0, 0.0], [84.0, -3.5], [115.0, -3.5]])
WEST = np.array([[115.0, 3.5], [84.0, 3.5], [80.0, 0.0], [40.0, 0.0], [36.0, 3.5], [5.0, 3.5]])


def _xs(track, t0, t1):
    return [x for t, x, _ in track if t0 <= t <= t1]


def test_head_on_without_control_comes_within_gap():
    """The honest check: the scene is a real conflict (they would meet on the one lane)."""
    res = simulate([SimRover("a", EAST), SimRover("b", WEST)], None)
    assert res.min_gap_m < GAP_M
    assert res.min_gap_m < 0  # they drive through each other


def test_head_on_one_lane_one_waits_in_the_wide_part():
    res = simulate([SimRover("a", EAST), SimRover("b", WEST)], TrafficController(), one_lane_between_wide)
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    assert res.wait_s["a"] == 0.0  # a (first in order at the tie) goes through
    assert res.wait_s["b"] > 10.0  # the lane is 40 m: b waits while a crosses it
    # b never enters the lane while a is in it (a is in x 40..80 from t = 18 s to 38.5 s)
    a_in_lane = [t for t, x, _ in res.track["a"] if 40.0 < x < 80.0]
    assert min(_xs(res.track["b"], a_in_lane[0], a_in_lane[-1])) > 80.0
    first = res.plans[0][1]
    assert [(z.kind, z.narrow) for z in first.zones] == [(ZoneKind.HEAD_ON, True)]
    assert first.holders == ("a",)
    b = first.allowances["b"]
    assert b.status == TrafficStatus.HOLD and b.yields_to == ("a",)
    assert b.hold_xy_m[0] > 84.0 and b.hold_xy_m[1] == pytest.approx(3.5)  # in the wide part, on its side
    assert "one lane" in b.waits[0].reason


def test_head_on_with_calls_every_two_seconds():
    """Rovers drive on their last allowance between calls (the daemon re-plans every few seconds)."""
    res = simulate([SimRover("a", EAST, speed_m_s=1.5), SimRover("b", WEST, speed_m_s=2.5)], TrafficController(),
                   one_lane_between_wide, call_every=8)
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_head_on_with_routes_moving_between_calls_does_not_flap(seed):
    """Each call gets routes whose vertices moved by up to 0.4 m (planned again on a growing map):
    the lane stays a's until it is out, b waits once."""
    res = simulate([SimRover("a", EAST), SimRover("b", WEST)], TrafficController(), one_lane_between_wide,
                   route_noise_m=0.4, seed=seed)
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    held = [p.allowances["b"].status == TrafficStatus.HOLD and "head-on" in p.allowances["b"].waits[0].kind
            for _, p in res.plans]
    first, last = held.index(True), len(held) - held[::-1].index(True)
    assert all(held[first:last])  # one wait, no go-and-stop
    assert all(h == "a" for _, p in res.plans for z, h in zip(p.zones, p.holders) if z.kind == ZoneKind.HEAD_ON)


def test_half_width_from_the_routing_raster():
    """The scene as a 0.25 m raster (12 m wide parts, a 3 m lane): its distance transform says the
    lane is one lane, and the controller's answer is that of the analytic widths."""
    res_m = 0.25
    road = np.zeros((64, 481), bool)  # rows: y from -8 m, cols: x from 0
    y = np.arange(64) * res_m - 8.0
    x = np.arange(481) * res_m
    wide = (np.abs(y) < 6.0)[:, None] & ((x < 40.0) | (x > 80.0))[None, :]
    lane = (np.abs(y) < 1.5)[:, None] & np.ones(481, bool)[None, :]
    road[wide | lane] = True
    hw = raster_half_width(road, res_m, lambda xy: np.column_stack([xy[:, 0], xy[:, 1] + 8.0]) / res_m)
    assert hw(np.array([[60.0, 0.0]]))[0] == pytest.approx(1.5, abs=0.25)
    plans = [RoverPlan("a", tuple(EAST[0]), EAST), RoverPlan("b", tuple(WEST[0]), WEST)]
    plan = TrafficController().step(plans, hw)
    ref = TrafficController().step(plans, one_lane_between_wide)
    assert [(z.kind, z.narrow) for z in plan.zones] == [(ZoneKind.HEAD_ON, True)]
    assert plan.allowances["b"].hold_xy_m == ref.allowances["b"].hold_xy_m


def test_holder_that_stops_keeps_the_zone():
    """a stops inside the lane for 30 s (link loss): b keeps waiting in the wide part, then both arrive."""
    a = SimRover("a", EAST, stopped=((22.0, 52.0),))
    res = simulate([a, SimRover("b", WEST)], TrafficController(), one_lane_between_wide)
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    xs_a = _xs(res.track["a"], 22.25, 52.0)
    assert 40.0 < xs_a[0] == xs_a[-1] < 80.0  # a stood in the lane
    xs_b = _xs(res.track["b"], 30.0, 52.0)
    assert min(xs_b) > 84.0 and xs_b[0] == xs_b[-1]  # b stood still in the wide part meanwhile
    assert all(p.holders == ("a",) for t, p in res.plans if 22.0 <= t <= 52.0 and p.zones)


CROSS_E = np.array([[-40.0, 0.0], [40.0, 0.0]])
CROSS_N = np.array([[0.0, -40.0], [0.0, 40.0]])


def test_crossing_without_control_comes_within_gap():
    res = simulate([SimRover("a", CROSS_E), SimRover("b", CROSS_N)], None)
    assert res.min_gap_m < GAP_M


@pytest.mark.parametrize("speeds", [(2.0, 2.0), (1.8, 2.0), (2.0, 1.8)])
def test_crossing_at_a_junction_keeps_the_gap(speeds):
    res = simulate([SimRover("a", CROSS_E, speed_m_s=speeds[0]), SimRover("b", CROSS_N, speed_m_s=speeds[1])],
                   TrafficController(), lambda xy: np.full(len(xy), 2.5))
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    kinds = {z.kind for _, p in res.plans for z in p.zones}
    assert kinds == {ZoneKind.CROSSING}
    slow = "a" if speeds[0] < speeds[1] else "b"  # the later one at the junction waits (tie: b)
    assert res.wait_s[slow] > 0.0 and res.wait_s[{"a": "b", "b": "a"}[slow]] == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("v_lead, v_follow", [(1.0, 2.0), (2.0, 1.0), (1.5, 1.5)])
def test_same_direction_follower_keeps_the_gap(v_lead, v_follow):
    road = np.array([[0.0, 0.0], [60.0, 0.0], [100.0, 30.0]])
    lead = SimRover("lead", np.vstack([[8.0, 0.0], road[1:]]), speed_m_s=v_lead)
    follow = SimRover("follow", np.vstack([road[:2], [92.0, 24.0]]), speed_m_s=v_follow)  # its goal 10 m short
    res = simulate([follow, lead], TrafficController(),
                   lambda xy: np.full(len(xy), 2.0))
    assert set(res.arrived) == {"lead", "follow"}
    assert res.min_gap_m >= GAP_M
    assert res.wait_s["lead"] == 0.0  # the leader is never held by the one behind it
    assert {z.kind for _, p in res.plans for z in p.zones} == {ZoneKind.FOLLOW}
    if v_follow > v_lead:
        assert res.wait_s["follow"] > 5.0
        assert res.min_gap_m < GAP_M + 2.0  # it closes up to the gap + margins (1.5 m), it does not hang back


def test_follower_merging_from_a_side_road_waits_for_the_leader():
    """side reaches the junction first (14.5 s against 16 s): main stops short of it until side has
    turned onto the main road, then follows it."""
    main = SimRover("main", np.array([[0.0, 0.0], [70.0, 0.0]]), speed_m_s=2.5)
    side = SimRover("side", np.array([[40.0, -32.0], [40.0, 0.0], [80.0, 0.0]]), speed_m_s=2.2)
    assert simulate([main, side], None).min_gap_m < GAP_M
    res = simulate([main, side], TrafficController(), lambda xy: np.full(len(xy), 3.0))
    assert set(res.arrived) == {"main", "side"}
    assert res.min_gap_m >= GAP_M
    assert res.wait_s["side"] == 0.0 and res.wait_s["main"] > 0.0
    assert max(_xs(res.track["main"], 0.0, 14.0)) < 40.0 - 4.5  # not at the junction while side comes


def test_wide_two_lane_road_both_pass_without_holding():
    east = np.array([[0.0, -2.5], [100.0, -2.5]])
    west = np.array([[100.0, 2.5], [0.0, 2.5]])
    res = simulate([SimRover("a", east), SimRover("b", west)], TrafficController(), lambda xy: np.full(len(xy), 7.0))
    assert res.wait_s == {"a": 0.0, "b": 0.0}
    assert all(a.status == TrafficStatus.GO for _, p in res.plans for a in p.allowances.values())
    assert all(not p.zones for _, p in res.plans)
    assert res.min_gap_m == pytest.approx(4.0)  # 5 m between the lanes less two half-widths


def test_lanes_too_close_are_a_zone_on_a_wide_road():
    """3.5 m between the lanes leaves 2.5 m between the bodies: a zone, but not a one-lane one."""
    plan = TrafficController().step([RoverPlan("a", (0.0, -1.75), [[100.0, -1.75]]),
                                     RoverPlan("b", (100.0, 1.75), [[0.0, 1.75]])],
                                    lambda xy: np.full(len(xy), 7.0))
    assert [(z.kind, z.narrow) for z in plan.zones] == [(ZoneKind.HEAD_ON, False)]


def narrow_east_of_40(xy: np.ndarray) -> np.ndarray:
    x = np.asarray(xy, float)[:, 0]
    return np.where(x > 40.0, 1.5, 6.0)


def test_rover_with_no_place_to_wait_is_told_so():
    """a and b both on the one-lane stretch, facing each other: b (farther from the zone's end) has no
    place to wait before the zone; a, holding it, stops 4.5 m short of b; the cycle is reported."""
    plan = TrafficController().step([RoverPlan("a", (45.0, 0.0), [[80.0, 0.0]]),
                                     RoverPlan("b", (78.0, 0.0), [[40.0, 0.0], [36.0, 3.5], [5.0, 3.5]])],
                                    narrow_east_of_40)
    assert [(z.kind, z.narrow) for z in plan.zones] == [(ZoneKind.HEAD_ON, True)]
    assert plan.holders == ("a",)
    b = plan.allowances["b"]
    assert b.status == TrafficStatus.NO_HOLD and b.s_allowed_m == 0.0
    assert "no place to wait" in b.waits[0].reason and b.yields_to == ("a",)
    a = plan.allowances["a"]
    assert a.status == TrafficStatus.HOLD and a.hold_xy_m == pytest.approx((73.5, 0.0))
    assert plan.deadlocks == (("a", "b"),)


def test_face_off_on_one_lane_is_a_deadlock_reported():
    """Both at the ends of a one-lane road facing each other: the first in order holds the zone."""
    plan = TrafficController().step([RoverPlan("a", (0.0, 0.0), [[40.0, 0.0]]),
                                     RoverPlan("b", (40.0, 0.0), [[0.0, 0.0]])], lambda xy: np.full(len(xy), 1.5))
    assert plan.holders == ("a",)
    assert plan.allowances["b"].status == TrafficStatus.NO_HOLD
    assert plan.allowances["a"].s_allowed_m == pytest.approx(35.5)  # 4.5 m short of b
    assert plan.deadlocks == (("a", "b"),)


def test_rover_inside_the_zone_gets_it():
    """b stands on the lane (on a's way, no place to wait before it): it holds the zone although a
    was first in order; a waits in the wide part; both arrive."""
    a_route = np.array([[10.0, -3.5], [36.0, -3.5], [40.0, 0.0], [110.0, 0.0]])
    b_route = np.array([[85.0, 0.0], [40.0, 0.0], [36.0, 3.5], [5.0, 3.5]])
    first = TrafficController().step([RoverPlan("a", (10.0, -3.5), a_route), RoverPlan("b", (85.0, 0.0), b_route)],
                                     narrow_east_of_40)
    assert first.holders == ("b",)
    assert first.allowances["a"].hold_xy_m[1] == pytest.approx(-3.5)  # in the wide part
    res = simulate([SimRover("a", a_route), SimRover("b", b_route)], TrafficController(), narrow_east_of_40)
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    assert res.wait_s["b"] == 0.0 and res.wait_s["a"] > 10.0


def test_waiter_nearer_than_the_hold_distance_stays_where_it_is():
    """b, slow, stands 5 m beyond the end of a's route: off a's way (4.5 m) but nearer than a hold
    point's 5.5 m: it holds where it is, a drives to its goal."""
    a_route = np.array([[10.0, -3.5], [36.0, -3.5], [40.0, 0.0], [80.0, 0.0]])
    b_route = np.array([[85.0, 0.0], [40.0, 0.0], [36.0, 3.5], [5.0, 3.5]])
    plan = TrafficController().step([RoverPlan("a", (10.0, -3.5), a_route),
                                     RoverPlan("b", (85.0, 0.0), b_route, speed_m_s=0.02)], narrow_east_of_40)
    assert plan.holders == ("a",)
    b = plan.allowances["b"]
    assert b.status == TrafficStatus.HOLD and b.s_allowed_m == 0.0 and b.yields_to == ("a",)
    assert plan.allowances["a"].status == TrafficStatus.GO


def test_routes_meeting_twice_in_opposite_orders_do_not_deadlock():
    """b's route crosses a's near b's start (a's leg x = 100, at y = 25) and again near a's start
    (x = 10), and between the two it keeps 5 m outside a's route (a lane of its own: no zone, but
    nearer than a hold point's 5.5 m). a holds the crossing near its start, b the other. Hold points
    clear of the holder's *whole* route would put each rover before its first zone, waiting for the
    other (the deadlock bench/traffic.py found on two-lane roads); clear of the holder's route up to
    the zone's end, neither waits."""
    a = SimRover("a", np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 50.0]]))
    b = SimRover("b", np.array([[94.0, 25.0], [105.0, 25.0], [105.0, 0.0], [103.54, -3.54], [100.0, -5.0],
                                [10.0, -5.0], [10.0, 30.0]]))
    res = simulate([a, b], TrafficController(), lambda xy: np.full(len(xy), 3.0))
    first = res.plans[0][1]
    # b reaches a's road after 11 + 25 + 2 x 3.829 (the corner) + 90 m, its zone 1 m on (y = -4)
    assert [(z.s_a[0], z.s_b[0], z.kind.value) for z in first.zones] == [
        (6.0, pytest.approx(134.66, abs=0.01), "crossing"), (121.0, 2.0, "crossing")]
    assert first.holders == ("a", "b")
    assert set(res.arrived) == {"a", "b"}
    assert res.min_gap_m >= GAP_M
    assert res.wait_s == {"a": 0.0, "b": 0.0}
    assert not any(p.deadlocks for _, p in res.plans)


def test_reservation_does_not_flap_and_is_released():
    """a reaches the crossing first and gets it; b then comes nearer than a: a keeps it (hysteresis)."""
    ctl = TrafficController()
    p1 = ctl.step([RoverPlan("a", (-20.0, 0.0), CROSS_E[1:]), RoverPlan("b", (0.0, -25.0), CROSS_N[1:])])
    assert p1.holders == ("a",)
    p2 = ctl.step([RoverPlan("a", (-20.0, 0.0), CROSS_E[1:]), RoverPlan("b", (0.0, -12.0), CROSS_N[1:])])
    assert p2.holders == ("a",) and p2.allowances["b"].status == TrafficStatus.HOLD
    fresh = TrafficController().step([RoverPlan("a", (-20.0, 0.0), CROSS_E[1:]),
                                      RoverPlan("b", (0.0, -12.0), CROSS_N[1:])])
    assert fresh.holders == ("b",)  # without the history b would get it
    p3 = ctl.step([RoverPlan("a", (5.0, 0.0), CROSS_E[1:]), RoverPlan("b", (0.0, -12.0), CROSS_N[1:])])
    assert not p3.zones and p3.allowances["b"].status == TrafficStatus.GO  # a is 5 m past: released


@pytest.mark.slow
def test_three_rovers_on_a_one_lane_road():
    """Two rovers one behind the other meet a third coming the other way on the lane."""
    east2 = np.vstack([[-5.0, -3.5], EAST[:-1], [105.0, -3.5]])  # c ends 10 m short of a
    res = simulate([SimRover("a", EAST), SimRover("c", east2), SimRover("b", WEST)], TrafficController(),
                   one_lane_between_wide, t_max_s=400.0)
    assert set(res.arrived) == {"a", "b", "c"}
    assert res.min_gap_m >= GAP_M


def side_roads_onto_a_lane(xy: np.ndarray) -> np.ndarray:
    return np.where(np.abs(np.asarray(xy, float)[:, 1]) < 3.0, 1.5, 3.0)  # the lane is y = 0


@pytest.mark.slow
def test_three_rovers_waiting_in_a_circle_are_untied():
    """a (slow) drives east along a one-lane road; b and d come down side roads onto its east end
    and turn west along it. a holds the lane against b (a stands on b's way), d reaches its stretch
    before a (d holds it), b reaches the merge before d (b holds it): a waits for d, d for b, b for a.
    Once all three stand, the zone a waits at goes to a (its holder d was not inside it)."""
    a = SimRover("a", np.array([[0.0, 0.0], [150.0, 0.0]]), speed_m_s=1.0)
    b = SimRover("b", np.array([[110.0, 30.0], [100.0, 0.0], [-50.0, 0.0]]))
    d = SimRover("d", np.array([[110.0, -31.0], [100.0, 0.0], [20.0, 0.0]]))
    res = simulate([a, b, d], TrafficController(), side_roads_onto_a_lane, t_max_s=600.0)
    first = res.plans[0][1]
    assert [(z.a, z.b, z.kind) for z in first.zones] == [("a", "b", ZoneKind.HEAD_ON), ("a", "d", ZoneKind.HEAD_ON),
                                                         ("b", "d", ZoneKind.FOLLOW)]
    assert first.holders == ("a", "d", "b")
    assert [p.broken for _, p in res.plans if p.broken] == [(("a", "d", "b"),)]
    assert not any(p.deadlocks for _, p in res.plans)
    assert set(res.arrived) == {"a", "b", "d"}
    assert res.min_gap_m >= GAP_M


def test_params_are_checked():
    with pytest.raises(ValueError, match="step_m"):
        TrafficParams(step_m=0.0)
    with pytest.raises(ValueError, match="unique"):
        TrafficController().step([RoverPlan("a", (0.0, 0.0), [[1.0, 0.0]]), RoverPlan("a", (5.0, 0.0), [[6.0, 0.0]])])
