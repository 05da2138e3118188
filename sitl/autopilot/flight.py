"""Flight control of the simulated vehicle: copter stages, RTL, landing, auto-disarm (the rover
drives in :mod:`sitl.autopilot.rover.drive`).

:class:`FlightControl` is a mixin of :class:`sitl.autopilot.vehicle.VehicleSim` and works on its
state.
"""

from __future__ import annotations

import math

from sitl.autopilot import modes
from sitl.autopilot.mission import (
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_WAYPOINT,
)
from sitl.autopilot.nav_state import MissionState, Stage
from sitl.autopilot.physics import CopterLimits, copter_step

__all__ = ["FlightControl"]


class FlightControl:
    """Copter/rover stage logic (mixin of :class:`~sitl.autopilot.vehicle.VehicleSim`)."""

    def _start_rtl(self) -> None:
        hn, he = self.home_local()
        if self.kind == modes.ROVER:  # ModeRTL::_enter: wp_nav.init, then drive home
            self.stage = Stage.RTL_RETURN
            self.target = (hn, he, self.body.alt_m)
            self._rover_nav_init()
            self._rover_go((hn, he))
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
        # motors.cpp auto_disarm_check: landed with the throttle low for DISARM_DELAY s disarms,
        # in AUTO too while the mission waits for MISSION_START (or throttle); a takeoff under way
        # (GUIDED, or AUTO started) and a landing keep the motors armed
        taking_off = self.stage == Stage.TAKEOFF and (self.mode != 3 or self.auto_armed)
        if delay > 0 and self.land_complete and not taking_off and self.stage != Stage.LAND:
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
