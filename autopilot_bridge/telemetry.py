"""Telemetry snapshot of a vehicle, updated from its messages (pure, no I/O).

Besides position and attitude the snapshot carries what says whether an ArduPilot
vehicle is ready to arm (see :mod:`autopilot_bridge.readiness`): GPS_RAW_INT fix,
EKF_STATUS_REPORT flags, the SYS_STATUS sensor bits (``MAV_SYS_STATUS_PREARM_CHECK``),
HOME_POSITION, and the vehicle's last "PreArm:"/"Arm:" and mode-change STATUSTEXTs.
GLOBAL_POSITION_INT with lat = lon = 0 is ArduPilot's "no location yet" (before the
GPS fix): the position stays NaN until a real one arrives.
"""

from __future__ import annotations

import dataclasses
import math

from autopilot_bridge.codec import Message
from autopilot_bridge.modes import mode_name

__all__ = ["ARM_TEXT_PREFIXES", "MODE_TEXT_PREFIXES", "SENSOR_PREARM_CHECK", "TelemetryTracker",
           "VehicleState", "is_booting", "kind_of_mav_type", "statustext"]

#: HEARTBEAT.system_status during the copter's start-up (MAV_STATE_BOOT), and the rover's
#: mode then (``mode_initializing``).
MAV_STATE_BOOT, ROVER_INITIALISING = 1, 16
#: SYS_STATUS sensor bit of the pre-arm checks (MAV_SYS_STATUS_PREARM_CHECK).
SENSOR_PREARM_CHECK = 0x10000000
#: STATUSTEXT prefixes of ArduPilot's arming reports (AP_Arming::check_failed).
ARM_TEXT_PREFIXES = ("PreArm:", "Arm:")
#: STATUSTEXT starts of ArduPilot's mode-change refusals (Copter mode_change_failed, Rover).
MODE_TEXT_PREFIXES = ("Mode change to", "Flight mode change failed", "No Mission", "Auto:")
#: STATUSTEXT start of Rover's (and Copter's) crash check switching the vehicle to HOLD / disarming it.
CRASH_TEXT_PREFIX = "Crash:"

_COPTER_TYPES = {2, 3, 4, 13, 14, 15, 29, 35}
_ROVER_TYPES = {10, 11}
_PLANE_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}


def kind_of_mav_type(mav_type: int) -> str:
    """Map HEARTBEAT.type to ``"copter"``, ``"rover"``, ``"plane"`` or ``"other"``.

    >>> kind_of_mav_type(2), kind_of_mav_type(10), kind_of_mav_type(1), kind_of_mav_type(6)
    ('copter', 'rover', 'plane', 'other')
    """
    if mav_type in _COPTER_TYPES:
        return "copter"
    if mav_type in _ROVER_TYPES:
        return "rover"
    if mav_type in _PLANE_TYPES:
        return "plane"
    return "other"


@dataclasses.dataclass(frozen=True, slots=True)
class VehicleState:
    """A snapshot of what the vehicle last reported (NaN / None = not reported yet)."""

    sysid: int
    kind: str
    mode: str = "UNKNOWN"
    custom_mode: int = -1
    armed: bool = False
    system_status: int = 0
    lat_deg: float = math.nan
    lon_deg: float = math.nan
    alt_msl_m: float = math.nan
    alt_rel_m: float = math.nan
    heading_deg: float = math.nan
    roll_deg: float = math.nan
    pitch_deg: float = math.nan
    yaw_deg: float = math.nan
    groundspeed_m_s: float = math.nan
    gps_fix_type: int = 0
    satellites: int = 0
    battery_pct: float = math.nan
    mission_seq: int = -1
    mission_total: int = -1
    ekf_flags: int = -1
    sensors_present: int = -1
    sensors_enabled: int = -1
    sensors_health: int = -1
    prearm_ok: bool | None = None
    home_set: bool = False
    home_lat_deg: float = math.nan
    home_lon_deg: float = math.nan
    home_alt_msl_m: float = math.nan
    last_arm_text: str | None = None
    last_mode_text: str | None = None
    #: How many "Crash: ..." texts the vehicle sent (``Rover::crash_check``), and the last one.
    crash_count: int = 0
    last_crash_text: str | None = None
    last_heartbeat_age_s: float = math.inf
    link_loss_pct: float = 0.0

    @property
    def booting(self) -> bool:
        """The HEARTBEAT says ArduPilot's ``init_ardupilot`` still runs: the copter reports
        MAV_STATE_BOOT (until ``land_complete`` is set at its end), the rover is in
        ``mode_initializing`` (INITIALISING, 16). The link answers already, but the mission
        storage may not be initialised and a mode set now is replaced by INITIAL_MODE."""
        return is_booting(self.kind, self.system_status, self.custom_mode)

    def as_dict(self) -> dict:
        """Plain dict (NaN/inf become ``None``) for JSON output."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out


class TelemetryTracker:
    """Folds messages into the fields of a :class:`VehicleState`."""

    def __init__(self, sysid: int, mav_type: int):
        self.fields: dict = {"sysid": sysid, "kind": kind_of_mav_type(mav_type)}
        self.last_heartbeat_t: float | None = None

    def update(self, msg: Message, now: float) -> None:
        """Apply one message received at ``now``."""
        handler = getattr(self, "_" + msg.get_type().lower(), None)
        if handler is not None:
            handler(msg, now)

    def snapshot(self, now: float, loss_pct: float) -> VehicleState:
        """Freeze the current fields."""
        age = math.inf if self.last_heartbeat_t is None else now - self.last_heartbeat_t
        return VehicleState(**self.fields, last_heartbeat_age_s=age, link_loss_pct=loss_pct)

    def _heartbeat(self, m: Message, now: float) -> None:
        if m.get_srcComponent() != 1 and "custom_mode" in self.fields:
            return                                  # a camera/gimbal component of this sysid
        self.last_heartbeat_t = now
        kind = kind_of_mav_type(m.type)
        self.fields.update(kind=kind, custom_mode=int(m.custom_mode),
                           mode=mode_name(kind, int(m.custom_mode)),
                           armed=bool(m.base_mode & 128), system_status=int(m.system_status))

    def _global_position_int(self, m: Message, now: float) -> None:
        heading = math.nan if m.hdg == 65535 else m.hdg / 100.0
        if m.lat == 0 and m.lon == 0:  # ArduPilot before its first location: not a position
            self.fields.update(lat_deg=math.nan, lon_deg=math.nan, alt_msl_m=math.nan,
                               alt_rel_m=m.relative_alt / 1000.0, heading_deg=heading)
            return
        self.fields.update(lat_deg=m.lat * 1e-7, lon_deg=m.lon * 1e-7, alt_msl_m=m.alt / 1000.0,
                           alt_rel_m=m.relative_alt / 1000.0, heading_deg=heading)

    def _attitude(self, m: Message, now: float) -> None:
        self.fields.update(roll_deg=math.degrees(m.roll), pitch_deg=math.degrees(m.pitch),
                           yaw_deg=math.degrees(m.yaw) % 360.0)

    def _vfr_hud(self, m: Message, now: float) -> None:
        self.fields["groundspeed_m_s"] = float(m.groundspeed)

    def _gps_raw_int(self, m: Message, now: float) -> None:
        self.fields.update(gps_fix_type=int(m.fix_type), satellites=int(m.satellites_visible))

    def _sys_status(self, m: Message, now: float) -> None:
        if m.battery_remaining >= 0:
            self.fields["battery_pct"] = float(m.battery_remaining)
        present = int(m.onboard_control_sensors_present)
        enabled = int(m.onboard_control_sensors_enabled)
        health = int(m.onboard_control_sensors_health)
        prearm = bool(health & SENSOR_PREARM_CHECK) if present & SENSOR_PREARM_CHECK else None
        self.fields.update(sensors_present=present, sensors_enabled=enabled, sensors_health=health,
                           prearm_ok=prearm)

    def _ekf_status_report(self, m: Message, now: float) -> None:
        self.fields["ekf_flags"] = int(m.flags)

    def _home_position(self, m: Message, now: float) -> None:
        self.fields.update(home_set=True, home_lat_deg=m.latitude * 1e-7,
                           home_lon_deg=m.longitude * 1e-7, home_alt_msl_m=m.altitude / 1000.0)

    def _statustext(self, m: Message, now: float) -> None:
        text = statustext(m)
        if text.startswith(ARM_TEXT_PREFIXES):
            self.fields["last_arm_text"] = text
        elif text.startswith(MODE_TEXT_PREFIXES):
            self.fields["last_mode_text"] = text
        elif text.startswith(CRASH_TEXT_PREFIX):
            self.fields["crash_count"] = self.fields.get("crash_count", 0) + 1
            self.fields["last_crash_text"] = text

    def _battery_status(self, m: Message, now: float) -> None:
        if m.battery_remaining >= 0:
            self.fields["battery_pct"] = float(m.battery_remaining)

    def _mission_current(self, m: Message, now: float) -> None:
        self.fields["mission_seq"] = int(m.seq)
        total = int(getattr(m, "total", 65535))
        if total != 65535:                          # UINT16_MAX: not reported
            self.fields["mission_total"] = total


def is_booting(kind: str, system_status: int | None, custom_mode: int | None) -> bool:
    """See :attr:`VehicleState.booting` (HEARTBEAT fields of a vehicle in ``init_ardupilot``).

    >>> is_booting("copter", 1, 0), is_booting("copter", 3, 0), is_booting("rover", 2, 16)
    (True, False, True)
    """
    return system_status == MAV_STATE_BOOT or (kind == "rover" and custom_mode == ROVER_INITIALISING)


def statustext(m: Message) -> str:
    """The text of a STATUSTEXT as a str (pymavlink may hand bytes or a NUL-padded str)."""
    raw = m.text
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    return str(raw).split("\0", 1)[0].strip()
