"""The simulated rover drives what ArduPilot Rover drives, and meets the world (real MAVLink).

ArduPilot (``AR_WPNav``): each leg is the straight line from the previous item (or, after a
(re)start, from where the rover stands) to the current one; corners are rounded by the
S-curve blend within ``max_corner_cut_m``; a skid-steered rover pivots on an item where the
heading changes by more than WP_PIVOT_ANGLE. With ``--world`` the rover stops at the wall of a
building it is sent through and says so; FS_CRASH_CHECK then switches it to HOLD
(``Rover::crash_check``).
"""

from __future__ import annotations

import math
import re
from typing import Any

import pytest

from sitl.autopilot.rover.nav import max_corner_cut_m, max_corner_overshoot_m
from sitl.autopilot.rover.world import FOOTPRINT_RADIUS_M
from sitl.world import generate_world
from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import (CMAC, collect, command, connect, distance_m, item_int, offset,
                                  set_mode, upload, wait, wait_fix)
from tests.sitl.rover_world_helpers import building_approach

GPI, NAV_OUT, VFR, ATT = 33, 62, 74, 30
HOLD, AUTO, GUIDED = 4, 10, 15


def _ne(lat: float, lon: float, ref: tuple[float, float] = CMAC[:2]) -> tuple[float, float]:
    """Local north/east metres of a position (the inverse of ``mavclient.offset``)."""
    return (math.radians(lat - ref[0]) * 6378137.0,
            math.radians(lon - ref[1]) * 6378137.0 * math.cos(math.radians(ref[0])))


def _line_dist(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Signed distance of ``p`` from the infinite line a->b (positive to the right)."""
    dn, de = b[0] - a[0], b[1] - a[1]
    return ((p[1] - a[1]) * dn - (p[0] - a[0]) * de) / math.hypot(dn, de)


def _seg_dist(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * dn + (p[1] - a[1]) * de) / (dn * dn + de * de)))
    return math.hypot(p[0] - a[0] - t * dn, p[1] - a[1] - t * de)


def _along(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    dn, de = b[0] - a[0], b[1] - a[1]
    return ((p[0] - a[0]) * dn + (p[1] - a[1]) * de) / math.hypot(dn, de)


def _streams(conn: Any, *msgids: int, hz: float = 20.0) -> None:
    for msgid in msgids:
        assert command(conn, 511, msgid, 1e6 / hz) == 0


def _record(conn: Any, done: Any, timeout: float) -> list[Any]:
    """Every message until ``done(msg)`` is true for one (wall ``timeout``)."""
    out = []
    while True:
        m = wait(conn, ["GLOBAL_POSITION_INT", "NAV_CONTROLLER_OUTPUT", "VFR_HUD", "ATTITUDE",
                        "STATUSTEXT", "MISSION_ITEM_REACHED", "MISSION_CURRENT", "HEARTBEAT"], None, timeout)
        out.append(m)
        if done(m):
            return out


def _track(msgs: list[Any]) -> list[tuple[float, float]]:
    return [_ne(m.lat * 1e-7, m.lon * 1e-7) for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]


def _mission(conn: Any, pts: list[tuple[float, float]]) -> None:
    items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1], alt=CMAC[2])]
    for k, (n, e) in enumerate(pts, start=1):
        lat, lon = offset(CMAC[0], CMAC[1], n, e)
        items.append(item_int(conn, k, 16, 3, lat=lat, lon=lon))
    assert upload(conn, items) == 0


def _turn(corner: tuple[float, float], turn_deg: float, length: float) -> tuple[float, float]:
    a = math.radians(turn_deg)  # leg 1 heads north; turning right by turn_deg
    return corner[0] + length * math.cos(a), corner[1] + length * math.sin(a)


@pytest.mark.slow
def test_rover_tracks_the_legs_and_rounds_a_sharp_corner_within_the_bound():
    corner = (40.0, 0.0)
    end = _turn(corner, 120.0, 40.0)
    with start_sitl("rover", speedup=10, extra=["--home", f"{CMAC[0]},{CMAC[1]},{CMAC[2]},0"]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        _streams(conn, GPI, NAV_OUT, VFR)
        _mission(conn, [corner, end])
        assert set_mode(conn, AUTO) == 0 and command(conn, 400, 1) == 0
        # (the last MISSION_ITEM_REACHED, a deferred message, may follow the "Mission Complete" text,
        # which ArduPilot sends at once)
        msgs = _record(conn, lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2, 60)
    track = _track(msgs)
    turn = min(range(len(track)), key=lambda i: math.dist(track[i], corner))
    leg1 = [p for p in track[:turn] if 1.0 < p[0] < corner[0] - 8.0]
    leg2 = [p for p in track[turn:] if 3.0 < _along(p, corner, end) < 35.0]
    late = [p for p in leg2 if _along(p, corner, end) > 20.0]
    assert leg1 and late
    assert max(abs(_line_dist(p, (0.0, 0.0), corner)) for p in leg1) < 0.1  # on the first leg
    assert max(abs(_line_dist(p, corner, end)) for p in leg2) < 0.3         # out of the turn
    assert max(abs(_line_dist(p, corner, end)) for p in late) < 0.06        # back on the second
    xtrack = [m.xtrack_error for m in msgs if m.get_type() == "NAV_CONTROLLER_OUTPUT"]
    assert max(abs(x) for x in xtrack[len(xtrack) // 10: len(xtrack) // 3]) < 0.1
    # the corner is rounded (a fast waypoint: no stop on it), by no more than the bound
    apex = math.dist(track[turn], corner)
    assert 0.3 < apex <= max_corner_cut_m(2.0, 120.0)
    outside = max(min(_seg_dist(p, (0.0, 0.0), corner), _seg_dist(p, corner, end)) for p in track
                  if not (_line_dist(p, (0.0, 0.0), corner) > 0 and _line_dist(p, corner, end) > 0))
    assert outside <= max_corner_overshoot_m(2.0, 120.0)
    near = [i for i, m in enumerate(msgs) if m.get_type() == "GLOBAL_POSITION_INT"
            and math.hypot(*(a - b for a, b in zip(_ne(m.lat * 1e-7, m.lon * 1e-7), corner))) < 3.0]
    speeds = [m.groundspeed for m in msgs[near[0]:near[-1]] if m.get_type() == "VFR_HUD"]
    assert min(speeds) > 0.5
    assert [m.seq for m in msgs if m.get_type() == "MISSION_ITEM_REACHED"] == [1, 2]


@pytest.mark.slow
def test_skid_steering_rover_pivots_on_an_item_turning_more_than_wp_pivot_angle(tmp_path):
    parm = tmp_path / "skid.parm"
    parm.write_text("SERVO1_FUNCTION 73\nSERVO3_FUNCTION 74\n")  # ThrottleLeft/Right: skid steering
    corner = (30.0, 0.0)
    end = _turn(corner, 120.0, 30.0)  # more than WP_PIVOT_ANGLE 60
    with start_sitl("rover", speedup=10, extra=["--home", f"{CMAC[0]},{CMAC[1]},{CMAC[2]},0",
                                                "--defaults", str(parm)]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        _streams(conn, GPI, VFR, ATT)
        _mission(conn, [corner, end])
        assert set_mode(conn, AUTO) == 0 and command(conn, 400, 1) == 0
        # (the last MISSION_ITEM_REACHED, a deferred message, may follow the "Mission Complete" text,
        # which ArduPilot sends at once)
        msgs = _record(conn, lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2, 60)
    track = _track(msgs)
    assert min(math.hypot(p[0] - corner[0], p[1] - corner[1]) for p in track) < 0.3  # stops on it
    # standing on the item (groundspeed ~0, within 0.5 m) it turns from north to 120 deg
    still, pos, gs = [], (0.0, 0.0), 1.0
    for m in msgs:
        if m.get_type() == "GLOBAL_POSITION_INT":
            pos = _ne(m.lat * 1e-7, m.lon * 1e-7)
        elif m.get_type() == "VFR_HUD":
            gs = m.groundspeed
        elif m.get_type() == "ATTITUDE" and gs < 0.05 and math.hypot(pos[0] - corner[0], pos[1] - corner[1]) < 0.5:
            still.append(m)
    yaws = [math.degrees(a.yaw) % 360.0 for a in still]
    assert min(yaws) < 5.0 and max(y for y in yaws if y < 200.0) > 114.0
    rates = [abs(math.degrees(a.yawspeed)) for a in still]
    assert 40.0 < max(rates) <= 60.0 + 1.0  # WP_PIVOT_RATE 60 deg/s
    turn = min(range(len(track)), key=lambda i: math.dist(track[i], corner))
    leg2 = [p for p in track[turn:] if 5.0 < _along(p, corner, end) < 25.0]
    assert leg2 and max(abs(_line_dist(p, corner, end)) for p in leg2) < 0.1


@pytest.mark.slow
def test_restart_of_auto_mid_route_drives_from_the_rover_to_the_current_item():
    wp1, wp2 = (60.0, 0.0), (60.0, 60.0)
    with start_sitl("rover", speedup=10, extra=["--home", f"{CMAC[0]},{CMAC[1]},{CMAC[2]},0"]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        _streams(conn, GPI, NAV_OUT)
        _mission(conn, [wp1, wp2])
        assert set_mode(conn, AUTO) == 0 and command(conn, 400, 1) == 0
        at = wait(conn, "GLOBAL_POSITION_INT", lambda m: _ne(m.lat * 1e-7, m.lon * 1e-7)[0] > 20.0, 40)
        assert set_mode(conn, GUIDED) == 0  # drive off the route, then stand
        side = offset(CMAC[0], CMAC[1], _ne(at.lat * 1e-7, at.lon * 1e-7)[0] + 5.0, 20.0)
        conn.mav.set_position_target_global_int_send(0, conn.target_system, 1, 6, 4088, int(side[0] * 1e7),
                                                     int(side[1] * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)
        wait(conn, "GLOBAL_POSITION_INT", lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, *side) < 1.0, 40)
        stood = collect(conn, "GLOBAL_POSITION_INT", 0.5)[-1]
        p0 = _ne(stood.lat * 1e-7, stood.lon * 1e-7)
        assert set_mode(conn, AUTO) == 0  # MIS_RESTART 0: resume the current item
        msgs = _record(conn, lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 1, 60)
    assert all(m.seq == 1 for m in msgs if m.get_type() == "MISSION_CURRENT")
    pos, pairs = None, []
    for m in msgs:  # AR_WPNav's cross-track error is from the new leg p0 -> wp1
        if m.get_type() == "GLOBAL_POSITION_INT":
            pos = _ne(m.lat * 1e-7, m.lon * 1e-7)
        elif m.get_type() == "NAV_CONTROLLER_OUTPUT" and pos is not None:
            pairs.append((m.xtrack_error, _line_dist(pos, p0, wp1)))
    assert pairs and all(abs(abs(x) - abs(d)) < 0.25 for x, d in pairs)
    # a car turns on a circle (never on the spot): off the line a little, then back onto it
    assert 0.3 < max(abs(d) for _, d in pairs) < 3.0
    track = _track(msgs)
    far = [p for p in track if 0.5 < _along(p, p0, wp1) / math.dist(p0, wp1) < 0.9]
    assert far and max(abs(_line_dist(p, p0, wp1)) for p in far) < 0.15
    assert all(p[1] > 2.0 for p in far)  # not back to the old leg (east 0) before the item


@pytest.fixture(scope="module")
def town(tmp_path_factory):
    d = tmp_path_factory.mktemp("rover_town")
    generate_world(d, seed=5, size_m=(200.0, 150.0), gsd_m=0.25, blockages=1)
    return d


@pytest.mark.slow
def test_rover_sent_through_a_building_stops_at_its_wall_and_says_so(town, tmp_path):
    ap = building_approach(town)
    parm = tmp_path / "crash.parm"
    parm.write_text("FS_CRASH_CHECK 1\n")  # Hold
    home = f"{ap.start[0]},{ap.start[1]},{CMAC[2]},{ap.heading_deg}"
    with start_sitl("rover", speedup=10, extra=["--home", home, "--world", str(town),
                                                "--defaults", str(parm)]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        _streams(conn, GPI)
        assert set_mode(conn, GUIDED) == 0 and command(conn, 400, 1) == 0
        conn.mav.set_position_target_global_int_send(0, conn.target_system, 1, 6, 4088, int(ap.target[0] * 1e7),
                                                     int(ap.target[1] * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)
        msgs = _record(conn, lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Crash:"), 60)
        hb = wait(conn, "HEARTBEAT", lambda m: m.get_srcSystem() == conn.target_system)
        after = collect(conn, "GLOBAL_POSITION_INT", 1.0)
    stuck = [m for m in msgs if m.get_type() == "STATUSTEXT" and m.text.startswith("Stuck:")]
    assert len(stuck) == 1 and stuck[0].severity == 4  # MAV_SEVERITY_WARNING, once
    got = re.fullmatch(r"Stuck: building at (-?\d+\.\d+), (-?\d+\.\d+)", stuck[0].text)
    assert got, stuck[0].text
    lat, lon = float(got[1]), float(got[2])
    crash = msgs[-1]
    assert crash.text == "Crash: Going to HOLD" and crash.severity == 0  # EMERGENCY, as Rover::crash_check
    assert hb.custom_mode == HOLD and hb.base_mode & 128  # HOLD, still armed (FS_CRASH_CHECK 1)
    end = after[-1]
    assert distance_m(end.lat * 1e-7, end.lon * 1e-7, lat, lon) < 0.2  # it stands where it said
    wall = distance_m(end.lat * 1e-7, end.lon * 1e-7, *ap.edge)
    assert FOOTPRINT_RADIUS_M - 0.3 < wall < FOOTPRINT_RADIUS_M + 0.4  # its front touches the wall
    assert max(distance_m(m.lat * 1e-7, m.lon * 1e-7, end.lat * 1e-7, end.lon * 1e-7) for m in after) < 0.05
    start_to_wall = distance_m(*ap.start, *ap.edge)
    assert all(distance_m(m.lat * 1e-7, m.lon * 1e-7, *ap.start) < start_to_wall for m in msgs
               if m.get_type() == "GLOBAL_POSITION_INT")  # never past the wall


@pytest.mark.slow
def test_rover_stuck_at_a_wall_backs_out_on_do_set_reverse_and_drives_forward_again(town, tmp_path):
    """ArduPilot Rover's DO_SET_REVERSE (``ModeAuto::do_set_reverse``, ``AR_PosControl``: negative
    speed) lets a rover that drove into a wall back away from it: the mission
    DO_SET_REVERSE 1, the item behind it, DO_SET_REVERSE 0, the next item."""
    ap = building_approach(town)
    home = f"{ap.start[0]},{ap.start[1]},{CMAC[2]},{ap.heading_deg}"
    with start_sitl("rover", speedup=10, extra=["--home", home, "--world", str(town)]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        _streams(conn, GPI, ATT)
        assert set_mode(conn, GUIDED) == 0 and command(conn, 400, 1) == 0
        conn.mav.set_position_target_global_int_send(0, conn.target_system, 1, 6, 4088, int(ap.target[0] * 1e7),
                                                     int(ap.target[1] * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)
        wait(conn, "STATUSTEXT", lambda m: m.text.startswith("Stuck:"), 60)
        stuck = collect(conn, "GLOBAL_POSITION_INT", 1.0)[-1]
        at = (stuck.lat * 1e-7, stuck.lon * 1e-7)
        yaw0 = stuck.hdg / 100.0
        # back 9 m along the way it came; then forward again, to 3 m short of the wall
        h = math.radians(ap.heading_deg)
        back = offset(*at, -9.0 * math.cos(h), -9.0 * math.sin(h))
        on = offset(*at, -3.0 * math.cos(h), -3.0 * math.sin(h))
        items = [item_int(conn, 0, 16, 0, lat=at[0], lon=at[1], alt=CMAC[2]),
                 item_int(conn, 1, 194, 2, p1=1), item_int(conn, 2, 16, 3, lat=back[0], lon=back[1]),
                 item_int(conn, 3, 194, 2, p1=0), item_int(conn, 4, 16, 3, lat=on[0], lon=on[1])]
        assert upload(conn, items) == 0
        assert set_mode(conn, AUTO) == 0
        msgs = _record(conn, lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == 2, 60)
        after = _record(conn, lambda m: m.get_type() == "STATUSTEXT" and m.text == "Mission Complete", 60)
    pos = [m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT"]
    assert distance_m(pos[-1].lat * 1e-7, pos[-1].lon * 1e-7, *back) < 3.1  # WP_RADIUS
    # it backed: it moved against its heading, and its heading stayed within 20 deg of the wall's
    moving = [m for m in pos if math.hypot(m.vx, m.vy) > 50]
    assert moving
    for m in moving:
        course = math.degrees(math.atan2(m.vy, m.vx))
        assert abs((course - m.hdg / 100.0 + 180.0) % 360.0 - 180.0) > 160.0
        assert abs((m.hdg / 100.0 - yaw0 + 180.0) % 360.0 - 180.0) < 20.0
    assert not [m for m in msgs + after if m.get_type() == "STATUSTEXT" and m.text.startswith("Stuck:")]
    # then forward again (DO_SET_REVERSE 0): its course is its heading on the way to the last item
    # (once it has braked from backing)
    fwd = [m for m in after if m.get_type() == "GLOBAL_POSITION_INT" and math.hypot(m.vx, m.vy) > 50]
    ahead = [abs((math.degrees(math.atan2(m.vy, m.vx)) - m.hdg / 100.0 + 180.0) % 360.0 - 180.0) < 20.0 for m in fwd]
    assert ahead and ahead[-1] and sum(ahead) > len(ahead) / 2
    assert ahead.index(True) + sum(ahead) == len(ahead)  # backwards while braking, then forwards only
    end = [m for m in after if m.get_type() == "GLOBAL_POSITION_INT"][-1]
    assert distance_m(end.lat * 1e-7, end.lon * 1e-7, *on) < 3.1
