"""ArduPilot's start-up and arming checks, in simulated time.

Two sans-I/O parts, both driven by the vehicle's ``time_boot_s``:

:class:`Estimator`
    The boot of the sensors and the estimator: the scheduler's "system
    initialised", EKF3 start and tilt/yaw alignment, GPS detection and 3-D fix,
    and EKF3's 10 s of good GPS (``NavEKF3_core::calcGpsGoodToAlign``) before it
    sets its origin and starts using GPS. It yields the STATUSTEXTs ArduPilot
    prints on the way ("EKF3 IMU0 initialised", "GPS 1: detected u-blox",
    "EKF3 IMU0 origin set", "EKF3 IMU0 is using GPS" ...) and the
    EKF_STATUS_REPORT flags. The stage times are drawn from the vehicle's seeded
    generator at every boot (:meth:`BootTimeline.draw`), so a reboot goes through
    it all again.

:class:`ArmingChecks`
    ``AP_Arming`` / ``AP_Arming_Copter`` / ``AP_Arming_Rover``: the pre-arm
    checks in ArduPilot's order with ArduPilot's texts, run at 1 Hz for the
    SYS_STATUS ``MAV_SYS_STATUS_PREARM_CHECK`` health bit and reported as
    "PreArm: ..." every 30 s (``PREARM_DISPLAY_PERIOD``); an arming request runs
    them again and reports every failure as "Arm: ..." (``running_arming_checks``),
    all at MAV_SEVERITY_CRITICAL. Force-arming (param2 = 2989) runs only the
    mandatory checks (``AP_Arming_Copter::mandatory_checks``: the AHRS must be
    healthy, and must have a position when the mode needs one).

Sources (ArduPilot master): ``libraries/AP_Arming/AP_Arming.cpp`` (``update``,
``check_failed``, ``ins_gyros_consistent``, ``gps_checks``, ``arm``),
``ArduCopter/AP_Arming_Copter.cpp`` (``run_pre_arm_checks``,
``parameter_checks``, ``mandatory_gps_checks``, ``alt_checks``, ``arm_checks``,
``arm``), ``Rover/AP_Arming.cpp`` (``gps_checks``, ``parameter_checks``,
``arm``), ``libraries/AP_NavEKF3/AP_NavEKF3_Measurements.cpp`` (``readGpsData``:
"Waiting for 3D fix"). See docs/ardupilot_behaviour.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import numpy as np

__all__ = [
    "EKF_ATTITUDE",
    "EKF_CONST_POS_MODE",
    "EKF_POS_HORIZ_ABS",
    "EKF_UNINITIALIZED",
    "PREARM_DISPLAY_PERIOD_S",
    "ArmingChecks",
    "ArmingVehicle",
    "BootTimeline",
    "Estimator",
]

SEV_CRITICAL, SEV_WARNING, SEV_INFO = 2, 4, 6
PREARM_DISPLAY_PERIOD_S = 30.0      # AP_Arming.h PREARM_DISPLAY_PERIOD
PREARM_CHECK_PERIOD_S = 1.0         # AP_Arming::update runs at 1 Hz
PREARM_REPORT_SOON_S = 4.0          # AP_Arming::update: report_immediately after 4 s
GYRO_CONSISTENT_S = 10.0            # ins_gyros_consistent: consistent for 10 s
EK3_GPS_GOOD_S = 10.0               # calcGpsGoodToAlign: 10 s without a GPS check failure
N_IMUS = 2                          # SITL's default IMU count: one EKF3 core per IMU

# EKF_STATUS_FLAGS (common.xml)
EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT = 1, 2, 4
EKF_POS_HORIZ_REL, EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS = 8, 16, 32
EKF_CONST_POS_MODE, EKF_PRED_POS_HORIZ_REL, EKF_PRED_POS_HORIZ_ABS = 128, 256, 512
EKF_UNINITIALIZED = 1024

# Copter modes with a pilot throttle (Mode::has_manual_throttle) that the simulator has
_COPTER_MANUAL_THROTTLE = frozenset({0, 1})


@dataclasses.dataclass(frozen=True)
class BootTimeline:
    """When each start-up stage is due, in simulated seconds after boot.

    Attributes
    ----------
    init_s : float
        ``init_ardupilot`` ends: ``hal.scheduler->is_system_initialized()`` becomes true,
        the copter sets INITIAL_MODE (``ModeReason::INITIALISED``; a mode a GCS set
        before is replaced) and reports STANDBY instead of BOOT.
    storage_s : float
        ``AP_Mission::init()`` has run (inside ``init_ardupilot``, before the INS
        calibration): until then ``num_commands_max()`` is 0 and a MISSION_COUNT gets
        ``MAV_MISSION_NO_SPACE`` with "Only 0 items are supported".
    ekf_start_s, tilt_s : float
        EKF3 cores start; tilt and initial yaw alignment complete.
    gps_detect_s, fix_s : float
        The GPS is detected; it reports a 3-D fix (``--gps-warmup``, never
        before detection).
    gps_good_s : float
        Seconds of good GPS EKF3 needs before it sets its origin (10 s plus
        the seeded jitter of its GPS quality checks).
    use_gps_after_s : float
        Delay from the origin to "is using GPS".
    """

    init_s: float
    ekf_start_s: float
    tilt_s: float
    gps_detect_s: float
    fix_s: float
    gps_good_s: float
    use_gps_after_s: float
    storage_s: float = 0.0

    @classmethod
    def draw(cls, rng: np.random.Generator, *, gps_warmup_s: float,
             ekf_gps_s: float = EK3_GPS_GOOD_S, init_s: float | None = None) -> BootTimeline:
        """Draw a boot from the vehicle's seeded generator.

        Parameters
        ----------
        rng : numpy.random.Generator
            The vehicle's generator (seeded with ``--seed``).
        gps_warmup_s : float
            Simulated seconds until the GPS has a 3-D fix.
        ekf_gps_s : float
            Seconds of good GPS EKF3 waits for (ArduPilot: 10); up to 6 s of
            seeded jitter is added, as the GPS drift checks take that long to
            settle in ArduPilot SITL.
        init_s : float, optional
            Length of ``init_ardupilot`` (default: drawn, 2-3.5 s); a slow board's start-up.

        ``init_ardupilot`` takes 2-3.5 s: on ArduPilot 4.7 SITL the first PreArm report
        (due after 30 s of ``AP_HAL::millis()``) lands ~28 s into the dataflash log,
        which starts with the main loop.
        """
        init = float(rng.uniform(2.0, 3.5))
        init = init if init_s is None else max(0.7, float(init_s))
        ekf_start = init + float(rng.uniform(0.1, 0.4))
        tilt = ekf_start + float(rng.uniform(0.6, 1.2))
        detect = init + float(rng.uniform(0.3, 1.2))
        jitter = float(rng.uniform(0.0, 6.0)) if ekf_gps_s > 0 else 0.0
        return cls(init_s=init, ekf_start_s=ekf_start, tilt_s=tilt, gps_detect_s=detect,
                   fix_s=max(detect, float(gps_warmup_s)), gps_good_s=max(0.0, ekf_gps_s) + jitter,
                   use_gps_after_s=float(rng.uniform(0.1, 0.5)),
                   storage_s=init - float(rng.uniform(0.6, 1.2)))


class Estimator:
    """INS, GPS and EKF3 start-up of one boot.

    Parameters
    ----------
    timeline : BootTimeline
        Stage times of this boot.
    gps_enabled : callable
        Returns False while ``SIM_GPS_DISABLE`` is set (no fix is gained then).
    """

    def __init__(self, timeline: BootTimeline, gps_enabled: Callable[[], bool]) -> None:
        self.timeline = timeline
        self._gps_enabled = gps_enabled
        self.initialised = False
        self.ekf_started = False
        self.tilt_aligned = False
        self.gps_detected = False
        self.fix_type = 0
        self.fix_time_s: float | None = None
        self.origin_set = False
        self.origin_time_s: float | None = None
        self.using_gps = False

    # ------------------------------------------------------------------ state
    def update(self, t: float) -> list[tuple[int, str]]:
        """Advance to boot time ``t``; return the STATUSTEXTs ``(severity, text)`` now due."""
        tl = self.timeline
        out: list[tuple[int, str]] = []
        if not self.initialised and t >= tl.init_s:
            self.initialised = True
        if self.initialised and not self.ekf_started and t >= tl.ekf_start_s:
            self.ekf_started = True
            out += [(SEV_INFO, f"EKF3 IMU{i} initialised") for i in range(N_IMUS)]
            out.append((SEV_INFO, "AHRS: EKF3 active"))
        if self.ekf_started and not self.tilt_aligned and t >= tl.tilt_s:
            self.tilt_aligned = True
            out += [(SEV_INFO, f"EKF3 IMU{i} tilt alignment complete") for i in range(N_IMUS)]
            out += [(SEV_INFO, f"EKF3 IMU{i} MAG0 initial yaw alignment complete")
                    for i in range(N_IMUS)]
        if not self.gps_detected and t >= tl.gps_detect_s:
            self.gps_detected = True
            self.fix_type = 1
            out.append((SEV_INFO, "GPS 1: detected u-blox"))
        if self.gps_detected and self.fix_type < 3 and t >= tl.fix_s and self._gps_enabled():
            self.fix_type = 3
            self.fix_time_s = t
        out += self._ekf_gps(t)
        return out

    def _ekf_gps(self, t: float) -> list[tuple[int, str]]:
        out: list[tuple[int, str]] = []
        if (not self.origin_set and self.tilt_aligned and self.fix_time_s is not None
                and t >= self.fix_time_s + self.timeline.gps_good_s):
            self.origin_set = True
            self.origin_time_s = t
            out += [(SEV_INFO, f"EKF3 IMU{i} origin set") for i in range(N_IMUS)]
        if (self.origin_set and not self.using_gps and self.origin_time_s is not None
                and t >= self.origin_time_s + self.timeline.use_gps_after_s):
            self.using_gps = True
            out += [(SEV_INFO, f"EKF3 IMU{i} is using GPS") for i in range(N_IMUS)]
        return out

    def storage_ready(self, t: float) -> bool:
        """``AP_Mission::init()`` has run: the mission storage holds items."""
        return t >= self.timeline.storage_s

    def gyros_consistent(self, t: float) -> bool:
        """``ins_gyros_consistent``: consistent for 10 s since the checks started (at init)."""
        return self.initialised and t >= self.timeline.init_s + GYRO_CONSISTENT_S

    @property
    def healthy(self) -> bool:
        """AHRS healthy: EKF3 running with an attitude."""
        return self.tilt_aligned

    @property
    def alt_ok(self) -> bool:
        """``Copter::ekf_alt_ok``: vertical velocity and position estimates."""
        return self.tilt_aligned

    @property
    def position_ok(self) -> bool:
        """``ekf_has_absolute_position`` / ``Rover::ekf_position_ok``: EKF3 uses GPS."""
        return self.using_gps

    @property
    def gps_location_ok(self) -> bool:
        """The AHRS reports a location (raw GPS before the EKF origin, ``NavEKF3_core::getLLH``)."""
        return self.fix_type >= 3

    def flags(self) -> int:
        """EKF_STATUS_REPORT flags of the primary core."""
        if not self.ekf_started:
            return EKF_UNINITIALIZED
        if not self.tilt_aligned:
            return 0
        flags = EKF_ATTITUDE | EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT | EKF_POS_VERT_ABS
        if not self.using_gps:
            return flags | EKF_CONST_POS_MODE
        return flags | EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS | EKF_PRED_POS_HORIZ_REL | \
            EKF_PRED_POS_HORIZ_ABS

    def ahrs_failure(self, requires_position: bool) -> str | None:
        """``AP_AHRS::pre_arm_check`` failure text (without the "AHRS: " prefix) or None."""
        if not self.ekf_started:
            return "EKF3 not started"
        if not self.healthy:
            return "Not healthy"
        if requires_position and self.fix_type < 3:
            return "Waiting for 3D fix"
        return None


class ArmingVehicle(Protocol):
    """What the arming checks read from the vehicle."""

    kind: str
    mode: int
    home_set: bool

    def param(self, name: str) -> float:
        """Parameter value."""

    def mode_requires_position(self) -> bool:
        """Whether the current mode needs a position estimate."""

    def mode_allows_arming(self) -> bool:
        """``Mode::allows_arming`` for an arming request from the GCS."""


class ArmingChecks:
    """Pre-arm and arm checks of one vehicle (``AP_Arming``), with ArduPilot's reporting.

    Parameters
    ----------
    vehicle : ArmingVehicle
        The vehicle the checks look at.
    ekf : Estimator
        Its start-up state.
    """

    def __init__(self, vehicle: ArmingVehicle, ekf: Estimator) -> None:
        self.v = vehicle
        self.ekf = ekf
        self.passed = False
        self._next_check_s = 0.0
        self._last_display_s = 0.0
        self._report_immediately = False

    # ------------------------------------------------------------------ periodic
    def update(self, t: float) -> list[str]:
        """1 Hz pre-arm check (``AP_Arming::update``); return the "PreArm: ..." texts due now.

        They are shown when more than 30 s (``PREARM_DISPLAY_PERIOD``) of boot time passed
        since the last display, which starts at 0: the first after 30 s of boot. When the
        checks go from passing to failing (``report_immediately``) they are shown as soon
        as 4 s passed since the last display. Armed, the checks pass (``run_pre_arm_checks``
        returns at once).
        """
        if t < self._next_check_s:
            return []
        self._next_check_s = t + PREARM_CHECK_PERIOD_S
        failures = [] if getattr(self.v, "armed", False) else self.failures(t)
        if failures and self.passed:
            self._report_immediately = True
        self.passed = not failures
        since = t - self._last_display_s
        if (self._report_immediately and since > PREARM_REPORT_SOON_S) or since > PREARM_DISPLAY_PERIOD_S:
            self._report_immediately = False
            self._last_display_s = t
            return [f"PreArm: {f}" for f in failures]
        return []

    def arm_failures(self, t: float, *, force: bool) -> list[str]:
        """Texts an arming request gets ("Arm: ..."), empty when it may arm (``AP_Arming::arm``)."""
        if force:
            found = self._mandatory(t)
        else:
            found = self.failures(t) or self._arm_checks()
            self.passed = not found
        return [f"Arm: {f}" for f in found]

    # ------------------------------------------------------------------ checks
    def failures(self, t: float) -> list[str]:
        """Every failing pre-arm check, in ArduPilot's order (empty = pre-arm checks pass)."""
        if self.v.kind == "copter" and not self.ekf.initialised:
            return ["System not initialised"]  # first thing AP_Arming_Copter::run_pre_arm_checks does
        if self.v.param("ARMING_CHECK") == 0:
            return self._mandatory(t)
        if self.v.kind == "copter":
            return self._copter(t)
        return self._rover(t)

    def _copter(self, t: float) -> list[str]:
        out = self._copter_parameters()
        if self.v.mode not in _COPTER_MANUAL_THROTTLE and not self.ekf.alt_ok:
            out.append("Need Alt Estimate")
        out += self._ins(t)
        if not self.ekf.healthy:
            out.append("EKF attitude is bad")
        needs_gps = self.v.mode_requires_position()
        gps = self._gps() if needs_gps else []
        out += gps
        if not gps:
            out += self._copter_mandatory_gps(needs_gps)
        return out

    def _copter_parameters(self) -> list[str]:
        angle_max = self.v.param("ANGLE_MAX")
        if angle_max < 1000 or angle_max > 8000:
            return ["Check ANGLE_MAX"]
        if self.v.param("PILOT_SPEED_UP") <= 0:
            return ["Check PILOT_SPEED_UP"]
        return []

    def _copter_mandatory_gps(self, needs_gps: bool) -> list[str]:
        why = self.ekf.ahrs_failure(needs_gps)
        if why is not None:
            return [f"AHRS: {why}"]
        if needs_gps and not self.ekf.position_ok:
            return ["Need Position Estimate"]
        return []

    def _rover(self, t: float) -> list[str]:
        out = self._ins(t)
        if self.v.mode_requires_position():  # AP_Arming_Rover::gps_checks
            why = self.ekf.ahrs_failure(True)
            if why is not None:
                out.append(f"AHRS: {why}")
            elif not self.ekf.position_ok:
                out.append("Need Position Estimate")
            else:
                out += self._gps()
        speed = self.v.param("WP_SPEED") or self.v.param("CRUISE_SPEED")
        if speed <= 0:
            out.append("WP_SPEED too low")
        if not self.v.mode_allows_arming():
            out.append("Mode not armable")
        return out

    def _ins(self, t: float) -> list[str]:
        return [] if self.ekf.gyros_consistent(t) else ["Gyros inconsistent"]

    def _gps(self) -> list[str]:
        if self.ekf.fix_type < 3:
            return ["GPS 1: Bad fix"]
        if not self.v.home_set:
            return ["GPS: waiting for home"]
        return []

    def _mandatory(self, t: float) -> list[str]:
        if self.v.kind != "copter":
            return []
        out = self._copter_mandatory_gps(self.v.mode_requires_position())
        if self.v.mode not in _COPTER_MANUAL_THROTTLE and not self.ekf.alt_ok:
            out.append("Need Alt Estimate")
        return out

    def _arm_checks(self) -> list[str]:
        if self.v.kind != "copter":
            return []
        if not self.ekf.healthy:  # AP_Arming_Copter::arm_checks
            return ["AHRS not healthy"]
        if not self.v.mode_allows_arming():
            return ["Mode not armable"]
        return []
