"""Another ground station on a vehicle's second port (pymavlink, its own sysid), for fault tests.

::

    with SecondGcs(rover.url_serial1, target_system=2) as other:
        other.reboot(force=True)                 # MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (armed: force magic)
        other.stall_upload(10.0)                 # MISSION_COUNT, then never answer, for 10 s
        other.upload([(lat, lon), ...])          # a whole mission of its own (NAV_WAYPOINTs)

Blocking calls (use them from the test thread, not inside an event loop).
"""

from __future__ import annotations

import contextlib
import dataclasses
import threading
import time
from collections.abc import Sequence
from typing import Self

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot.commands import FORCE_REBOOT_MAGIC  # ArduPilot's param6: reboot while armed

MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN = 246
MISSION_ACCEPTED, MISSION_OPERATION_CANCELLED = 0, 15


@dataclasses.dataclass
class StallReport:
    """What a stalled upload saw: MISSION_REQUESTs ignored, timeouts (CANCELLED) and restarts."""

    requests_ignored: int = 0
    cancelled: int = 0
    counts_sent: int = 0


class SecondGcs:
    """A pymavlink connection with its own sysid to ``url`` (``tcp:HOST:PORT``)."""

    def __init__(self, url: str, *, target_system: int, sysid: int = 250, compid: int = 190,
                 timeout_s: float = 15.0):
        self.target = target_system
        self.m = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                            autoreconnect=False)
        if self.m.wait_heartbeat(timeout=timeout_s) is None:
            self.close()
            raise TimeoutError(f"second GCS: no HEARTBEAT on {url} in {timeout_s:.0f} s")

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.m.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _recv(self, types: Sequence[str], until: float):
        left = until - time.monotonic()
        if left <= 0:
            return None
        return self.m.recv_match(type=list(types), blocking=True, timeout=min(left, 0.5))

    def reboot(self, *, force: bool = True, tries: int = 5) -> int:
        """Send MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 1: reboot the autopilot); the ACK result."""
        for _ in range(tries):
            self.m.mav.command_long_send(self.target, 1, MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0, 1, 0, 0, 0, 0,
                                         FORCE_REBOOT_MAGIC if force else 0, 0)
            until = time.monotonic() + 1.0
            while time.monotonic() < until:
                msg = self._recv(["COMMAND_ACK"], until)
                if msg is not None and msg.command == MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
                    return int(msg.result)
        raise TimeoutError("second GCS: no COMMAND_ACK to the reboot")

    def stall_upload(self, seconds: float, *, count: int = 10, stop: threading.Event | None = None) -> StallReport:
        """Start an upload of ``count`` items and never send one, for ``seconds`` (or until ``stop``).

        The vehicle times the upload out after 8 s of its own time without an item
        (MAV_MISSION_OPERATION_CANCELLED); the upload is started again at once until the end,
        so the vehicle stays busy with this GCS the whole time.
        """
        rep = StallReport()
        end = time.monotonic() + seconds
        self._send_count(count)
        rep.counts_sent += 1
        while time.monotonic() < end and not (stop is not None and stop.is_set()):
            msg = self._recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], end)
            if msg is None:
                continue
            if msg.get_type() == "MISSION_ACK":
                rep.cancelled += int(msg.type == MISSION_OPERATION_CANCELLED)
                self._send_count(count)
                rep.counts_sent += 1
            else:
                rep.requests_ignored += 1
        return rep

    def _send_count(self, count: int) -> None:
        self.m.mav.mission_count_send(self.target, 1, count, mavlink.MAV_MISSION_TYPE_MISSION)

    def upload(self, waypoints_latlon: Sequence[tuple[float, float]], *, alt_m: float = 0.0,
               timeout_s: float = 20.0) -> int:
        """Upload home + one NAV_WAYPOINT per point (as a planner would); the final MISSION_ACK type."""
        items = [(0.0, 0.0)] + list(waypoints_latlon)
        end = time.monotonic() + timeout_s
        self._send_count(len(items))
        last_sent = time.monotonic()
        while time.monotonic() < end:
            msg = self._recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], end)
            if msg is None:
                if time.monotonic() - last_sent > 2.0:
                    self._send_count(len(items))
                    last_sent = time.monotonic()
                continue
            if msg.get_type() == "MISSION_ACK":
                return int(msg.type)
            seq = int(msg.seq)
            if 0 <= seq < len(items):
                lat, lon = items[seq]
                self.m.mav.mission_item_int_send(
                    self.target, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT,
                    0, 1, 0, 0, 0, 0, round(lat * 1e7), round(lon * 1e7), alt_m,
                    mavlink.MAV_MISSION_TYPE_MISSION)
                last_sent = time.monotonic()
        raise TimeoutError("second GCS: mission upload not acknowledged")
