"""MAVLink links of the simulated vehicle: TCP servers (like SITL's SERIALn) and UDP out.

Every link is a channel of the :class:`~sitl.autopilot.Autopilot`. Each TCP
port accepts any number of clients; all clients of a port share the channel
(they all receive its messages). Outgoing frames are packed with the
channel's own sequence numbers (MAVLink2, sysid = SYSID_THISMAV, compid 1).
With signing set up (:mod:`sitl.autopilot.signing`) outgoing frames are signed and
incoming ones pass ArduPilot's signing rules before the vehicle sees them.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.faults import FaultInjector, FaultParams
from sitl.autopilot.signing import Signing

logger = logging.getLogger(__name__)

MAX_WRITE_BUFFER = 1 << 20

Deliver = Callable[[Any, int], None]


class ChannelIO:
    """Byte side of one channel: encoder, connected writers, fault injectors."""

    def __init__(self, index: int, name: str, faults: FaultParams, seed: int) -> None:
        self.index = index
        self.name = name
        self.encoder = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.writers: set[Callable[[bytes], None]] = set()
        self.out_faults = FaultInjector(faults, seed * 1000 + 2 * index)
        self.in_faults = FaultInjector(faults, seed * 1000 + 2 * index + 1)
        self.always_active = False
        self.signing: Signing | None = None

    @property
    def active(self) -> bool:
        """True while at least one peer is connected."""
        return self.always_active or bool(self.writers)

    def pack(self, msg: Any, sysid: int) -> bytes:
        """Pack ``msg`` with this channel's sequence number."""
        self.encoder.srcSystem = sysid
        if self.signing is not None:
            self.signing.prepare(self.encoder, self.index)
        buf = msg.pack(self.encoder)
        if self.signing is not None:
            self.signing.after_pack(self.encoder)
        self.encoder.seq = (self.encoder.seq + 1) % 256
        return bytes(buf)

    def write(self, data: bytes) -> None:
        """Write a frame to every connected peer, through the fault injector."""
        if not self.writers:
            return
        loop = asyncio.get_running_loop()
        for delay in self.out_faults.plan():
            for w in list(self.writers):
                if delay <= 0:
                    w(data)
                else:
                    loop.call_later(delay, w, data)


class _TcpPeer(asyncio.Protocol):
    def __init__(self, chan: ChannelIO, deliver: Deliver, on_change: Callable[[], None]) -> None:
        self.chan = chan
        self.deliver = deliver
        self.on_change = on_change
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self.chan.writers.add(self._write)
        logger.info("%s: client connected from %s", self.chan.name, transport.get_extra_info("peername"))
        self.on_change()

    def _write(self, data: bytes) -> None:
        t = self.transport
        if t is None or t.is_closing():
            return
        if t.get_write_buffer_size() > MAX_WRITE_BUFFER:
            return  # peer not reading: drop like an overflowing serial port
        t.write(data)

    def data_received(self, data: bytes) -> None:
        feed_bytes(self.parser, data, self.chan, self.deliver)

    def connection_lost(self, exc: Exception | None) -> None:
        self.chan.writers.discard(self._write)
        self.transport = None
        logger.info("%s: client disconnected", self.chan.name)
        self.on_change()

    def close(self) -> None:
        if self.transport is not None:
            self.transport.abort()


def feed_bytes(parser: Any, data: bytes, chan: ChannelIO, deliver: Deliver) -> None:
    """Parse bytes and deliver each good message (after inbound faults)."""
    try:
        msgs = parser.parse_buffer(data) or []
    except Exception as exc:  # noqa: BLE001 - a malformed frame must never kill the vehicle
        logger.debug("%s: parse error %s", chan.name, exc)
        return
    loop = asyncio.get_running_loop()
    for msg in msgs:
        if msg.get_type() == "BAD_DATA":
            continue
        if chan.signing is not None and not chan.signing.accept(msg, chan.index):
            continue
        for delay in chan.in_faults.plan():
            if delay <= 0:
                deliver(msg, chan.index)
            else:
                loop.call_later(delay, deliver, msg, chan.index)


class _UdpOut(asyncio.DatagramProtocol):
    def __init__(self, chan: ChannelIO, deliver: Deliver, on_change: Callable[[], None]) -> None:
        self.chan = chan
        self.deliver = deliver
        self.on_change = on_change
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]  # selector transport is not a subclass on 3.11
        self.chan.writers.add(self._write)
        self.chan.always_active = True
        self.on_change()

    def _write(self, data: bytes) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data)

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        feed_bytes(self.parser, data, self.chan, self.deliver)

    def error_received(self, exc: Exception) -> None:
        logger.debug("%s: %s", self.chan.name, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self.chan.writers.discard(self._write)
        self.chan.always_active = False


class Links:
    """All links of a vehicle: TCP ports ``base, base+2, base+3`` and ``udpout`` targets."""

    def __init__(self, tcp_ports: list[int], udp_out: list[tuple[str, int]], faults: FaultParams,
                 seed: int, deliver: Deliver, on_change: Callable[[], None],
                 bind_host: str = "0.0.0.0", signing: Signing | None = None) -> None:
        self.tcp_ports = tcp_ports
        self.udp_out = udp_out
        self.deliver = deliver
        self.on_change = on_change
        self.bind_host = bind_host
        self.wait_serial0 = False  # only says so (the runner holds the clock)
        names = [f"SERIAL{i} tcp:{p}" for i, p in enumerate(tcp_ports)]
        names += [f"udpout:{h}:{p}" for h, p in udp_out]
        self.channels = [ChannelIO(i, n, faults, seed) for i, n in enumerate(names)]
        for ch in self.channels:
            ch.signing = signing
        self._servers: list[asyncio.base_events.Server] = []
        self._peers: set[_TcpPeer] = set()
        self._udp: list[asyncio.DatagramTransport] = []

    async def start(self) -> None:
        """Open the TCP listeners and UDP sockets."""
        loop = asyncio.get_running_loop()
        for i, (chan, port) in enumerate(zip(self.channels, self.tcp_ports)):
            server = await loop.create_server(lambda c=chan: self._peer(c), self.bind_host, port,
                                              reuse_address=True)
            self._servers.append(server)
            print(f"Serial port {i} on TCP port {port}", flush=True)  # as ArduPilot's SITL says it
            if i == 0 and self.wait_serial0:
                print("Waiting for connection ....", flush=True)
        for chan, (host, port) in zip(self.channels[len(self.tcp_ports):], self.udp_out):
            transport, _ = await loop.create_datagram_endpoint(
                lambda c=chan: _UdpOut(c, self.deliver, self.on_change), remote_addr=(host, port))
            self._udp.append(transport)  # type: ignore[arg-type]

    def _peer(self, chan: ChannelIO) -> _TcpPeer:
        peer = _TcpPeer(chan, self.deliver, self.on_change)
        self._peers.add(peer)
        return peer

    async def stop(self) -> None:
        """Close listeners, drop every client and close UDP sockets."""
        for s in self._servers:
            s.close()
        for peer in list(self._peers):
            peer.close()
        self._peers.clear()
        for s in self._servers:
            await s.wait_closed()
        self._servers.clear()
        for t in self._udp:
            t.close()
        self._udp.clear()
        for ch in self.channels:
            ch.writers.clear()
            ch.always_active = False
        self.on_change()

    def send(self, chan: int | None, msg: Any, sysid: int) -> None:
        """Pack and write a message on one channel or (``None``) all active channels."""
        targets = self.channels if chan is None else [self.channels[chan]]
        for ch in targets:
            if ch.active:
                ch.write(ch.pack(msg, sysid))
