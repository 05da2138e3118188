"""What every mission-transfer machine shares: :class:`TransferParams`, the RTT estimator, the base.

The base machine keeps done / error, the next deadline and the counters, and turns
``step(msg_or_None, now)`` into ``_handle`` / ``_tick`` calls (see
:mod:`autopilot_bridge.mission_transfer`).
"""

from __future__ import annotations

import dataclasses

from autopilot_bridge.codec import Message
from autopilot_bridge.errors import MissionTransferError

#: Message types the mission drivers subscribe to.
MISSION_MESSAGES = frozenset(
    {"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_COUNT",
     "MISSION_ITEM_INT", "MISSION_ITEM"}
)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class TransferParams:
    """Timers and windows of the transfer machines (wall-clock seconds).

    Attributes
    ----------
    handshake_retry_s : float
        Resend MISSION_COUNT / MISSION_REQUEST_LIST / MISSION_CLEAR_ALL this often until the
        vehicle answers.
    window : int
        Upload: items sent ahead of the awaited one (go-back-N window).
    download_window : int
        Download: MISSION_REQUEST_INTs outstanding at once (selective repeat).
    min_retry_s, max_retry_s : float
        Bounds of the RTT-adaptive resend timer.
    initial_rtt_s : float
        RTT assumed before the first measurement.
    dup_suppress_s : float
        A request for an item sent less than this long (or 1.5 smoothed RTTs) ago is not
        answered again: that copy is still in flight.
    stall_timeout_s : float
        Give up after this long without progress (ArduPilot itself cancels after 8 s).
    max_restarts : int
        Upload restarts (MISSION_COUNT again) after the vehicle cancelled.
    fast_retransmit : bool
        Resend from the awaited item as soon as an INVALID_SEQUENCE NACK shows a gap.
    boot_wait_s : float
        Upload: how long a MISSION_COUNT answered NO_SPACE is sent again while the vehicle
        may still be starting (:mod:`~autopilot_bridge.mission_transfer.boot_wait`).
    boot_retry_s : float
        First pause before such a retry (doubling, at most 4 s).
    """

    handshake_retry_s: float = 0.12
    window: int = 12
    download_window: int = 32
    min_retry_s: float = 0.02
    max_retry_s: float = 0.4
    initial_rtt_s: float = 0.03
    dup_suppress_s: float = 0.02
    stall_timeout_s: float = 10.0
    max_restarts: int = 3
    fast_retransmit: bool = True
    boot_wait_s: float = 60.0
    boot_retry_s: float = 0.5


class _Rtt:
    """Smoothed RTT (RFC 6298 style) giving the resend timeout."""

    def __init__(self, params: TransferParams):
        self.p = params
        self.srtt = params.initial_rtt_s
        self.rttvar = params.initial_rtt_s / 2
        self.samples = 0

    def sample(self, rtt_s: float) -> None:
        if self.samples == 0:
            self.srtt, self.rttvar = rtt_s, rtt_s / 2
        else:
            self.rttvar = 0.75 * self.rttvar + 0.25 * abs(self.srtt - rtt_s)
            self.srtt = 0.875 * self.srtt + 0.125 * rtt_s
        self.samples += 1

    @property
    def rto(self) -> float:
        return min(self.p.max_retry_s, max(self.p.min_retry_s, self.srtt + 4 * self.rttvar))


def _is_for_us(msg: Message, mission_type: int) -> bool:
    return int(getattr(msg, "mission_type", 0)) == mission_type


class _Machine:
    """Common bookkeeping: done/error, deadline, counters."""

    phase = "start"

    def __init__(self, target_system: int, target_component: int, mission_type: int,
                 params: TransferParams):
        self.ts, self.tc = target_system, target_component
        self.mission_type = int(mission_type)
        self.p = params
        self.done = False
        self.error: MissionTransferError | None = None
        self.deadline = float("inf")
        self.rtt = _Rtt(params)
        self.stats = {"sent": 0, "received": 0, "retransmits": 0, "nacks": 0, "restarts": 0}

    def _finish(self, error: MissionTransferError | None = None) -> list[Message]:
        self.done, self.error, self.deadline = True, error, float("inf")
        self.phase = "done" if error is None else "failed"
        return []

    def _out(self, msgs: list[Message]) -> list[Message]:
        self.stats["sent"] += len(msgs)
        return msgs

    def step(self, msg: Message | None, now: float) -> list[Message]:
        """Feed one received message (or ``None`` for a clock tick); return what to send."""
        if self.done:
            return []
        if msg is None:
            out = self._tick(now)
            if not self.done and self.deadline <= now:
                self.deadline = now + 1e-3      # float round-off must never stall the timer
            return self._out(out)
        if not _is_for_us(msg, self.mission_type):
            return []
        self.stats["received"] += 1
        return self._out(self._handle(msg, now))

    def _tick(self, now: float) -> list[Message]:  # pragma: no cover - abstract
        raise NotImplementedError

    def _handle(self, msg: Message, now: float) -> list[Message]:  # pragma: no cover
        raise NotImplementedError
