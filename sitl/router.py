"""``python -m sitl router``: a small MAVLink router (mavlink-router's routing rules) for tests and demos.

Put several vehicles behind one link, as a radio or mavlink-router does::

    python -m sitl copter -I0 &  python -m sitl rover -I1 --sysid 2 &
    python -m sitl router --listen tcp:127.0.0.1:5800 --listen udp:127.0.0.1:14550 \\
                          --to tcp:127.0.0.1:5760 --to tcp:127.0.0.1:5770
    python -m gcs vehicle tcp:127.0.0.1:5800 --sysid 2        # the rover, through the router

Endpoints: ``--listen tcp:HOST:PORT`` accepts any number of clients, each its own endpoint;
``--listen udp:HOST:PORT`` answers every address that sends to it (each its own endpoint, forgotten
after ``--peer-ttl`` s of silence); ``--to tcp:HOST:PORT`` connects and reconnects whenever the
peer is not up (yet); ``--to udp:HOST:PORT`` sends datagrams there and takes the replies. Port 0
listens on a free port; the ports taken are printed (``router: listening tcp:127.0.0.1:40123``),
then ``router: ready``.

Routing (mavlink-router's ``Endpoint::accept_msg``): every CRC-checked frame
(:mod:`sitl.frames`) is forwarded unchanged (signature included) to every other endpoint, except

* never back to the endpoint it came from, nor to one that has itself carried frames of the same
  (sysid, compid) (no loops);
* a message with a ``target_system`` other than 0 goes only to the endpoints that have carried
  that sysid (and that (sysid, compid) when ``target_component`` is not 0); to none while no
  endpoint has.

Frames with a bad CRC or an id the dialect lacks are dropped (mavlink-router forwards the latter).
ArduPilot SITL (and ``python -m sitl``) boots only once a client connects to its SERIAL0 port:
the router's ``--to tcp:`` connection is that client.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import dataclasses
import logging
import signal
import sys
import time
from collections.abc import Callable, Sequence

from sitl.frames import NO_TARGET, Frame, FrameSplitter

__all__ = ["Endpoint", "EndpointSpec", "Router", "Routes", "main", "parse_endpoint", "run_router"]

logger = logging.getLogger(__name__)

MAX_WRITE_BUFFER = 1 << 20


@dataclasses.dataclass(frozen=True, slots=True)
class EndpointSpec:
    """One ``--listen`` / ``--to`` argument: ``kind`` "tcp" or "udp", ``role`` "listen" or "to"."""

    kind: str
    role: str
    host: str
    port: int

    def __str__(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


def parse_endpoint(text: str, role: str) -> EndpointSpec:
    """Parse ``tcp:HOST:PORT`` or ``udp:HOST:PORT`` (``udpin:`` / ``udpout:`` accepted as ``udp:``).

    >>> parse_endpoint("tcp:127.0.0.1:5760", "to")
    EndpointSpec(kind='tcp', role='to', host='127.0.0.1', port=5760)

    Raises
    ------
    ValueError
        Naming the argument and what is wrong with it.
    """
    scheme, _, rest = text.partition(":")
    scheme = {"udpin": "udp", "udpout": "udp"}.get(scheme.lower(), scheme.lower())
    host, sep, port_s = rest.removeprefix("//").rpartition(":")
    if scheme not in ("tcp", "udp") or not sep or not host:
        raise ValueError(f"--{role} {text!r}: expected tcp:HOST:PORT or udp:HOST:PORT")
    if not port_s.isdigit() or not (0 <= int(port_s) < 65536) or (role == "to" and int(port_s) == 0):
        raise ValueError(f"--{role} {text!r}: bad port {port_s!r}")
    return EndpointSpec(scheme, role, host.strip("[]"), int(port_s))


class Endpoint:
    """One peer of the router: its framing, its writer (None while down) and its counters."""

    def __init__(self, name: str):
        self.name = name
        self.splitter = FrameSplitter()
        self.write: Callable[[bytes], None] | None = None
        self.last_rx = time.monotonic()
        self.rx_frames = self.tx_frames = 0

    def __repr__(self) -> str:
        return f"<Endpoint {self.name}>"

    def send(self, data: bytes) -> None:
        """Write one frame if the endpoint is up."""
        if self.write is not None:
            self.write(data)
            self.tx_frames += 1


class Routes:
    """Which endpoint has carried which (sysid, compid), and where a frame may go (pure)."""

    def __init__(self) -> None:
        self.seen: dict[Endpoint, set[tuple[int, int]]] = {}

    def learn(self, ep: Endpoint, frame: Frame) -> None:
        """Note that ``ep`` carried ``frame`` 's source."""
        self.seen.setdefault(ep, set()).add((frame.src_system, frame.src_component))

    def forget(self, ep: Endpoint) -> None:
        """Drop what ``ep`` carried (it is gone)."""
        self.seen.pop(ep, None)

    def accepts(self, ep: Endpoint, frame: Frame) -> bool:
        """Whether ``frame`` goes to ``ep`` (which is not its source): mavlink-router's rules."""
        ids = self.seen.get(ep, set())
        if (frame.src_system, frame.src_component) in ids:
            return False
        if frame.target_system in (0, NO_TARGET):
            return True
        if frame.target_component > 0:
            return (frame.target_system, frame.target_component) in ids
        return any(sysid == frame.target_system for sysid, _ in ids)


class _Stream(asyncio.Protocol):
    """A TCP connection feeding an :class:`Endpoint`."""

    def __init__(self, router: Router, ep: Endpoint, on_lost: Callable[[], None]):
        self.router, self.ep, self.on_lost = router, ep, on_lost
        self.transport: asyncio.Transport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]
        self.ep.write = self._write
        logger.info("router: %s connected", self.ep.name)

    def _write(self, data: bytes) -> None:
        t = self.transport
        if t is not None and not t.is_closing() and t.get_write_buffer_size() < MAX_WRITE_BUFFER:
            t.write(data)

    def data_received(self, data: bytes) -> None:
        self.router.deliver(self.ep, data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None
        self.ep.write = None
        self.ep.splitter = FrameSplitter()          # a partial frame dies with its connection
        logger.info("router: %s disconnected", self.ep.name)
        self.on_lost()


class _UdpServer(asyncio.DatagramProtocol):
    """A bound UDP socket: every sender address is an endpoint of its own."""

    def __init__(self, router: Router, name: str, peer_ttl_s: float):
        self.router, self.name, self.peer_ttl_s = router, name, peer_ttl_s
        self.peers: dict[tuple[str, int], Endpoint] = {}
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        ep = self.peers.get(addr)
        if ep is None:
            ep = self.peers[addr] = Endpoint(f"{self.name} peer {addr[0]}:{addr[1]}")
            ep.write = lambda d, a=addr, e=ep: self._sendto(d, a, e)
            self.router.add(ep)
            self._prune()
        ep.last_rx = time.monotonic()
        self.router.deliver(ep, data)

    def _sendto(self, data: bytes, addr: tuple[str, int], ep: Endpoint) -> None:
        fresh = time.monotonic() - ep.last_rx <= self.peer_ttl_s
        if fresh and self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(data, addr)

    def _prune(self) -> None:
        now = time.monotonic()
        for addr, ep in list(self.peers.items()):
            if now - ep.last_rx > self.peer_ttl_s:
                del self.peers[addr]
                self.router.remove(ep)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable and the like
        logger.debug("router: %s: %s", self.name, exc)


class _UdpClient(asyncio.DatagramProtocol):
    def __init__(self, router: Router, ep: Endpoint):
        self.router, self.ep = router, ep

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.ep.write = transport.sendto  # type: ignore[attr-defined]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.router.deliver(self.ep, data)

    def error_received(self, exc: Exception) -> None:
        logger.debug("router: %s: %s", self.ep.name, exc)

    def connection_lost(self, exc: Exception | None) -> None:
        self.ep.write = None


class Router:
    """Forward frames between endpoints by :class:`Routes`; open with :meth:`start`.

    Parameters
    ----------
    specs : sequence of EndpointSpec
        The ``--listen`` and ``--to`` endpoints.
    retry_s : float
        Pause between connection attempts of a ``--to tcp:`` endpoint.
    peer_ttl_s : float
        A UDP sender silent this long is no longer sent to.
    """

    def __init__(self, specs: Sequence[EndpointSpec], *, retry_s: float = 0.5,
                 peer_ttl_s: float = 30.0):
        self.specs = list(specs)
        self.retry_s, self.peer_ttl_s = retry_s, peer_ttl_s
        self.routes = Routes()
        self.endpoints: list[Endpoint] = []
        #: ``str(spec)`` with the port actually bound, for each listening spec.
        self.listening: list[str] = []
        self.dropped = 0
        self._closers: list[Callable[[], object]] = []
        self._tasks: list[asyncio.Task[None]] = []

    # -- routing --------------------------------------------------------------------------------
    def add(self, ep: Endpoint) -> None:
        """Route to and from ``ep``."""
        self.endpoints.append(ep)

    def remove(self, ep: Endpoint) -> None:
        """Stop routing to ``ep`` and forget what it carried."""
        with contextlib.suppress(ValueError):
            self.endpoints.remove(ep)
        self.routes.forget(ep)

    def deliver(self, source: Endpoint, data: bytes) -> None:
        """Take bytes received on ``source``; forward each good frame where :class:`Routes` says."""
        for frame in source.splitter.feed(data):
            source.rx_frames += 1
            self.routes.learn(source, frame)
            sent = False
            for ep in self.endpoints:
                if ep is not source and self.routes.accepts(ep, frame):
                    ep.send(frame.data)
                    sent = True
            self.dropped += not sent

    # -- endpoints ------------------------------------------------------------------------------
    async def start(self) -> None:
        """Open every endpoint (``--to tcp:`` ones connect in the background)."""
        for spec in self.specs:
            await getattr(self, f"_open_{spec.kind}_{spec.role}")(spec)

    async def _open_tcp_listen(self, spec: EndpointSpec) -> None:
        def client() -> _Stream:
            ep = Endpoint(f"tcp client of {spec}")
            self.add(ep)
            return _Stream(self, ep, lambda: self.remove(ep))

        server = await asyncio.get_running_loop().create_server(client, spec.host, spec.port,
                                                                reuse_address=True)
        port = server.sockets[0].getsockname()[1]
        self.listening.append(f"tcp:{spec.host}:{port}")
        self._closers.append(server.close)

    async def _open_udp_listen(self, spec: EndpointSpec) -> None:
        name = f"udp:{spec.host}:{spec.port}"
        transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
            lambda: _UdpServer(self, name, self.peer_ttl_s), local_addr=(spec.host, spec.port))
        port = transport.get_extra_info("sockname")[1]
        self.listening.append(f"udp:{spec.host}:{port}")
        self._closers.append(transport.close)

    async def _open_udp_to(self, spec: EndpointSpec) -> None:
        ep = Endpoint(f"to {spec}")
        self.add(ep)
        transport, _ = await asyncio.get_running_loop().create_datagram_endpoint(
            lambda: _UdpClient(self, ep), remote_addr=(spec.host, spec.port))
        self._closers.append(transport.close)

    async def _open_tcp_to(self, spec: EndpointSpec) -> None:
        ep = Endpoint(f"to {spec}")
        self.add(ep)
        self._tasks.append(asyncio.create_task(self._keep_connected(spec, ep), name=f"router.{spec}"))

    async def _keep_connected(self, spec: EndpointSpec, ep: Endpoint) -> None:
        loop = asyncio.get_running_loop()
        while True:
            lost = loop.create_future()
            try:
                transport, _ = await loop.create_connection(
                    lambda: _Stream(self, ep, lambda: lost.done() or lost.set_result(None)),
                    spec.host, spec.port)
            except OSError:
                await asyncio.sleep(self.retry_s)
                continue
            try:
                await lost
            finally:
                transport.close()
            await asyncio.sleep(self.retry_s)

    async def aclose(self) -> None:
        """Close every socket and stop reconnecting."""
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        for close in self._closers:
            with contextlib.suppress(Exception):
                close()

    def stats_lines(self) -> list[str]:
        """One line per endpoint: frames in and out, CRC errors, the ids it carried."""
        lines = []
        for ep in self.endpoints:
            ids = sorted(self.routes.seen.get(ep, ()))
            s = ep.splitter
            lines.append(f"{ep.name}: rx {ep.rx_frames} tx {ep.tx_frames} bad_crc {s.bad_crc} "
                         f"unknown_id {s.unknown_id} ids {ids}")
        return lines


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sitl router", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="A small MAVLink router (mavlink-router's routing rules): forwards every "
                    "CRC-checked frame between the endpoints unchanged; targeted messages only "
                    "towards their system.",
        epilog="example:\n  python -m sitl router --listen tcp:127.0.0.1:5800 --listen udp:127.0.0.1:14550 \\\n"
               "      --to tcp:127.0.0.1:5760 --to tcp:127.0.0.1:5770")
    p.add_argument("--listen", action="append", default=[], metavar="tcp|udp:HOST:PORT",
                   help="accept TCP clients / UDP senders here (repeatable; port 0: a free one)")
    p.add_argument("--to", action="append", default=[], metavar="tcp|udp:HOST:PORT",
                   help="connect to a vehicle or GCS (TCP reconnects; UDP sends there) (repeatable)")
    p.add_argument("--retry", type=float, default=0.5, metavar="S",
                   help="pause between TCP connection attempts (0.5)")
    p.add_argument("--peer-ttl", type=float, default=30.0, metavar="S",
                   help="forget a UDP sender after S s of silence (30)")
    p.add_argument("--log-level", default="WARNING", help="logging level")
    return p


async def run_router(router: Router, stop: asyncio.Event) -> None:
    """Start ``router``, print its ports and ``router: ready``, run until ``stop`` is set."""
    await router.start()
    for where in router.listening:
        print(f"router: listening {where}", flush=True)
    print("router: ready", flush=True)
    try:
        await stop.wait()
    finally:
        for line in router.stats_lines():
            logger.info("router: %s", line)
        await router.aclose()


async def _main(router: Router) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    await run_router(router, stop)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sitl router ...``; returns the exit code."""
    args = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s: %(message)s")
    try:
        specs = [parse_endpoint(t, "listen") for t in args.listen] + [parse_endpoint(t, "to") for t in args.to]
        if not specs:
            raise ValueError("give at least one --listen or --to endpoint")
        asyncio.run(_main(Router(specs, retry_s=args.retry, peer_ttl_s=args.peer_ttl)))
    except ValueError as exc:
        print(f"sitl router: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"sitl router: cannot open an endpoint: {exc}", file=sys.stderr)
        return 1
    return 0
