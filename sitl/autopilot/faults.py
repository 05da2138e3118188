"""Link fault injection: loss, duplication, reordering and delay (seeded).

Each direction of each link has its own :class:`FaultInjector`. For every
MAVLink frame, :meth:`FaultInjector.plan` returns the wall-clock delays (s)
at which copies of the frame are delivered: ``[]`` drops it, two entries
duplicate it, a reordered frame is held back so the next frame overtakes it.
"""

from __future__ import annotations

import dataclasses
import random


@dataclasses.dataclass(frozen=True)
class FaultParams:
    """Fault probabilities (0..1) and delays (ms)."""

    loss: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    delay_ms: float = 0.0
    jitter_ms: float = 0.0

    @property
    def active(self) -> bool:
        """True if any fault is configured."""
        return any((self.loss, self.dup, self.reorder, self.delay_ms, self.jitter_ms))


class FaultInjector:
    """Decides the fate of each frame on one link direction."""

    REORDER_HOLD_S = 0.03

    def __init__(self, params: FaultParams, seed: int) -> None:
        self.params = params
        self.rng = random.Random(seed)
        self.frames = 0
        self.dropped = 0

    def plan(self) -> list[float]:
        """Return the delivery delays (s) for the next frame; empty = dropped."""
        p = self.params
        self.frames += 1
        if not p.active:
            return [0.0]
        if p.loss > 0 and self.rng.random() < p.loss:
            self.dropped += 1
            return []
        base = p.delay_ms / 1000.0
        if p.jitter_ms > 0:
            base += self.rng.uniform(0.0, p.jitter_ms / 1000.0)
        if p.reorder > 0 and self.rng.random() < p.reorder:
            base += self.REORDER_HOLD_S
        out = [base]
        if p.dup > 0 and self.rng.random() < p.dup:
            out.append(base + 0.001)
        return out

    @property
    def drop_fraction(self) -> float:
        """Fraction of frames dropped so far."""
        return self.dropped / self.frames if self.frames else 0.0
