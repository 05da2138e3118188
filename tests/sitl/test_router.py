"""sitl.router: mavlink-router's routing between real TCP/UDP sockets, with tiny peers sending real
pymavlink frames (the two-sitl-vehicle runs through one bridge link: tests/bridge/test_multi_vehicle.py)."""

from __future__ import annotations

import asyncio
import contextlib
import socket
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.frames import Frame, FrameSplitter
from sitl.router import Endpoint, Router, Routes, parse_endpoint
from tests.helpers.sitl_proc import REPO


def _pack(msg, sysid: int, compid: int = 1, *, v1: bool = False, key: bytes | None = None) -> bytes:
    enc = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    if key is not None:
        enc.signing.secret_key, enc.signing.sign_outgoing = key, True
        enc.signing.link_id, enc.signing.timestamp = 1, 987654321
    return bytes(msg.pack(enc, force_mavlink1=v1))


def heartbeat(sysid: int, compid: int = 1, mav_type: int = 2) -> bytes:
    return _pack(mav.MAVLink_heartbeat_message(mav_type, 3, 0, 0, 4, 3), sysid, compid)


def command(target: int, target_comp: int = 1, *, src: int = 255, key: bytes | None = None,
            v1: bool = False) -> bytes:
    msg = mav.MAVLink_command_long_message(target, target_comp, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    return _pack(msg, src, 190, key=key, v1=v1)


class Peer:
    """A TCP peer (a vehicle server or a GCS client) keeping every byte it receives."""

    def __init__(self) -> None:
        self.received = bytearray()
        self.writer: asyncio.StreamWriter | None = None
        self.connected = asyncio.Event()

    def frames(self) -> list[bytes]:
        return [f.data for f in FrameSplitter().feed(bytes(self.received))]

    async def _pump(self, reader: asyncio.StreamReader) -> None:
        while data := await reader.read(65536):
            self.received += data

    def send(self, data: bytes) -> None:
        assert self.writer is not None
        self.writer.write(data)


class VehicleServer(Peer):
    """A listening 'vehicle' (as sitl's SERIAL0): sends ``hello`` to each client that connects."""

    def __init__(self, hello: bytes):
        super().__init__()
        self.hello = hello
        self.server: asyncio.base_events.Server | None = None
        self.tasks: list[asyncio.Task] = []

    async def start(self, port: int = 0) -> int:
        self.server = await asyncio.start_server(self._client, "127.0.0.1", port)
        return self.server.sockets[0].getsockname()[1]

    async def _client(self, reader, writer) -> None:
        self.writer = writer
        writer.write(self.hello)
        self.connected.set()
        with contextlib.suppress(asyncio.CancelledError, ConnectionError):  # the loop ends first
            await self._pump(reader)

    async def aclose(self) -> None:
        if self.writer is not None:
            self.writer.close()
        if self.server is not None:
            self.server.close()


class Client(Peer):
    async def connect(self, port: int) -> None:
        reader, self.writer = await asyncio.open_connection("127.0.0.1", port)
        self.task = asyncio.create_task(self._pump(reader))

    async def aclose(self) -> None:
        if self.writer is not None:
            self.writer.close()
        self.task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await self.task


async def _until(cond, timeout: float = 3.0) -> None:
    async with asyncio.timeout(timeout):
        while not cond():
            await asyncio.sleep(0.01)


@contextlib.asynccontextmanager
async def routed(n_vehicles: int = 2):
    """``n`` vehicle servers (sysid 1..n), a router (--listen tcp:0 --to each), one GCS client."""
    vehicles = [VehicleServer(b"") for _ in range(n_vehicles)]
    ports = [await v.start() for v in vehicles]
    router = Router([parse_endpoint("tcp:127.0.0.1:0", "listen")]
                    + [parse_endpoint(f"tcp:127.0.0.1:{p}", "to") for p in ports], retry_s=0.05)
    await router.start()
    client = Client()
    try:
        await _until(lambda: all(v.connected.is_set() for v in vehicles)
                     and all(ep.write is not None for ep in router.endpoints))
        await client.connect(int(router.listening[0].rsplit(":", 1)[1]))
        await _until(lambda: len(router.endpoints) == n_vehicles + 1)
        for i, v in enumerate(vehicles):                           # each says who it is, once
            v.send(heartbeat(i + 1, mav_type=(2, 10)[i % 2]))
        yield router, vehicles, client
    finally:
        await client.aclose()
        await router.aclose()
        for v in vehicles:
            await v.aclose()


def _frame(src: int, comp: int = 1, target: int = -1, target_comp: int = -1) -> Frame:
    return Frame(b"", 0, src, comp, target, target_comp)


def test_routes_follow_mavlink_routers_accept_rules():
    r, a, b = Routes(), Endpoint("a"), Endpoint("b")
    r.learn(a, _frame(1, 1))
    r.learn(b, _frame(2, 1))
    r.learn(b, _frame(2, 154))                                     # a camera of vehicle 2
    assert r.accepts(a, _frame(255, 190)) and r.accepts(b, _frame(255, 190))     # no target
    assert r.accepts(a, _frame(255, 190, 0, 0))                                  # broadcast
    assert [r.accepts(a, _frame(255, 190, 2, 1)), r.accepts(b, _frame(255, 190, 2, 1))] == [False, True]
    assert r.accepts(b, _frame(255, 190, 2, 0)) and not r.accepts(b, _frame(255, 190, 2, 7))
    assert not r.accepts(a, _frame(255, 190, 9, 1)) and not r.accepts(b, _frame(255, 190, 9, 1))
    assert not r.accepts(b, _frame(2, 1))                          # b carried 2/1 itself: no loop
    r.forget(b)
    assert not r.accepts(b, _frame(255, 190, 2, 1))


async def test_a_targeted_command_reaches_only_the_vehicle_that_carried_its_sysid():
    async with routed() as (router, (v1, v2), gcs):
        await _until(lambda: len(gcs.frames()) >= 2)
        assert sorted(gcs.frames()) == sorted([heartbeat(1, mav_type=2), heartbeat(2, mav_type=10)])
        to2, to1, gcs_hb = command(2), command(1, 0), heartbeat(255, 190, mav_type=6)
        gcs.send(to2 + to1 + gcs_hb)
        await _until(lambda: gcs_hb in v1.frames() and gcs_hb in v2.frames())
        assert v2.frames() == [heartbeat(1, mav_type=2), to2, gcs_hb]   # vehicle 1's HEARTBEAT too
        assert v1.frames() == [heartbeat(2, mav_type=10), to1, gcs_hb]
        assert gcs.frames().count(gcs_hb) == 0                     # never back to the source
        gcs.send(command(7))                                       # nobody carried sysid 7
        await asyncio.sleep(0.1)
        assert command(7) not in v1.frames() + v2.frames() and router.dropped >= 1


async def test_signed_v1_frames_pass_unchanged_and_bad_ones_not_at_all():
    async with routed() as (router, (v1, v2), gcs):
        await _until(lambda: len(gcs.frames()) >= 2)
        signed, old = command(2, key=bytes(32)), command(2, v1=True)
        bad = bytearray(command(2))
        bad[-3] ^= 0x55
        gcs.send(b"noise" + bytes(bad) + signed + old)
        await _until(lambda: old in v2.frames())
        assert v2.frames()[1:] == [signed, old]
        assert bytes(bad) not in v2.received and router.endpoints[-1].splitter.bad_crc >= 1


async def test_tcp_to_connects_once_the_vehicle_is_up_and_after_it_restarts():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    router = Router([parse_endpoint("tcp:127.0.0.1:0", "listen"),
                     parse_endpoint(f"tcp:127.0.0.1:{port}", "to")], retry_s=0.05)
    await router.start()
    gcs = Client()
    await gcs.connect(int(router.listening[0].rsplit(":", 1)[1]))
    vehicle = VehicleServer(heartbeat(3))
    try:
        await asyncio.sleep(0.2)                                   # refused a few times meanwhile
        await vehicle.start(port)
        await _until(lambda: gcs.frames() == [heartbeat(3)])
        await vehicle.aclose()                                     # the vehicle goes away, comes back
        await asyncio.sleep(0.1)
        again = VehicleServer(heartbeat(3) + heartbeat(3))
        await again.start(port)
        await _until(lambda: len(gcs.frames()) == 3)
        gcs.send(command(3))
        await _until(lambda: command(3) in again.frames())
        await again.aclose()
    finally:
        await gcs.aclose()
        await router.aclose()


async def test_udp_listen_answers_each_sender_and_udp_to_sends_to_its_peer():
    loop = asyncio.get_running_loop()
    got: dict[str, bytearray] = {"gcs": bytearray(), "vehicle": bytearray()}

    class Sink(asyncio.DatagramProtocol):
        def __init__(self, name):
            self.name = name

        def datagram_received(self, data, addr):
            got[self.name] += data
            self.addr = addr

    vt, vp = await loop.create_datagram_endpoint(lambda: Sink("vehicle"), local_addr=("127.0.0.1", 0))
    vport = vt.get_extra_info("sockname")[1]
    router = Router([parse_endpoint("udp:127.0.0.1:0", "listen"),
                     parse_endpoint(f"udpout:127.0.0.1:{vport}", "to")])
    await router.start()
    rport = int(router.listening[0].rsplit(":", 1)[1])
    gt, _ = await loop.create_datagram_endpoint(lambda: Sink("gcs"), remote_addr=("127.0.0.1", rport))
    try:
        gcs_hb = heartbeat(255, 190, mav_type=6)
        gt.sendto(gcs_hb)                                          # the router learns the GCS peer
        await _until(lambda: bytes(got["vehicle"]) == gcs_hb)
        vt.sendto(heartbeat(2, mav_type=10), vp.addr)              # the vehicle answers the router
        gt.sendto(command(2))
        await _until(lambda: bytes(got["gcs"]) == heartbeat(2, mav_type=10))
        await _until(lambda: bytes(got["vehicle"]) == gcs_hb + command(2))
    finally:
        gt.close()
        vt.close()
        await router.aclose()


def test_parse_endpoint_rejects_what_it_cannot_open():
    assert parse_endpoint("udpin:0.0.0.0:14550", "listen").kind == "udp"
    for bad, role in (("tcp:127.0.0.1", "to"), ("serial:/dev/ttyS0:57600", "to"),
                      ("tcp:127.0.0.1:0", "to"), ("udp:h:70000", "listen")):
        with pytest.raises(ValueError, match=f"--{role}"):
            parse_endpoint(bad, role)


def test_cli_exits_2_on_a_bad_endpoint_and_without_any():
    for args in (["--to", "tcp:nowhere"], []):
        r = subprocess.run([sys.executable, "-m", "sitl", "router", *args], cwd=REPO,
                           capture_output=True, text=True, timeout=30)
        assert r.returncode == 2 and r.stderr.startswith("sitl router: ")
