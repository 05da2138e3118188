"""The download and clear machines.

:class:`DownloadMachine`: MISSION_REQUEST_LIST -> MISSION_COUNT -> pipelined
MISSION_REQUEST_INTs with resends -> MISSION_ACK. :class:`ClearMachine`: MISSION_CLEAR_ALL,
resent until the vehicle's MISSION_ACK.
"""

from __future__ import annotations

import logging

from autopilot_bridge.codec import Message, message, msg_to_item
from autopilot_bridge.errors import MissionTransferError, MissionTransferTimeout
from autopilot_bridge.mission_transfer.machine import TransferParams, _Machine
from autopilot_bridge.types import MissionItem, MissionResult, MissionType

logger = logging.getLogger(__name__)


class DownloadMachine(_Machine):
    """Client side of MISSION_REQUEST_LIST -> MISSION_COUNT -> MISSION_REQUEST_INT* -> ACK.

    Requests up to ``params.window`` items at once (selective repeat), resending requests
    that got no answer within the adaptive timeout. ``items`` holds the result when done.
    """

    def __init__(self, *, target_system: int, target_component: int = 1,
                 mission_type: int = MissionType.MISSION,
                 params: TransferParams = TransferParams()):  # noqa: B008 (frozen)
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
                 params: TransferParams = TransferParams(), timeout_s: float = 5.0):  # noqa: B008 (frozen)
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
