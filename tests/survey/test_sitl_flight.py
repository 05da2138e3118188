"""A `gcs plan` mission flown by the simulated copter: CAMERA_FEEDBACK at the planned spacing (± 10 %).

Plain pymavlink over the copter's TCP port (what Mission Planner or MAVProxy would do):
upload with MISSION_COUNT / MISSION_REQUEST(_INT) / MISSION_ITEM_INT, arm in LOITER,
AUTO, throttle up by RC override (ArduPilot autotest's recipe for an AUTO takeoff),
then collect CAMERA_FEEDBACK until the mission reaches RTL.
"""

from __future__ import annotations

import json
import math
import time

import pytest
from pymavlink import mavutil

from autopilot_bridge.missionfile import load_mission
from gcs.cli import main
from tests.conftest import shared_path
from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import booting

START, GOAL = "48.1352,10.0685", "48.1365,10.0705"  # inside the Bavaria OSM extract
SPEEDUP = 10


def _haversine_m(a, b):
    lat1, lon1, lat2, lon2 = map(math.radians, (*a, *b))
    h = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2
    return 2 * 6371008.8 * math.asin(math.sqrt(h))


def _recv(mav, types, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = mav.recv_match(type=types, blocking=True, timeout=0.5)
        if msg is not None:
            return msg
    raise TimeoutError(f"no {types} in {timeout_s} s")


def _recv_until(mav, pred, timeout_s):
    """The first HEARTBEAT of the autopilot matching ``pred``."""
    deadline = time.monotonic() + timeout_s
    while True:
        hb = _recv(mav, ["HEARTBEAT"], max(0.5, deadline - time.monotonic()))
        if hb.get_srcComponent() == 1 and pred(hb):
            return hb


def _upload(mav, items):
    mav.mav.mission_count_send(mav.target_system, mav.target_component, len(items), 0)
    while True:
        msg = _recv(mav, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 10)
        if msg.get_type() == "MISSION_ACK":
            assert msg.type == 0, f"mission upload refused: {msg}"
            return
        it = items[msg.seq]
        mav.mav.mission_item_int_send(mav.target_system, mav.target_component, it.seq, it.frame, it.command,
                                      it.current, it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                      round(it.x * 1e7), round(it.y * 1e7), it.z, 0)


def _wait_gps_fix(mav):
    while _recv(mav, ["GPS_RAW_INT"], 30).fix_type < 3:
        pass


def _set_mode(mav, number):
    mav.mav.command_long_send(mav.target_system, mav.target_component, 176, 0, 1, number, 0, 0, 0, 0, 0)
    ack = _recv(mav, ["COMMAND_ACK"], 5)
    assert ack.result == 0, f"mode {number} refused: {ack}"


def _arm(mav):
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        mav.mav.command_long_send(mav.target_system, mav.target_component, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = _recv(mav, ["COMMAND_ACK"], 5)
        if ack.command == 400 and ack.result == 0:
            return
        time.sleep(0.5)  # pre-arm checks (GPS fix, EKF) settle
    raise AssertionError("copter did not arm")


@pytest.mark.slow
@pytest.mark.timeout(150)
def test_planned_survey_flies_with_camera_feedback_at_trigger_spacing(tmp_path, capsys):
    roads = shared_path("osm", "planet_10.068_48.135_10.071_48.137.osm")
    out = tmp_path / "plan"
    assert main(["plan", "--roads", str(roads), "--start", START, "--goal", GOAL, "--out", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    items = list(load_mission(out / "survey.waypoints").items)
    trigger_m = summary["trigger_distance_m"]
    defaults = tmp_path / "camera.parm"
    defaults.write_text("CAM1_TYPE 1\nSERVO9_FUNCTION 10\n")
    home = f"{items[0].x},{items[0].y},500,0"
    with start_sitl("copter", speedup=SPEEDUP, extra=["--defaults", str(defaults), "--home", home],
                    log_dir=tmp_path) as sim:
        mav = mavutil.mavlink_connection(sim.url, source_system=255, source_component=190, autoreconnect=False)
        try:
            mav.wait_heartbeat(timeout=15)
            mav.mav.request_data_stream_send(mav.target_system, mav.target_component, 0, 4, 1)
            _recv_until(mav, lambda m: not booting(m), 15)  # NO_SPACE during the start-up
            _upload(mav, items)
            _wait_gps_fix(mav)
            _set_mode(mav, 5)  # LOITER
            _arm(mav)
            _set_mode(mav, 3)  # AUTO
            shots, rtl_seq = [], len(items) - 1
            deadline = time.monotonic() + 110
            while time.monotonic() < deadline:
                mav.mav.rc_channels_override_send(mav.target_system, mav.target_component,
                                                  0, 0, 1500, 0, 0, 0, 0, 0)
                msg = mav.recv_match(type=["CAMERA_FEEDBACK", "MISSION_CURRENT"], blocking=True, timeout=0.5)
                if msg is None:
                    continue
                if msg.get_type() == "CAMERA_FEEDBACK":
                    shots.append((msg.img_idx, msg.lat / 1e7, msg.lng / 1e7))
                elif msg.seq >= rtl_seq:
                    break
            else:
                pytest.fail(f"mission did not reach RTL; {len(shots)} shots\n{sim.log()[-2000:]}")
        finally:
            mav.close()
    assert [s[0] for s in shots] == list(range(1, len(shots) + 1)), "img_idx must run 1, 2, ... without gaps"
    gaps = [_haversine_m(a[1:], b[1:]) for a, b in zip(shots[:-1], shots[1:])]
    # the first shot (at takeoff, param3=1) and the last (DO_SET_CAM_TRIGG_DIST 0,0,1) are not distance-driven
    inner = sorted(gaps[1:-1])
    median = inner[len(inner) // 2]
    report = f"{len(shots)} shots (planned {summary['expected_shots']}), gaps {[round(g, 1) for g in gaps]}"
    assert median == pytest.approx(trigger_m, rel=0.10), report
    within = [abs(g - trigger_m) <= 0.10 * trigger_m for g in gaps[:-1]]
    assert sum(within) >= 0.8 * len(within), report  # chords across turns may be a little short
    assert len(shots) == pytest.approx(summary["expected_shots"], rel=0.25)
