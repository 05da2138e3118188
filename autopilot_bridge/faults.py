"""FaultyTransport: drop, duplicate, reorder and delay whole MAVLink frames (for tests).

Wraps any :class:`~autopilot_bridge.transport.Transport`. Faults are applied per MAVLink
frame in both directions with a seeded ``numpy`` generator, so a lossy run is repeatable::

    lossy = FaultyTransport(tcp, FaultParams(drop=0.3), rng=7)
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging

import numpy as np

from autopilot_bridge.errors import LinkClosed
from autopilot_bridge.transport import Transport

__all__ = ["FaultParams", "FaultyTransport", "split_frames"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, slots=True)
class FaultParams:
    """Probabilities (per frame, per direction) and delay of injected faults."""

    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    send: bool = True
    recv: bool = True


def _frame_len(buf: bytes | bytearray, i: int) -> int:
    """Length of the frame starting at ``buf[i]`` (0 if incomplete, -1 if no magic)."""
    magic = buf[i]
    if magic == 0xFD:
        if len(buf) - i < 3:
            return 0
        n = buf[i + 1] + 12 + (13 if buf[i + 2] & 1 else 0)
    elif magic == 0xFE:
        if len(buf) - i < 2:
            return 0
        n = buf[i + 1] + 8
    else:
        return -1
    return n if len(buf) - i >= n else 0


def split_frames(buf: bytearray) -> list[bytes]:
    """Remove and return complete MAVLink v1/v2 frames from the front of ``buf``.

    Bytes before a frame start are discarded; an incomplete tail stays in ``buf``.

    >>> b = bytearray(b"x" + bytes([0xFE, 1]) + bytes(7) + bytes([0xFD, 0, 0]))
    >>> [len(f) for f in split_frames(b)], len(b)
    ([9], 3)
    """
    out: list[bytes] = []
    i = 0
    while i < len(buf):
        n = _frame_len(buf, i)
        if n < 0:
            i += 1
            continue
        if n == 0:
            break
        out.append(bytes(buf[i:i + n]))
        i += n
    del buf[:i]
    return out


class FaultyTransport:
    """A transport that loses, duplicates, reorders and delays frames.

    Parameters
    ----------
    inner : Transport
        The real transport.
    params : FaultParams
        Fault probabilities.
    rng : int or numpy.random.Generator or None
        Seed or generator.
    """

    def __init__(self, inner: Transport, params: FaultParams = FaultParams(), *, rng=None):
        self.inner = inner
        self.params = params
        self.rng = np.random.default_rng(rng)
        self._rx: asyncio.Queue[bytes | None] = asyncio.Queue()
        self._rx_buf = bytearray()
        self._held: dict[str, bytes | None] = {"send": None, "recv": None}
        self._pump: asyncio.Task[None] | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self.stats = {"dropped": 0, "duplicated": 0, "reordered": 0, "passed": 0}

    def _apply(self, frame: bytes, direction: str) -> list[bytes]:
        p = self.params
        if not getattr(p, direction):
            return [frame]
        r = self.rng.random(3)
        if r[0] < p.drop:
            self.stats["dropped"] += 1
            return []
        out = [frame, frame] if r[1] < p.duplicate else [frame]
        self.stats["duplicated"] += len(out) - 1
        held = self._held[direction]
        if held is None and r[2] < p.reorder:
            self._held[direction] = frame
            self.stats["reordered"] += 1
            return out[1:]
        if held is not None:
            self._held[direction] = None
            out.append(held)
        self.stats["passed"] += 1
        return out

    def _later(self, coro) -> None:
        task = asyncio.get_running_loop().create_task(coro, name="faulty-delay")
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _delayed_send(self, frames: list[bytes]) -> None:
        await asyncio.sleep(self.params.delay_s)
        for f in frames:
            with contextlib.suppress(LinkClosed):
                await self.inner.send(f)

    async def send(self, data: bytes) -> None:
        """Send each frame of ``data`` through the fault model."""
        frames: list[bytes] = []
        for f in split_frames(bytearray(data)):
            frames.extend(self._apply(f, "send"))
        if self.params.delay_s > 0 and self.params.send:
            self._later(self._delayed_send(frames))
            return
        for f in frames:
            await self.inner.send(f)

    async def _pump_rx(self) -> None:
        try:
            while True:
                self._rx_buf.extend(await self.inner.recv())
                for f in split_frames(self._rx_buf):
                    out = self._apply(f, "recv")
                    if not out:
                        continue
                    if self.params.delay_s > 0 and self.params.recv:
                        loop = asyncio.get_running_loop()
                        loop.call_later(self.params.delay_s, self._rx.put_nowait, b"".join(out))
                    else:
                        self._rx.put_nowait(b"".join(out))
        except LinkClosed:
            self._rx.put_nowait(None)

    async def recv(self) -> bytes:
        """Return the next surviving received frame(s)."""
        if self._pump is None:
            self._pump = asyncio.get_running_loop().create_task(self._pump_rx(), name="faulty-rx")
        data = await self._rx.get()
        if data is None:
            self._rx.put_nowait(None)
            raise LinkClosed("faulty transport: inner transport closed")
        return data

    async def aclose(self) -> None:
        """Close the inner transport and stop the pump."""
        for t in list(self._tasks) + ([self._pump] if self._pump else []):
            t.cancel()
        await self.inner.aclose()
        self._rx.put_nowait(None)
