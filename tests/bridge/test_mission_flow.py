"""The daemon's whole mission, step by step over the bridge, as ArduPilot runs it.

Copter: GUIDED, arm after the boot, NAV_TAKEOFF, AUTO with DO_SET_CAM_TRIGG_DIST, RTL,
land and disarm. Rover: AUTO while disarmed, arm, drive a pushed route, a re-push while it
drives ("Auto mission changed, restarted command", MISSION_CURRENT kept, then set to 1).
Conformance tests: ``python -m sitl`` and, with ``ARDUPILOT_DIR``, real ArduPilot SITL. On
ArduPilot 4.7 SITL both uploads, sent in the start-up, were answered MAV_MISSION_NO_SPACE
(issue 26): the bridge sends the MISSION_COUNT again until the mission storage is up.
"""

from __future__ import annotations

import asyncio
import math

import pytest

from autopilot_bridge import MissionItem, connect
from tests.sitl.ardupilot import BACKENDS, start_vehicle
from tests.sitl.mavclient import distance_m, offset

CMAC = (-35.363261, 149.165230, 584.0)
CAMERA = ["CAM1_TYPE 1", "SERVO9_FUNCTION 10"]


def _home() -> MissionItem:
    return MissionItem(seq=0, command=16, frame=0, x=CMAC[0], y=CMAC[1], z=CMAC[2])


def _wp(seq: int, north_m: float, east_m: float, alt_m: float) -> MissionItem:
    lat, lon = offset(CMAC[0], CMAC[1], north_m, east_m)
    return MissionItem(seq=seq, command=16, frame=3, x=round(lat, 7), y=round(lon, 7), z=alt_m)


async def _until(pred, timeout: float, what: str) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not pred():
        if loop.time() > end:
            raise AssertionError(f"{what}: not within {timeout} s")
        await asyncio.sleep(0.1)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
async def test_copter_guided_takeoff_auto_survey_with_camera_rtl_and_landing(backend, tmp_path):
    items = [_home(),
             MissionItem(seq=1, command=22, frame=3, z=20.0),
             MissionItem(seq=2, command=206, frame=0, param1=20.0, param3=1.0),
             _wp(3, 0.0, 80.0, 20.0), _wp(4, 60.0, 80.0, 20.0),
             MissionItem(seq=5, command=206, frame=0, param1=0.0, param3=1.0),
             MissionItem(seq=6, command=20, frame=0)]
    with start_vehicle(backend, "copter", tmp_path, speedup=10, params=CAMERA) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            await v.set_message_rate("CAMERA_FEEDBACK", 10)
            await v.upload_mission(items)                  # NO_SPACE during the start-up: waited out
            await v.set_mode("GUIDED")
            await v.arm_when_ready(timeout_s=60, mode="GUIDED")
            await v.takeoff(10.0)
            await _until(lambda: (v.state.alt_rel_m or 0) > 8.0, 30, "GUIDED takeoff")
            shots: list = []

            async def feedback() -> None:
                async for msg in v.messages("CAMERA_FEEDBACK"):
                    shots.append(msg)

            fb = asyncio.create_task(feedback())
            await v.set_mode("AUTO")
            await _until(lambda: v.state.mission_seq >= 6, 60, "mission reaches RTL")
            await _until(lambda: not v.state.armed, 60, "RTL lands and disarms")
            fb.cancel()
            end = v.state
    assert end.mode == "AUTO"                       # NAV_RTL runs inside AUTO
    assert distance_m(end.lat_deg, end.lon_deg, CMAC[0], CMAC[1]) < 3.0
    assert abs(end.alt_rel_m) < 0.5
    idx = [m.img_idx for m in shots]
    assert len(idx) >= 5 and idx == sorted(idx)                  # 1 + ~140 m / 20 m + the last
    first = shots[0]
    assert first.alt_rel == pytest.approx(20.0, abs=1.5)          # geotag relative to home
    assert first.alt_msl == pytest.approx(CMAC[2] + first.alt_rel, abs=1.5)


@pytest.mark.slow
@pytest.mark.parametrize("backend", BACKENDS)
async def test_rover_auto_route_repushed_while_driving(backend, tmp_path):
    first = [_home(), _wp(1, 0.0, 0.0, 0.0), _wp(2, 40.0, 0.0, 0.0), _wp(3, 80.0, 0.0, 0.0)]
    second = [_home(), _wp(1, 0.0, 0.0, 0.0), _wp(2, 20.0, 25.0, 0.0), _wp(3, 20.0, 50.0, 0.0)]
    home = f"{CMAC[0]},{CMAC[1]},{CMAC[2]},0"
    with start_vehicle(backend, "rover", tmp_path, speedup=10, home=home) as veh:
        async with await connect(veh.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            await v.upload_mission(first)                          # NO_SPACE while it starts: waited out
            await v.set_mode("AUTO")                               # disarmed: accepted at once
            await v.arm_when_ready(timeout_s=60, mode="AUTO")
            await _until(lambda: v.state.mission_seq >= 2 and (v.state.groundspeed_m_s or 0) > 0.5,
                         40, "driving the first route")
            texts: list[str] = []

            async def listen() -> None:
                async for msg in v.messages("STATUSTEXT"):
                    texts.append(msg.text)

            tl = asyncio.create_task(listen())
            before = v.state.mission_seq
            await v.upload_mission(second)                         # while it drives
            await asyncio.sleep(0.5)
            kept = await v.wait_message("MISSION_CURRENT", timeout=3)
            await v.set_current(1)
            await _until(lambda: v.state.mission_seq == 3, 60, "driving the new route")
            goal = (second[3].x, second[3].y)
            await _until(lambda: distance_m(v.state.lat_deg, v.state.lon_deg, *goal) < 3.0, 60,
                         "at the new route's end")
            tl.cancel()
            state = v.state
    assert "Auto mission changed, restarted command" in texts
    assert kept is not None and kept.seq == before                 # upload keeps the current index
    assert state.mode == "AUTO" and state.armed
    assert math.isfinite(state.lat_deg)
