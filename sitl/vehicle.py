"""Simulated ArduPilot vehicle: modes, arming, GUIDED/RTL/LAND and AUTO missions.

The mission executor follows ``AP_Mission``: a nav command runs until it
verifies; then the DO commands between it and the next nav command run (when
the earlier nav command completes, as ``advance_current_nav_cmd`` does) and
the next nav command starts. ``MISSION_ITEM_REACHED`` is sent for each
completed nav command; copter prints "Reached command #N", rover "Reached
waypoint #N dist Dm".
"""

from __future__ import annotations

import enum
import logging
import math
from typing import Protocol

import numpy as np

from sitl import modes
from sitl.geo import ne_m, offset_deg
from sitl.mission import (DO_CHANGE_SPEED, NAV_CMDS, NAV_DELAY, NAV_LAND, NAV_LOITER_TIME,
                          NAV_LOITER_TURNS, NAV_LOITER_UNLIM, NAV_RTL, NAV_SPLINE_WAYPOINT,
                          NAV_TAKEOFF, NAV_WAYPOINT, DO_JUMP, Item, WaypointStore)
from sitl.params import ParamTable
from sitl.physics import Body, CopterLimits, RoverLimits, copter_step, rover_step

logger = logging.getLogger(__name__)

SEV_CRITICAL, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 4, 5, 6
FORCE_ARM_MAGIC = 2989.0
FORCE_DISARM_MAGIC = 21196.0


class MissionState(enum.IntEnum):
    """AP_Mission state (values are MAVLink MISSION_STATE)."""

    NO_MISSION = 1
    STOPPED = 2
    RUNNING = 3
    PAUSED = 4
    COMPLETE = 5


class Stage(enum.Enum):
    """What the navigation controller is doing right now."""

    IDLE = "idle"          # hold position (or on the ground)
    TAKEOFF = "takeoff"
    GOTO = "goto"          # fly/drive to target
    LOITER = "loiter"      # at target, waiting
    RTL_CLIMB = "rtl_climb"
    RTL_RETURN = "rtl_return"
    RTL_LOITER = "rtl_loiter"
    LAND = "land"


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


class VehicleSim:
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
    """

    def __init__(self, kind: str, params: ParamTable, home: tuple[float, float, float, float],
                 rng: np.random.Generator, hooks: Hooks, *, gps_warmup_s: float = 4.0) -> None:
        self.kind = kind
        self.params = params
        self.rng = rng
        self.hooks = hooks
        self.gps_warmup_s = gps_warmup_s
        self.origin = (home[0], home[1], home[2])
        self.ground_alt_m = home[2]
        self.body = Body(alt_m=home[2], yaw_deg=home[3] % 360.0)
        self.store: WaypointStore | None = None
        self.reset_boot(0.0)

    # ------------------------------------------------------------------ boot
    def reset_boot(self, now: float) -> None:
        """(Re)boot: disarmed, boot mode, GPS warm-up again; position and mission kept."""
        self.boot_time = now
        self.time_boot_s = 0.0
        self.armed = False
        self.gps_fix = 0
        self.home_set = False
        self.home = self.origin
        self.mode = 0 if self.kind == modes.COPTER else int(self.params.get("INITIAL_MODE"))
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

    def position_ok(self) -> bool:
        """Position estimate available (3-D fix and EKF origin/home)."""
        return self.gps_fix >= 3 and self.home_set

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

    def prearm_failure(self) -> str | None:
        """Return the first failing arming check text, or ``None``."""
        if self._p("ARMING_CHECK") == 0:
            return None
        if self.gps_fix < 3:
            return "PreArm: GPS 1: Bad fix"
        if not self.home_set:
            return "PreArm: AHRS: waiting for home"
        if self.kind == modes.COPTER and not self.position_ok():
            return "PreArm: Need Position Estimate"
        return None

    def arm(self, force: bool) -> bool:
        """Arm (``AP_Arming::arm``); send the failure text and return False if refused."""
        if self.armed:
            return True
        if self.kind == modes.COPTER:
            armable = self.mode in modes.COPTER_ARMABLE or (
                self.mode == 3 and int(self._p("AUTO_OPTIONS")) & 1)
            if not armable and not force:
                self.hooks.text(SEV_CRITICAL, "Arm: Mode not armable")
                return False
        if not force:
            failure = self.prearm_failure()
            if failure is not None:
                self.hooks.text(SEV_CRITICAL, failure)
                return False
        self.armed = True
        self.auto_armed = False
        self.landed_since = self.time_boot_s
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

    def _disarm_now(self) -> None:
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
        needs = modes.COPTER_REQUIRES_GPS if self.kind == modes.COPTER else modes.ROVER_REQUIRES_GPS
        if number in needs and not self.position_ok():
            self.hooks.text(SEV_WARNING, f"Mode change to {name} failed: requires position")
            return False
        if self.kind == modes.COPTER and number == 3 and not self._copter_auto_init():
            self.hooks.text(SEV_WARNING, f"Mode change to {name} failed: init failed")
            return False
        self._leave_mode()
        self.mode = number
        self._enter_mode()
        return True

    def _copter_auto_init(self) -> bool:
        assert self.store is not None
        if self.store.count() <= 1:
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
        """Set a GUIDED position target (SET_POSITION_TARGET_GLOBAL_INT / guided item)."""
        if self.mode != (4 if self.kind == modes.COPTER else 15) or not self.position_ok():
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
        return True

    def change_speed(self, speed_m_s: float) -> bool:
        """DO_CHANGE_SPEED (param2 > 0)."""
        if speed_m_s <= 0:
            return False
        self.speed_override_m_s = speed_m_s
        return True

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

    # ------------------------------------------------------------------ mission
    def mission_current_seq(self) -> int:
        """Seq MISSION_CURRENT reports (current nav command index, 0 before any)."""
        if self.nav_index is not None:
            return self.nav_index
        return self.pending_restart_index or 0

    def mission_running(self) -> bool:
        """True while the AUTO mission runs."""
        return self.mis_state == MissionState.RUNNING

    def _mission_start_or_resume(self) -> None:
        assert self.store is not None
        restart = int(self._p("MIS_RESTART")) == 1
        if self.pending_restart_index is not None:
            start = self.pending_restart_index
            self.pending_restart_index = None
            self.mis_state = MissionState.RUNNING
            self._advance(start)
        elif restart or self.mis_state == MissionState.COMPLETE or self.nav_index is None:
            self.jump_counts.clear()
            self.mis_state = MissionState.RUNNING
            self._advance(1)
        else:
            self.mis_state = MissionState.RUNNING
            item = self.store.read(self.nav_index)
            if item is None:
                self._advance(1)
            else:
                self._start_nav(self.nav_index, item)
        self.hooks.mission_current_changed()

    def set_current(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT (``AP_Mission::set_current_cmd``)."""
        assert self.store is not None
        n = self.store.count()
        if n <= 1 or seq >= n or seq < 0:
            return False
        seq = max(1, seq)
        if self.mis_state == MissionState.RUNNING:
            self._advance(seq)
        else:
            self.pending_restart_index = seq
            self.nav_index = None
            if self.mis_state == MissionState.COMPLETE:
                self.mis_state = MissionState.STOPPED
        self.hooks.mission_current_changed()
        return True

    def _next_cmd(self, index: int) -> tuple[int, Item] | None:
        """``AP_Mission::get_next_cmd`` with DO_JUMP handling (counts incremented)."""
        assert self.store is not None
        loops = 64
        while index < self.store.count():
            item = self.store.read(index)
            if item is None:
                return None
            if item.command != DO_JUMP:
                return index, item
            loops -= 1
            target, times = int(item.param1), int(item.param2)
            if loops == 0 or target >= self.store.count() or target == 0:
                return None
            run = self.jump_counts.get(index, 0)
            if times < 0 or run < times:
                if times >= 0:
                    self.jump_counts[index] = run + 1
                index = target
            else:
                index += 1
        return None

    def _advance(self, start: int) -> None:
        """Run the DO commands from ``start`` and start the next nav command."""
        index = start
        for _ in range(255):
            found = self._next_cmd(index)
            if found is None:
                self._mission_complete()
                return
            idx, item = found
            if item.command in NAV_CMDS:
                self._start_nav(idx, item)
                return
            self._do_command(item)
            index = idx + 1
        self._mission_complete()

    def _mission_complete(self) -> None:
        self.mis_state = MissionState.COMPLETE
        self.nav_item = None
        self.hooks.text(SEV_INFO, "Mission Complete")
        if self.kind == modes.COPTER:
            if self.land_complete and self.armed:
                self._disarm_now()
            else:
                self.stage = Stage.LOITER
                self.target = (self.body.north_m, self.body.east_m, self.body.alt_m)
        else:
            self.stage = Stage.IDLE
            self.target = None
        self.hooks.mission_current_changed()

    def _do_command(self, item: Item) -> None:
        if item.command == DO_CHANGE_SPEED:
            self.change_speed(item.param2)
        elif item.command == 179:  # DO_SET_HOME
            if item.param1 == 1 or (item.x == 0 and item.y == 0):
                self.set_home_here()
            else:
                self.set_home(item.lat_deg, item.lon_deg, item.z)
        self.hooks.run_do_command(item)

    def _start_nav(self, index: int, item: Item) -> None:
        changed = self.nav_index != index
        self.nav_index, self.nav_item = index, item
        self.hold_until = None
        c = self.kind == modes.COPTER
        cmd = item.command
        if cmd == NAV_TAKEOFF and c:
            alt = self.item_target(item)[2]
            self.stage = Stage.TAKEOFF
            self.target = (self.body.north_m, self.body.east_m, max(alt, self.home[2] + 1.0))
        elif cmd in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM,
                     NAV_LOITER_TURNS):
            self.stage = Stage.GOTO
            self.target = self.item_target(item)
            if not c:
                self.target = (self.target[0], self.target[1], self.body.alt_m)
        elif cmd == NAV_RTL:
            self._start_rtl()
        elif cmd == NAV_LAND and c:
            if item.x != 0 or item.y != 0:
                n, e = self.local_of(item.lat_deg, item.lon_deg)
                self.stage = Stage.GOTO
                self.target = (n, e, self.body.alt_m)
            else:
                self.stage = Stage.LAND
                self.target = None
        elif cmd == NAV_DELAY:
            self.stage = Stage.LOITER
            self.target = (self.body.north_m, self.body.east_m, self.body.alt_m)
            self.hold_until = self.time_boot_s + max(0.0, item.param1)
        else:
            self.stage = Stage.IDLE  # unsupported nav command: verify at once
            self.target = None
        if changed:
            self.hooks.mission_current_changed()

    def _nav_complete(self) -> None:
        assert self.nav_index is not None
        seq = self.nav_index
        if self.kind == modes.COPTER:
            self.hooks.text(SEV_INFO, f"Reached command #{seq}")
        else:
            assert self.target is not None or True
            self.hooks.text(SEV_INFO, f"Reached waypoint #{seq} dist {int(self._dist_to_target())}m")
        self.hooks.mission_item_reached(seq)
        self._advance(seq + 1)

    def mission_changed(self) -> None:
        """A mission upload changed storage: copter restarts a changed current WP command."""
        if self.store is None or not self.mission_running() or self.nav_index is None:
            return
        if self.kind != modes.COPTER:
            return
        item = self.store.read(self.nav_index)
        if item is None:
            return
        if item != self.nav_item and item.command in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT):
            self._start_nav(self.nav_index, item)
            self.hooks.text(SEV_CRITICAL, "Auto mission changed, restarted command")

    # ------------------------------------------------------------------ RTL / land
    def _start_rtl(self) -> None:
        hn, he = self.home_local()
        if self.kind == modes.ROVER:
            self.stage = Stage.RTL_RETURN
            self.target = (hn, he, self.body.alt_m)
            return
        if self.land_complete:
            self.stage = Stage.IDLE
            self.target = None
            return
        rtl_alt = self._p("RTL_ALT") / 100.0
        want = self.home[2] + rtl_alt if rtl_alt > 0 else self.body.alt_m
        self.rtl_alt_m = max(want, self.body.alt_m)
        self.stage = Stage.RTL_CLIMB
        self.target = (self.body.north_m, self.body.east_m, self.rtl_alt_m)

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
        if self.gps_fix < 3 and self.time_boot_s >= self.gps_warmup_s and not self._p("SIM_GPS_DISABLE"):
            self.gps_fix = 3
            if not self.home_set:
                self.set_home_here()
        noise = self._p("SIM_GPS_NOISE")
        if noise > 0:
            # first-order Gauss-Markov offset with a 10 s time constant
            a = math.exp(-dt / 10.0)
            self.gps_offset_ne = a * self.gps_offset_ne + math.sqrt(1 - a * a) * noise * \
                self.rng.standard_normal(2)
        elif self.gps_offset_ne.any():
            self.gps_offset_ne[:] = 0.0

    def _copter_limits(self) -> CopterLimits:
        speed = self._p("WPNAV_SPEED") / 100.0
        if self.stage in (Stage.RTL_RETURN,) and self._p("RTL_SPEED") > 0:
            speed = self._p("RTL_SPEED") / 100.0
        elif self.speed_override_m_s is not None:
            speed = self.speed_override_m_s
        return CopterLimits(speed_xy_m_s=max(0.2, speed),
                            speed_up_m_s=max(0.1, self._p("WPNAV_SPEED_UP") / 100.0),
                            speed_down_m_s=max(0.1, self._p("WPNAV_SPEED_DN") / 100.0),
                            accel_xy_m_s2=max(0.5, self._p("WPNAV_ACCEL") / 100.0),
                            accel_z_m_s2=max(0.5, self._p("WPNAV_ACCEL_Z") / 100.0),
                            angle_max_deg=self._p("ANGLE_MAX") / 100.0)

    def _wobble(self) -> tuple[float, float]:
        t = self.time_boot_s
        ph = self.wobble_phase
        flying = not self.land_complete
        amp = 0.8 if flying else 0.05
        roll = amp * (math.sin(2 * math.pi * 0.31 * t + ph[0]) + 0.5 * math.sin(2 * math.pi * 1.7 * t + ph[1]))
        pitch = amp * (math.sin(2 * math.pi * 0.23 * t + ph[2]) + 0.5 * math.sin(2 * math.pi * 1.3 * t + ph[3]))
        return roll, pitch

    def _wind_ne(self) -> tuple[float, float]:
        spd = self._p("SIM_WIND_SPD")
        if spd <= 0 or self.land_complete:
            return 0.0, 0.0
        frm = math.radians(self._p("SIM_WIND_DIR"))  # direction the wind comes from
        residual = 0.08  # part of the wind the position controller has not yet rejected
        return -spd * math.cos(frm) * residual, -spd * math.sin(frm) * residual

    def _dist_to_target(self) -> float:
        if self.target is None:
            return 0.0
        return math.hypot(self.target[0] - self.body.north_m, self.target[1] - self.body.east_m)

    def _copter_logic(self, dt: float) -> None:
        b = self.body
        if self.armed and self.throttle_up:
            self.auto_armed = True
        wants_takeoff = self.stage == Stage.TAKEOFF and (self.mode != 3 or self.auto_armed)
        if not self.armed or (self.land_complete and not wants_takeoff):
            b.vn_m_s = b.ve_m_s = b.vd_m_s = 0.0
            b.yaw_rate_deg_s = 0.0
            b.roll_deg, b.pitch_deg = self._wobble()
        else:
            face = self.stage in (Stage.GOTO, Stage.RTL_RETURN)
            vz = self._land_speed() if self.stage == Stage.LAND else None
            copter_step(b, dt, self.target, self._copter_limits(), face_target=face,
                        wind_ne_m_s=self._wind_ne(), vz_override_m_s=vz,
                        wobble=self._wobble(), ground_alt_m=self.ground_alt_m)
        self._copter_land_detect(dt)
        self._copter_stage_logic()
        self._auto_disarm()

    def _land_speed(self) -> float:
        high = self._p("LAND_SPEED_HIGH") or self._p("WPNAV_SPEED_DN")
        if self.body.alt_m - self.ground_alt_m > self._p("LAND_ALT_LOW") / 100.0:
            return high / 100.0
        return self._p("LAND_SPEED") / 100.0

    def _copter_land_detect(self, dt: float) -> None:
        b = self.body
        on_ground = b.alt_m <= self.ground_alt_m + 0.01
        if self.land_complete and not on_ground:
            self.land_complete = False
            self.landed_since = None
            self.touchdown_time = None
        elif not self.land_complete and on_ground and b.vd_m_s >= 0:
            self.land_complete = True
            self.landed_since = self.time_boot_s
            self.touchdown_time = self.time_boot_s
            b.vn_m_s = b.ve_m_s = b.vd_m_s = 0.0

    def _auto_disarm(self) -> None:
        if not self.armed:
            return
        if self.touchdown_time is not None and self.stage == Stage.LAND:
            if self.time_boot_s - self.touchdown_time >= 1.0:
                self.touchdown_time = None
                self._disarm_now()
                self.stage = Stage.IDLE
                if self.nav_item is not None and self.mode == 3 and self.nav_item.command in (NAV_LAND, NAV_RTL):
                    self._nav_complete()
                return
        delay = self._p("DISARM_DELAY")
        if delay > 0 and self.land_complete and self.stage not in (Stage.TAKEOFF, Stage.LAND):
            if self.landed_since is not None and self.time_boot_s - self.landed_since > delay:
                if not (self.mode == 3 and self.auto_armed):
                    self._disarm_now()

    def _copter_stage_logic(self) -> None:
        b = self.body
        st = self.stage
        if st == Stage.TAKEOFF and self.target is not None:
            if b.alt_m >= self.target[2] - 0.1:
                self.target = (b.north_m, b.east_m, self.target[2])
                if self.mode == 3 and self.nav_item is not None:
                    self._nav_complete()
                else:
                    self.stage = Stage.IDLE
        elif st == Stage.GOTO and self.target is not None:
            self._goto_progress(self._copter_reached())
        elif st == Stage.LOITER:
            self._loiter_progress()
        elif st == Stage.RTL_CLIMB and self.target is not None:
            if b.alt_m >= self.target[2] - 0.2:
                hn, he = self.home_local()
                self.stage = Stage.RTL_RETURN
                self.target = (hn, he, self.target[2])
        elif st == Stage.RTL_RETURN and self.target is not None:
            if self._dist_to_target() < max(0.5, self._p("WPNAV_RADIUS") / 100.0) and b.groundspeed_m_s < 1.0:
                self.stage = Stage.RTL_LOITER
                self.hold_until = self.time_boot_s + self._p("RTL_LOIT_TIME") / 1000.0
        elif st == Stage.RTL_LOITER:
            if self.hold_until is not None and self.time_boot_s >= self.hold_until:
                self.hold_until = None
                self.stage = Stage.LAND
                self.target = (self.target[0], self.target[1], b.alt_m) if self.target else None
        elif st == Stage.LAND and self.land_complete and self.touchdown_time is None and not self.armed:
            self.stage = Stage.IDLE

    def _copter_reached(self) -> bool:
        assert self.target is not None
        radius = max(0.05, self._p("WPNAV_RADIUS") / 100.0)
        d3 = math.sqrt(self._dist_to_target() ** 2 + (self.target[2] - self.body.alt_m) ** 2)
        return d3 <= radius

    def _goto_progress(self, reached: bool) -> None:
        if not reached:
            return
        item = self.nav_item if self.mode in (3, 10) else None
        if item is None:
            if self.kind == modes.COPTER:
                self.stage = Stage.LOITER  # guided target reached: hold there
            else:
                self.stage = Stage.IDLE
                self.target = None
            return
        if item.command == NAV_LAND:
            self.stage = Stage.LAND
            return
        if item.command == NAV_LOITER_UNLIM:
            self.stage = Stage.LOITER
            self.hold_until = math.inf
            return
        hold = item.param1 if item.command in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
        if item.command == NAV_LOITER_TURNS:
            hold = abs(item.param1) * 10.0
        if hold > 0:
            self.stage = Stage.LOITER
            self.hold_until = self.time_boot_s + hold
            return
        self._nav_complete()

    def _loiter_progress(self) -> None:
        if self.hold_until is None or self.time_boot_s < self.hold_until:
            return
        self.hold_until = None
        if self.mode in (3, 10) and self.nav_item is not None and self.mis_state == MissionState.RUNNING:
            self._nav_complete()

    # ------------------------------------------------------------------ rover
    def _rover_limits(self, stage_speed: float | None = None) -> RoverLimits:
        speed = self._p("WP_SPEED") or self._p("CRUISE_SPEED")
        if self.speed_override_m_s is not None:
            speed = self.speed_override_m_s
        if self.stage == Stage.RTL_RETURN and self._p("RTL_SPEED") > 0:
            speed = self._p("RTL_SPEED")
        accel = max(0.1, self._p("WP_ACCEL") or self._p("ATC_ACCEL_MAX"))
        decel = max(0.1, self._p("ATC_DECEL_MAX") or accel)
        return RoverLimits(speed_m_s=max(0.1, speed), accel_m_s2=accel, decel_m_s2=decel,
                           turn_rate_deg_s=max(1.0, self._p("ATC_STR_RAT_MAX")),
                           turn_max_g=max(0.05, self._p("ATC_TURN_MAX_G")))

    def _rover_stop_at_target(self) -> bool:
        if self.mode != 10 or self.nav_item is None or self.nav_index is None or self.store is None:
            return True
        if self.nav_item.param1 > 0:
            return True
        nxt = self.store.read(self.nav_index + 1)
        return nxt is None or nxt.command not in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT)

    def _rover_logic(self, dt: float) -> None:
        moving = self.armed and self.stage in (Stage.GOTO, Stage.RTL_RETURN) and self.target is not None
        target = (self.target[0], self.target[1]) if moving and self.target else None
        rover_step(self.body, dt, target, self._rover_limits(), stop_at_target=self._rover_stop_at_target())
        self.land_complete = True
        if not moving:
            if self.stage == Stage.LOITER:
                self._loiter_progress()
            return
        if self._rover_reached():
            if self.stage == Stage.RTL_RETURN:
                self.stage = Stage.IDLE
                self.target = None
                if self.mode == 10 and self.nav_item is not None and self.nav_item.command == NAV_RTL:
                    self._nav_complete()
                return
            self._goto_progress(True)

    def _rover_reached(self) -> bool:
        assert self.target is not None
        radius = max(0.05, self._p("WP_RADIUS"))
        dn, de = self.target[0] - self.body.north_m, self.target[1] - self.body.east_m
        if math.hypot(dn, de) <= radius:
            return True
        # past the finish line (AR_WPNav): the target is behind the vehicle and close
        yaw = math.radians(self.body.yaw_deg)
        ahead = dn * math.cos(yaw) + de * math.sin(yaw)
        return ahead < 0 and math.hypot(dn, de) <= radius + max(self._p("WP_OVERSHOOT"), 0.0) and \
            abs(self.body.speed_m_s) > 0.1
