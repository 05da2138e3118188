"""Vehicle behaviour ArduPilot users rely on: arming checks, mode rules, GUIDED, streams, reboot."""

from __future__ import annotations

import socket
import time

from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import (
    CMAC,
    collect,
    command,
    command_texts,
    connect,
    distance_m,
    item_int,
    mavlink,
    offset,
    request_streams,
    set_mode,
    upload,
    wait,
    wait_fix,
)
import pytest

FAILED, ACCEPTED, DENIED = 4, 0, 2


@pytest.mark.slow
def test_copter_arming_checks_force_arm_and_missing_takeoff_cmd():
    with start_sitl("copter", speedup=10, extra=["--gps-warmup", "20"]) as sim:
        conn = connect(sim.url)
        # before the GPS fix: refused with an "Arm: " text; 21196 (MAVLink's value) is no force-arm
        res, texts = command_texts(conn, 400, 1)   # texts before the ACK, as ArduPilot sends them
        assert res == FAILED and any(t.startswith("Arm: ") for t in texts)
        assert command(conn, 400, 1, 21196) == FAILED
        assert set_mode(conn, 4) == ACCEPTED  # disarmed: any mode (Copter::set_mode ignore_checks)
        res, texts = command_texts(conn, 400, 1, 2989)  # force-arm keeps the mandatory checks ...
        assert res == FAILED and any(t.startswith("Arm: AHRS: ") for t in texts)  # AHRS, a position
        assert set_mode(conn, 0) == ACCEPTED  # STABILIZE: only a healthy AHRS is mandatory
        conn.mav.command_long_send(1, 1, 511, 0, 193, 100000, 0, 0, 0, 0, 0)
        wait(conn, "EKF_STATUS_REPORT", lambda m: m.flags & 1, 10)  # attitude aligned
        assert command(conn, 400, 1, 2989) == ACCEPTED  # ArduPilot's magic force-arm
        assert wait(conn, "HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        res, texts = command_texts(conn, 176, 1, 4)  # armed: GUIDED needs a position estimate
        assert res == FAILED and "Mode change to GUIDED failed: requires position" in texts
        assert command(conn, 400, 0) == ACCEPTED
        request_streams(conn, 5)
        wait_fix(conn)
        items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1], alt=CMAC[2])]
        lat, lon = offset(CMAC[0], CMAC[1], 30, 0)
        items.append(item_int(conn, 1, 16, 3, lat=lat, lon=lon, alt=20))
        assert upload(conn, items) == ACCEPTED
        assert set_mode(conn, 4) == ACCEPTED and command(conn, 400, 1) == ACCEPTED
        res, texts = command_texts(conn, 176, 1, 3)  # armed on the ground, no takeoff first
        assert res == FAILED and "Auto: Missing Takeoff Cmd" in texts
        assert wait(conn, "HEARTBEAT").custom_mode == 4
        # GUIDED takeoff: COMMAND_INT needs GLOBAL_RELATIVE_ALT
        conn.mav.command_int_send(1, 1, 0, 22, 0, 0, 0, 0, 0, 0, 0, 0, 10.0)
        assert wait(conn, "COMMAND_ACK", lambda m: m.command == 22).result == DENIED
        assert command(conn, 22, 0, 0, 0, 0, 0, 0, 10.0) == ACCEPTED
        pos = wait(conn, "GLOBAL_POSITION_INT", lambda m: m.relative_alt > 9800, 30)
        assert command(conn, 400, 0) == FAILED  # no disarm in flight
        # goto via SET_POSITION_TARGET_GLOBAL_INT, position only (type_mask 4088)
        lat, lon = offset(CMAC[0], CMAC[1], 0, 40)
        conn.mav.set_position_target_global_int_send(0, 1, 1, 6, 4088, int(lat * 1e7), int(lon * 1e7),
                                                     15.0, 0, 0, 0, 0, 0, 0, 0, 0)
        pos = wait(conn, "GLOBAL_POSITION_INT",
                   lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, lat, lon) < 1.0, 40)
        assert abs(pos.relative_alt - 15000) < 1000
        tgt = wait(conn, "POSITION_TARGET_GLOBAL_INT")
        assert tgt.type_mask == 4088 and abs(tgt.lat_int - int(lat * 1e7)) < 5
        att = collect(conn, "ATTITUDE", 1.0)  # hovering: small oscillation, not frozen
        rolls = [a.roll for a in att]
        assert 0.0 < max(rolls) - min(rolls) < 0.1
        assert command(conn, 20) == ACCEPTED  # NAV_RETURN_TO_LAUNCH -> RTL
        wait(conn, "HEARTBEAT", lambda m: m.custom_mode == 6)
        wait(conn, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 60)
        home = wait(conn, "GLOBAL_POSITION_INT")
    assert distance_m(home.lat * 1e-7, home.lon * 1e-7, CMAC[0], CMAC[1]) < 2.0
    assert abs(home.relative_alt) < 300


@pytest.mark.slow
def test_rover_guided_targets_ignored_unless_guided_and_turn_rate_limited():
    with start_sitl("rover", speedup=10, extra=["--home", f"{CMAC[0]},{CMAC[1]},{CMAC[2]},0"]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        assert command(conn, 400, 1) == ACCEPTED and set_mode(conn, 4) == ACCEPTED  # HOLD
        lat, lon = offset(CMAC[0], CMAC[1], 0, -30)  # due west: a 90 deg turn to the left
        target = (0, 1, 1, 6, 4088, int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0, 0, 0, 0)
        conn.mav.set_position_target_global_int_send(*target)
        still = collect(conn, "GLOBAL_POSITION_INT", 1.0)
        assert max(distance_m(m.lat * 1e-7, m.lon * 1e-7, CMAC[0], CMAC[1]) for m in still) < 0.05
        assert set_mode(conn, 15) == ACCEPTED
        conn.mav.set_position_target_global_int_send(*target)
        conn.mav.command_long_send(1, 1, 511, 0, 30, 50000, 0, 0, 0, 0, 0)  # ATTITUDE at 20 Hz
        att = collect(conn, "ATTITUDE", 1.2)
        wait(conn, "GLOBAL_POSITION_INT",
             lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, lat, lon) < 2.5, 40)
    rates = [abs(a.yawspeed) for a in att]
    assert max(rates) <= 120.0 * 3.1416 / 180 + 1e-3  # ATC_STR_RAT_MAX 120 deg/s
    assert max(rates) > 0.2


@pytest.mark.slow
def test_message_intervals_request_message_and_streams_per_port():
    with start_sitl("copter", speedup=5) as sim:
        conn = connect(sim.url)
        other = connect(sim.url_serial1, sysid=250)
        assert collect(conn, "GLOBAL_POSITION_INT", 0.6) == []  # copter default 0 Hz
        assert command(conn, 511, 33, 200000) == ACCEPTED  # 5 Hz in simulated time
        got = collect(conn, "GLOBAL_POSITION_INT", 2.0)      # 10 simulated s
        assert 40 <= len(got) <= 60
        assert collect(other, "GLOBAL_POSITION_INT", 0.4) == []  # per port, like SRn_*
        assert command(conn, 511, 9999, 100000) == DENIED
        conn.mav.command_long_send(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        ver = wait(conn, "AUTOPILOT_VERSION")
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        assert ver.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
        hbs = collect(other, "HEARTBEAT", 2.0)  # 1 Hz simulated on every port
        assert 8 <= len([h for h in hbs if h.get_srcSystem() == 1]) <= 12
        conn.mav.param_request_read_send(1, 1, b"SR0_POSITION", -1)
        assert wait(conn, "PARAM_VALUE", lambda m: m.param_id == "SR0_POSITION").param_value == 0
        request_streams(conn, 4)
        conn.mav.param_request_read_send(1, 1, b"SR0_POSITION", -1)
        assert wait(conn, "PARAM_VALUE", lambda m: m.param_id == "SR0_POSITION").param_value == 4


@pytest.mark.slow
def test_params_defaults_files_camera_enable_and_reboot(tmp_path):
    parm = tmp_path / "a.parm"
    parm.write_text("WPNAV_SPEED 500\n")
    parm2 = tmp_path / "b.parm"
    parm2.write_text("SYSID_THISMAV,7\n")
    with start_sitl("copter", speedup=10, extra=["--defaults", f"{parm},{parm2}"]) as sim:
        conn = connect(sim.url)
        assert conn.target_system == 7

        def read(name):
            conn.mav.param_request_read_send(7, 1, name.encode(), -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            while m is not None and m.param_id != name:
                m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
            return None if m is None else m.param_value

        assert read("WPNAV_SPEED") == 500.0
        assert read("CAM1_TRIGG_DIST") is None  # camera disabled: its params do not exist
        conn.mav.param_set_send(7, 1, b"CAM1_TYPE", 1, mavlink.MAV_PARAM_TYPE_INT8)
        assert wait(conn, "PARAM_VALUE", lambda m: m.param_id == "CAM1_TYPE").param_value == 1
        assert read("CAM1_TRIGG_DIST") is None  # needs a reboot
        items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1]),
                 item_int(conn, 1, 22, 3, alt=10)]
        assert upload(conn, items) == ACCEPTED
        conn.mav.param_request_list_send(7, 1)
        params = collect(conn, "PARAM_VALUE", 1.0)
        assert len({p.param_id for p in params}) == params[0].param_count
        assert command(conn, 246, 1) == ACCEPTED
        t0 = time.monotonic()
        while conn.recv_match(blocking=True, timeout=0.2) is not None or time.monotonic() - t0 < 0.3:
            if time.monotonic() - t0 > 5:
                break
        conn.close()
        conn = connect(sim.url, timeout=15)
        assert read("CAM1_TRIGG_DIST") == 0.0  # camera enabled after the reboot
        assert read("WPNAV_SPEED") == 500.0
        conn.mav.mission_request_list_send(7, 1, 0)
        assert wait(conn, "MISSION_COUNT").count == 2  # mission kept
        assert not wait(conn, "HEARTBEAT").base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED


@pytest.mark.slow
def test_cli_errors_are_one_line_and_sigterm_exits_cleanly(tmp_path):
    import subprocess
    import sys

    bad = tmp_path / "bad.parm"
    bad.write_text("WPNAV_SPEED 500\nCAM1_TYPE one\n")
    for args, needle in ((["copter", "--home", "1,2"], "--home"),
                         (["rover", "--defaults", str(bad)], f"{bad}:2"),
                         (["copter", "--loss", "2"], "--loss")):
        r = subprocess.run([sys.executable, "-m", "sitl", *args], capture_output=True, text=True,
                           timeout=30)
        assert r.returncode == 2
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0], r.stderr
    with start_sitl("rover", speedup=1) as sim, start_sitl("copter", speedup=1) as sim2:
        assert sim.port != sim2.port
        c1, c2 = connect(sim.url), connect(sim2.url)
        assert wait(c1, "HEARTBEAT").type == 10 and wait(c2, "HEARTBEAT").type == 2
        t0 = time.monotonic()
        assert sim.stop() == 0
        assert time.monotonic() - t0 < 5
    with socket.socket() as s:  # the port is free again
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", sim.port))


@pytest.mark.slow
def test_loss_injection_drops_about_the_requested_fraction():
    with start_sitl("rover", speedup=10, extra=["--loss", "0.3", "--seed", "3"]) as sim:
        conn = connect(sim.url)
        for _ in range(5):  # the request itself can be lost
            request_streams(conn, 10)
        time.sleep(0.3)
        got = collect(conn, "ATTITUDE", 2.0)  # 10 Hz x 20 simulated s = 200 sent
    assert 100 <= len(got) <= 170
