"""AUTO mission commands (DO_CHANGE_SPEED, NAV_LOITER_TIME, NAV_LAND), MISSION_START, guided
items, images through the world camera, and duplicate-frame injection."""

from __future__ import annotations

import json

import pytest

from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import (CMAC, collect, command, connect, distance_m, item_int, mavlink,
                                  offset, request_streams, set_mode, upload, wait, wait_fix)


@pytest.mark.slow
def test_copter_change_speed_loiter_time_and_land_from_mission_start():
    with start_sitl("copter", speedup=10) as sim:
        conn = connect(sim.url)
        request_streams(conn, 10)
        wait_fix(conn)
        a = offset(CMAC[0], CMAC[1], 120, 0)
        b = offset(CMAC[0], CMAC[1], 120, 30)
        items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1], alt=CMAC[2]),
                 item_int(conn, 1, 22, 3, alt=15),
                 item_int(conn, 2, 178, 2, 1, 4.0, -1),            # 4 m/s ground speed
                 item_int(conn, 3, 16, 3, lat=a[0], lon=a[1], alt=15),
                 item_int(conn, 4, 19, 3, 8, lat=b[0], lon=b[1], alt=15),  # loiter 8 s
                 item_int(conn, 5, 21, 3)]                          # land here
        assert upload(conn, items) == 0
        assert set_mode(conn, 4) == 0 and command(conn, 400, 1) == 0
        assert command(conn, mavlink.MAV_CMD_MISSION_START) == 0
        assert wait(conn, "HEARTBEAT").custom_mode == 3
        wait(conn, "MISSION_CURRENT", lambda m: m.seq == 3, 20)
        wait(conn, "GLOBAL_POSITION_INT", lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, *CMAC[:2]) > 40, 20)
        speeds = [v.groundspeed for v in collect(conn, "VFR_HUD", 0.8)]
        reached = wait(conn, "MISSION_ITEM_REACHED", lambda m: m.seq == 3, 30)
        assert reached.seq == 3
        wait(conn, "MISSION_CURRENT", lambda m: m.seq == 4, 5)
        arrive = wait(conn, "GLOBAL_POSITION_INT",
                      lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, *b) < 2.0, 30).time_boot_ms
        done = wait(conn, "MISSION_ITEM_REACHED", lambda m: m.seq == 4, 30)
        left = wait(conn, "GLOBAL_POSITION_INT").time_boot_ms
        wait(conn, "HEARTBEAT", lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, 60)
        pos = wait(conn, "GLOBAL_POSITION_INT")
    assert done.seq == 4
    assert max(speeds) == pytest.approx(4.0, abs=0.3)
    assert 7.0 <= (left - arrive) / 1000.0 <= 10.5       # NAV_LOITER_TIME 8 s (sim time)
    assert distance_m(pos.lat * 1e-7, pos.lon * 1e-7, *b) < 2.0 and abs(pos.relative_alt) < 300


@pytest.mark.slow
def test_guided_mission_item_current2_and_duplicate_injection():
    with start_sitl("rover", speedup=10, extra=["--dup", "0.5", "--seed", "1"]) as sim:
        conn = connect(sim.url)
        wait_fix(conn)
        hbs = collect(conn, "HEARTBEAT", 1.0)
        seqs = [h.get_seq() for h in hbs]
        assert len(seqs) > len(set(seqs))  # duplicated frames carry the same sequence number
        assert command(conn, 400, 1) == 0 and set_mode(conn, 15) == 0
        goal = offset(CMAC[0], CMAC[1], 12, 12)
        msg = item_int(conn, 0, 16, 3, lat=goal[0], lon=goal[1])
        msg.current = 2  # "guided mode" waypoint (QGC/MP fly-to-here)
        conn.mav.send(msg)
        assert wait(conn, "MISSION_ACK").type == 0
        wait(conn, "GLOBAL_POSITION_INT",
             lambda m: distance_m(m.lat * 1e-7, m.lon * 1e-7, *goal) < 2.5, 30)
        assert set_mode(conn, 4) == 0
        conn.mav.send(msg)  # not in GUIDED any more: refused
        assert wait(conn, "MISSION_ACK").type == mavlink.MAV_MISSION_ERROR


@pytest.mark.slow
def test_camera_feedback_renders_images_with_the_world(tmp_path):
    pytest.importorskip("sitl.camera.camera", reason="engineer C's sitl.camera not present")
    import subprocess
    import sys

    world = tmp_path / "world"
    r = subprocess.run([sys.executable, "-m", "sitl", "world", "--out", str(world), "--size-m",
                        "240x160", "--gsd-m", "0.25", "--blockages", "1"], capture_output=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    parm = tmp_path / "cam.parm"
    parm.write_text("CAM1_TYPE 1\nSERVO9_FUNCTION 10\n")
    images = tmp_path / "images"
    with start_sitl("copter", speedup=10, extra=["--defaults", str(parm), "--world", str(world),
                                                 "--images", str(images)]) as sim:
        conn = connect(sim.url)
        request_streams(conn, 4)
        wait_fix(conn)
        a = offset(CMAC[0], CMAC[1], 80, 0)  # 1 shot at once + 6 on the 78 m to the WP radius
        items = [item_int(conn, 0, 16, 0, lat=CMAC[0], lon=CMAC[1], alt=CMAC[2]),
                 item_int(conn, 1, 22, 3, alt=40),
                 item_int(conn, 2, 206, 2, 12.5, 0, 1),
                 item_int(conn, 3, 16, 3, lat=a[0], lon=a[1], alt=40),
                 item_int(conn, 4, 206, 2, 0, 0, 0),
                 item_int(conn, 5, 20, 2)]
        assert upload(conn, items) == 0
        assert set_mode(conn, 4) == 0 and command(conn, 400, 1) == 0
        assert command(conn, mavlink.MAV_CMD_MISSION_START) == 0
        fb = []
        while not fb or fb[-1].get_type() != "MISSION_ITEM_REACHED":
            fb.append(wait(conn, ["CAMERA_FEEDBACK", "MISSION_ITEM_REACHED"],
                           lambda m: m.get_type() == "CAMERA_FEEDBACK" or m.seq == 3, 30))
        fb = fb[:-1]
        assert [f.img_idx for f in fb] == list(range(1, 8))
    # sim.stop() waited for the worker: one JPEG + truth per CAMERA_FEEDBACK
    jpgs = sorted(p.name for p in images.glob("IMG_*.jpg"))
    assert jpgs == [f"IMG_{i:05d}.jpg" for i in range(1, 8)]
    truth = json.loads((tmp_path / "truth" / "IMG_00002.jpg".replace(".jpg", ".json")).read_text())
    f2 = next(f for f in fb if f.img_idx == 2)
    assert distance_m(truth["lat_deg"], truth["lon_deg"], f2.lat * 1e-7, f2.lng * 1e-7) < 0.05
    assert truth["alt_msl_m"] == pytest.approx(f2.alt_msl, abs=0.05)
