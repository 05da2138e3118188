"""Builders for the telemetry messages ArduPilot streams, and the stream tables.

Stream membership follows ``GCS_MAVLink_Parameters.cpp`` (``STREAM_*_msgs``):
EXTENDED_STATUS = SYS_STATUS, MISSION_CURRENT, GPS_RAW_INT,
NAV_CONTROLLER_OUTPUT, POSITION_TARGET_GLOBAL_INT; POSITION =
GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1 = ATTITUDE, AHRS2; EXTRA2 =
VFR_HUD; EXTRA3 = SYSTEM_TIME, BATTERY_STATUS, EKF_STATUS_REPORT, VIBRATION ...
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sitl.autopilot import modes
from sitl.autopilot.nav_state import MissionState, Stage

if TYPE_CHECKING:
    from sitl.autopilot.mission import WaypointStore
    from sitl.autopilot.vehicle import VehicleSim

# MAV_DATA_STREAM id -> (SRn_ suffix, MAVLink message ids)
STREAMS: dict[int, tuple[str, tuple[int, ...]]] = {
    1: ("RAW_SENS", (27, 29)),
    2: ("EXT_STAT", (1, 42, 24, 62, 87)),
    3: ("RC_CHAN", (36, 65)),
    4: ("RAW_CTRL", ()),
    6: ("POSITION", (33, 32)),
    10: ("EXTRA1", (30, 178)),
    11: ("EXTRA2", (74,)),
    12: ("EXTRA3", (2, 147, 193, 241)),
}
MSG_STREAM = {mid: sid for sid, (_, ids) in STREAMS.items() for mid in ids}

MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER = 2, 10
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
FLAG_CUSTOM, FLAG_GUIDED, FLAG_STABILIZE, FLAG_MANUAL, FLAG_ARMED = 1, 8, 16, 64, 128
MAV_STATE_BOOT, MAV_STATE_CALIBRATING, MAV_STATE_STANDBY, MAV_STATE_ACTIVE = 1, 2, 3, 4

# SYS_STATUS sensor bits (MAV_SYS_STATUS_SENSOR): gyro, accel, mag, baro, gps, ahrs, battery, prearm
SENSOR_GPS, SENSOR_AHRS, SENSOR_PREARM_CHECK = 32, 0x200000, 0x10000000
_SENSORS = 1 | 2 | 4 | 8 | SENSOR_GPS | SENSOR_AHRS | 0x2000000 | SENSOR_PREARM_CHECK
CAPABILITIES = (
    1 | 2 | 4 | 8 | 32 | 64 | 128 | 256 | 512 | 1024 | 2048 | 8192 | 16384 | 65536 | 131072
) & ~(1 << 10 | 1 << 12)  # no FTP (bit 10), keep MISSION_INT, COMMAND_INT, MAVLINK2, FENCE, RALLY
FLIGHT_SW_VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255  # 4.5.7 official


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


class AutopilotState(Protocol):
    """What the builders read of the autopilot (:class:`~sitl.autopilot.Autopilot` has it)."""

    sim: VehicleSim
    store: WaypointStore
    now: float
    epoch_unix_s: float
    fault_drop_pct: float
    sysid: int


class Telemetry:
    """Builds telemetry messages from an :class:`~sitl.autopilot.Autopilot`'s state."""

    def __init__(self, ap: AutopilotState) -> None:
        self.ap = ap
        self.builders: dict[int, Callable[[], Any]] = {
            0: self.heartbeat, 1: self.sys_status, 2: self.system_time, 24: self.gps_raw_int,
            27: self.raw_imu, 29: self.scaled_pressure, 30: self.attitude,
            32: self.local_position_ned, 33: self.global_position_int, 36: self.servo_output_raw,
            42: self.mission_current, 62: self.nav_controller_output, 65: self.rc_channels,
            74: self.vfr_hud, 87: self.position_target_global_int, 147: self.battery_status,
            148: self.autopilot_version, 178: self.ahrs2, 193: self.ekf_status_report,
            241: self.vibration, 242: self.home_position, 245: self.extended_sys_state,
        }

    def build(self, msgid: int) -> Any | None:
        """Return a fresh message for ``msgid`` (``None`` when there is nothing to send)."""
        fn = self.builders.get(msgid)
        return fn() if fn is not None else None

    # ------------------------------------------------------------------ helpers
    @property
    def sim(self):  # noqa: ANN201 - VehicleSim
        return self.ap.sim

    def _boot_ms(self) -> int:
        return int(self.sim.time_boot_s * 1000) & 0xFFFFFFFF

    def gps_time_usec(self) -> int:
        """GPS epoch time in microseconds (0 before the first fix)."""
        if self.sim.gps_fix < 3:
            return 0
        return int((self.ap.epoch_unix_s + self.ap.now) * 1e6)

    # ------------------------------------------------------------------ builders
    def heartbeat(self) -> Any:
        """HEARTBEAT as ``GCS_MAVLINK_Copter::base_mode`` builds it."""
        s = self.sim
        copter = s.kind == modes.COPTER
        base = FLAG_CUSTOM | FLAG_MANUAL | FLAG_STABILIZE
        if s.target is not None or s.stage != Stage.IDLE:
            if (copter and s.mode in (3, 4, 5, 6, 9, 16, 17, 21)) or (
                    not copter and s.mode in (4, 5, 10, 11, 12, 15)):
                base |= FLAG_GUIDED
        if s.armed:
            base |= FLAG_ARMED
        return mavlink.MAVLink_heartbeat_message(
            MAV_TYPE_QUADROTOR if copter else MAV_TYPE_GROUND_ROVER, MAV_AUTOPILOT_ARDUPILOTMEGA,
            base, s.mode, self._system_status(), 3)

    def _system_status(self) -> int:
        """``vehicle_system_status``: copter BOOT until ``ap.initialised`` (``land_complete`` is
        set at the end of ``init_ardupilot``), rover CALIBRATING in ``mode_initializing``."""
        s = self.sim
        if s.kind == modes.COPTER and not s.initialised:
            return MAV_STATE_BOOT
        if s.kind == modes.ROVER and s.mode == modes.ROVER_INITIALISING:
            return MAV_STATE_CALIBRATING
        return MAV_STATE_ACTIVE if s.armed else MAV_STATE_STANDBY

    def sys_status(self) -> Any:
        """SYS_STATUS with a simulated 3S battery.

        Health bits as ``GCS_MAVLINK::send_sys_status`` fills them: GPS once it has a
        3-D fix, AHRS once EKF3 is aligned, PREARM_CHECK while the 1 Hz pre-arm checks
        pass (``AP_Arming::get_last_prearm_checks_result``).
        """
        s = self.sim
        health = _SENSORS
        if s.gps_fix < 3:
            health &= ~SENSOR_GPS
        if not s.ekf.healthy:
            health &= ~SENSOR_AHRS
        if not s.checks.passed:
            health &= ~SENSOR_PREARM_CHECK
        volt = int(11100 + 1500 * s.battery_pct / 100.0)
        cur = 1500 if s.armed else 0
        drop = int(self.ap.fault_drop_pct * 100)
        return mavlink.MAVLink_sys_status_message(_SENSORS, _SENSORS, health, 200, volt, cur,
                                                  int(s.battery_pct), drop, 0, 0, 0, 0, 0)

    def system_time(self) -> Any:
        """SYSTEM_TIME."""
        return mavlink.MAVLink_system_time_message(self.gps_time_usec(), self._boot_ms())

    def gps_raw_int(self) -> Any:
        """GPS_RAW_INT: fix_type 0 (NO_GPS) before detection, 1 (NO_FIX) until the fix, then 3."""
        s = self.sim
        b = s.body
        if s.gps_fix < 3:
            return mavlink.MAVLink_gps_raw_int_message(0, s.gps_fix, 0, 0, 0, 65535, 65535, 0, 0, 0)
        lat, lon, alt = s.reported_location()
        cog = int(math.degrees(math.atan2(b.ve_m_s, b.vn_m_s)) % 360 * 100) if b.groundspeed_m_s > 0.2 else 0
        return mavlink.MAVLink_gps_raw_int_message(
            self.gps_time_usec(), 3, _e7(lat), _e7(lon), int(alt * 1000), 121, 200,
            int(b.groundspeed_m_s * 100), cog, 10, int(alt * 1000), 300, 500, 40, 0, 0)

    def raw_imu(self) -> Any:
        """RAW_IMU (gravity on z)."""
        return mavlink.MAVLink_raw_imu_message(self.gps_time_usec() or self._boot_ms() * 1000,
                                               0, 0, -1000, 0, 0, 0, 200, 0, -400)

    def scaled_pressure(self) -> Any:
        """SCALED_PRESSURE from the ISA at the vehicle altitude."""
        alt = self.sim.body.alt_m
        press = 1013.25 * (1 - 2.25577e-5 * alt) ** 5.25588
        return mavlink.MAVLink_scaled_pressure_message(self._boot_ms(), press, 0.0, 2500)

    def attitude(self) -> Any:
        """ATTITUDE (radians, yaw in -pi..pi)."""
        b = self.sim.body
        yaw = math.radians(((b.yaw_deg + 180.0) % 360.0) - 180.0)
        return mavlink.MAVLink_attitude_message(self._boot_ms(), math.radians(b.roll_deg),
                                                math.radians(b.pitch_deg), yaw, 0.0, 0.0,
                                                math.radians(b.yaw_rate_deg_s))

    def ahrs2(self) -> Any:
        """AHRS2 (secondary estimate; same as primary here)."""
        b = self.sim.body
        lat, lon, alt = self.sim.reported_location()
        return mavlink.MAVLink_ahrs2_message(math.radians(b.roll_deg), math.radians(b.pitch_deg),
                                             math.radians(b.yaw_deg), alt, _e7(lat), _e7(lon))

    def local_position_ned(self) -> Any | None:
        """LOCAL_POSITION_NED relative to the EKF origin (only once it is set)."""
        s = self.sim
        if not s.ekf.origin_set:
            return None
        b = s.body
        return mavlink.MAVLink_local_position_ned_message(
            self._boot_ms(), b.north_m, b.east_m, -(b.alt_m - s.origin[2]), b.vn_m_s, b.ve_m_s, b.vd_m_s)

    def global_position_int(self) -> Any:
        """GLOBAL_POSITION_INT as ``send_global_position_int`` sends ``ahrs.get_location``.

        lat/lon/alt are 0 until the GPS has a 3-D fix, then the GPS location (EKF3's
        ``getLLH`` hands out the raw GPS before its origin is set); relative_alt is
        above home (before home: the baro height above where it booted).
        """
        s = self.sim
        b = s.body
        if not s.ekf.gps_location_ok:
            return mavlink.MAVLink_global_position_int_message(
                self._boot_ms(), 0, 0, 0, int(s.rel_alt_m() * 1000), 0, 0, 0, 65535)
        lat, lon, alt = s.reported_location()
        return mavlink.MAVLink_global_position_int_message(
            self._boot_ms(), _e7(lat), _e7(lon), int(alt * 1000), int(s.rel_alt_m() * 1000),
            int(b.vn_m_s * 100), int(b.ve_m_s * 100), int(b.vd_m_s * 100), int(b.yaw_deg * 100) % 36000)

    def servo_output_raw(self) -> Any:
        """SERVO_OUTPUT_RAW."""
        s = self.sim
        pwm = 1500 if s.armed else 1000
        return mavlink.MAVLink_servo_output_raw_message(self._boot_ms() * 1000 & 0xFFFFFFFF, 0,
                                                        pwm, pwm, pwm, pwm, 0, 0, 0, 0)

    def rc_channels(self) -> Any:
        """RC_CHANNELS (no RC: all mid, throttle low)."""
        ch = [1500, 1500, 1000, 1500, 1800, 1000, 1000, 1000] + [0] * 10
        return mavlink.MAVLink_rc_channels_message(self._boot_ms(), 8, *ch, 255)

    def mission_current(self) -> Any:
        """MISSION_CURRENT: seq = current nav index; total excludes home."""
        s = self.sim
        total = max(0, self.ap.store.count() - 1)
        state = int(s.mis_state)
        if total == 0:
            state = int(MissionState.NO_MISSION)
        elif s.mis_state == MissionState.STOPPED and s.nav_index is None:
            state = int(MissionState.STOPPED)
        auto = (s.kind == modes.COPTER and s.mode == 3) or (s.kind == modes.ROVER and s.mode == 10)
        return mavlink.MAVLink_mission_current_message(s.mission_current_seq(), total, state,
                                                       1 if auto else 0)

    def nav_controller_output(self) -> Any:
        """NAV_CONTROLLER_OUTPUT towards the current target."""
        s = self.sim
        b = s.body
        if s.target is None:
            return mavlink.MAVLink_nav_controller_output_message(b.roll_deg, b.pitch_deg,
                                                                 int(b.yaw_deg), int(b.yaw_deg), 0, 0, 0, 0)
        dn, de = s.target[0] - b.north_m, s.target[1] - b.east_m
        brg = int(math.degrees(math.atan2(de, dn)) % 360)
        dist = int(min(65535, math.hypot(dn, de)))
        xtrack = s.rnav.crosstrack_m if s.kind == "rover" else 0.0  # AR_WPNav::crosstrack_error
        return mavlink.MAVLink_nav_controller_output_message(
            b.roll_deg, b.pitch_deg, brg, brg, dist, s.target[2] - b.alt_m, 0, xtrack)

    def position_target_global_int(self) -> Any | None:
        """POSITION_TARGET_GLOBAL_INT while a GUIDED target is active."""
        s = self.sim
        if s.guided_target is None:
            return None
        from sitl.autopilot.geo import offset_deg
        lat, lon = offset_deg(s.origin[0], s.origin[1], s.guided_target[0], s.guided_target[1])
        return mavlink.MAVLink_position_target_global_int_message(
            self._boot_ms(), 6, 4088, _e7(lat), _e7(lon), s.guided_target[2] - s.home[2],
            0, 0, 0, 0, 0, 0, 0, 0)

    def vfr_hud(self) -> Any:
        """VFR_HUD (alt AMSL, as ArduPilot)."""
        b = self.sim.body
        thr = 50 if self.sim.armed and not self.sim.land_complete else 0
        return mavlink.MAVLink_vfr_hud_message(b.groundspeed_m_s, b.groundspeed_m_s,
                                               int(b.yaw_deg) % 360, thr, b.alt_m, -b.vd_m_s)

    def battery_status(self) -> Any:
        """BATTERY_STATUS."""
        s = self.sim
        volt = int(11100 + 1500 * s.battery_pct / 100.0)
        cells = [volt // 3] * 3 + [65535] * 7
        return mavlink.MAVLink_battery_status_message(
            0, 1, 1, 32767, cells, 1500 if s.armed else 0, int((100 - s.battery_pct) * 33), -1,
            int(s.battery_pct))

    def autopilot_version(self) -> Any:
        """AUTOPILOT_VERSION (ArduPilot 4.5.7-like capabilities, no MAVFTP)."""
        sysid = self.ap.sysid
        return mavlink.MAVLink_autopilot_version_message(
            CAPABILITIES, FLIGHT_SW_VERSION, 0, 0, 0, b"sitlpy\0\0", [0] * 8, [0] * 8,
            0x1209, 0x5740, 0x5349_5450_0000_0000 | sysid)

    def ekf_status_report(self) -> Any:
        """EKF_STATUS_REPORT: flags from :meth:`sitl.autopilot.prearm.Estimator.flags`
        (UNINITIALIZED, then attitude in CONST_POS_MODE, then absolute position once EKF3 uses
        GPS)."""
        flags = self.sim.ekf.flags()
        var = 0.05 if self.sim.ekf.using_gps else 0.0
        return mavlink.MAVLink_ekf_status_report_message(flags, var, var, var, var, 0.0)

    def vibration(self) -> Any:
        """VIBRATION."""
        return mavlink.MAVLink_vibration_message(self.gps_time_usec(), 0.01, 0.01, 0.01, 0, 0, 0)

    def home_position(self) -> Any | None:
        """HOME_POSITION (only once home is set)."""
        s = self.sim
        if not s.home_set:
            return None
        hn, he = s.home_local()
        return mavlink.MAVLink_home_position_message(
            _e7(s.home[0]), _e7(s.home[1]), int(s.home[2] * 1000), hn, he, -(s.home[2] - s.origin[2]),
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.gps_time_usec())

    def extended_sys_state(self) -> Any:
        """EXTENDED_SYS_STATE (landed state)."""
        s = self.sim
        if s.kind == modes.ROVER or s.land_complete:
            landed = 1
        elif s.stage == Stage.TAKEOFF:
            landed = 3
        elif s.stage == Stage.LAND:
            landed = 4
        else:
            landed = 2
        return mavlink.MAVLink_extended_sys_state_message(0, landed)
