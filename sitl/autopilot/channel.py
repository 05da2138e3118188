"""Per-link state of the simulated autopilot, its message streams and the parameter protocol.

:class:`Channel` is ArduPilot's ``GCS_MAVLINK`` channel (stream intervals from ``SRn_*``,
the queue of a PARAM_REQUEST_LIST). :class:`ChannelServices` holds the
:class:`~sitl.autopilot.Autopilot` methods that serve them: the stream scheduler,
REQUEST_DATA_STREAM, PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET, and
MAV_CMD_REQUEST_MESSAGE / SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.params import ParamTable
from sitl.autopilot.telemetry import MSG_STREAM, STREAMS

logger = logging.getLogger(__name__)

SEV_WARNING, SEV_INFO = 4, 6
PARAMS_PER_STEP = 20
HEARTBEAT_INTERVAL_S = 1.0
VERSION_TEXT = {"copter": "ArduCopter V4.5.7 (sitl.py)", "rover": "ArduRover V4.5.7 (sitl.py)"}


class Channel:
    """Per-link state: ArduPilot's GCS_MAVLINK channel (stream intervals, param queue)."""

    def __init__(self, index: int, params: ParamTable) -> None:
        self.index = index
        self.params = params
        self.active = False
        self.intervals: dict[int, float] = {}
        self.next_due: dict[int, float] = {}
        self.param_queue: deque[int] = deque()
        self.init_intervals()

    def stream_rate(self, stream_id: int) -> float:
        """Rate (Hz) of a stream from ``SRn_*``."""
        suffix = STREAMS[stream_id][0]
        name = f"SR{min(self.index, 3)}_{suffix}"
        return self.params.get(name) if name in self.params else 0.0

    def default_interval(self, msgid: int) -> float:
        """Default interval (s) of a message; 0 = not sent."""
        if msgid == 0:
            return HEARTBEAT_INTERVAL_S
        sid = MSG_STREAM.get(msgid)
        if sid is None:
            return 0.0
        rate = self.stream_rate(sid)
        return 1.0 / rate if rate > 0 else 0.0

    def init_intervals(self) -> None:
        """Reset every message interval to its stream default (boot)."""
        self.intervals = {0: HEARTBEAT_INTERVAL_S}
        for mid in MSG_STREAM:
            self.intervals[mid] = self.default_interval(mid)
        self.next_due.clear()

    def set_stream(self, stream_id: int, rate_hz: float) -> None:
        """REQUEST_DATA_STREAM for one stream: store SRn_* and reset its messages' intervals."""
        suffix = STREAMS[stream_id][0]
        self.params.set_internal(f"SR{min(self.index, 3)}_{suffix}", rate_hz)
        for mid in STREAMS[stream_id][1]:
            self.intervals[mid] = 1.0 / rate_hz if rate_hz > 0 else 0.0
            self.next_due.pop(mid, None)


class ChannelServices:
    """Streams and parameters of :class:`~sitl.autopilot.Autopilot` (mixed into it).

    Uses the autopilot's ``params``, ``channels``, ``kind``, ``sim``, ``telemetry``,
    ``send`` and ``send_text_chan``.
    """

    def _streams(self) -> None:
        t = self.sim.time_boot_s
        cache: dict[int, Any] = {}
        for ch in self.channels:
            if not ch.active:
                continue
            for mid, interval in ch.intervals.items():
                if interval <= 0:
                    continue
                due = ch.next_due.get(mid)
                if due is not None and t < due:
                    continue
                ch.next_due[mid] = t + interval if due is None or t - due > interval else due + interval
                if mid not in cache:
                    cache[mid] = self.telemetry.build(mid)
                if cache[mid] is not None:
                    self.send(ch.index, cache[mid])
            for _ in range(min(PARAMS_PER_STEP, len(ch.param_queue))):
                self._send_param(ch.index, ch.param_queue.popleft())

    def set_channel_active(self, chan: int, active: bool) -> None:
        """Mark a channel connected (streams run only on connected channels)."""
        ch = self.channels[chan]
        if active and not ch.active:
            ch.next_due.clear()
        ch.active = active
        if not active:
            ch.param_queue.clear()

    # ------------------------------------------------------------------ streams
    def _request_data_stream(self, msg: Any, chan: int) -> None:
        if msg.start_stop == 0:
            rate = 0.0
        elif msg.start_stop == 1:
            rate = float(msg.req_message_rate)
        else:
            return
        ch = self.channels[chan]
        sid = int(msg.req_stream_id)
        if sid == 0:
            for s in STREAMS:
                ch.set_stream(s, rate)
        elif sid in STREAMS:
            ch.set_stream(sid, rate)

    # ------------------------------------------------------------------ params
    def _param_msg(self, index: int) -> Any | None:
        p = self.params.by_index(index)
        if p is None:
            return None
        return mavlink.MAVLink_param_value_message(p.name.encode(), p.value, p.ptype,
                                                   len(self.params.visible()), index)

    def _send_param(self, chan: int | None, index: int) -> None:
        msg = self._param_msg(index)
        if msg is not None:
            self.send(chan, msg)

    def _param_request_list(self, msg: Any, chan: int) -> None:
        self.send_text_chan(SEV_INFO, VERSION_TEXT[self.kind], chan)
        ch = self.channels[chan]
        ch.param_queue.clear()
        ch.param_queue.extend(range(len(self.params.visible())))

    def _param_request_read(self, msg: Any, chan: int) -> None:
        idx = int(msg.param_index)
        if idx < 0:
            name = _decode_name(msg.param_id)
            found = self.params.lookup(name)
            if found is None:
                return
            idx = found[0]
        self._send_param(chan, idx)

    def _param_set(self, msg: Any, chan: int) -> None:
        name = _decode_name(msg.param_id)
        value = float(msg.param_value)
        if not math.isfinite(value):
            return
        p = self.params.set(name, value)
        if p is None:
            if name in ("MIS_TOTAL", "STAT_BOOTCNT"):
                self.send_text_chan(SEV_WARNING, f"Param write denied ({name})", chan)
            return
        if name == "SIM_SPEEDUP":
            logger.info("SIM_SPEEDUP set to %s", p.value)
        found = self.params.lookup(name)
        if found is not None:
            self._send_param(None, found[0])

    # ------------------------------------------------------------------ misc
    def request_message(self, chan: int, msgid: int, param2: float = 0.0) -> bool:
        """Send one message on request (MAV_CMD_REQUEST_MESSAGE); False if unknown."""
        if msgid == 22:  # PARAM_VALUE by index
            self._send_param(chan, int(param2))
            return True
        if msgid == 39 or msgid == 73:
            return False
        msg = self.telemetry.build(msgid)
        if msgid not in self.telemetry.builders:
            return False
        if msg is not None:
            self.send(chan, msg)
        return True

    def set_message_interval(self, chan: int, msgid: int, interval_us: float) -> bool:
        """MAV_CMD_SET_MESSAGE_INTERVAL (``GCS_MAVLINK::set_message_interval``)."""
        if msgid not in self.telemetry.builders:
            self.send_text_chan(SEV_INFO, f"No ap_message for mavlink id ({msgid})", chan)
            return False
        ch = self.channels[chan]
        if interval_us == -1:
            interval = 0.0
        elif interval_us == 0:
            interval = ch.default_interval(msgid)
        elif interval_us < 1000:
            interval = 0.001
        elif interval_us > 60e6:
            interval = 60.0
        else:
            interval = interval_us / 1e6
        ch.intervals[msgid] = interval
        ch.next_due.pop(msgid, None)
        return True

    def message_interval_us(self, chan: int, msgid: int) -> int:
        """Current interval (µs) of a message on a channel (-1 if off)."""
        iv = self.channels[chan].intervals.get(msgid, 0.0)
        return int(iv * 1e6) if iv > 0 else -1


def _decode_name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\0", 1)[0].strip().upper()
