"""Fly a mission file with plain pymavlink (for ``python -m sitl camera --mission FILE``).

ArduPilot's own recipe (autotest): once the start-up is over, upload with MISSION_COUNT / MISSION_REQUEST(_INT) /
MISSION_ITEM_INT, wait for a 3-D fix, arm in LOITER (copter) or HOLD (rover), switch to AUTO;
a copter on the ground also needs throttle above zero (RC3 override 1500) to start the
takeoff. Only what a camera run needs, so no GCS is required to get pictures of a world.
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time
from collections.abc import Iterator
from typing import Any

__all__ = ["COPTER_MODES", "ROVER_MODES", "WplItem", "parse_wpl_rows", "read_wpl_items", "start_mission", "throttle_up"]

logger = logging.getLogger(__name__)

COPTER_MODES = {"LOITER": 5, "AUTO": 3}
ROVER_MODES = {"HOLD": 4, "AUTO": 10}
GROUND_TYPES = {10, 11}  # MAV_TYPE_GROUND_ROVER, MAV_TYPE_SURFACE_BOAT


@dataclasses.dataclass(frozen=True)
class WplItem:
    """One line of a QGC WPL 110 file."""

    seq: int
    current: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    x: float
    y: float
    z: float
    autocontinue: int


def parse_wpl_rows(p: pathlib.Path, lines: list[str]) -> Iterator[tuple[int, WplItem]]:
    """Yield ``(line number, item)`` for the rows after a QGC WPL 110 header; errors name the line."""
    for no, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) < 12:
            raise ValueError(f"{p}: line {no}: expected 12 fields, got {len(f)}")
        try:
            yield no, WplItem(int(f[0]), int(f[1]), int(f[2]), int(f[3]),
                              (float(f[4]), float(f[5]), float(f[6]), float(f[7])),
                              float(f[8]), float(f[9]), float(f[10]), int(float(f[11])))
        except ValueError:
            raise ValueError(f"{p}: line {no}: bad number in {line.strip()!r}") from None


def read_wpl_items(path: str | pathlib.Path) -> list[WplItem]:
    """Read every item of a QGC WPL 110 file (seq 0 = home); errors name the file and line."""
    p = pathlib.Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read mission: {exc.strerror}") from None
    if not lines or not lines[0].startswith("QGC WPL"):
        raise ValueError(f"{p}: line 1: expected 'QGC WPL 110' header")
    items = []
    for no, item in parse_wpl_rows(p, lines):
        if item.seq != len(items):
            raise ValueError(f"{p}: line {no}: seq {item.seq}, expected {len(items)}")
        items.append(item)
    if len(items) < 2:
        raise ValueError(f"{p}: mission needs home and at least one item")
    return items


def _recv(conn: Any, types: list[str], sysid: int, timeout_s: float) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=0.3)
        if msg is not None and msg.get_srcSystem() == sysid:
            return msg
    raise RuntimeError(f"no {'/'.join(types)} from system {sysid} within {timeout_s:.0f} s")


def _wait_started(conn: Any, sysid: int, timeout_s: float) -> None:
    """Wait for a HEARTBEAT past ArduPilot's start-up (``init_ardupilot``): before it a
    MISSION_COUNT gets NO_SPACE ("Only 0 items are supported") and a mode set is replaced by
    INITIAL_MODE. The copter says MAV_STATE_BOOT (1) then, the rover is in INITIALISING (16)."""
    deadline = time.monotonic() + timeout_s
    while True:
        hb = _recv(conn, ["HEARTBEAT"], sysid, max(0.5, deadline - time.monotonic()))
        if hb.get_srcComponent() != 1:
            continue
        rover = hb.type in GROUND_TYPES
        if hb.system_status != 1 and not (rover and hb.custom_mode == 16):
            return
        if time.monotonic() > deadline:
            raise RuntimeError("the vehicle did not finish its start-up")


def _upload(conn: Any, sysid: int, compid: int, items: list[WplItem]) -> None:
    conn.mav.mission_count_send(sysid, compid, len(items), 0)
    while True:
        msg = _recv(conn, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], sysid, 10.0)
        if msg.get_type() == "MISSION_ACK":
            if msg.type != 0:
                raise RuntimeError(f"mission upload refused (MISSION_ACK type {msg.type})")
            return
        if not 0 <= msg.seq < len(items):
            continue
        it = items[msg.seq]
        conn.mav.mission_item_int_send(sysid, compid, it.seq, it.frame, it.command, 0, it.autocontinue,
                                       *it.params, round(it.x * 1e7), round(it.y * 1e7), it.z, 0)


def _command(conn: Any, sysid: int, compid: int, cmd: int, *params: float) -> int:
    conn.mav.command_long_send(sysid, compid, cmd, 0, *params, *[0.0] * (7 - len(params)))
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        ack = _recv(conn, ["COMMAND_ACK"], sysid, 5.0)
        if ack.command == cmd:
            return int(ack.result)
    return -1


def start_mission(conn: Any, sysid: int, compid: int, vehicle_type: int, items: list[WplItem], *,
                  timeout_s: float = 60.0) -> None:
    """Upload ``items``, arm and switch to AUTO (raises RuntimeError saying which step failed)."""
    conn.mav.request_data_stream_send(sysid, compid, 0, 4, 1)
    _wait_started(conn, sysid, timeout_s)
    _upload(conn, sysid, compid, items)
    logger.info("camera: mission of %d items uploaded", len(items))
    deadline = time.monotonic() + timeout_s
    while _recv(conn, ["GPS_RAW_INT"], sysid, timeout_s).fix_type < 3:
        if time.monotonic() > deadline:
            raise RuntimeError("no 3-D GPS fix")
    rover = vehicle_type in GROUND_TYPES
    modes = ROVER_MODES if rover else COPTER_MODES
    if _command(conn, sysid, compid, 176, 1, modes["HOLD" if rover else "LOITER"]) != 0:
        raise RuntimeError("vehicle refused the arming mode")
    while _command(conn, sysid, compid, 400, 1) != 0:  # pre-arm checks may need a moment
        if time.monotonic() > deadline:
            raise RuntimeError("vehicle did not arm")
        time.sleep(0.5)
    if _command(conn, sysid, compid, 176, 1, modes["AUTO"]) != 0:
        raise RuntimeError("vehicle refused AUTO")
    logger.info("camera: armed, AUTO")


def throttle_up(conn: Any, sysid: int, compid: int) -> None:
    """Hold RC3 at mid-stick (a copter's AUTO takeoff from the ground needs throttle)."""
    conn.mav.rc_channels_override_send(sysid, compid, 0, 0, 1500, 0, 0, 0, 0, 0)
