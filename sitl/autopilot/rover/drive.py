"""How the simulated rover drives: waypoint navigation, the chassis, the world, the crash check.

:class:`RoverDrive` is a mixin of :class:`sitl.autopilot.vehicle.VehicleSim` and works on its state:

* AUTO waypoints, GUIDED targets and RTL go through ArduPilot's waypoint controller
  (:mod:`sitl.autopilot.rover.nav`): ``ModeAuto::do_nav_wp`` passes the next nav command's location
  unless the command holds (param1 > 0, LOITER_*), so corners are blended;
* the chassis (:func:`sitl.autopilot.physics.rover_step`) limits speed changes and turning;
* with a world (``--world``) the rover cannot move into an obstacle: it stays where it
  touched it, and says "Stuck: <class> at <lat>, <lon>" (WARNING) once per contact;
* ``Rover::crash_check`` (10 Hz): with FS_CRASH_CHECK set, an armed rover in an autopilot
  mode that stands still (under 0.08 m/s and 0.08 rad/s) with its throttle over 5 % for 2 s
  says "Crash: Going to HOLD" (EMERGENCY) and changes to HOLD; FS_CRASH_CHECK 2 also disarms.
"""

from __future__ import annotations

import math

from sitl.autopilot.geo import offset_deg
from sitl.autopilot.mission import (
    NAV_CMDS,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_SPLINE_WAYPOINT,
    NAV_WAYPOINT,
    Item,
)
from sitl.autopilot.nav_state import Stage
from sitl.autopilot.physics import RoverLimits, rover_step
from sitl.autopilot.rover.nav import (
    NavParams,
    WPNav,
    nav_init,
    nav_stop,
    nav_update,
    set_desired_location,
)

__all__ = ["RoverDrive"]

SEV_EMERGENCY, SEV_WARNING = 0, 4
HOLD = 4
AUTOPILOT_MODES = frozenset({5, 10, 11, 12, 15})  # Mode::is_autopilot_mode (LOITER AUTO RTL SMART_RTL GUIDED)
CRASH_TRIGGER_S = 2.0      # CRASH_CHECK_TRIGGER_SEC
CRASH_VEL_MIN = 0.08       # CRASH_CHECK_VEL_MIN (m/s and rad/s)
CRASH_THROTTLE_MIN = 5.0   # CRASH_CHECK_THROTTLE_MIN (%)
SPEED_P = 0.2              # ATC_SPEED_P default: the speed controller's proportional part
STUCK_CLEAR_M = 1.0        # a new contact is reported once the rover got this far from the last one
WP_CMDS = (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_LOITER_TURNS)


class RoverDrive:
    """Rover driving (mixin of :class:`~sitl.autopilot.vehicle.VehicleSim`)."""

    def _rover_reset(self) -> None:
        """Boot: a fresh controller, not stuck."""
        self.rnav = WPNav()
        self.rover_throttle_pct = 0.0
        self.crash_counter_s = 0.0
        self.stuck_at: tuple[float, float] | None = None

    # ------------------------------------------------------------------ targets
    def _rover_params(self) -> NavParams:
        speed = self.speed_override_m_s
        if self.stage == Stage.RTL_RETURN and self._p("RTL_SPEED") > 0:
            speed = self._p("RTL_SPEED")  # Mode::get_speed_default(rtl)
        return NavParams.from_params(self._p, speed=speed)

    def _rover_go(self, dest: tuple[float, float], next_dest: tuple[float, float] | None = None) -> None:
        """Drive to ``dest`` (then towards ``next_dest``): ``Mode::set_desired_location``."""
        set_desired_location(self.rnav, self.body, dest, next_dest, self._rover_params(), self.time_boot_s)

    def _rover_nav_init(self) -> None:
        """A mode that navigates was entered (``g2.wp_nav.init()``)."""
        nav_init(self.rnav)

    def _rover_start_wp(self, index: int, item: Item) -> None:
        """``ModeAuto::do_nav_wp``: a single destination when it holds there, else with the next."""
        assert self.target is not None
        dest = (self.target[0], self.target[1])
        stop = item.command in (NAV_LOITER_TIME, NAV_LOITER_UNLIM, NAV_LOITER_TURNS) or item.param1 > 0
        nxt = None if stop else self._next_nav_location(index + 1, dest)
        self._rover_go(dest, nxt)

    def _next_nav_location(self, start: int, here: tuple[float, float]) -> tuple[float, float] | None:
        """Location of the next nav command (``AP_Mission::get_next_nav_cmd``; DO_JUMPs followed,
        not counted); a command without a location (RTL, lat/lon 0) sanitizes to ``here``."""
        found = self._next_nav_cmd(start)
        if found is None:
            return None
        item = found[1]
        if item.command == NAV_RTL or (item.x == 0 and item.y == 0) or item.command not in NAV_CMDS:
            return here
        return self.local_of(item.lat_deg, item.lon_deg)

    # ------------------------------------------------------------------ step
    def _rover_chassis(self, p: NavParams) -> RoverLimits:
        return RoverLimits(accel_m_s2=max(0.1, p.accel), decel_m_s2=max(0.1, p.decel_max),
                           turn_max_g=max(0.05, p.turn_max_g), turn_radius_m=p.turn_radius, skid=p.skid)

    def _rover_logic(self, dt: float) -> None:
        b = self.body
        p = self._rover_params()
        moving = self.armed and self.stage in (Stage.GOTO, Stage.RTL_RETURN) and self.target is not None
        if moving:
            speed, rate = nav_update(self.rnav, b, dt, p, self.time_boot_s)
        else:
            speed, rate = nav_stop(self.rnav, b, dt, p)
        if not self.armed:
            speed, rate = 0.0, 0.0
        self.rover_throttle_pct = self._throttle_pct(speed)
        before = (b.north_m, b.east_m, b.yaw_deg)
        rover_step(b, dt, speed, math.degrees(rate), self._rover_chassis(p))
        self._world_contact(before, p.skid)
        self.land_complete = True
        self._crash_check(dt)
        if self.stage not in (Stage.GOTO, Stage.RTL_RETURN) or self.target is None:
            if self.stage == Stage.LOITER:
                self._loiter_progress()
            return
        if moving and self.rnav.reached:
            if self.stage == Stage.RTL_RETURN:
                self.stage = Stage.IDLE
                self.target = None
                if self.mode == 10 and self.nav_item is not None and self.nav_item.command == NAV_RTL:
                    self._nav_complete()
                return
            self._goto_progress(True)

    def _throttle_pct(self, desired_speed: float) -> float:
        """Throttle of the speed controller: feed-forward ``speed / CRUISE_SPEED * CRUISE_THROTTLE``
        plus ATC_SPEED_P times the speed error (``get_throttle_out_speed``, I and D left out)."""
        cruise = self._p("CRUISE_SPEED")
        ff = abs(desired_speed) / cruise * self._p("CRUISE_THROTTLE") if cruise > 0 else 0.0
        return min(100.0, ff + 100.0 * SPEED_P * abs(desired_speed - self.body.speed_m_s))

    # ------------------------------------------------------------------ the world
    def _world_contact(self, before: tuple[float, float, float], skid: bool) -> None:
        """Keep the rover out of obstacles: a step into one is undone and the rover stands."""
        world = getattr(self, "obstacles", None)
        if world is None:
            return
        b = self.body
        kind = world.hit(b.north_m, b.east_m)
        if kind is None or world.hit(before[0], before[1]) is not None:
            if self.stuck_at is not None and math.hypot(b.north_m - self.stuck_at[0],
                                                        b.east_m - self.stuck_at[1]) > STUCK_CLEAR_M:
                self.stuck_at = None
            return
        b.north_m, b.east_m = before[0], before[1]
        if not skid:
            b.yaw_deg = before[2]  # a car-like rover cannot turn without moving
            b.yaw_rate_deg_s = 0.0
        b.speed_m_s = b.vn_m_s = b.ve_m_s = 0.0
        if self.stuck_at is None:
            self.stuck_at = (b.north_m, b.east_m)
            lat, lon = offset_deg(self.origin[0], self.origin[1], b.north_m, b.east_m)
            self.hooks.text(SEV_WARNING, f"Stuck: {kind.replace('_', ' ')} at {lat:.7f}, {lon:.7f}")

    def _crash_check(self, dt: float) -> None:
        """``Rover::crash_check``: blocked for 2 s with the throttle up -> HOLD (and disarm)."""
        fs = int(self._p("FS_CRASH_CHECK"))
        if not self.armed or fs == 0 or self.mode not in AUTOPILOT_MODES:
            self.crash_counter_s = 0.0
            return
        b = self.body
        if (b.groundspeed_m_s >= CRASH_VEL_MIN or abs(math.radians(b.yaw_rate_deg_s)) >= CRASH_VEL_MIN
                or self.rover_throttle_pct < CRASH_THROTTLE_MIN):
            self.crash_counter_s = 0.0
            return
        self.crash_counter_s += dt
        if self.crash_counter_s < CRASH_TRIGGER_S - 1e-9:
            return
        self.crash_counter_s = 0.0
        self.hooks.text(SEV_EMERGENCY, "Crash: Going to HOLD")
        self.set_mode(HOLD)
        if fs == 2:
            self._disarm_now()
