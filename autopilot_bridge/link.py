"""MavLink: one reader task per link, GCS heartbeat, vehicle discovery, link health, routing.

>>> from autopilot_bridge import connect                 # doctest: +SKIP
>>> async def main():                                     # doctest: +SKIP
...     async with await connect("tcp:127.0.0.1:5760") as link:
...         v = await link.wait_vehicle(timeout=15)
...         print(v.kind, v.state.mode)

Received messages are routed to bounded subscriber queues (a slow consumer loses its oldest
messages, never blocks the reader) and to per-vehicle objects. Nobody "receives until
match": request/reply code subscribes first, sends, then waits on its queue.

The link does not know the :class:`~autopilot_bridge.vehicle.Vehicle` facade, which sits
above it: it makes one object per autopilot it hears with the ``vehicle_factory`` it is
given (any callable returning a :class:`Peer`). :func:`autopilot_bridge.connect` passes
``Vehicle``; :func:`open_link` is the same opener with the factory left to the caller.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import itertools
import logging
from collections.abc import AsyncIterator, Callable, Iterable
from typing import Generic, Protocol, Self, TypeVar

from autopilot_bridge.clock import SYSTEM_CLOCK, Clock
from autopilot_bridge.codec import (
    MAV_AUTOPILOT_INVALID,
    MAV_TYPE_GCS,
    MavCodec,
    Message,
    message,
)
from autopilot_bridge.errors import LinkClosed, LinkTimeout
from autopilot_bridge.faults import FaultParams, FaultyTransport
from autopilot_bridge.transport import Transport, open_transport

__all__ = ["MavLink", "Peer", "SourceStats", "Subscription", "VehicleFactory", "open_link"]

logger = logging.getLogger(__name__)

_CLOSED = object()
#: Signing link ids handed to links in this process (as mavutil does), so two links never share a stream.
_LINK_IDS = itertools.count()


class Peer(Protocol):
    """What the link needs of its per-vehicle object (:class:`~autopilot_bridge.vehicle.Vehicle`).

    Attributes
    ----------
    compid : int
        The component the vehicle is talked to through; the link sets it to 1 (the
        autopilot) when a HEARTBEAT of component 1 follows one of another component.
    """

    compid: int

    def _on_message(self, msg: Message) -> None:
        """Take every message of the vehicle's sysid, as the reader receives it."""
        ...


V = TypeVar("V", bound=Peer)

#: ``factory(link, sysid, compid, mav_type)`` -> the object for a newly heard vehicle.
VehicleFactory = Callable[["MavLink[V]", int, int, int], V]


class SourceStats:
    """Packet loss of one (sysid, compid) estimated from MAVLink sequence gaps.

    Keeps the last ``window`` expected packets (received or lost).
    """

    def __init__(self, window: int = 500):
        self.last_seq: int | None = None
        self.recent: collections.deque[bool] = collections.deque(maxlen=window)
        self.received = 0
        self.lost = 0

    def update(self, seq: int) -> None:
        """Record a packet with sequence number ``seq`` (0-255)."""
        if self.last_seq is not None:
            gap = (seq - self.last_seq - 1) % 256
            if gap >= 128:              # duplicate or reordered: not a loss
                return
            self.lost += gap
            self.recent.extend([False] * gap)
        self.last_seq = seq
        self.received += 1
        self.recent.append(True)

    @property
    def loss_pct(self) -> float:
        """Lost share of the recent packets, in percent."""
        if not self.recent:
            return 0.0
        return 100.0 * self.recent.count(False) / len(self.recent)


class Subscription:
    """A bounded queue of messages matching types/sysid; use as an async iterator.

    ``get(timeout)`` returns a message or ``None`` on timeout; raises :class:`LinkClosed`
    once the link closes.
    """

    def __init__(self, link: MavLink, types: frozenset[str] | None, sysid: int | None,
                 maxsize: int):
        self.link, self.types, self.sysid = link, types, sysid
        self.queue: asyncio.Queue[object] = asyncio.Queue(maxsize)
        self.dropped = 0

    def matches(self, msg: Message) -> bool:
        """Whether this subscription wants ``msg``."""
        if self.types is not None and msg.get_type() not in self.types:
            return False
        return self.sysid is None or msg.get_srcSystem() == self.sysid

    def put(self, item: object) -> None:
        """Queue ``item``, dropping the oldest when full."""
        while True:
            try:
                self.queue.put_nowait(item)
                return
            except asyncio.QueueFull:
                with contextlib.suppress(asyncio.QueueEmpty):
                    self.queue.get_nowait()
                    self.dropped += 1

    def _check(self, item: object) -> Message:
        if item is _CLOSED:
            self.put(_CLOSED)
            raise LinkClosed("link closed")
        return item  # type: ignore[return-value]

    async def get(self, timeout: float | None = None) -> Message | None:
        """Next message, or ``None`` after ``timeout`` seconds."""
        if self.link.closed and self.queue.empty():
            raise LinkClosed("link closed")
        try:
            async with asyncio.timeout(timeout):
                item = await self.queue.get()
        except TimeoutError:
            return None
        return self._check(item)

    def get_nowait(self) -> Message | None:
        """Next queued message or ``None``."""
        try:
            item = self.queue.get_nowait()
        except asyncio.QueueEmpty:
            return None
        return self._check(item)

    def close(self) -> None:
        """Stop receiving."""
        self.link._unsubscribe(self)

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def __aiter__(self) -> AsyncIterator[Message]:
        return self._iter()

    async def _iter(self) -> AsyncIterator[Message]:
        try:
            while True:
                msg = await self.get()
                if msg is not None:
                    yield msg
        finally:
            self.close()


class MavLink(Generic[V]):
    """A MAVLink connection to one or more vehicles.

    Parameters
    ----------
    transport : Transport
        An open transport.
    vehicle_factory : callable
        ``vehicle_factory(link, sysid, compid, mav_type)`` makes the object of each vehicle
        heard (by its first HEARTBEAT): :class:`autopilot_bridge.vehicle.Vehicle`.
    sysid, compid : int
        Our ids (GCS default 255/190, MAV_COMP_ID_MISSIONPLANNER).
    heartbeat_interval_s : float or None
        GCS HEARTBEAT period; ``None`` sends none.
    clock : Clock
        Time source.
    name : str
        For log messages (usually the connection string).
    signing_key : bytes or None
        MAVLink2 signing key (32 bytes): sign everything we send, drop unsigned or badly
        signed frames except RADIO_STATUS / RADIO (counts in :attr:`codec`).
    signing_link_id : int or None
        Signing link id; default: the next one of this process (0, 1, ... 255).
    """

    def __init__(self, transport: Transport, *, vehicle_factory: VehicleFactory[V],
                 sysid: int = 255, compid: int = 190,
                 heartbeat_interval_s: float | None = 1.0, clock: Clock = SYSTEM_CLOCK,
                 name: str = "link", signing_key: bytes | None = None,
                 signing_link_id: int | None = None):
        self.transport = transport
        self.vehicle_factory = vehicle_factory
        if signing_key is not None and signing_link_id is None:
            signing_link_id = min(next(_LINK_IDS), 255)
        self.codec = MavCodec(sysid, compid, signing_key=signing_key, link_id=signing_link_id or 0)
        self.sysid, self.compid = sysid, compid
        self.heartbeat_interval_s = heartbeat_interval_s
        self.clock = clock
        self.name = name
        self.vehicles: dict[int, V] = {}
        self.sources: dict[tuple[int, int], SourceStats] = {}
        self._subs: list[Subscription] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._vehicle_event = asyncio.Event()
        self.closed = False
        self.sent = 0
        self.received = 0
        #: Smoothed round-trip time learned by the mission transfers (``None`` until one ran).
        self.rtt_hint_s: float | None = None
        self._dropped_noted: tuple[dict[str, int], float] = ({}, -float("inf"))

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> Self:
        """Start the reader (and heartbeat) tasks."""
        self._tasks.append(asyncio.create_task(self._reader(), name=f"{self.name}.reader"))
        if self.heartbeat_interval_s:
            self._tasks.append(asyncio.create_task(self._heartbeat(),
                                                   name=f"{self.name}.heartbeat"))
        return self

    async def aclose(self) -> None:
        """Stop the tasks, close the transport, wake every waiter with LinkClosed."""
        if self.closed:
            return
        self.closed = True
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        with contextlib.suppress(Exception):
            await self.transport.aclose()
        for s in list(self._subs):
            s.put(_CLOSED)
        self._vehicle_event.set()

    async def __aenter__(self) -> Self:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.aclose()

    # -- tasks ----------------------------------------------------------------------------
    async def _reader(self) -> None:
        try:
            while True:
                data = await self.transport.recv()
                for msg in self.codec.feed(data):
                    try:
                        self._dispatch(msg)
                    except Exception:
                        logger.exception("%s: error handling %s", self.name, msg.get_type())
        except LinkClosed:
            logger.info("%s: transport closed", self.name)
        finally:
            if not self.closed:
                self.closed = True
                for s in list(self._subs):
                    s.put(_CLOSED)
                self._vehicle_event.set()

    async def _heartbeat(self) -> None:
        hb = message("HEARTBEAT", type=MAV_TYPE_GCS, autopilot=MAV_AUTOPILOT_INVALID,
                     base_mode=0, custom_mode=0, system_status=4, mavlink_version=3)
        while True:
            with contextlib.suppress(LinkClosed):
                await self.send(hb)
            await self.clock.sleep(self.heartbeat_interval_s or 1.0)

    # -- routing --------------------------------------------------------------------------
    def _dispatch(self, msg: Message) -> None:
        self.received += 1
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        stats = self.sources.get(src)
        if stats is None:
            stats = self.sources[src] = SourceStats()
        stats.update(msg.get_seq())
        if msg.get_type() == "HEARTBEAT":
            self._on_heartbeat(msg)
        v = self.vehicles.get(src[0])
        if v is not None:
            v._on_message(msg)
        for s in self._subs:
            if s.matches(msg):
                s.put(msg)

    def _on_heartbeat(self, msg: Message) -> None:
        if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
            return
        sysid = msg.get_srcSystem()
        known = self.vehicles.get(sysid)
        if known is not None and known.compid != 1 and msg.get_srcComponent() == 1:
            known.compid = 1                # prefer the autopilot over e.g. a companion
        if sysid not in self.vehicles:
            self.vehicles[sysid] = self.vehicle_factory(self, sysid, msg.get_srcComponent(),
                                                        msg.type)
            logger.info("%s: vehicle sysid %d (MAV_TYPE %d) found", self.name, sysid, msg.type)
            self._vehicle_event.set()

    def subscribe(self, types: Iterable[str] | str | None = None, *, sysid: int | None = None,
                  maxsize: int = 256) -> Subscription:
        """Subscribe to messages by type name(s) and/or source sysid."""
        if isinstance(types, str):
            types = [types]
        sub = Subscription(self, frozenset(types) if types is not None else None, sysid, maxsize)
        if self.closed:
            sub.put(_CLOSED)
        self._subs.append(sub)
        return sub

    def _unsubscribe(self, sub: Subscription) -> None:
        with contextlib.suppress(ValueError):
            self._subs.remove(sub)

    async def send(self, msg: Message) -> None:
        """Encode and send one message."""
        if self.closed:
            raise LinkClosed(f"{self.name} is closed")
        await self.transport.send(self.codec.encode(msg))
        self.sent += 1

    # -- vehicles -------------------------------------------------------------------------
    async def wait_vehicle(self, sysid: int | None = None, *, timeout: float = 15.0) -> V:
        """Return the first vehicle (or the one with ``sysid``) that sends a HEARTBEAT.

        Raises
        ------
        LinkTimeout
            No such vehicle within ``timeout`` seconds.
        """
        async def _wait() -> V:
            while True:
                if sysid is None and self.vehicles:
                    return next(iter(self.vehicles.values()))
                if sysid is not None and sysid in self.vehicles:
                    return self.vehicles[sysid]
                if self.closed:
                    raise LinkClosed(f"{self.name} closed while waiting for a vehicle")
                self._vehicle_event.clear()
                await self._vehicle_event.wait()
        try:
            async with asyncio.timeout(timeout):
                return await _wait()
        except TimeoutError:
            who = "a vehicle" if sysid is None else f"vehicle sysid {sysid}"
            raise LinkTimeout(f"{self.name}: no HEARTBEAT from {who} in {timeout:.1f} s") from None

    @property
    def frame_stats(self) -> dict[str, int]:
        """Frames received and dropped: ``received``, ``bad_crc`` (bad CRC / length), ``unknown_id``
        and ``rejected_unsigned`` (signing rules); ``non_mavlink_bytes``: bytes that were no MAVLink
        frame at all (text or noise between frames, see :attr:`MavCodec.non_mavlink_text`)."""
        c = self.codec
        return {"received": self.received, "bad_crc": c.bad_frames, "unknown_id": c.unknown_frames,
                "rejected_unsigned": c.rejected_frames, "non_mavlink_bytes": c.non_mavlink_bytes}

    def dropped_frames_note(self, every_s: float = 10.0) -> str | None:
        """A line for the operator when frames were dropped since the last one (at most every ``every_s``).

        Returns e.g. ``"dropped frames so far: 4 with a bad CRC, 1 of unknown message ids"``, or
        ``"118 bytes of non-MAVLink data so far (text: 'Init Gyro*** Ready to FLY')"`` for
        bytes that were no frame at all, or ``None`` when nothing new was dropped or the last line
        is more recent than ``every_s``.
        """
        stats = self.frame_stats
        dropped = {k: stats[k] for k in ("bad_crc", "unknown_id", "rejected_unsigned", "non_mavlink_bytes")}
        last, at = self._dropped_noted
        now = self.clock.monotonic()
        if not any(dropped.values()) or dropped == last or now - at < every_s:
            return None
        self._dropped_noted = (dropped, now)
        what = {"bad_crc": "with a bad CRC", "unknown_id": "of unknown message ids",
                "rejected_unsigned": "unsigned or badly signed (signing key mismatch?)"}
        parts = [f"{n} {w}" for k, w in what.items() if (n := dropped[k])]
        lines = ["dropped frames so far: " + ", ".join(parts)] if parts else []
        if n := dropped["non_mavlink_bytes"]:
            text = self.codec.non_mavlink_text
            lines.append(f"{n} bytes of non-MAVLink data so far" + (f" (text: {text!r})" if text else ""))
        return "; ".join(lines)

    def loss_pct(self, sysid: int | None = None) -> float:
        """Estimated inbound loss (%) over all sources, or those of ``sysid``."""
        stats = [s for (sy, _), s in self.sources.items() if sysid is None or sy == sysid]
        total = sum(len(s.recent) for s in stats)
        lost = sum(s.recent.count(False) for s in stats)
        return 100.0 * lost / total if total else 0.0


async def open_link(url: str, *, vehicle_factory: VehicleFactory[V], sysid: int = 255,
                    compid: int = 190, heartbeat_interval_s: float | None = 1.0,
                    connect_timeout_s: float = 5.0, faults: FaultParams | None = None,
                    fault_rng: int | None = None, clock: Clock = SYSTEM_CLOCK,
                    signing_key: bytes | None = None,
                    signing_link_id: int | None = None) -> MavLink[V]:
    """Open a link from a connection string and start its tasks.

    :func:`autopilot_bridge.connect` is this with ``vehicle_factory=Vehicle``.

    Parameters
    ----------
    url : str
        ``tcp:HOST:PORT``, ``udpin:HOST:PORT``, ``udp:HOST:PORT``, ``udpout:HOST:PORT`` or
        ``serial:DEVICE:BAUD``.
    vehicle_factory : callable
        Makes the object of each vehicle heard (see :class:`MavLink`).
    sysid, compid : int
        Our MAVLink ids.
    heartbeat_interval_s : float or None
        GCS HEARTBEAT period (``None``: send none).
    connect_timeout_s : float
        TCP: how long to retry a refused connection.
    faults : FaultParams or None
        Wrap the transport in a :class:`~autopilot_bridge.faults.FaultyTransport` (tests).
    fault_rng : int or None
        Seed for the fault model.
    signing_key : bytes or None
        MAVLink2 signing key (32 bytes, e.g. from
        :func:`autopilot_bridge.signing.load_key_file`): every frame is signed and unsigned
        frames are dropped (RADIO_STATUS / RADIO excepted). Never logged.
    signing_link_id : int or None
        Signing link id (default: the next one of this process).

    Returns
    -------
    MavLink
        Started; use ``async with`` to close it.
    """
    transport: Transport = await open_transport(url, connect_timeout_s=connect_timeout_s)
    if faults is not None:
        transport = FaultyTransport(transport, faults, rng=fault_rng)
    link = MavLink(transport, vehicle_factory=vehicle_factory, sysid=sysid, compid=compid,
                   heartbeat_interval_s=heartbeat_interval_s, clock=clock, name=url,
                   signing_key=signing_key, signing_link_id=signing_link_id)
    return await link.start()
