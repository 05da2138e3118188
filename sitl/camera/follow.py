"""Follow CAMERA_FEEDBACK on any MAVLink link and take a picture per event.

Works against real ArduPilot SITL (e.g. its second port ``tcp:127.0.0.1:5762``) and against
``python -m sitl copter``. This is a stand-alone tool (not the GCS daemon), so it uses
pymavlink's ``mavutil`` directly. It:

- waits for the first autopilot HEARTBEAT and only follows that system;
- asks for GLOBAL_POSITION_INT and ATTITUDE at 5 Hz (SET_MESSAGE_INTERVAL) and keeps the
  latest of each as context (used when a CAMERA_FEEDBACK has no position, lat = lng = 0);
- sends its own HEARTBEAT (MAV_TYPE_CAMERA) once a second;
- writes one image per distinct ``img_idx`` (duplicates from a lossy link are ignored).
"""

from __future__ import annotations

import contextlib
import logging
import pathlib
import sys
import threading
import time
from typing import Any

from sitl.camera.camera import CaptureEvent, TriggeredCamera
from sitl.camera.fly import GROUND_TYPES, WplItem, start_mission, throttle_up
from sitl.camera.model import CameraModel

__all__ = ["event_from_feedback", "follow"]

logger = logging.getLogger(__name__)

CONTEXT_TYPES = ("GLOBAL_POSITION_INT", "ATTITUDE")


def event_from_feedback(fb: Any, position: Any | None = None, attitude: Any | None = None) -> CaptureEvent:
    """Turn a CAMERA_FEEDBACK (plus optional latest GLOBAL_POSITION_INT / ATTITUDE) into an event."""
    lat, lon = fb.lat / 1e7, fb.lng / 1e7
    alt_msl, alt_rel = float(fb.alt_msl), float(fb.alt_rel)
    if lat == 0.0 and lon == 0.0 and position is not None:
        lat, lon = position.lat / 1e7, position.lon / 1e7
        alt_msl, alt_rel = position.alt / 1000.0, position.relative_alt / 1000.0
    roll, pitch, yaw = float(fb.roll), float(fb.pitch), float(fb.yaw)
    if roll == pitch == yaw == 0.0 and attitude is not None:
        import math

        roll, pitch, yaw = (math.degrees(v) for v in (attitude.roll, attitude.pitch, attitude.yaw))
    return CaptureEvent(int(fb.img_idx), int(fb.time_usec), lat, lon, alt_msl, alt_rel, roll,
                        pitch, yaw % 360.0)


def _connect(link: str, timeout_s: float):
    from pymavlink import mavutil

    with contextlib.redirect_stdout(sys.stderr):  # pymavlink prints its connect retries
        conn = mavutil.mavlink_connection(link, source_system=255,
                                          source_component=mavutil.mavlink.MAV_COMP_ID_CAMERA,
                                          dialect="ardupilotmega", autoreconnect=True)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        _heartbeat(conn)
        hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        if hb is not None and hb.type not in (mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_TYPE_CAMERA) \
                and hb.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
            return conn, hb.get_srcSystem(), hb.get_srcComponent(), hb.type
    conn.close()
    raise RuntimeError(f"no autopilot HEARTBEAT on {link} within {timeout_s:.0f} s")


def _heartbeat(conn) -> None:
    from pymavlink import mavutil

    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_CAMERA, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def _request_context(conn, sysid: int, compid: int) -> None:
    from pymavlink import mavutil

    for msg_id in (mavutil.mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavutil.mavlink.MAVLINK_MSG_ID_ATTITUDE):
        conn.mav.command_long_send(sysid, compid, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   msg_id, 200_000, 0, 0, 0, 0, 0)


def follow(
    world_dir: str | pathlib.Path,
    link: str,
    images_dir: str | pathlib.Path,
    *,
    truth_dir: str | pathlib.Path | None = None,
    seed: int = 0,
    count: int = 0,
    idle_timeout_s: float = 0.0,
    connect_timeout_s: float = 30.0,
    camera: CameraModel | None = None,
    stop: threading.Event | None = None,
    mission: list[WplItem] | None = None,
) -> int:
    """Write a geotagged image per CAMERA_FEEDBACK until stopped; return the number written.

    Parameters
    ----------
    world_dir : path
        World folder.
    link : str
        pymavlink connection string (``tcp:HOST:PORT``, ``udpin:0.0.0.0:PORT``, ``udpout:...``).
    images_dir : path
        Output folder for the JPEGs (truth goes to ``images_dir/../truth`` unless ``truth_dir``).
    seed : int
        Sensor-noise seed.
    count : int
        Stop after this many images (0 = no limit).
    idle_timeout_s : float
        Stop after this long without any message from the vehicle (0 = never).
    connect_timeout_s : float
        How long to wait for the first autopilot HEARTBEAT.
    camera : CameraModel, optional
        The camera model.
    stop : threading.Event, optional
        Set it to stop the loop.
    mission : list of WplItem, optional
        Upload this mission, arm and start AUTO first; the run then ends 2 s after the vehicle
        disarms (landed at the end of the mission).

    Raises
    ------
    RuntimeError
        When no autopilot is heard within ``connect_timeout_s``.
    """
    cam = TriggeredCamera(world_dir, images_dir, seed=seed, camera=camera, truth_dir=truth_dir)
    conn, sysid, compid, vtype = _connect(link, connect_timeout_s)
    logger.info("camera: following system %d on %s, writing to %s", sysid, link, images_dir)
    _request_context(conn, sysid, compid)
    ctx: dict[str, Any] = {}
    seen: set[int] = set()
    written = 0
    flight = _Flight(conn, sysid, compid, vtype, mission) if mission else None
    last_rx = last_hb = time.monotonic()
    try:
        while not (stop is not None and stop.is_set()) and not (count and written >= count):
            now = time.monotonic()
            if now - last_hb >= 1.0:
                _heartbeat(conn)
                last_hb = now
                if flight is not None:
                    flight.tick()
            if idle_timeout_s and now - last_rx > idle_timeout_s:
                logger.info("camera: no message for %.1f s; stopping", idle_timeout_s)
                break
            if flight is not None and flight.done():
                logger.info("camera: vehicle disarmed after the mission; stopping")
                break
            msg = conn.recv_match(type=["CAMERA_FEEDBACK", "HEARTBEAT", *CONTEXT_TYPES], blocking=True, timeout=0.2)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            last_rx = time.monotonic()
            kind = msg.get_type()
            if kind == "HEARTBEAT":
                if flight is not None and msg.get_srcComponent() == compid:
                    flight.heartbeat(msg)
                continue
            if kind != "CAMERA_FEEDBACK":
                ctx[kind] = msg
                continue
            if msg.img_idx in seen:
                logger.debug("camera: duplicate CAMERA_FEEDBACK img_idx=%d ignored", msg.img_idx)
                continue
            seen.add(msg.img_idx)
            ev = event_from_feedback(msg, ctx.get("GLOBAL_POSITION_INT"), ctx.get("ATTITUDE"))
            path = cam.capture(ev)
            written += 1
            logger.info("camera: %s at %.7f, %.7f, %.1f m rel", path.name, ev.lat_deg, ev.lon_deg, ev.alt_rel_m)
    finally:
        if flight is not None:
            flight.release()
        conn.close()
    return written


class _Flight:
    """Start a mission and tell when it is over (armed, then disarmed)."""

    def __init__(self, conn: Any, sysid: int, compid: int, vtype: int, mission: list[WplItem]) -> None:
        self.conn, self.sysid, self.compid = conn, sysid, compid
        self.copter = vtype not in GROUND_TYPES
        start_mission(conn, sysid, compid, vtype, mission)
        self.armed_seen = False
        self.disarmed_at: float | None = None
        self.tick()

    def tick(self) -> None:
        """Once a second: keep the copter's throttle at mid-stick until it has landed."""
        if self.copter and self.disarmed_at is None:
            throttle_up(self.conn, self.sysid, self.compid)

    def heartbeat(self, hb: Any) -> None:
        """Track arming from the vehicle's HEARTBEAT."""
        armed = bool(hb.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
        self.armed_seen = self.armed_seen or armed
        if self.armed_seen and not armed and self.disarmed_at is None:
            self.disarmed_at = time.monotonic()

    def done(self) -> bool:
        """True 2 s after the vehicle disarmed (late CAMERA_FEEDBACK still arrive)."""
        return self.disarmed_at is not None and time.monotonic() - self.disarmed_at > 2.0

    def release(self) -> None:
        """Hand RC3 back (override value 0)."""
        if self.copter:
            self.conn.mav.rc_channels_override_send(self.sysid, self.compid, 0, 0, 0, 0, 0, 0, 0, 0)
