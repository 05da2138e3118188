"""MAVSDK (pip ``mavsdk`` 4.x, the native binding) drives ``sitl`` as it would ArduPilot.

Mission-raw upload/download, action arm/takeoff, mission start and progress,
and CAMERA_FEEDBACK through MAVSDK's MavlinkDirect plugin.
"""

from __future__ import annotations

import asyncio
import json

import pytest

from tests.helpers.sitl_proc import start_sitl
from tests.sitl.mavclient import CMAC, offset

mavsdk = pytest.importorskip("mavsdk.asyncio", reason="mavsdk>=4 (native binding) not installed")

# The stream rates MAVProxy would have left in eeprom (copter defaults are 0 Hz; MAVSDK's
# telemetry plugin does not request the legacy streams itself).
STREAMS_PARM = "SR0_EXT_STAT 4\nSR0_POSITION 4\nSR0_EXTRA1 4\nSR0_EXTRA2 4\nSR0_EXTRA3 2\n"


def _mission(MissionItem):  # noqa: N803 - MAVSDK class passed in
    items = [MissionItem(0, 0, 16, 1, 1, 0, 0, 0, 0, int(CMAC[0] * 1e7), int(CMAC[1] * 1e7), CMAC[2], 0),
             MissionItem(1, 3, 22, 0, 1, 0, 0, 0, 0, 0, 0, 20.0, 0),
             MissionItem(2, 2, 206, 0, 1, 15.0, 0, 1, 0, 0, 0, 0, 0)]
    for k, (n, e) in enumerate([(80, 0), (80, 40)], start=3):
        lat, lon = offset(CMAC[0], CMAC[1], n, e)
        items.append(MissionItem(k, 3, 16, 0, 1, 0, 0, 0, 0, int(lat * 1e7), int(lon * 1e7), 25.0, 0))
    items.append(MissionItem(len(items), 2, 20, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0))
    return items


async def _fly(url: str) -> dict:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission_raw import MissionItem

    out: dict = {"progress": [], "feedback": []}
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as m:
        await m.add_any_connection(url)
        system = await m.first_autopilot(timeout_s=15)
        assert system is not None
        out["sysid"] = await system.get_system_id()
        tel, act = TelemetryAsync(system), ActionAsync(system)
        raw, direct = MissionRawAsync(system), MavlinkDirectAsync(system)
        async for h in tel.subscribe_health():
            if h.is_global_position_ok and h.is_home_position_ok:
                break
        items = _mission(MissionItem)
        await raw.upload_mission(items)
        out["download"] = [(i.seq, i.command, i.x, i.y, round(i.z, 2)) for i in await raw.download_mission()]
        out["uploaded"] = [(i.seq, i.command, i.x, i.y, round(i.z, 2)) for i in items]

        async def feedback() -> None:
            async for msg in direct.subscribe_message("CAMERA_FEEDBACK"):
                out["feedback"].append(json.loads(msg.fields_json))

        fb_task = asyncio.create_task(feedback())
        await act.set_takeoff_altitude(8.0)
        await act.arm()
        await act.takeoff()
        async for pos in tel.subscribe_position():
            if pos.relative_altitude_m > 4.0:
                break
        await raw.start_mission()
        async for p in raw.subscribe_mission_progress():
            out["progress"].append((p.current, p.total))
            if p.current == p.total:
                break
        async for armed in tel.subscribe_armed():
            if not armed:
                break
        out["mode"] = await tel.flight_mode()
        fb_task.cancel()
    return out


@pytest.mark.slow
async def test_mavsdk_mission_raw_action_telemetry_and_camera_feedback(tmp_path):
    parm = tmp_path / "sitl.parm"
    parm.write_text("CAM1_TYPE 1\nSERVO9_FUNCTION 10\n" + STREAMS_PARM)
    with start_sitl("copter", speedup=10, extra=["--defaults", str(parm)]) as sim:
        out = await asyncio.wait_for(_fly(f"tcpout://127.0.0.1:{sim.port}"), 90)
    assert out["sysid"] == 1
    # seq 0 comes back as home (ArduPilot), the rest as uploaded
    assert out["download"][1:] == out["uploaded"][1:]
    assert out["download"][0][1] == 16
    currents = [c for c, _ in out["progress"]]
    assert currents == sorted(currents) and currents[-1] == out["progress"][-1][1] == 6
    assert {3, 4, 5} <= set(currents)
    idx = [f["img_idx"] for f in out["feedback"]]
    assert idx and idx == list(range(1, len(idx) + 1))
    # 1 at once + (80 + 40) m / 15 m + the ~89 m RTL leg (no 206(0) stop in this mission)
    assert 12 <= len(idx) <= 16
