"""The bridge against ``sitl/`` copter and rover processes over real TCP and UDP sockets."""

from __future__ import annotations

import asyncio
import math
import socket

import pytest

from autopilot_bridge import (
    FaultParams,
    MissionTransferError,
    MissionType,
    connect,
    items_equal,
)
from autopilot_bridge.types import MissionItem
from tests.bridge.conftest import make_items
from tests.helpers.sitl_proc import start_sitl

HOME = (-35.363261, 149.165230)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _same(sent, got) -> bool:
    return len(sent) == len(got) and all(items_equal(a, b) for a, b in zip(sent, got))


@pytest.mark.slow
async def test_copter_and_rover_at_once_over_tcp():
    with start_sitl("copter", speedup=1, extra=["--gps-warmup", "0"]) as cop, \
            start_sitl("rover", speedup=1, extra=["--sysid", "2", "--gps-warmup", "0"]) as rov:
        async with await connect(cop.url) as lc, await connect(rov.url) as lr:
            c, r = await asyncio.gather(lc.wait_vehicle(timeout=10), lr.wait_vehicle(timeout=10))
            assert (c.kind, c.sysid, r.kind, r.sysid) == ("copter", 1, "rover", 2)
            mc, mr = make_items(120), make_items(80, lat0=HOME[0] + 0.01)
            reps = await asyncio.gather(c.upload_mission(mc), r.upload_mission(mr))
            assert [rep.count for rep in reps] == [120, 80]
            got_c, got_r = await asyncio.gather(c.download_mission(), r.download_mission())
            assert _same(mc, got_c) and _same(mr, got_r)
            assert got_c[0].command == 16 and got_c[0].frame == 0      # seq 0 is home
            await c.set_message_rate("MISSION_CURRENT", 5)
            await c.set_current(5)
            msg = await c.wait_message("MISSION_CURRENT", timeout=3, predicate=lambda m: m.seq == 5)
            assert msg is not None
            await asyncio.gather(c.set_mode("GUIDED"), r.set_mode("HOLD"))
            assert (c.state.mode, r.state.mode) == ("GUIDED", "HOLD")
            assert await r.set_param("WP_RADIUS", 3.5) == pytest.approx(3.5)
            assert await r.get_param("WP_RADIUS") == pytest.approx(3.5)
            await r.clear_mission()
            assert len(await r.download_mission()) <= 1                # at most home stays
            assert len(await c.download_mission()) == 120              # the other is untouched


@pytest.mark.slow
async def test_lossy_500_items_copter_and_rover_at_speedup_10():
    """30 % loss both ways on the copter, 10 % on the rover, vehicle timers 10x faster."""
    with start_sitl("copter", speedup=10, extra=["--loss", "0.3", "--seed", "3"]) as cop, \
            start_sitl("rover", speedup=10, extra=["--loss", "0.1", "--seed", "4",
                                                  "--sysid", "2"]) as rov:
        async with await connect(cop.url) as lc, await connect(rov.url) as lr:
            c, r = await asyncio.gather(lc.wait_vehicle(timeout=10), lr.wait_vehicle(timeout=10))
            mc, mr = make_items(500), make_items(500, lat0=HOME[0] - 0.01)
            rc, rr = await asyncio.gather(c.upload_mission(mc), r.upload_mission(mr))
            assert rc.count == rr.count == 500
            assert rc.stats["retransmits"] > 0                         # the loss was real
            assert _same(mc, await c.download_mission())


@pytest.mark.slow
async def test_udp_link_to_rover_with_local_faults():
    port = _free_udp_port()
    with start_sitl("rover", speedup=10, extra=["--out", f"udpout:127.0.0.1:{port}"]) as rov:
        assert rov.proc.poll() is None
        async with await connect(f"udpin:127.0.0.1:{port}", faults=FaultParams(
                drop=0.15, duplicate=0.05, reorder=0.05), fault_rng=2) as link:
            v = await link.wait_vehicle(timeout=10)
            assert v.kind == "rover"
            items = make_items(150)
            rep = await v.upload_mission(items)
            assert rep.count == 150
            await v.set_mode("GUIDED")
            assert v.state.mode == "GUIDED"


async def test_fence_and_rally_and_rejections():
    with start_sitl("copter", speedup=10) as cop:
        async with await connect(cop.url) as link:
            v = await link.wait_vehicle(timeout=10)
            fence = [MissionItem(seq=i, command=5001, frame=0, param1=4.0,
                                 x=HOME[0] + 0.001 * math.cos(i), y=HOME[1] + 0.001 * math.sin(i),
                                 mission_type=1) for i in range(4)]
            rally = [MissionItem(seq=0, command=5100, frame=3, x=HOME[0], y=HOME[1] + 0.001,
                                 z=30, mission_type=2)]
            await v.upload_mission(fence, mission_type=MissionType.FENCE)
            await v.upload_mission(rally, mission_type=MissionType.RALLY)
            got = await v.download_mission(mission_type=MissionType.FENCE)
            assert all(items_equal(a, b, compare_home=True) for a, b in zip(fence, got))
            assert len(await v.download_mission(mission_type=MissionType.RALLY)) == 1
            bad = make_items(10)
            bad[4] = MissionItem(seq=4, command=9999, frame=3, x=HOME[0], y=HOME[1], z=10)
            with pytest.raises(MissionTransferError) as ei:
                await v.upload_mission(bad)
            assert (ei.value.result.name, ei.value.phase, ei.value.item_seq) == \
                ("UNSUPPORTED", "upload", 4)


@pytest.mark.slow
async def test_telemetry_snapshot_and_message_interval():
    with start_sitl("copter", speedup=10) as cop:
        async with await connect(cop.url) as link:
            v = await link.wait_vehicle(timeout=10)
            assert await v.set_message_rate("GLOBAL_POSITION_INT", 5) == "interval"
            await v.request_telemetry(5)
            for _ in range(100):
                s = v.state
                if s.gps_fix_type >= 3 and not math.isnan(s.lat_deg) and s.lat_deg != 0:
                    break
                await asyncio.sleep(0.05)
            s = v.state
            assert s.gps_fix_type >= 3
            assert s.lat_deg == pytest.approx(HOME[0], abs=1e-3)
            assert s.lon_deg == pytest.approx(HOME[1], abs=1e-3)
            assert s.last_heartbeat_age_s < 1.5 and s.link_loss_pct < 5
            await v.set_mode("GUIDED")
            await v.arm(force=True)
            await v.takeoff(alt_m=10)
            await v.disarm(force=True)
            assert not v.state.armed


async def test_items_ardupilot_stores_lossily_still_verify():
    """param2 = 0.5 on waypoints and DO items in frame 2: AP_Mission drops/changes them."""
    with start_sitl("rover", speedup=10) as rov:
        async with await connect(rov.url) as link:
            v = await link.wait_vehicle(timeout=10)
            items = make_items(40, ap_exact=False)
            rep = await v.upload_mission(items)
            assert rep.attempts == 1
            got = await v.download_mission()
            assert any(not items_equal(a, b) for a, b in zip(items, got))   # it was lossy
            for a, b in zip(items[1:], got[1:]):
                assert (a.command, a.param1) == (b.command, b.param1)
                if a.command == 16:
                    assert abs(a.x - b.x) < 2e-7 and abs(a.y - b.y) < 2e-7


@pytest.mark.slow
async def test_rover_guided_goto_moves_it():
    with start_sitl("rover", speedup=10, extra=["--gps-warmup", "0"]) as rov:
        async with await connect(rov.url) as link:
            v = await link.wait_vehicle(timeout=10)
            await v.request_telemetry(10)
            await v.set_mode("GUIDED")
            await v.arm(force=True)           # a rover force-arms without a position ...
            assert (await v.wait_ready(timeout_s=30)).ready  # ... but GUIDED needs the EKF's
            start = v.state
            goal = (start.lat_deg + 2.0e-4, start.lon_deg)          # ~22 m north
            await v.goto(*goal)
            for _ in range(100):
                await asyncio.sleep(0.1)
                if abs(v.state.lat_deg - goal[0]) < 3e-5:             # within ~3 m
                    break
            assert abs(v.state.lat_deg - goal[0]) < 3e-5
            assert abs(v.state.lon_deg - goal[1]) < 3e-5


@pytest.mark.slow
async def test_rover_auto_mission_reports_progress_stream():
    with start_sitl("rover", speedup=10, extra=["--gps-warmup", "0"]) as rov:
        async with await connect(rov.url) as link:
            v = await link.wait_vehicle(timeout=10)
            await v.request_telemetry(10)
            assert (await v.wait_ready(timeout_s=30)).ready
            lat, lon = v.state.lat_deg, v.state.lon_deg
            wps = [MissionItem(seq=0, command=16, frame=0, x=lat, y=lon, z=0)]
            for k, (dn, de) in enumerate([(1.5e-4, 0), (1.5e-4, 1.5e-4)], start=1):
                wps.append(MissionItem(seq=k, command=16, frame=3, x=lat + dn, y=lon + de, z=0))
            await v.upload_mission(wps)
            reached: list[int] = []

            async def collect():
                async for msg in v.messages("MISSION_ITEM_REACHED"):
                    reached.append(msg.seq)
                    if msg.seq == 2:
                        return

            task = asyncio.create_task(collect())
            await v.set_mode("AUTO")
            await v.arm(force=True)
            await asyncio.wait_for(task, timeout=30)
            assert reached[-1] == 2 and v.state.mission_total == 2
            # the stream's subscription was removed when the generator finished
            assert all(s.types != frozenset({"MISSION_ITEM_REACHED"}) for s in link._subs)


@pytest.mark.slow
async def test_telemetry_is_asked_for_again_after_a_reboot():
    """A reboot makes ArduPilot forget the rates a GCS asked for (SET_MESSAGE_INTERVAL; the
    copter's SRn_* are 0) and, in SITL, drops the TCP connection: the bridge reconnects, sees
    the start-up again in the HEARTBEAT (MAV_STATE_BOOT) and asks for its telemetry again."""
    with start_sitl("copter", speedup=10) as sim:
        async with await connect(sim.url) as link:
            v = await link.wait_vehicle(timeout=15)
            await v.request_telemetry(5)
            before = await v.wait_message("ATTITUDE", timeout=5)
            await v.command_long(246, 1)                       # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
            loop = asyncio.get_running_loop()
            end = loop.time() + 20
            while v.reboots == 0 and loop.time() < end:
                await asyncio.sleep(0.1)
            after = await v.wait_message("ATTITUDE", timeout=10)
    assert before is not None and v.reboots == 1
    assert after is not None and after.time_boot_ms < before.time_boot_ms + 5000  # the new boot's
