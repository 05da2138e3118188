"""The upload machine: MISSION_COUNT -> MISSION_REQUEST* -> MISSION_ACK, built for lossy links.

Go-back-N streaming of a window of items, RTT-adaptive resends, fast retransmit on
INVALID_SEQUENCE NACKs, restarts after OPERATION_CANCELLED (see
:mod:`autopilot_bridge.mission_transfer`).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence

from autopilot_bridge.codec import Message, item_to_msg, message
from autopilot_bridge.errors import MissionTransferError, MissionTransferTimeout
from autopilot_bridge.mission_transfer.machine import TransferParams, _Machine
from autopilot_bridge.types import MissionItem, MissionResult, MissionType

logger = logging.getLogger(__name__)


class UploadMachine(_Machine):
    """Client side of a MISSION_COUNT -> MISSION_REQUEST* -> MISSION_ACK upload.

    Parameters
    ----------
    items : sequence of MissionItem
        Items with seq 0..n-1 (seq 0 is home for a MISSION on ArduPilot).
    target_system, target_component : int
        The vehicle.
    mission_type : MissionType
        MISSION, FENCE or RALLY; written into every message.
    params : TransferParams
        Timers.

    Attributes
    ----------
    ack_result : MissionResult or None
        The last terminal MISSION_ACK seen (ACCEPTED on success).
    maybe_complete : bool
        The upload ended with MAV_MISSION_ERROR after the last item was sent: the final ACK
        may have been lost, only a read-back can tell.
    """

    def __init__(self, items: Sequence[MissionItem], *, target_system: int,
                 target_component: int = 1, mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams()):  # noqa: B008 (frozen)
        super().__init__(target_system, target_component, mission_type, params)
        for i, it in enumerate(items):
            if it.seq != i:
                raise ValueError(f"mission item {i} has seq {it.seq}; seqs must run 0..n-1")
        self.items = [dataclasses.replace(it, mission_type=self.mission_type) for it in items]
        self.n = len(self.items)
        self._msgs = [item_to_msg(it, target_system, target_component) for it in self.items]
        self.awaited = -1          # highest seq the vehicle has requested
        self.sent_hi = -1          # highest seq streamed since the last (re)start
        self._first_sent: dict[int, float] = {}
        self._last_sent: dict[int, float] = {}
        self._resent: set[int] = set()
        self._count_sent_at = 0.0
        self._count_sends = 0
        self._last_progress = 0.0
        self._last_resend = 0.0
        self._nack_holdoff = 0.0
        self.ack_result: MissionResult | None = None
        self.maybe_complete = False
        self._error_since: float | None = None
        self._suspect: int | None = None

    def _error_hold(self) -> float:
        return max(1.0, 10 * self.rtt.rto)

    # -- outgoing -------------------------------------------------------------------------
    def _count_msg(self) -> Message:
        return message("MISSION_COUNT", target_system=self.ts, target_component=self.tc,
                       count=self.n, mission_type=self.mission_type)

    def _send_count(self, now: float) -> list[Message]:
        self.phase = "count"
        self._count_sent_at = now
        self._count_sends += 1
        self.deadline = now + self.p.handshake_retry_s
        return [self._count_msg()]

    def _item(self, seq: int, now: float) -> Message:
        if seq in self._first_sent:
            self._resent.add(seq)
            self.stats["retransmits"] += 1
        else:
            self._first_sent[seq] = now
        self._last_sent[seq] = now
        self.sent_hi = max(self.sent_hi, seq)
        return self._msgs[seq]

    def _hi(self, seq: int) -> int:
        """Last seq to stream after ``seq`` (stop-and-wait from a suspect item on)."""
        hi = min(self.n - 1, seq + self.p.window)
        if self._suspect is not None:
            hi = min(hi, self._suspect - 1) if seq < self._suspect else seq
        return max(hi, seq)

    def _window_from(self, seq: int, now: float) -> list[Message]:
        hi = self._hi(seq)
        self._last_resend = now
        self._arm(now)
        return [self._item(s, now) for s in range(seq, hi + 1)]

    def _arm(self, now: float) -> None:
        base = max(self._last_progress, self._last_resend)
        self.deadline = min(base + self.rtt.rto, self._last_progress + self.p.stall_timeout_s)
        if self._error_since is not None:
            self.deadline = min(self.deadline, self._error_since + self._error_hold())

    def start(self, now: float) -> list[Message]:
        """Send the first MISSION_COUNT."""
        self._last_progress = now
        return self._out(self._send_count(now))

    # -- incoming -------------------------------------------------------------------------
    def _handle(self, msg: Message, now: float) -> list[Message]:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST", "MISSION_REQUEST_INT"):
            return self._on_request(int(msg.seq), now)
        if kind == "MISSION_ACK":
            return self._on_ack(MissionResult(msg.type) if msg.type in
                                MissionResult._value2member_map_ else msg.type, now)
        return []

    def _on_request(self, seq: int, now: float) -> list[Message]:
        if seq < 0 or seq >= self.n:
            logger.debug("upload: request for seq %d outside 0..%d ignored", seq, self.n - 1)
            return []
        if self.phase == "count":
            if self._count_sends == 1 and seq == 0:
                self.rtt.sample(now - self._count_sent_at)
            self.phase = "items"
        if seq < self.awaited:
            return []                       # stale (reordered/duplicated) request
        if seq > self.awaited:
            self._error_since = None
            prev = seq - 1
            if prev in self._first_sent and prev not in self._resent:
                self.rtt.sample(now - self._first_sent[prev])
            elif prev in self._last_sent:
                # Karn's rule would leave a lossy link without samples (every item resent
                # before its request comes back); in go-back-N the request usually answers
                # the latest copy, so take that (it can only under-estimate the RTT).
                self.rtt.sample(now - self._last_sent[prev])
            self.awaited = seq
            self._last_progress = now
        out: list[Message] = []
        suppress = min(self.rtt.rto, max(self.p.dup_suppress_s, 1.5 * self.rtt.srtt))
        if now - self._last_sent.get(seq, -1e9) >= suppress:
            out.append(self._item(seq, now))
        hi = self._hi(seq)
        out.extend(self._item(s, now) for s in range(max(self.sent_hi + 1, seq + 1), hi + 1))
        self._arm(now)
        return out

    def _restart(self, now: float, why: MissionResult) -> list[Message]:
        if self.stats["restarts"] >= self.p.max_restarts:
            return self._finish(MissionTransferError(why, "upload", max(self.awaited, 0),
                                                     f"after {self.stats['restarts']} restarts"))
        self.stats["restarts"] += 1
        logger.warning("upload: vehicle answered %s; restarting (%d)", why.name,
                    self.stats["restarts"])
        self.awaited, self.sent_hi = -1, -1
        self._first_sent.clear()
        self._last_sent.clear()
        self._resent.clear()
        self._count_sends = 0
        self._last_progress = now
        self._error_since = None
        return self._send_count(now)

    def _on_ack(self, result: MissionResult | int, now: float) -> list[Message]:
        if result == MissionResult.ACCEPTED:
            if (self.phase == "items" and self.sent_hi == self.n - 1) or self.n == 0:
                self.ack_result = MissionResult.ACCEPTED
                return self._finish()
            return []                       # stale ACK of an earlier operation
        if result == MissionResult.INVALID_SEQUENCE:
            self.stats["nacks"] += 1
            if (self.p.fast_retransmit and self.phase == "items" and now >= self._nack_holdoff
                    and self.awaited >= 0):
                self._nack_holdoff = now + max(self.p.min_retry_s / 2, 1.5 * self.rtt.srtt)
                return self._window_from(self.awaited, now)
            return []
        if result == MissionResult.OPERATION_CANCELLED:
            return self._restart(now, MissionResult.OPERATION_CANCELLED)
        if result == MissionResult.ERROR:
            # ERROR answers items sent while the vehicle is not receiving: either it stopped
            # (lost cancel / lost final ACK) or the ERROR is a late answer to stray items of an
            # earlier transfer. Only the first kind is followed by silence, so wait and see.
            if self.phase == "items" and self._error_since is None:
                self._error_since = now
                self.deadline = min(self.deadline, now + self._error_hold())
            return []
        phase = "count" if self.phase == "count" else "upload"
        if phase == "upload" and self._suspect is None and self.p.window > 0:
            # Streaming ahead makes the rejected item ambiguous (awaited..sent_hi): upload
            # again, stop-and-wait from the first suspect, so the answer names the item.
            self._suspect = max(self.awaited, 0)
            logger.info("upload: %s near item %d; re-checking item by item", result,
                        self._suspect)
            self.stats["restarts"] -= 1         # not a vehicle-side restart
            why = result if isinstance(result, MissionResult) else MissionResult.ERROR
            return self._restart(now, why)
        self.ack_result = result if isinstance(result, MissionResult) else None
        item = None if phase == "count" else max(self.awaited, 0)
        return self._finish(MissionTransferError(result, phase, item))

    # -- timers ---------------------------------------------------------------------------
    def _tick(self, now: float) -> list[Message]:
        if now < self.deadline:
            return []
        if now - self._last_progress >= self.p.stall_timeout_s:
            phase = "count" if self.phase == "count" else "upload"
            item = None if self.phase == "count" else self.awaited
            return self._finish(MissionTransferTimeout(
                None, phase, item, f"vehicle silent for {self.p.stall_timeout_s:.1f} s"))
        if self.phase == "count":
            out = self._send_count(now)
            self.deadline = min(self.deadline, self._last_progress + self.p.stall_timeout_s)
            return out
        if self._error_since is not None and now >= self._error_since + self._error_hold() - 1e-9:
            self._error_since = None
            if self.awaited == self.n - 1 and self.sent_hi == self.n - 1:
                self.ack_result, self.maybe_complete = MissionResult.ERROR, True
                return self._finish()       # final ACK probably lost: the read-back decides
            return self._restart(now, MissionResult.ERROR)
        self.stats["timer_resends"] = self.stats.get("timer_resends", 0) + 1
        return self._window_from(self.awaited, now)
