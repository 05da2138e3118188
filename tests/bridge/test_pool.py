"""LinkPool: one shared link per connection string, over real UDP/TCP sockets and HEARTBEAT bytes."""

from __future__ import annotations

import asyncio
import socket

import pytest

from autopilot_bridge import LinkClosed, LinkError, LinkPool, LinkPoolConflict, connect
from autopilot_bridge.codec import message
from tests.bridge.ap_peer import PeerVehicle


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


class CountingOpener:
    """The real :func:`connect`, counting (and optionally slowing) each opening."""

    def __init__(self, delay_s: float = 0.0):
        self.calls: list[str] = []
        self.delay_s = delay_s

    async def __call__(self, url, **kwargs):
        self.calls.append(url)
        await asyncio.sleep(self.delay_s)
        return await connect(url, **kwargs)


async def _two_vehicles_sending_to(port: int) -> tuple[PeerVehicle, PeerVehicle]:
    copter, rover = PeerVehicle(sysid=1, mav_type=2), PeerVehicle(sysid=2, mav_type=10)
    for peer in (copter, rover):
        await peer.serve_udp()
        await peer.send_to(("127.0.0.1", port))
    return copter, rover


async def test_two_users_of_one_udpin_port_share_one_link_and_see_their_own_vehicle():
    port = _free_udp_port()
    copter, rover = await _two_vehicles_sending_to(port)
    opener = CountingOpener(delay_s=0.05)
    pool = LinkPool(opener)
    seen: dict[str, tuple] = {}

    async def agent(name: str, url: str, sysid: int) -> None:
        async with pool.acquire(url, sysid=255, heartbeat_interval_s=0.2) as link:
            v = await link.wait_vehicle(sysid, timeout=5)
            seen[name] = (link, v.sysid, v.kind)
            if v.kind == "rover":
                await v.set_mode("HOLD")
            await asyncio.sleep(0.3)                        # both hold the link at once

    try:
        # udp: and udpin: name the same link; two first acquires at once open it once
        await asyncio.gather(agent("c", f"udpin:127.0.0.1:{port}", 1),
                             agent("r", f"udp:127.0.0.1:{port}", 2))
        assert len(opener.calls) == 1 and pool.opened == 1
        assert seen["c"][0] is seen["r"][0]
        assert (seen["c"][1:], seen["r"][1:]) == ((1, "copter"), (2, "rover"))
        assert rover.custom_mode == 4 and copter.custom_mode == 0       # HOLD reached the rover only
        assert seen["c"][0].closed                                      # the last user closed it
        assert pool.users(f"udpin:127.0.0.1:{port}") == 0
        assert _udp_port_free(port)
    finally:
        await copter.aclose()
        await rover.aclose()


async def test_the_link_closes_only_when_the_last_user_leaves():
    peer = PeerVehicle(sysid=1)
    port = await peer.serve_tcp()
    url = f"tcp:127.0.0.1:{port}"
    pool = LinkPool()
    try:
        async with pool.acquire(url) as first:
            async with pool.acquire(f"tcp://127.0.0.1:{port}") as second:
                assert second is first and pool.users(url) == 2
            assert not first.closed and pool.users(url) == 1
            assert (await first.wait_vehicle(1, timeout=5)).sysid == 1
        assert first.closed and pool.users(url) == 0
        async with pool.acquire(url) as third:                      # a new link after the last left
            assert third is not first and not third.closed
        assert pool.opened == 2
    finally:
        await peer.aclose()


async def test_mismatched_connect_arguments_raise_and_leave_the_link_alone():
    peer = PeerVehicle(sysid=1)
    port = await peer.serve_tcp()
    url = f"tcp:127.0.0.1:{port}"
    pool = LinkPool()
    try:
        async with pool.acquire(url, sysid=255, compid=190) as link:
            with pytest.raises(LinkPoolConflict, match=r"sysid=255 \(asked 254\)"):
                async with pool.acquire(url, sysid=254, compid=190):
                    pass
            with pytest.raises(LinkPoolConflict, match="heartbeat_interval_s"):
                async with pool.acquire(url, sysid=255, compid=190, heartbeat_interval_s=None):
                    pass
            # only how long the opener retries: no conflict
            async with pool.acquire(url, sysid=255, compid=190, connect_timeout_s=1.0) as same:
                assert same is link
            assert pool.users(url) == 1 and not link.closed
            with pytest.raises(ValueError):                          # LinkPoolConflict is one too
                async with pool.acquire(url, compid=191):
                    pass
    finally:
        await peer.aclose()


async def test_a_dead_shared_link_is_seen_closed_by_every_user_and_replaced():
    port = _free_udp_port()
    copter, rover = await _two_vehicles_sending_to(port)
    url = f"udpin:127.0.0.1:{port}"
    pool = LinkPool()
    try:
        async with pool.acquire(url) as a, pool.acquire(url) as b:
            assert a is b
            sub = b.subscribe("HEARTBEAT", sysid=2)
            await a.wait_vehicle(2, timeout=5)
            await a.transport.aclose()                               # the socket dies under both
            with pytest.raises(LinkClosed):
                while True:
                    await sub.get(timeout=2)
            assert a.closed and b.closed
            with pytest.raises(LinkClosed):
                await b.send(message("HEARTBEAT"))
            async with pool.acquire(url) as fresh:                   # the next user gets a new link
                assert fresh is not a and not fresh.closed
                assert (await fresh.wait_vehicle(1, timeout=5)).kind == "copter"
            assert fresh.closed
        assert pool.opened == 2 and pool.users(url) == 0
    finally:
        await copter.aclose()
        await rover.aclose()


async def test_a_failed_opening_pools_nothing():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pool = LinkPool()
    url = f"tcp:127.0.0.1:{port}"
    with pytest.raises(LinkError, match="cannot connect"):
        async with pool.acquire(url, connect_timeout_s=0.2):
            pass
    assert pool.users(url) == 0 and pool.opened == 0
