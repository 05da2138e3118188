"""A plain pymavlink script (mavutil + mavwp) flies a survey and a rover route against ``sitl``.

This is how one would drive real ``arducopter``/``ardurover`` SITL: a QGC WPL 110
file loaded with ``mavwp.MAVWPLoader``, an upload answering the vehicle's requests,
GUIDED takeoff, AUTO, and watching MISSION_CURRENT and CAMERA_FEEDBACK.
"""

from __future__ import annotations

import time

from pymavlink import mavwp

from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import (CMAC, collect, command, connect, distance_m, download, item_int,
                                  mavlink, offset, request_streams, set_mode, upload, wait, wait_fix)
import pytest

TRIGG_DIST_M = 20.0
ALT_M = 30.0


def _survey_file(path, home=CMAC) -> None:
    """Write a lawn-mower survey as Mission Planner would save it (QGC WPL 110, tabs)."""
    lanes = [(0, 0), (120, 0), (120, 40), (0, 40), (0, 80), (120, 80)]
    rows = [(0, 1, 0, 16, 0, 0, 0, 0, home[0], home[1], home[2], 1),
            (1, 0, 3, 22, 0, 0, 0, 0, 0, 0, ALT_M, 1)]
    lat, lon = offset(home[0], home[1], *lanes[0])
    rows.append((2, 0, 3, 16, 0, 0, 0, 0, lat, lon, ALT_M, 1))
    rows.append((3, 0, 2, 206, TRIGG_DIST_M, 0, 1, 0, 0, 0, 0, 1))
    for n, e in lanes[1:]:
        lat, lon = offset(home[0], home[1], n, e)
        rows.append((len(rows), 0, 3, 16, 0, 0, 0, 0, lat, lon, ALT_M, 1))
    rows.append((len(rows), 0, 2, 206, 0, 0, 1, 0, 0, 0, 0, 1))
    rows.append((len(rows), 0, 2, 20, 0, 0, 0, 0, 0, 0, 0, 1))
    text = "QGC WPL 110\n" + "".join(
        "%u\t%u\t%u\t%u\t%f\t%f\t%f\t%f\t%.8f\t%.8f\t%f\t%u\n" % r for r in rows)
    path.write_text(text)


def _as_int_items(conn, wp: mavwp.MAVWPLoader) -> list:
    out = []
    for i in range(wp.count()):
        w = wp.wp(i)
        out.append(item_int(conn, i, w.command, w.frame, w.param1, w.param2, w.param3, w.param4,
                            w.x, w.y, w.z))
    return out


@pytest.mark.slow
def test_copter_survey_mission_with_mavutil_and_mavwp(tmp_path):
    parm = tmp_path / "camera.parm"
    parm.write_text("# as for arducopter --defaults\nCAM1_TYPE 1\nSERVO9_FUNCTION 10\n")
    plan = tmp_path / "survey.waypoints"
    _survey_file(plan)
    wp = mavwp.MAVWPLoader()
    assert wp.load(str(plan)) == 11
    t_start = time.monotonic()
    with start_sitl("copter", speedup=10, extra=["--defaults", str(parm)]) as sim:
        conn = connect(sim.url)
        hb = wait(conn, "HEARTBEAT")
        assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 0
        request_streams(conn, 10)
        wait_fix(conn)
        items = _as_int_items(conn, wp)
        assert upload(conn, items) == mavlink.MAV_MISSION_ACCEPTED
        back = download(conn)
        assert len(back) == len(items)
        assert abs(back[0].x * 1e-7 - CMAC[0]) < 1e-6 and back[0].frame == 0  # seq 0 = home
        for sent, got in zip(items[1:], back[1:]):
            assert (got.command, got.x, got.y) == (sent.command, sent.x, sent.y)
            assert abs(got.z - sent.z) < 0.01 and abs(got.param1 - sent.param1) < 1e-4

        assert set_mode(conn, 4) == 0                       # GUIDED
        assert command(conn, 400, 1) == 0                   # arm
        assert command(conn, 22, 0, 0, 0, 0, 0, 0, 5.0) == 0  # NAV_TAKEOFF 5 m
        wait(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 2000, 20)
        assert set_mode(conn, 3) == 0                       # AUTO: mission continues in the air

        seqs, feedback, reached = [], [], []
        last_hb = hb
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            m = conn.recv_match(type=["MISSION_CURRENT", "CAMERA_FEEDBACK", "HEARTBEAT",
                                      "MISSION_ITEM_REACHED"], blocking=True, timeout=1)
            if m is None:
                continue
            t = m.get_type()
            if t == "MISSION_CURRENT":
                assert m.total == len(items) - 1       # total excludes home
                if not seqs or seqs[-1] != m.seq:
                    seqs.append(m.seq)
            elif t == "CAMERA_FEEDBACK":
                feedback.append(m)
            elif t == "MISSION_ITEM_REACHED":
                reached.append(m.seq)
            elif t == "HEARTBEAT" and m.get_srcSystem() == conn.target_system:
                last_hb = m
                if seqs and seqs[-1] == 10 and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
                    break
        assert not last_hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "did not land and disarm"
        # the last MISSION_ITEM_REACHED is an event queued in the same step as the disarm: it may
        # arrive just after the HEARTBEAT that showed the disarm
        settle = time.monotonic() + 1.0
        while reached[-1:] != [10] and time.monotonic() < settle:
            m = conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=0.2)
            if m is not None:
                reached.append(m.seq)
        pos = wait(conn, "GLOBAL_POSITION_INT")
    wall = time.monotonic() - t_start
    nav_seqs = [1, 2, 4, 5, 6, 7, 8, 10]
    assert [s for s in seqs if s in nav_seqs] == nav_seqs and seqs == sorted(seqs)
    assert reached == nav_seqs
    assert abs(pos.relative_alt) < 500 and distance_m(pos.lat * 1e-7, pos.lon * 1e-7, *CMAC[:2]) < 3
    # CAMERA_FEEDBACK: running index from 1, one per TRIGG_DIST_M flown (distance from the last
    # trigger position, as AP_Camera_Backend measures it), at survey altitude
    idx = [f.img_idx for f in feedback]
    assert idx == list(range(1, len(idx) + 1))
    gaps = [distance_m(a.lat * 1e-7, a.lng * 1e-7, b.lat * 1e-7, b.lng * 1e-7)
            for a, b in zip(feedback, feedback[1:])]
    bad = [g for g in gaps[:-1] if not TRIGG_DIST_M - 0.05 <= g <= TRIGG_DIST_M + 0.5]
    assert not bad, (bad, gaps)
    assert gaps[-1] <= TRIGG_DIST_M + 0.5  # the closing 206(0,0,1) shoots once more, at once
    assert 20 <= len(feedback) <= 32  # ~520 m of lanes / 20 m, plus the shot at param3=1
    assert all(abs(f.alt_rel - ALT_M) < 1.0 for f in feedback)
    assert all(f.completed_captures == f.img_idx for f in feedback)
    assert wall < 60


@pytest.mark.slow
def test_rover_route_in_auto_with_legacy_mission_item(tmp_path):
    with start_sitl("rover", speedup=10, extra=["--sysid", "2"]) as sim:
        conn = connect(sim.url)
        assert conn.target_system == 2
        hb = wait(conn, "HEARTBEAT")
        assert hb.type == mavlink.MAV_TYPE_GROUND_ROVER
        wait_fix(conn)  # rover streams default to 1 Hz, no request needed
        wp = mavwp.MAVWPLoader(target_system=2, target_component=1)
        route = [(0, 0), (25, 0), (25, 20), (5, 30)]
        wp.add(mavlink.MAVLink_mission_item_message(2, 1, 0, 0, 16, 0, 1, 0, 0, 0, 0, *CMAC))
        for k, (n, e) in enumerate(route[1:], start=1):
            lat, lon = offset(CMAC[0], CMAC[1], n, e)
            wp.add(mavlink.MAVLink_mission_item_message(2, 1, k, 3, 16, 0, 1, 0, 0, 0, 0, lat, lon, 0))
        conn.mav.mission_count_send(2, 1, wp.count())
        texts = []
        while True:  # answer with the legacy MISSION_ITEM, as old scripts do
            m = wait(conn, ["MISSION_REQUEST", "MISSION_ACK", "STATUSTEXT"])
            if m.get_type() == "STATUSTEXT":
                texts.append(m.text)
                continue
            if m.get_type() == "MISSION_ACK":
                assert m.type == 0
                break
            conn.mav.send(wp.wp(m.seq))
        texts += [m.text for m in collect(conn, "STATUSTEXT", 0.3)]
        assert "got MISSION_ITEM; GCS should send MISSION_ITEM_INT" in texts
        assert "Flight plan received" in texts
        assert set_mode(conn, 10) == 0 and command(conn, 400, 1) == 0
        m = wait(conn, "STATUSTEXT", lambda m: m.text == "Mission Complete", 30)
        pos = wait(conn, "GLOBAL_POSITION_INT")
        cur = wait(conn, "MISSION_CURRENT")
        vfr = collect(conn, "VFR_HUD", 2.0)
    goal = offset(CMAC[0], CMAC[1], *route[-1])
    assert distance_m(pos.lat * 1e-7, pos.lon * 1e-7, *goal) < 3.0  # WP_RADIUS 2 m + braking
    assert cur.seq == 3 and cur.total == 3
    assert all(v.groundspeed < 0.3 for v in vfr[-3:])  # stopped at the end of the route
