"""Byte transports under a MAVLink link: TCP client, UDP in/out, serial, and open_transport().

Every transport has the same three coroutines (the seam the link and the tests use)::

    await t.send(frame_bytes)   # never blocks the loop for long; dropped while disconnected
    data = await t.recv()       # next chunk (TCP/serial) or datagram (UDP); LinkClosed when closed
    await t.aclose()

Nothing here blocks the event loop: TCP uses asyncio streams, UDP a datagram endpoint that feeds
a bounded queue, serial a reader thread (``pyserial`` when installed, else raw POSIX termios).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import select
import threading
import time
from typing import Protocol

from autopilot_bridge.errors import LinkClosed, LinkError
from autopilot_bridge.url import Endpoint, parse_url

__all__ = [
    "SerialTransport",
    "TcpClientTransport",
    "Transport",
    "UdpTransport",
    "open_transport",
]

logger = logging.getLogger(__name__)


class Transport(Protocol):
    """Bytes in and out."""

    async def send(self, data: bytes) -> None:
        """Send one MAVLink frame (or several concatenated)."""
        ...

    async def recv(self) -> bytes:
        """Return the next chunk of received bytes; raise LinkClosed once closed."""
        ...

    async def aclose(self) -> None:
        """Close; pending and later recv() calls raise LinkClosed."""
        ...


class TcpClientTransport:
    """TCP client that reconnects after the peer goes away (ArduPilot SITL's 5760 + 10*I).

    Parameters
    ----------
    host, port : str, int
        Server address.
    reconnect : bool
        Reconnect on EOF/error (default) instead of raising :class:`LinkClosed`.
    retry_interval_s : float
        Pause between connection attempts.
    """

    def __init__(self, host: str, port: int, *, reconnect: bool = True,
                 retry_interval_s: float = 0.5):
        self.host, self.port = host, port
        self.reconnect = reconnect
        self.retry_interval_s = retry_interval_s
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._closed = False
        self.connects = 0

    @property
    def connected(self) -> bool:
        """Whether a TCP connection is currently up."""
        return self._writer is not None

    async def open(self, timeout_s: float = 5.0) -> None:
        """Connect, retrying refused connections until ``timeout_s``.

        Raises
        ------
        LinkError
            When no connection could be made in time.
        """
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                await self._connect_once()
                return
            except OSError as exc:
                if time.monotonic() + self.retry_interval_s > deadline:
                    raise LinkError(f"tcp:{self.host}:{self.port}: cannot connect ({exc})") from exc
                await asyncio.sleep(min(self.retry_interval_s, 0.2))

    async def _connect_once(self) -> None:
        reader, writer = await asyncio.wait_for(
            asyncio.open_connection(self.host, self.port), timeout=3.0)
        sock = writer.get_extra_info("socket")
        if sock is not None:
            import socket as _s
            with contextlib.suppress(OSError):
                sock.setsockopt(_s.IPPROTO_TCP, _s.TCP_NODELAY, 1)
        self._reader, self._writer = reader, writer
        self.connects += 1
        logger.info("tcp: connected to %s:%d", self.host, self.port)

    def _drop(self) -> None:
        if self._writer is not None:
            self._writer.close()
        self._reader = self._writer = None

    async def send(self, data: bytes) -> None:
        """Write a frame; silently dropped while reconnecting (the protocols retry)."""
        if self._closed:
            raise LinkClosed(f"tcp:{self.host}:{self.port} is closed")
        w = self._writer
        if w is None:
            return
        try:
            w.write(data)
            if w.transport.get_write_buffer_size() > 256_000:
                await asyncio.wait_for(w.drain(), timeout=2.0)
        except (TimeoutError, OSError) as exc:
            logger.warning("tcp: send failed (%s); reconnecting", exc)
            self._drop()

    async def recv(self) -> bytes:
        """Return the next chunk, reconnecting as needed."""
        while not self._closed:
            if self._reader is None:
                try:
                    await self._connect_once()
                except (TimeoutError, OSError):
                    if not self.reconnect:
                        raise LinkClosed(f"tcp:{self.host}:{self.port}: connection lost") from None
                    await asyncio.sleep(self.retry_interval_s)
                    continue
            assert self._reader is not None
            try:
                data = await self._reader.read(65536)
            except OSError as exc:
                logger.warning("tcp: read failed (%s)", exc)
                data = b""
            if data:
                return data
            logger.warning("tcp: %s:%d closed the connection", self.host, self.port)
            self._drop()
            if not self.reconnect:
                break
        raise LinkClosed(f"tcp:{self.host}:{self.port} is closed")

    async def aclose(self) -> None:
        """Close the connection and stop reconnecting."""
        self._closed = True
        w = self._writer
        self._drop()
        if w is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(w.wait_closed(), timeout=1.0)


class _DatagramQueue(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport):
        self.owner = owner

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.owner._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        logger.debug("udp: %s", exc)


class UdpTransport:
    """UDP datagram transport: ``udpin`` (listen, answer senders) or ``udpout`` (send to peer).

    Parameters
    ----------
    local : (host, port) or None
        Address to bind (``udpin``).
    remote : (host, port) or None
        Fixed peer (``udpout``). Without it, frames go to every peer heard from in the
        last ``peer_ttl_s`` seconds.
    """

    def __init__(self, *, local: tuple[str, int] | None = None,
                 remote: tuple[str, int] | None = None, peer_ttl_s: float = 30.0,
                 queue_size: int = 20000):
        self.local, self.remote = local, remote
        self.peer_ttl_s = peer_ttl_s
        self._queue: asyncio.Queue[bytes | None] = asyncio.Queue(queue_size)
        self._peers: dict[tuple[str, int], float] = {}
        self._transport: asyncio.DatagramTransport | None = None
        self._closed = False
        self.dropped = 0

    async def open(self) -> None:
        """Create the datagram endpoint."""
        loop = asyncio.get_running_loop()
        try:
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _DatagramQueue(self), local_addr=self.local, remote_addr=self.remote)
        except OSError as exc:
            where = self.local or self.remote
            raise LinkError(f"udp {where}: {exc}") from exc

    @property
    def local_address(self) -> tuple[str, int]:
        """The bound (host, port)."""
        assert self._transport is not None
        return self._transport.get_extra_info("sockname")[:2]

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.remote is None:
            self._peers[addr] = time.monotonic()
        try:
            self._queue.put_nowait(data)
        except asyncio.QueueFull:
            self.dropped += 1

    async def send(self, data: bytes) -> None:
        """Send one datagram (to the fixed peer, or to every recent peer)."""
        if self._closed or self._transport is None:
            raise LinkClosed("udp transport is closed")
        if self.remote is not None:
            self._transport.sendto(data)
            return
        now = time.monotonic()
        for addr, seen in list(self._peers.items()):
            if now - seen > self.peer_ttl_s:
                del self._peers[addr]
            else:
                self._transport.sendto(data, addr)

    async def recv(self) -> bytes:
        """Return the next datagram."""
        if self._closed:
            raise LinkClosed("udp transport is closed")
        data = await self._queue.get()
        if data is None:
            raise LinkClosed("udp transport is closed")
        return data

    async def aclose(self) -> None:
        """Close the socket and wake a pending recv()."""
        if self._closed:
            return
        self._closed = True
        if self._transport is not None:
            self._transport.close()
        with contextlib.suppress(asyncio.QueueFull):
            self._queue.put_nowait(None)


class _PosixSerial:
    """Minimal raw POSIX tty (termios) used when pyserial is not installed."""

    def __init__(self, device: str, baud: int):
        import termios
        import tty

        speed = getattr(termios, f"B{baud}", None)
        if speed is None:
            raise ValueError(f"unsupported baud rate {baud}")
        self.fd = os.open(device, os.O_RDWR | os.O_NOCTTY)
        try:
            tty.setraw(self.fd)
            attrs = termios.tcgetattr(self.fd)
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
        except termios.error:
            pass                                    # e.g. a pty that ignores the speed
        self.timeout = 0.2

    def read(self, n: int) -> bytes:
        ready, _, _ = select.select([self.fd], [], [], self.timeout)
        return os.read(self.fd, n) if ready else b""

    def write(self, data: bytes) -> int:
        return os.write(self.fd, data)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            os.close(self.fd)


class SerialTransport:
    """Serial port with a reader thread: ``pyserial`` if installed, else raw POSIX termios."""

    def __init__(self, device: str, baud: int):
        self.device, self.baud = device, baud
        self._queue: asyncio.Queue[bytes | None] = asyncio.Queue(20000)
        self._port = None
        self._thread: threading.Thread | None = None
        self._closed = False

    def _open_port(self):
        try:
            import serial  # type: ignore[import-not-found]
        except ImportError:
            if os.name != "posix":
                raise LinkError(f"serial:{self.device}: needs pyserial (pip install pyserial)"
                                ) from None
            return _PosixSerial(self.device, self.baud)
        return serial.Serial(self.device, self.baud, timeout=0.2)

    async def open(self) -> None:
        """Open the port and start the reader thread."""
        try:
            self._port = self._open_port()
        except (OSError, ValueError) as exc:
            raise LinkError(f"serial:{self.device}:{self.baud}: {exc}") from exc
        loop = asyncio.get_running_loop()
        self._thread = threading.Thread(target=self._read_loop, args=(loop,), daemon=True,
                                        name=f"serial-{self.device}")
        self._thread.start()

    def _read_loop(self, loop: asyncio.AbstractEventLoop) -> None:
        while not self._closed:
            try:
                data = self._port.read(4096)  # type: ignore[union-attr]
            except Exception as exc:  # noqa: BLE001 - port unplugged etc.
                if not self._closed:
                    logger.warning("serial: read failed: %s", exc)
                break
            if data:
                loop.call_soon_threadsafe(self._put, data)
        with contextlib.suppress(RuntimeError):     # loop already closed
            loop.call_soon_threadsafe(self._put, None)

    def _put(self, data: bytes | None) -> None:
        with contextlib.suppress(asyncio.QueueFull):
            self._queue.put_nowait(data)

    async def send(self, data: bytes) -> None:
        """Write in a worker thread."""
        if self._closed or self._port is None:
            raise LinkClosed(f"serial:{self.device} is closed")
        try:
            await asyncio.to_thread(self._port.write, data)
        except OSError as exc:
            logger.warning("serial: write failed: %s", exc)

    async def recv(self) -> bytes:
        """Return the next chunk read by the thread."""
        data = await self._queue.get()
        if data is None or self._closed:
            self._put(None)
            raise LinkClosed(f"serial:{self.device} is closed")
        return data

    async def aclose(self) -> None:
        """Stop the thread and close the port."""
        self._closed = True
        if self._thread is not None:
            await asyncio.to_thread(self._thread.join, 1.0)
        if self._port is not None:
            self._port.close()
        self._put(None)


async def open_transport(url: str | Endpoint, *, connect_timeout_s: float = 5.0) -> Transport:
    """Open the transport a connection string names.

    Raises
    ------
    ValueError
        Malformed connection string.
    LinkError
        The socket/port could not be opened.
    """
    ep = parse_url(url) if isinstance(url, str) else url
    if ep.kind == "tcp":
        tcp = TcpClientTransport(ep.host, ep.port)
        await tcp.open(connect_timeout_s)
        return tcp
    if ep.kind == "udpin":
        udp = UdpTransport(local=(ep.host, ep.port))
        await udp.open()
        return udp
    if ep.kind == "udpout":
        udp = UdpTransport(remote=(ep.host, ep.port))
        await udp.open()
        return udp
    ser = SerialTransport(ep.device, ep.baud)
    await ser.open()
    return ser
