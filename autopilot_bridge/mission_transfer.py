"""Mission, fence and rally transfer: pure state machines and a thin async driver.

Each machine is sans-I/O: ``start(now)`` and ``step(msg_or_None, now)`` return the messages
to send; ``None`` is a clock tick. ``deadline`` says when the next tick is due. When
``done`` is set, ``error`` is ``None`` (success) or the :class:`MissionTransferError` to raise.

Upload (:class:`UploadMachine`) is built for lossy links and ArduPilot's server
(``MissionItemProtocol.cpp``): it resends MISSION_COUNT on its own short timer until the first
request; answers MISSION_REQUEST and MISSION_REQUEST_INT with MISSION_ITEM_INT (duplicates
too); streams a window of items ahead of the awaited one (go-back-N, the vehicle's requests
are cumulative acks); resends from the awaited seq on an RTT-adaptive timer well under the
vehicle's 1 s re-request and also as soon as an INVALID_SEQUENCE NACK shows a gap; ignores
those NACKs otherwise; restarts after OPERATION_CANCELLED. It never trusts the final ACK alone:
:func:`upload` always verifies by download (:class:`DownloadMachine`, pipelined requests
with resends) and compares with :func:`~autopilot_bridge.types.items_equal`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from autopilot_bridge.codec import Message, item_to_msg, message, msg_to_item
from autopilot_bridge.errors import (
    MissionTransferError,
    MissionTransferTimeout,
    MissionVerifyError,
)
from autopilot_bridge.types import MissionItem, MissionResult, MissionType, items_equal

if TYPE_CHECKING:  # pragma: no cover
    from autopilot_bridge.link import MavLink

__all__ = [
    "MISSION_MESSAGES",
    "ClearMachine",
    "DownloadMachine",
    "TransferParams",
    "UploadMachine",
    "UploadReport",
    "ardupilot_item_matches",
    "clear",
    "download",
    "run_machine",
    "upload",
]

logger = logging.getLogger(__name__)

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
                 params: TransferParams = TransferParams()):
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


class DownloadMachine(_Machine):
    """Client side of MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT* -> ACK.

    Requests up to ``params.window`` items at once (selective repeat), resending requests
    that got no answer within the adaptive timeout. ``items`` holds the result when done.
    """

    def __init__(self, *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams()):
        super().__init__(target_system, target_component, mission_type, params)
        self.n: int | None = None
        self._got: dict[int, MissionItem] = {}
        self._asked: dict[int, float] = {}
        self._next = 0
        self._list_sent_at = 0.0
        self._last_progress = 0.0
        self.items: list[MissionItem] = []

    def _list_msg(self, now: float) -> list[Message]:
        self.phase = "list"
        self._list_sent_at = now
        self.deadline = now + self.p.handshake_retry_s
        return [message("MISSION_REQUEST_LIST", target_system=self.ts, target_component=self.tc,
                        mission_type=self.mission_type)]

    def start(self, now: float) -> list[Message]:
        """Send MISSION_REQUEST_LIST."""
        self._last_progress = now
        return self._out(self._list_msg(now))

    def _request(self, seq: int, now: float) -> Message:
        if seq in self._asked:
            self.stats["retransmits"] += 1
        self._asked[seq] = now
        return message("MISSION_REQUEST_INT", target_system=self.ts, target_component=self.tc,
                       seq=seq, mission_type=self.mission_type)

    def _fill(self, now: float) -> list[Message]:
        assert self.n is not None
        out = []
        while len(self._asked) < self.p.download_window and self._next < self.n:
            if self._next not in self._got:
                out.append(self._request(self._next, now))
            self._next += 1
        self._arm(now)
        return out

    def _arm(self, now: float) -> None:
        oldest = min(self._asked.values(), default=now)
        self.deadline = min(oldest + self.rtt.rto, self._last_progress + self.p.stall_timeout_s)

    def _complete(self) -> list[Message]:
        assert self.n is not None
        self.items = [self._got[i] for i in range(self.n)]
        self._finish()
        return [message("MISSION_ACK", target_system=self.ts, target_component=self.tc,
                        type=MissionResult.ACCEPTED, mission_type=self.mission_type)]

    def _on_count(self, count: int, now: float) -> list[Message]:
        if self.phase == "items" and count == self.n:
            return []
        if self.phase == "items":
            logger.warning("download: vehicle changed count %s -> %d; restarting", self.n, count)
        if self.phase == "list":
            self.rtt.sample(now - self._list_sent_at)
        self.phase, self.n = "items", count
        self._got.clear()
        self._asked.clear()
        self._next = 0
        self._last_progress = now
        if count == 0:
            return self._complete()
        return self._fill(now)

    def _on_item(self, msg: Message, now: float) -> list[Message]:
        assert self.n is not None
        seq = int(msg.seq)
        if seq >= self.n or seq in self._got:
            return []
        asked = self._asked.pop(seq, None)
        if asked is not None:
            self.rtt.sample(now - asked)
        self._got[seq] = msg_to_item(msg)
        self._last_progress = now
        if len(self._got) == self.n:
            return self._complete()
        return self._fill(now)

    def _handle(self, msg: Message, now: float) -> list[Message]:
        kind = msg.get_type()
        if kind == "MISSION_COUNT":
            return self._on_count(int(msg.count), now)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self.phase == "items":
            return self._on_item(msg, now)
        if kind == "MISSION_ACK" and msg.type in (MissionResult.DENIED, MissionResult.UNSUPPORTED):
            missing = self._lowest_missing()
            return self._finish(MissionTransferError(msg.type, "download", missing))
        return []

    def _lowest_missing(self) -> int | None:
        if self.n is None:
            return None
        return next((i for i in range(self.n) if i not in self._got), None)

    def _tick(self, now: float) -> list[Message]:
        if now < self.deadline:
            return []
        if now - self._last_progress >= self.p.stall_timeout_s:
            phase_item = self._lowest_missing()
            return self._finish(MissionTransferTimeout(
                None, "download", phase_item, f"vehicle silent for {self.p.stall_timeout_s:.1f} s"))
        if self.phase == "list":
            out = self._list_msg(now)
            self.deadline = min(self.deadline, self._last_progress + self.p.stall_timeout_s)
            return out
        rto = self.rtt.rto
        out = [self._request(s, now) for s, t in sorted(self._asked.items())
               if t + rto <= now + 1e-6]
        self._arm(now)
        self.deadline = max(self.deadline, now + 1e-3)
        return out


class ClearMachine(_Machine):
    """MISSION_CLEAR_ALL, resent until the vehicle's MISSION_ACK.

    ArduPilot answers ERROR while it is receiving an upload or running the mission armed; as
    a stray ERROR may answer an earlier message, two ERRORs are needed to fail.
    """

    def __init__(self, *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams(), timeout_s: float = 5.0):
        super().__init__(target_system, target_component, mission_type, params)
        self.timeout_s = timeout_s
        self._started = 0.0
        self._errors = 0

    def _send(self, now: float) -> list[Message]:
        self.phase = "clear"
        self.deadline = now + self.p.handshake_retry_s * 2
        return [message("MISSION_CLEAR_ALL", target_system=self.ts, target_component=self.tc,
                        mission_type=self.mission_type)]

    def start(self, now: float) -> list[Message]:
        """Send MISSION_CLEAR_ALL."""
        self._started = now
        return self._out(self._send(now))

    def _handle(self, msg: Message, now: float) -> list[Message]:
        if msg.get_type() != "MISSION_ACK":
            return []
        if msg.type == MissionResult.ACCEPTED:
            return self._finish()
        if msg.type == MissionResult.INVALID_SEQUENCE:
            return []
        self._errors += 1
        if self._errors >= 2 or msg.type != MissionResult.ERROR:
            return self._finish(MissionTransferError(msg.type, "clear"))
        return self._send(now)

    def _tick(self, now: float) -> list[Message]:
        if now < self.deadline:
            return []
        if now - self._started >= self.timeout_s:
            return self._finish(MissionTransferTimeout(None, "clear", None,
                                                       f"no MISSION_ACK in {self.timeout_s:.1f} s"))
        self.stats["retransmits"] += 1
        return self._send(now)


# ---------------------------------------------------------------------------------------
# async driver
# ---------------------------------------------------------------------------------------

async def run_machine(link: MavLink, machine: _Machine) -> None:
    """Drive a machine with the link's messages from its target and the wall clock.

    Raises the machine's error, if any.
    """
    clock = link.clock
    hint = getattr(link, "rtt_hint_s", None)    # RTT learned by earlier transfers on this link
    if hint is not None and machine.rtt.samples == 0:
        machine.rtt.srtt, machine.rtt.rttvar = hint, hint / 2
    async with link.subscribe(MISSION_MESSAGES, sysid=machine.ts, maxsize=5000) as sub:
        for m in machine.start(clock.monotonic()):  # type: ignore[attr-defined]
            await link.send(m)
        while not machine.done:
            wait_s = machine.deadline - clock.monotonic()
            msg = await sub.get(timeout=max(0.0, min(wait_s, 1.0)))
            out = machine.step(msg, clock.monotonic())
            if msg is not None:             # a burst of replies: process them all first
                while not machine.done and (nxt := sub.get_nowait()) is not None:
                    out += machine.step(nxt, clock.monotonic())
                out += machine.step(None, clock.monotonic())
            for m in out:
                await link.send(m)
    if machine.rtt.samples:
        link.rtt_hint_s = machine.rtt.srtt
    if machine.error is not None:
        raise machine.error


@dataclasses.dataclass(frozen=True, slots=True)
class UploadReport:
    """What an upload took.

    Attributes
    ----------
    count : int
        Items on the vehicle (verified).
    duration_s : float
        Upload + verify, wall time.
    upload_s, verify_s : float
        The two phases.
    attempts : int
        Whole upload attempts (a failed verify triggers one more).
    stats : dict
        Counters of the last upload machine (sent, retransmits, nacks, restarts).
    ack : MissionResult or None
        Final MISSION_ACK of the upload (``None`` if lost).
    """

    count: int
    duration_s: float
    upload_s: float
    verify_s: float
    attempts: int
    stats: dict
    ack: MissionResult | None


#: Commands whose x/y/z ArduPilot keeps (``AP_Mission::stored_in_location``); every other
#: command reads back with x = y = z = 0 (DIGICAM 202/203 keep theirs as integers).
AP_LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 189, 191, 201,
                                  84, 85, 94, 5000, 5001, 5002, 5003, 5004, 5100})
_AP_PLAIN_FRAME = {5: 0, 6: 3, 11: 10}


def _param_as_stored(sent: float, got: float) -> bool:
    """Could ``got`` be what ArduPilot stored for ``sent``?

    ``AP_Mission`` keeps only the params a command uses, many as 8/16-bit integers
    (NAV_WAYPOINT keeps param1 only, as uint16); dropped params read back as 0, and some
    come back as a direction flag of +-1 (NAV_LAND param4, LOITER_TIME param3).
    """
    if math.isnan(sent) or math.isnan(got):
        return math.isnan(got) or got == 0.0        # NaN ("unchanged") may come back as 0
    if math.isclose(sent, got, rel_tol=1e-4, abs_tol=1e-4) or got == 0.0:
        return True
    if abs(got) == 1.0 and (got < 0) == (sent < 0):
        return True                                 # direction-only flags (LAND p4, LOITER p3)
    return got == float(int(sent))


def ardupilot_item_matches(sent: MissionItem, got: MissionItem) -> bool:
    """Does the read-back ``got`` show that ``sent`` was stored, given AP_Mission's storage?

    Stricter checks (seq, command, position within 1.5e-7 deg, altitude within the 1 cm that
    AP_Mission keeps, frame up to the _INT variants) for what ArduPilot stores exactly;
    params as :func:`_param_as_stored`; x/y/z and frame are not compared for commands that
    ArduPilot does not store a location for.
    """
    if sent.seq != got.seq or sent.command != got.command:
        return False
    if sent.seq == 0 and sent.mission_type == MissionType.MISSION:
        return True                                 # home: the vehicle's own position
    params = zip((sent.param1, sent.param2, sent.param3, sent.param4),
                 (got.param1, got.param2, got.param3, got.param4))
    if not all(_param_as_stored(a, b) for a, b in params):
        return False
    if sent.command not in AP_LOCATION_COMMANDS:
        return True
    if _AP_PLAIN_FRAME.get(sent.frame, sent.frame) != _AP_PLAIN_FRAME.get(got.frame, got.frame):
        return False
    return (abs(sent.x - got.x) <= 1.5e-7 and abs(sent.y - got.y) <= 1.5e-7
            and abs(sent.z - got.z) <= 0.0105)


def _first_mismatch(sent: Sequence[MissionItem], got: Sequence[MissionItem],
                    compare_home: bool, ardupilot: bool = True) -> int | None:
    for a, b in zip(sent, got):
        if items_equal(a, b, compare_home=compare_home):
            continue
        if not (ardupilot and ardupilot_item_matches(a, b)):
            return a.seq
    if len(sent) != len(got):
        return min(len(sent), len(got))
    return None


async def upload(link: MavLink, target_system: int, items: Sequence[MissionItem], *,
                 target_component: int = 1, mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams(), verify: bool = True,
                 attempts: int = 2, ardupilot: bool = True) -> UploadReport:
    """Upload ``items`` and verify them by download.

    Parameters
    ----------
    link : MavLink
        An open link.
    target_system, target_component : int
        The vehicle.
    items : sequence of MissionItem
        Seq 0..n-1; for MISSION seq 0 is the home placeholder.
    mission_type : MissionType
        MISSION, FENCE or RALLY.
    params : TransferParams
        Timers.
    verify : bool
        Read the mission back and compare (default; only skip it for diagnostics).
    attempts : int
        Whole uploads to try when the read-back differs.
    ardupilot : bool
        The vehicle runs ArduPilot: accept a read-back that differs only as AP_Mission's
        storage changes items (:func:`ardupilot_item_matches`); otherwise compare exactly.

    Returns
    -------
    UploadReport

    Raises
    ------
    MissionTransferError
        Rejected (``result`` = MAV_MISSION_RESULT, ``phase``, ``item_seq``).
    MissionTransferTimeout
        The vehicle stopped answering.
    MissionVerifyError
        The read-back differs after every attempt.
    """
    compare_home = int(mission_type) != MissionType.MISSION
    t0 = time.monotonic()
    last: MissionTransferError | None = None
    for attempt in range(1, attempts + 1):
        up = UploadMachine(items, target_system=target_system,
                           target_component=target_component, mission_type=mission_type,
                           params=params)
        try:
            await run_machine(link, up)
        except MissionTransferError:
            if not up.maybe_complete:
                raise
        t_up = time.monotonic()
        if not verify:
            return UploadReport(len(items), t_up - t0, t_up - t0, 0.0, attempt, up.stats,
                                up.ack_result)
        got = await download(link, target_system, target_component=target_component,
                             mission_type=mission_type, params=params)
        bad = _first_mismatch(up.items, got, compare_home, ardupilot)
        t_end = time.monotonic()
        if bad is None:
            logger.info("upload: %d items verified in %.2f s (%s)", len(items), t_end - t0,
                        up.stats)
            return UploadReport(len(items), t_end - t0, t_up - t0, t_end - t_up, attempt,
                                up.stats, up.ack_result)
        last = MissionVerifyError(up.ack_result, "verify", bad,
                                  f"read back {len(got)} items, sent {len(items)}")
        logger.warning("upload attempt %d: %s", attempt, last)
    assert last is not None
    raise last


async def download(link: MavLink, target_system: int, *, target_component: int = 1,
                   mission_type: int = MissionType.MISSION,
                   params: TransferParams = TransferParams()) -> list[MissionItem]:
    """Download the vehicle's mission (or fence/rally) items, seq 0..n-1."""
    m = DownloadMachine(target_system=target_system, target_component=target_component,
                        mission_type=mission_type, params=params)
    await run_machine(link, m)
    return m.items


async def clear(link: MavLink, target_system: int, *, target_component: int = 1,
                mission_type: int = MissionType.MISSION,
                params: TransferParams = TransferParams(), timeout_s: float = 5.0) -> None:
    """Clear the vehicle's items with MISSION_CLEAR_ALL (confirmed by MISSION_ACK)."""
    m = ClearMachine(target_system=target_system, target_component=target_component,
                     mission_type=mission_type, params=params, timeout_s=timeout_s)
    await run_machine(link, m)
