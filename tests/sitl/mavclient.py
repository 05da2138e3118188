"""A plain pymavlink (``mavutil``) client used by the sitl tests, written as a GCS script would be.

It deliberately knows nothing about ``sitl`` internals: it speaks MAVLink over
TCP to the simulator subprocess, exactly as it would to ``arducopter``.
"""

from __future__ import annotations

import math
import time
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import (
    ardupilotmega as mavlink,  # mavutil switches to MAVLink2 on the first v2 frame
)

CMAC = (-35.363261, 149.165230, 584.0)


MAV_STATE_BOOT, ROVER_INITIALISING = 1, 16


def booting(hb: Any) -> bool:
    """A HEARTBEAT sent during ``init_ardupilot``: the copter reports MAV_STATE_BOOT (until
    ``land_complete`` is set at its end), the rover is in mode INITIALISING (16)."""
    rover = hb.type in (mavlink.MAV_TYPE_GROUND_ROVER, mavlink.MAV_TYPE_SURFACE_BOAT)
    return hb.system_status == MAV_STATE_BOOT or (rover and hb.custom_mode == ROVER_INITIALISING)


def connect(url: str, *, sysid: int = 255, compid: int = 190, timeout: float = 15.0,
            after_boot: bool = True) -> Any:
    """Open ``url`` (``tcp:HOST:PORT``) and wait for the vehicle's HEARTBEAT.

    With ``after_boot`` (as a GCS script must, after the vehicle starts) also wait until
    the HEARTBEAT no longer says the start-up is running (:func:`booting`): before that
    ArduPilot answers already, but a MISSION_COUNT gets NO_SPACE ("Only 0 items are
    supported") and a mode set is replaced by INITIAL_MODE at the end.
    """
    deadline = time.monotonic() + timeout
    while True:
        try:
            conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                              autoreconnect=False)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)
    hb = conn.wait_heartbeat(timeout=timeout)
    assert hb is not None, f"no HEARTBEAT from {url}"
    conn.target_component = 1
    if after_boot:
        wait(conn, "HEARTBEAT", lambda m: m.get_srcComponent() == 1 and not booting(m), timeout)
    return conn


def wait_closed(conn: Any, timeout: float = 15.0) -> None:
    """Read until the vehicle closes the TCP connection, then close ours.

    A SITL reboot re-executes the process (``HAL_SITL::actually_reboot``); the accepted
    socket is ``FD_CLOEXEC``, so the GCS sees EOF, and the new process waits for a client on
    SERIAL0 again before it boots.
    """
    sock = conn.port
    sock.settimeout(0.2)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            try:
                if not sock.recv(65536):
                    return
            except TimeoutError:
                continue
            except OSError:
                return
        raise AssertionError(f"the vehicle kept the connection open for {timeout} s")
    finally:
        conn.close()


def wait(conn: Any, types: str | list[str], pred: Any = None, timeout: float = 10.0) -> Any:
    """Return the first message of ``types`` satisfying ``pred``; fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None and (pred is None or pred(msg)):
            return msg
    raise AssertionError(f"no {types} (matching) within {timeout} s")


def wait_with_texts(conn: Any, types: str | list[str], pred: Any = None,
                    timeout: float = 10.0) -> tuple[Any, list[str]]:
    """Like :func:`wait`, and also return the STATUSTEXTs that came before the message.

    ArduPilot sends a handler's texts as it makes them (``GCS::send_textv`` services the
    statustext queue at once), so an arming refusal's "Arm: ..." arrive *before* the
    COMMAND_ACK and "Mission upload timeout" before the MISSION_ACK.
    """
    want = [types] if isinstance(types, str) else list(types)
    texts: list[str] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=[*want, "STATUSTEXT"], blocking=True,
                              timeout=max(0.01, deadline - time.monotonic()))
        if msg is None:
            continue
        if msg.get_type() in want and (pred is None or pred(msg)):
            return msg, texts
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
    raise AssertionError(f"no {types} (matching) within {timeout} s; texts {texts[-5:]}")


def collect(conn: Any, types: str | list[str], duration: float) -> list[Any]:
    """Return every message of ``types`` received during ``duration`` wall seconds."""
    out = []
    deadline = time.monotonic() + duration
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=types, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None:
            out.append(msg)
    return out


def request_streams(conn: Any, rate_hz: int = 10) -> None:
    """REQUEST_DATA_STREAM(ALL) as MAVProxy does on connect."""
    conn.mav.request_data_stream_send(conn.target_system, 1, mavlink.MAV_DATA_STREAM_ALL, rate_hz, 1)


EKF_POS_HORIZ_ABS, EKF_CONST_POS_MODE = 16, 128


def ekf_has_position(m: Any) -> bool:
    """EKF_STATUS_REPORT: absolute horizontal position, not in constant-position mode."""
    return bool(m.flags & EKF_POS_HORIZ_ABS) and not m.flags & EKF_CONST_POS_MODE


EKF_PRED_POS_HORIZ_ABS = 512


def ekf_position_ok_disarmed(m: Any) -> bool:
    """What ``Rover::ekf_position_ok`` / ``Copter::ekf_has_absolute_position`` accept while
    disarmed: an absolute or a *predicted* absolute horizontal position."""
    return bool(m.flags & (EKF_POS_HORIZ_ABS | EKF_PRED_POS_HORIZ_ABS))


def wait_fix(conn: Any, timeout: float = 40.0) -> Any:
    """Wait until the vehicle can navigate, as a GCS must after a boot: a 3-D GPS fix, the
    EKF using it (EKF_STATUS_REPORT), home set (HOME_POSITION); return a GLOBAL_POSITION_INT.

    ``timeout`` is wall seconds; ArduPilot's EKF3 needs 10+ simulated s of good GPS.
    """
    for msgid in (193, 242):  # EKF_STATUS_REPORT, HOME_POSITION at 2 Hz
        conn.mav.command_long_send(conn.target_system, 1, 511, 0, msgid, 500000, 0, 0, 0, 0, 0)
    wait(conn, "GPS_RAW_INT", lambda m: m.fix_type >= 3, timeout)
    wait(conn, "EKF_STATUS_REPORT", ekf_has_position, timeout)
    wait(conn, "HOME_POSITION", None, timeout)
    return wait(conn, "GLOBAL_POSITION_INT", lambda m: m.lat != 0, timeout)


def arm_when_ready(conn: Any, timeout: float = 40.0) -> list[str]:
    """Send MAV_CMD_COMPONENT_ARM_DISARM until accepted; return the refusal texts seen."""
    deadline = time.monotonic() + timeout
    texts: list[str] = []
    while time.monotonic() < deadline:
        conn.mav.command_long_send(conn.target_system, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = wait(conn, "COMMAND_ACK", lambda m: m.command == 400, 5.0)
        if ack.result == 0:
            return texts
        texts += [m.text for m in collect(conn, "STATUSTEXT", 0.3)]
    raise AssertionError(f"not armed within {timeout} s; texts {texts[-5:]}")


def command(conn: Any, cmd: int, *params: float, timeout: float = 5.0) -> int:
    """Send COMMAND_LONG and return the COMMAND_ACK result."""
    return command_texts(conn, cmd, *params, timeout=timeout, after=0.0)[0]


def command_texts(conn: Any, cmd: int, *params: float, timeout: float = 5.0,
                  after: float = 0.3) -> tuple[int, list[str]]:
    """Send COMMAND_LONG; return the COMMAND_ACK result and the STATUSTEXTs around it: those
    before the ACK (ArduPilot sends them first) and those within ``after`` wall seconds."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(conn.target_system, 1, cmd, 0, *p)
    ack, texts = wait_with_texts(conn, "COMMAND_ACK", lambda m: m.command == cmd, timeout)
    if after > 0:
        texts += [m.text for m in collect(conn, "STATUSTEXT", after)]
    return ack.result, texts


def set_mode(conn: Any, custom_mode: int) -> int:
    """MAV_CMD_DO_SET_MODE with CUSTOM_MODE_ENABLED; returns the result."""
    return command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, custom_mode)


def item_int(conn: Any, seq: int, cmd: int, frame: int, p1: float = 0, p2: float = 0, p3: float = 0,
             p4: float = 0, lat: float = 0.0, lon: float = 0.0, alt: float = 0.0,
             mission_type: int = 0) -> Any:
    """A MISSION_ITEM_INT for ``conn``'s target."""
    return mavlink.MAVLink_mission_item_int_message(
        conn.target_system, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4, int(round(lat * 1e7)),
        int(round(lon * 1e7)), alt, mission_type)


def upload(conn: Any, items: list[Any], *, mission_type: int = 0, timeout: float = 20.0) -> int:
    """Upload driven by the vehicle's requests (MISSION_REQUEST or _INT); return the ACK type."""
    conn.mav.mission_count_send(conn.target_system, 1, len(items), mission_type)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = wait(conn, ["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                   lambda m: getattr(m, "mission_type", 0) == mission_type, deadline - time.monotonic())
        if msg.get_type() == "MISSION_ACK":
            if msg.type == 13:  # MAV_MISSION_INVALID_SEQUENCE: our late answer to a request it has re-sent;
                continue        # ArduPilot says so and goes on waiting for the item it asked for
            return msg.type
        conn.mav.send(items[msg.seq])
    raise AssertionError("upload did not finish")


def download(conn: Any, *, mission_type: int = 0, timeout: float = 10.0) -> list[Any]:
    """Download with MISSION_REQUEST_LIST / MISSION_REQUEST_INT; sends the final ACK."""
    conn.mav.mission_request_list_send(conn.target_system, 1, mission_type)
    count = wait(conn, "MISSION_COUNT", None, timeout).count
    items = []
    for seq in range(count):
        conn.mav.mission_request_int_send(conn.target_system, 1, seq, mission_type)
        items.append(wait(conn, "MISSION_ITEM_INT", lambda m, s=seq: m.seq == s, timeout))
    conn.mav.mission_ack_send(conn.target_system, 1, 0, mission_type)
    return items


def distance_m(lat1: float, lon1: float, lat2: float, lon2: float) -> float:
    """Equirectangular distance (fine at survey scales)."""
    dn = math.radians(lat2 - lat1) * 6378137.0
    de = math.radians(lon2 - lon1) * 6378137.0 * math.cos(math.radians((lat1 + lat2) / 2))
    return math.hypot(dn, de)


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Move a location by metres north/east (spherical approximation)."""
    dlat = math.degrees(north_m / 6378137.0)
    dlon = math.degrees(east_m / (6378137.0 * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon
