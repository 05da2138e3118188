"""A TCP relay to put between a GCS and a vehicle, and cut on demand (a radio out of range).

::

    with TcpRelay(5760) as relay:         # listens on a free port of 127.0.0.1
        gcs_url = relay.url               # "tcp:127.0.0.1:<port>"
        relay.cut(20.0)                   # 20 s without a link, then restored (returns at once)
        relay.cut(20.0, mode="blackhole") # connections stay up, every byte is discarded

``mode="drop"`` (default) closes every relayed connection and refuses new ones (the listening
socket is closed) until the cut ends: the client sees its TCP connection go and reconnects.
``mode="blackhole"`` keeps the connections and discards what crosses in both directions, as a
radio link that fades does. Each accepted client gets its own connection to the target.

``drop`` (optional) is called with each MAVLink message a client sends the target; the relay
leaves out those it returns True for (one lost packet, chosen by content)::

    TcpRelay(5760, drop=lambda m: m.get_type() == "COMMAND_LONG" and m.command == 300)
"""

from __future__ import annotations

import contextlib
import dataclasses
import selectors
import socket
import threading
import time
from typing import Any, Callable, Literal, Self

CutMode = Literal["drop", "blackhole"]


@dataclasses.dataclass
class RelayStats:
    """Bytes forwarded and discarded, connections accepted, cuts done (with their start times)."""

    forwarded: int = 0
    discarded: int = 0
    accepted: int = 0
    cuts: list[tuple[float, float, str]] = dataclasses.field(default_factory=list)  # (monotonic start, s, mode)


class TcpRelay:
    """Forward TCP clients of a free local port to ``target_host:target_port``.

    Parameters
    ----------
    target_port : int
        The port to forward to (e.g. a sitl vehicle's 5760 + 10*I).
    target_host : str
        Its host.
    """

    def __init__(self, target_port: int, target_host: str = "127.0.0.1", *,
                 drop: Callable[[Any], bool] | None = None):
        self.target = (target_host, target_port)
        self._drop = drop
        self._parsers: dict[socket.socket, Any] = {}  # client socket -> its MAVLink parser (with drop)
        self.stats = RelayStats()
        self._lock = threading.Lock()
        self._sel = selectors.DefaultSelector()
        self._peer: dict[socket.socket, socket.socket] = {}
        self._listener: socket.socket | None = None
        self._cut_until = 0.0
        self._cut_mode: CutMode = "drop"
        self._stop = threading.Event()
        self.port = self._listen(0)
        self._thread = threading.Thread(target=self._loop, name="tcp-relay", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        """The ``tcp:HOST:PORT`` URL clients connect to."""
        return f"tcp:127.0.0.1:{self.port}"

    @property
    def cutting(self) -> bool:
        """Whether a cut is in progress."""
        return time.monotonic() < self._cut_until

    def cut(self, seconds: float, *, mode: CutMode = "drop") -> None:
        """Cut the link for ``seconds`` (returns at once; the relay restores it by itself)."""
        if mode not in ("drop", "blackhole"):
            raise ValueError(f"cut mode must be 'drop' or 'blackhole', got {mode!r}")
        with self._lock:
            self._cut_mode = mode
            self._cut_until = time.monotonic() + seconds
            self.stats.cuts.append((time.monotonic(), seconds, mode))

    def close(self) -> None:
        """Stop relaying and close every socket."""
        self._stop.set()
        self._thread.join(5)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the relay thread ------------------------------------------------------------------------
    def _listen(self, port: int) -> int:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen(8)
        s.setblocking(False)
        self._listener = s
        self._sel.register(s, selectors.EVENT_READ, "listen")
        return s.getsockname()[1]

    def _loop(self) -> None:
        try:
            while not self._stop.is_set():
                self._apply_cut()
                for key, _ in self._sel.select(timeout=0.05):
                    if key.data == "listen":
                        self._accept()
                    else:
                        self._pump(key.fileobj)  # type: ignore[arg-type]
        finally:
            for s in list(self._peer):
                self._close_pair(s)
            if self._listener is not None:
                self._sel.unregister(self._listener)
                self._listener.close()
            self._sel.close()

    def _apply_cut(self) -> None:
        dropping = self.cutting and self._cut_mode == "drop"
        if dropping and self._listener is not None:
            self._sel.unregister(self._listener)
            self._listener.close()
            self._listener = None
            for s in list(self._peer):
                self._close_pair(s)
        elif not dropping and self._listener is None:
            self._listen(self.port)

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        try:
            upstream = socket.create_connection(self.target, timeout=3.0)
        except OSError:
            client.close()
            return
        self.stats.accepted += 1
        for s in (client, upstream):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            s.setblocking(False)
        self._peer[client], self._peer[upstream] = upstream, client
        if self._drop is not None:
            from pymavlink.dialects.v20 import ardupilotmega as mavlink

            self._parsers[client] = mavlink.MAVLink(None)
            self._parsers[client].robust_parsing = True
        self._sel.register(client, selectors.EVENT_READ, "conn")
        self._sel.register(upstream, selectors.EVENT_READ, "conn")

    def _pump(self, src: socket.socket) -> None:
        dst = self._peer.get(src)
        if dst is None:
            return
        try:
            data = src.recv(65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if not data:
            self._close_pair(src)
            return
        if self.cutting:
            self.stats.discarded += len(data)
            return
        if src in self._parsers:
            data = self._filter(src, data)
        try:
            dst.setblocking(True)
            dst.settimeout(2.0)
            dst.sendall(data)
            dst.setblocking(False)
            self.stats.forwarded += len(data)
        except OSError:
            self._close_pair(src)

    def _filter(self, src: socket.socket, data: bytes) -> bytes:
        """The client's bytes less the messages ``drop`` picks (whole frames; partial ones wait)."""
        kept = []
        for m in self._parsers[src].parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                continue
            if self._drop(m):  # type: ignore[misc]
                self.stats.discarded += len(m.get_msgbuf())
                continue
            kept.append(bytes(m.get_msgbuf()))
        return b"".join(kept)

    def _close_pair(self, s: socket.socket) -> None:
        self._parsers.pop(s, None)
        other = self._peer.pop(s, None)
        for x in (s, other):
            if x is None:
                continue
            self._peer.pop(x, None)
            with contextlib.suppress(KeyError, ValueError):
                self._sel.unregister(x)
            with contextlib.suppress(OSError):
                x.close()
