"""Two ``python -m sitl`` vehicles behind one ``python -m sitl router``, reached through ONE bridge link
(TCP and UDP), shared by two agent-like users through :class:`LinkPool` (issue 22)."""

from __future__ import annotations

import asyncio
import socket

import pytest

from autopilot_bridge import LinkPool, items_equal
from tests.bridge.conftest import make_items
from tests.helpers.router_proc import start_router
from tests.helpers.sitl_proc import start_sitl

HOME_LAT = -35.363261
EXPECTED = {"copter": 1, "rover": 2}


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _same(sent, got) -> bool:
    return len(sent) == len(got) and all(items_equal(a, b) for a, b in zip(sent, got))


async def _find(link, kind: str, timeout: float = 20.0):
    """The vehicle of ``kind`` on the link, as VehicleAgent._wait_vehicle_on looks for it."""
    async with asyncio.timeout(timeout):
        while True:
            for v in list(link.vehicles.values()):
                if v.kind == kind:
                    return v
            await asyncio.sleep(0.05)


async def _agent(pool: LinkPool, url: str, kind: str, mission, mode: str, out: dict) -> None:
    """One agent: its vehicle on the shared link, its mission, its mode."""
    async with pool.acquire(url) as link:
        v = await _find(link, kind)
        await v.upload_mission(mission)
        got = await v.download_mission()
        await v.set_mode(mode)
        out[kind] = {"link": link, "sysid": v.sysid, "mission": got, "vehicle": v}
        await asyncio.sleep(0.5)                  # both agents on the link at once (and the HEARTBEATs)


async def _two_agents(url: str) -> tuple[dict, LinkPool]:
    pool = LinkPool()
    out: dict = {}
    missions = {"copter": make_items(40), "rover": make_items(25, lat0=HOME_LAT + 0.01)}
    await asyncio.gather(_agent(pool, url, "copter", missions["copter"], "GUIDED", out),
                         _agent(pool, url, "rover", missions["rover"], "HOLD", out))
    assert out["copter"]["link"] is out["rover"]["link"] and pool.opened == 1
    for kind, sysid in EXPECTED.items():
        assert out[kind]["sysid"] == sysid
        assert _same(missions[kind], out[kind]["mission"])                    # its own mission ...
    other = {"copter": "rover", "rover": "copter"}
    for kind in EXPECTED:
        assert not _same(missions[other[kind]], out[kind]["mission"])         # ... not the other's
    c, r = out["copter"]["vehicle"], out["rover"]["vehicle"]
    assert (c.state.mode, r.state.mode) == ("GUIDED", "HOLD")                 # each reached only its own
    link = out["copter"]["link"]
    assert sorted(link.vehicles) == [1, 2] and link.frame_stats["bad_crc"] == 0
    assert link.closed                                                        # the last agent closed it
    return out, pool


@pytest.mark.slow
async def test_two_sitl_vehicles_through_one_tcp_link_and_a_router():
    with start_sitl("copter", extra=["--gps-warmup", "0"]) as cop, \
            start_sitl("rover", extra=["--sysid", "2", "--gps-warmup", "0"]) as rov, \
            start_router("--listen", "tcp:127.0.0.1:0", "--to", cop.url, "--to", rov.url) as router:
        (url,) = router.listening
        await _two_agents(url)
        assert router.proc.poll() is None


@pytest.mark.slow
async def test_two_sitl_vehicles_through_one_udpin_link_and_a_router():
    port = _free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    with start_sitl("copter", extra=["--gps-warmup", "0"]) as cop, \
            start_sitl("rover", extra=["--sysid", "2", "--gps-warmup", "0"]) as rov, \
            start_router("--to", f"udp:127.0.0.1:{port}", "--to", cop.url, "--to", rov.url):
        await _two_agents(url)
