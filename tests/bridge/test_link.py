"""Link, transports and Vehicle facade over real loopback TCP/UDP against a small peer."""

from __future__ import annotations

import asyncio
import socket

import pytest

from autopilot_bridge import (
    CommandError,
    FaultParams,
    LinkClosed,
    LinkError,
    LinkTimeout,
    MavLink,
    ModeError,
    Vehicle,
    connect,
    parse_url,
)
from autopilot_bridge.codec import MavCodec, message
from autopilot_bridge.faults import FaultyTransport, split_frames
from autopilot_bridge.link import SourceStats
from autopilot_bridge.transport import UdpTransport
from tests.bridge.ap_peer import PeerVehicle
from tests.bridge.conftest import make_items


def test_parse_url_variants_and_errors():
    assert parse_url("tcp://localhost:5760").host == "localhost"
    assert parse_url("udpout:10.0.0.2:14550").kind == "udpout"
    assert parse_url("serial:/dev/ttyACM0").baud == 57600
    for bad, why in [("tcp:5760", "HOST:PORT"), ("tcp:h:port", "not a number"),
                     ("ftp:h:1", "unknown scheme"), ("tcp:h:70000", "out of range"),
                     ("nothing", "SCHEME")]:
        with pytest.raises(ValueError, match=why):
            parse_url(bad)


def test_source_stats_counts_gaps_not_reorders():
    s = SourceStats()
    for seq in [250, 251, 252, 255, 0, 1, 0, 5]:   # lost 253,254 and 2,3,4; 0 again = dup
        s.update(seq)
    assert s.lost == 5 and s.received == 7
    assert s.loss_pct == pytest.approx(100 * 5 / 12)


@pytest.mark.slow
async def test_tcp_discovery_heartbeat_state_and_commands():
    peer = PeerVehicle(sysid=3, mav_type=2, custom_mode=0)
    port = await peer.serve_tcp()
    try:
        async with await connect(f"tcp:127.0.0.1:{port}") as link:
            v = await link.wait_vehicle(timeout=5)
            assert (v.sysid, v.kind) == (3, "copter")
            await v.set_mode("GUIDED")
            assert v.state.mode == "GUIDED" and peer.custom_mode == 4
            await v.arm(force=True)
            assert peer.commands[-1][:3] == (400, 1, 2989) and v.state.armed
            await v.disarm()
            assert not v.state.armed
            with pytest.raises(ModeError, match="HOLD"):
                await v.set_mode("HOLD")               # copter has no HOLD
            assert await v.get_param("WP_RADIUS") == 2.0
            assert await v.set_param("WP_RADIUS", 4.5) == 4.5
            assert peer.params["WP_RADIUS"] == (4.5, 9)
            assert v.state.last_heartbeat_age_s < 1.0
            await asyncio.sleep(1.1)
            assert peer.gcs_heartbeats >= 1          # our 1 Hz GCS heartbeat reached it
    finally:
        await peer.aclose()


async def test_command_error_and_message_interval_fallback():
    peer = PeerVehicle(command_results={22: 4, 511: 3})       # takeoff FAILED, 511 UNSUPPORTED
    port = await peer.serve_tcp()
    try:
        async with await connect(f"tcp:127.0.0.1:{port}") as link:
            v = await link.wait_vehicle(timeout=5)
            with pytest.raises(CommandError, match="MAV_RESULT_FAILED") as ei:
                await v.takeoff(alt_m=30)
            assert ei.value.result == 4
            assert await v.set_message_rate("GLOBAL_POSITION_INT", 4) == "stream"
            await asyncio.sleep(0.1)
            assert "REQUEST_DATA_STREAM" in peer.received_types
    finally:
        await peer.aclose()


async def test_set_current_falls_back_to_mission_set_current():
    peer = PeerVehicle(command_results={224: 3})
    port = await peer.serve_tcp()
    try:
        async with await connect(f"tcp:127.0.0.1:{port}") as link:
            v = await link.wait_vehicle(timeout=5)
            await v.set_current(2)
            assert peer.mission_current == 2
    finally:
        await peer.aclose()


async def test_tcp_reconnects_after_peer_drops_connection():
    peer = PeerVehicle()
    port = await peer.serve_tcp()
    try:
        async with await connect(f"tcp:127.0.0.1:{port}") as link:
            v = await link.wait_vehicle(timeout=5)
            await peer.close_clients()
            await asyncio.sleep(0.3)
            assert await v.get_param("WP_RADIUS", timeout_s=0.5) == 2.0
            assert link.transport.connects >= 2
    finally:
        await peer.aclose()


async def test_tcp_connect_refused_is_a_link_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(LinkError, match="cannot connect"):
        await connect(f"tcp:127.0.0.1:{port}", connect_timeout_s=0.3)


@pytest.mark.slow
async def test_udpout_mission_roundtrip_with_faults_and_two_vehicles_udpin():
    a, b = PeerVehicle(sysid=1, mav_type=2), PeerVehicle(sysid=2, mav_type=10)
    pa = await a.serve_udp()
    await b.serve_udp()
    try:
        async with await connect(f"udpout:127.0.0.1:{pa}", faults=FaultParams(
                drop=0.2, duplicate=0.05, reorder=0.05), fault_rng=1) as link:
            v = await link.wait_vehicle(sysid=1, timeout=5)
            items = make_items(60)
            rep = await v.upload_mission(items)
            assert rep.count == 60 and len(a.mission.items) == 60
            got = await v.download_mission()
            assert [it.seq for it in got] == list(range(60))
            await v.clear_mission()
            assert len(a.mission.items) == 1
        # one udpin link hears both vehicles (each sends to our port)
        listener = UdpTransport(local=("127.0.0.1", 0))
        await listener.open()
        gcs_addr = listener.local_address
        link = await MavLink(listener, name="udpin", vehicle_factory=Vehicle).start()
        async with link:
            await a.send_to(gcs_addr)
            await b.send_to(gcs_addr)
            va = await link.wait_vehicle(sysid=1, timeout=5)
            vb = await link.wait_vehicle(sysid=2, timeout=5)
            assert (va.kind, vb.kind) == ("copter", "rover")
            await vb.set_mode("HOLD")
            assert b.custom_mode == 4 and a.custom_mode == 0
    finally:
        await a.aclose()
        await b.aclose()


async def test_wait_vehicle_timeout_and_closed_link():
    peer = PeerVehicle(sysid=1)
    port = await peer.serve_tcp()
    try:
        link = await connect(f"tcp:127.0.0.1:{port}")
        with pytest.raises(LinkTimeout, match="sysid 9"):
            await link.wait_vehicle(sysid=9, timeout=0.3)
        sub = link.subscribe("HEARTBEAT")
        await link.aclose()
        with pytest.raises(LinkClosed):
            while True:
                await sub.get(timeout=1)
        with pytest.raises(LinkClosed):
            await link.send(message("HEARTBEAT"))
    finally:
        await peer.aclose()


async def test_faulty_transport_is_seeded_and_frame_exact():
    class Sink:
        def __init__(self):
            self.frames = []

        async def send(self, data):
            self.frames.append(data)

        async def recv(self):
            await asyncio.sleep(3600)

        async def aclose(self):
            pass

    codec = MavCodec()
    frames = [codec.encode(message("MISSION_REQUEST", seq=i)) for i in range(400)]
    runs = []
    for _ in range(2):
        sink = Sink()
        ft = FaultyTransport(sink, FaultParams(drop=0.3, duplicate=0.1, reorder=0.1), rng=42)
        for f in frames:
            await ft.send(f)
        runs.append(sink.frames)
    assert runs[0] == runs[1]
    kept = len(set(runs[0]))
    assert 0.6 * 400 < kept < 0.8 * 400
    assert len(runs[0]) > kept                         # some duplicates
    got = MavCodec(1, 1).feed(b"".join(runs[0]))
    seqs = [m.seq for m in got]
    assert seqs != sorted(seqs)                        # some reordering
    buf = bytearray(b"".join(frames[:3]) + frames[3][:5])
    assert split_frames(buf) == frames[:3] and bytes(buf) == frames[3][:5]


async def test_serial_link_over_a_pty():
    import os
    import pty

    master, slave = pty.openpty()
    name = os.ttyname(slave)
    peer = PeerVehicle(sysid=5, mav_type=10)
    peer_codec = MavCodec(5, 1)
    loop = asyncio.get_running_loop()

    def on_master():
        for m in peer_codec.feed(os.read(master, 4096)):
            for out in peer.handle(m):
                os.write(master, peer_codec.encode(out))

    loop.add_reader(master, on_master)
    try:
        async with await connect(f"serial:{name}:57600") as link:
            os.write(master, peer_codec.encode(peer.heartbeat()))
            v = await link.wait_vehicle(timeout=5)
            assert (v.sysid, v.kind) == (5, "rover")
            assert await v.get_param("WP_RADIUS") == 2.0
            await v.upload_mission(make_items(20))
            assert len(peer.mission.items) == 20
    finally:
        loop.remove_reader(master)
        os.close(master)
        os.close(slave)
