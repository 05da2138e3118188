"""Simulated ArduPilot vehicle: boot, modes, arming, GUIDED commands (and, through its
mixins, AUTO missions and flight control).

* start-up and arming checks: :mod:`sitl.autopilot.prearm` (``AP_Arming``, EKF3 start-up);
* the AUTO mission executor: :mod:`sitl.autopilot.mission_exec` (``AP_Mission``);
* copter stages, RTL, landing: :mod:`sitl.autopilot.flight`;
* how the rover drives (ArduPilot's waypoint controller, the world, crash check):
  :mod:`sitl.autopilot.rover.drive`.

Mode changes follow ``Copter::set_mode`` / ``Rover::set_mode``: while disarmed any
mode is accepted ("allow switching to any mode if disarmed. We rely on the arming
check"); once armed a mode that needs a position is refused without one.

The start-up (``init_ardupilot``) answers the GCS already, but ends by setting
INITIAL_MODE (``ModeReason::INITIALISED``): a mode set before is replaced. Until then the
copter sits in STABILIZE and reports MAV_STATE_BOOT, the rover in INITIALISING (16).
"""

from __future__ import annotations

import logging
import math
from typing import Protocol

import numpy as np

from sitl.autopilot import modes
from sitl.autopilot.flight import FlightControl
from sitl.autopilot.geo import ne_m, offset_deg
from sitl.autopilot.mission import NAV_CMDS, NAV_TAKEOFF, NAV_WAYPOINT, Item, WaypointStore
from sitl.autopilot.mission_exec import MissionExecutor
from sitl.autopilot.nav_state import MissionState, Stage
from sitl.autopilot.params import ParamTable
from sitl.autopilot.physics import Body
from sitl.autopilot.prearm import EK3_GPS_GOOD_S, ArmingChecks, BootTimeline, Estimator
from sitl.autopilot.rover.drive import RoverDrive

__all__ = ["FORCE_ARM_MAGIC", "FORCE_DISARM_MAGIC", "Hooks", "MissionState", "Stage", "VehicleSim"]

logger = logging.getLogger(__name__)

SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0


class Hooks(Protocol):
    """Callbacks from the vehicle to the autopilot (telemetry side)."""

    def text(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT to all links."""

    def mission_item_reached(self, seq: int) -> None:
        """Send MISSION_ITEM_REACHED to all links."""

    def mission_current_changed(self) -> None:
        """Send MISSION_CURRENT to all links."""

    def run_do_command(self, item: Item) -> None:
        """Execute a DO command the vehicle does not handle itself (camera, servo ...)."""

    def home_changed(self) -> None:
        """Send HOME_POSITION to all links."""


class VehicleSim(MissionExecutor, FlightControl, RoverDrive):
    """Simulated copter or rover.

    Parameters
    ----------
    kind : str
        ``"copter"`` or ``"rover"``.
    params : ParamTable
        Live parameters (read every step, so PARAM_SET takes effect at once).
    home : tuple
        ``(lat_deg, lon_deg, alt_m, heading_deg)`` start location.
    rng : numpy.random.Generator
        Source of the attitude wobble and GPS noise.
    hooks : Hooks
        Telemetry callbacks.
    gps_warmup_s : float
        Simulated seconds from boot to the GPS's 3-D fix.
    ekf_gps_s : float
        Seconds of good GPS EKF3 waits for before it uses GPS (ArduPilot: 10).
    init_s : float, optional
        Length of the start-up (``init_ardupilot``); drawn when None.
    """

    def __init__(self, kind: str, params: ParamTable, home: tuple[float, float, float, float],
                 rng: np.random.Generator, hooks: Hooks, *, gps_warmup_s: float = 4.0,
                 ekf_gps_s: float = EK3_GPS_GOOD_S, init_s: float | None = None) -> None:
        self.kind = kind
        self.params = params
        self.rng = rng
        self.hooks = hooks
        self.gps_warmup_s = gps_warmup_s
        self.ekf_gps_s = ekf_gps_s
        self.init_s = init_s
        self.origin = (home[0], home[1], home[2])
        self.ground_alt_m = home[2]
        self.body = Body(alt_m=home[2], yaw_deg=home[3] % 360.0)
        self.store: WaypointStore | None = None
        self.obstacles = None  # sitl.autopilot.rover.world.ObstacleMap of the world (rover --world)
        self.reset_boot(0.0)

    # ------------------------------------------------------------------ boot
    def reset_boot(self, now: float) -> None:
        """(Re)boot: disarmed, boot mode, sensor and EKF start-up again; position and mission kept."""
        self.boot_time = now
        self.time_boot_s = 0.0
        self.armed = False
        self.ekf = Estimator(BootTimeline.draw(self.rng, gps_warmup_s=self.gps_warmup_s,
                                               ekf_gps_s=self.ekf_gps_s, init_s=self.init_s),
                             gps_enabled=lambda: not self._p("SIM_GPS_DISABLE"))
        self.checks = ArmingChecks(self, self.ekf)
        self.home_set = False
        self.home = self.origin
        self.mode = 0 if self.kind == modes.COPTER else modes.ROVER_INITIALISING
        self.initialised = False
        self.stage = Stage.IDLE
        self.target: tuple[float, float, float] | None = None
        self.land_complete = True
        self.auto_armed = False
        self.throttle_up = False
        self.speed_override_m_s: float | None = None
        self.mis_state = MissionState.STOPPED
        self.nav_index: int | None = None
        self.nav_item: Item | None = None
        self.jump_counts: dict[int, int] = {}
        self.hold_until: float | None = None
        self.touchdown_time: float | None = None
        self.landed_since: float | None = now
        self.guided_target: tuple[float, float, float] | None = None
        self.battery_pct = 100.0
        self.last_reached: int | None = None
        self.pending_restart_index: int | None = None
        self.wobble_phase = self.rng.uniform(0, 2 * math.pi, size=4)
        self.gps_offset_ne = np.zeros(2)
        self._rover_reset()

    # ------------------------------------------------------------------ geometry
    def location(self) -> tuple[float, float, float]:
        """Return ``(lat_deg, lon_deg, alt_msl_m)`` of the vehicle (truth)."""
        lat, lon = offset_deg(self.origin[0], self.origin[1], self.body.north_m, self.body.east_m)
        return lat, lon, self.body.alt_m

    def reported_location(self) -> tuple[float, float, float]:
        """Return the position estimate as telemetry reports it (truth + GPS noise)."""
        n = self.body.north_m + float(self.gps_offset_ne[0])
        e = self.body.east_m + float(self.gps_offset_ne[1])
        lat, lon = offset_deg(self.origin[0], self.origin[1], n, e)
        return lat, lon, self.body.alt_m

    def rel_alt_m(self) -> float:
        """Altitude above home."""
        return self.body.alt_m - self.home[2]

    def local_of(self, lat: float, lon: float) -> tuple[float, float]:
        """Return local ``(north_m, east_m)`` of a location."""
        return ne_m(self.origin[0], self.origin[1], lat, lon)

    def home_local(self) -> tuple[float, float]:
        """Home in local metres."""
        return self.local_of(self.home[0], self.home[1])

    @property
    def gps_fix(self) -> int:
        """GPS_RAW_INT fix type: 0 before the GPS is detected, 1 without a fix, 3 with one."""
        return self.ekf.fix_type

    def position_ok(self) -> bool:
        """EKF3 has an absolute position (it uses GPS): ``Copter::position_ok``."""
        return self.ekf.position_ok

    def item_target(self, item: Item) -> tuple[float, float, float]:
        """Target (north, east, alt AMSL) of a location item; lat/lon 0 = current position."""
        if item.x == 0 and item.y == 0:
            n, e = self.body.north_m, self.body.east_m
        else:
            n, e = self.local_of(item.lat_deg, item.lon_deg)
        if item.frame in (0, 5):
            alt = item.z
        else:
            alt = self.home[2] + item.z
        if self.kind == modes.COPTER and item.z == 0 and item.command == NAV_WAYPOINT:
            alt = self.body.alt_m if item.frame not in (0, 5) else alt
        return n, e, alt

    # ------------------------------------------------------------------ checks
    def _p(self, name: str) -> float:
        return self.params.get(name)

    def param(self, name: str) -> float:
        """Parameter value (for :class:`~sitl.autopilot.prearm.ArmingChecks`)."""
        return self.params.get(name)

    def mode_requires_position(self) -> bool:
        """Copter ``Mode::requires_GPS`` / Rover ``Mode::requires_position`` of the current mode."""
        needs = modes.COPTER_REQUIRES_GPS if self.kind == modes.COPTER else modes.ROVER_REQUIRES_GPS
        return self.mode in needs

    def mode_allows_arming(self) -> bool:
        """``Mode::allows_arming`` for a GCS request (copter AUTO only with AUTO_OPTIONS bit 0)."""
        if self.kind != modes.COPTER:
            return self.mode != modes.ROVER_INITIALISING
        return self.mode in modes.COPTER_ARMABLE or bool(self.mode == 3 and int(self._p("AUTO_OPTIONS")) & 1)

    def arm(self, force: bool) -> bool:
        """Arm (``AP_Arming::arm``); report every failing check ("Arm: ...") and return False if refused."""
        if self.armed:
            return True
        failures = self.checks.arm_failures(self.time_boot_s, force=force)
        if failures:
            for text in failures:
                self.hooks.text(SEV_CRITICAL, text)
            return False
        self.armed = True
        self.auto_armed = False
        self.landed_since = self.time_boot_s
        if self.kind == modes.COPTER:
            self.hooks.text(SEV_INFO, "Arming motors")
            if self.home_set:
                self.set_home_here()  # AP_Arming_Copter::arm: home (not locked) moves to where it armed
        else:
            self.hooks.text(SEV_INFO, "Throttle armed")
        if self.kind == modes.COPTER and self.mode == 3 and int(self._p("AUTO_OPTIONS")) & 2:
            self.auto_armed = True
        if self.kind == modes.ROVER and self.mode == 10:
            self._auto_enter_armed()
        return True

    def disarm(self, force: bool) -> bool:
        """Disarm; a flying copter refuses unless forced (``allow_disarm``)."""
        if not self.armed:
            return True
        if self.kind == modes.COPTER and not self.land_complete and not force:
            return False
        self._disarm_now()
        return True

    def _disarm_text(self) -> None:
        self.hooks.text(SEV_INFO, "Disarming motors" if self.kind == modes.COPTER else "Throttle disarmed")

    def _disarm_now(self) -> None:
        self._disarm_text()
        self.armed = False
        self.auto_armed = False
        self.stage = Stage.IDLE if self.land_complete or self.kind == modes.ROVER else self.stage
        self.body.speed_m_s = 0.0
        if self.kind == modes.ROVER:
            self.body.vn_m_s = self.body.ve_m_s = 0.0
        if self.mis_state == MissionState.RUNNING and self.kind == modes.COPTER:
            self.mis_state = MissionState.STOPPED

    # ------------------------------------------------------------------ modes
    def set_mode(self, number: int) -> bool:
        """Change mode as ``Copter::set_mode`` / ``Rover::set_mode`` do; False if refused."""
        supported = modes.COPTER_SUPPORTED if self.kind == modes.COPTER else modes.ROVER_SUPPORTED
        name = modes.mode_name(self.kind, number)
        if number == self.mode:
            return True
        if number not in supported:
            self.hooks.text(SEV_WARNING, f"Mode change to {name} failed: unknown mode")
            return False
        refusal = self._mode_refusal(number)
        if refusal is not None:
            if self.kind == modes.COPTER:
                self.hooks.text(SEV_WARNING, f"Mode change to {name} failed: {refusal}")
            else:
                self.hooks.text(SEV_WARNING, "Flight mode change failed")
            return False
        self._leave_mode()
        self.mode = number
        self._enter_mode()
        return True

    def _mode_refusal(self, number: int) -> str | None:
        """Why ``Copter::set_mode`` / ``Mode::enter`` refuses ``number`` (None: accepted).

        Disarmed, the position checks are skipped (``ignore_checks = !armed``).
        """
        needs = modes.COPTER_REQUIRES_GPS if self.kind == modes.COPTER else modes.ROVER_REQUIRES_GPS
        if self.armed and number in needs and not self.position_ok():
            return "requires position"
        if self.kind == modes.COPTER and number == 3 and not self._copter_auto_init():
            return "init failed"
        if self.kind == modes.ROVER and number == 10 and (self.store is None or self.store.count() <= 1):
            self.hooks.text(SEV_NOTICE, "No Mission. Can't set AUTO.")  # Rover ModeAuto::_enter
            return "no mission"
        return None

    def _copter_auto_init(self) -> bool:
        assert self.store is not None
        if self.armed and self.store.count() <= 1:  # ModeAuto::init: num_commands() > 1 || ignore_checks
            return False
        if self.armed and self.land_complete and not self._starts_with_takeoff():
            self.hooks.text(SEV_CRITICAL, "Auto: Missing Takeoff Cmd")
            return False
        return True

    def _starts_with_takeoff(self) -> bool:
        assert self.store is not None
        for seq in range(1, self.store.count()):
            item = self.store.read(seq)
            if item is None:
                return False
            if item.command in NAV_CMDS:
                return item.command == NAV_TAKEOFF
        return False

    def _leave_mode(self) -> None:
        if self.mode in (3, 10) and self.mis_state == MissionState.RUNNING:
            self.mis_state = MissionState.STOPPED
        self.guided_target = None
        self.hold_until = None

    def _enter_mode(self) -> None:
        c = self.kind == modes.COPTER
        self.target = None
        self.stage = Stage.IDLE
        if not c and self.mode in (10, 11, 12, 15):
            self._rover_nav_init()
        if (c and self.mode == 3) or (not c and self.mode == 10):
            if self.armed or c:
                self._mission_start_or_resume()
        elif (c and self.mode in (6, 21)) or (not c and self.mode in (11, 12)):
            self._start_rtl()
        elif c and self.mode == 9:
            self.stage = Stage.LAND if not self.land_complete else Stage.IDLE
        if not self.land_complete or not c:
            self._hold_here()

    def _hold_here(self) -> None:
        if self.stage == Stage.IDLE:
            self.target = None

    def _auto_enter_armed(self) -> None:
        if self.mis_state != MissionState.RUNNING:
            self._mission_start_or_resume()

    def _init_done(self) -> None:
        """End of ``init_ardupilot``: ``set_mode(INITIAL_MODE, ModeReason::INITIALISED)``,
        falling back to STABILIZE / MANUAL (``ModeReason::UNAVAILABLE``) if refused."""
        self.initialised = True
        fallback = 0
        wanted = int(self._p("INITIAL_MODE"))
        if not self._force_mode(wanted):
            self._force_mode(fallback)

    def _force_mode(self, number: int) -> bool:
        """Switch without the GCS's refusal texts (the start-up's own mode change)."""
        supported = modes.COPTER_SUPPORTED if self.kind == modes.COPTER else modes.ROVER_SUPPORTED
        if number not in supported:
            return False
        if number == self.mode:
            return True
        if self.kind == modes.ROVER and number == 10 and (self.store is None or self.store.count() <= 1):
            return False
        self._leave_mode()
        self.mode = number
        self._enter_mode()
        return True

    # ------------------------------------------------------------------ commands
    def user_takeoff(self, alt_rel_m: float) -> bool:
        """GUIDED (or LOITER/ALT_HOLD/POSHOLD) takeoff (``Mode::do_user_takeoff``)."""
        if self.kind != modes.COPTER or not self.armed or not self.land_complete:
            return False
        if self.mode not in (2, 4, 5, 16):
            return False
        target_alt = self.home[2] + alt_rel_m
        if target_alt <= self.body.alt_m:
            return False
        self.auto_armed = True
        self.stage = Stage.TAKEOFF
        self.target = (self.body.north_m, self.body.east_m, target_alt)
        return True

    def guided_goto(self, lat: float, lon: float, alt_m: float, frame: int) -> bool:
        """Set a GUIDED position target (SET_POSITION_TARGET_GLOBAL_INT / guided item).

        The copter needs the EKF origin (``ModeGuided::set_destination``). The rover needs a
        location from the AHRS (``AR_WPNav::set_desired_location``), which an armed rover
        with a 3-D fix gets from DCM while EKF3 does not use GPS yet (``AP_AHRS``: "plane
        and rover would prefer to use the GPS position from DCM").
        """
        if self.mode != (4 if self.kind == modes.COPTER else 15):
            return False
        dcm = self.kind == modes.ROVER and self.armed and self.gps_fix >= 3
        if not (self.position_ok() or dcm):
            return False
        n, e = self.local_of(lat, lon)
        if self.kind == modes.COPTER:
            alt = alt_m if frame in (0, 5) else self.home[2] + alt_m
            if self.land_complete:
                return False
        else:
            alt = self.body.alt_m
        self.guided_target = (n, e, alt)
        self.target = self.guided_target
        self.stage = Stage.GOTO
        if self.kind == modes.ROVER:
            self._rover_go((n, e))
        return True

    def change_speed(self, speed_m_s: float) -> bool:
        """DO_CHANGE_SPEED (param2 > 0)."""
        if speed_m_s <= 0:
            return False
        self.speed_override_m_s = speed_m_s
        return True

    def set_reversed(self, reverse: bool) -> None:
        """DO_SET_REVERSE (Rover ``Mode::set_reversed``): drive backwards to the waypoints, or forwards."""
        self.rnav.reversed = bool(reverse)

    def set_home_here(self) -> None:
        """Set home to the current location."""
        lat, lon, alt = self.location()
        self.set_home(lat, lon, alt)

    def set_home(self, lat: float, lon: float, alt: float) -> None:
        """Set home (DO_SET_HOME)."""
        self.home = (lat, lon, alt)
        self.home_set = True
        if self.store is not None:
            self.store.ensure_home_slot()
        self.hooks.home_changed()

    # ------------------------------------------------------------------ step
    def step(self, now: float, dt: float) -> None:
        """Advance the simulation by ``dt`` simulated seconds."""
        self.time_boot_s = now - self.boot_time
        self._gps_update(dt)
        if self.kind == modes.COPTER:
            self._copter_logic(dt)
        else:
            self._rover_logic(dt)
        if self.armed:
            self.battery_pct = max(0.0, self.battery_pct - dt * (1.0 / 60.0))

    def _gps_update(self, dt: float) -> None:
        for severity, text in self.ekf.update(self.time_boot_s):
            self.hooks.text(severity, text)
        if self.ekf.initialised and not self.initialised:
            self._init_done()
        if self.ekf.position_ok and not self.home_set:  # Copter::update_home_from_EKF / Rover::update_home
            self.set_home_here()
            self.hooks.text(SEV_INFO, f"Field Elevation Set: {self.home[2]:.0f}m")
        for text in self.checks.update(self.time_boot_s):  # AP_Arming::update, 1 Hz
            self.hooks.text(SEV_CRITICAL, text)
        noise = self._p("SIM_GPS_NOISE")
        if noise > 0:
            # first-order Gauss-Markov offset with a 10 s time constant
            a = math.exp(-dt / 10.0)
            self.gps_offset_ne = a * self.gps_offset_ne + math.sqrt(1 - a * a) * noise * \
                self.rng.standard_normal(2)
        elif self.gps_offset_ne.any():
            self.gps_offset_ne[:] = 0.0
