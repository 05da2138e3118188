"""The AUTO mission executor of the simulated vehicle (``AP_Mission``).

A nav command runs until it verifies; then the DO commands between it and the
next nav command run (when the earlier nav command completes, as
``advance_current_nav_cmd`` does) and the next nav command starts.
``MISSION_ITEM_REACHED`` is sent for each completed nav command; copter prints
"Reached command #N", rover "Reached waypoint #N dist Dm". A mission upload
while the mission runs restarts the current waypoint command when it changed
(Copter and Rover ``ModeAuto``: "Auto mission changed, restarted command").

:class:`MissionExecutor` is a mixin of :class:`sitl.autopilot.vehicle.VehicleSim` and
works on its state.
"""

from __future__ import annotations

from sitl.autopilot import modes
from sitl.autopilot.mission import (
    DO_CHANGE_SPEED,
    DO_SET_REVERSE,
    DO_JUMP,
    NAV_CMDS,
    NAV_DELAY,
    NAV_LAND,
    NAV_LOITER_TIME,
    NAV_LOITER_TURNS,
    NAV_LOITER_UNLIM,
    NAV_RTL,
    NAV_SPLINE_WAYPOINT,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Item,
)
from sitl.autopilot.nav_state import MissionState, Stage

__all__ = ["MissionExecutor"]

SEV_CRITICAL, SEV_NOTICE, SEV_INFO = 2, 5, 6


class MissionExecutor:
    """AUTO mission execution (mixin of :class:`~sitl.autopilot.vehicle.VehicleSim`)."""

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

    def _next_cmd(self, index: int, *, count_jumps: bool = True) -> tuple[int, Item] | None:
        """``AP_Mission::get_next_cmd`` with DO_JUMP handling (counts incremented if ``count_jumps``)."""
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
                if times >= 0 and count_jumps:
                    self.jump_counts[index] = run + 1
                index = target
            else:
                index += 1
        return None

    def _next_nav_cmd(self, start: int) -> tuple[int, Item] | None:
        """``AP_Mission::get_next_nav_cmd``: the next nav command from ``start`` (jumps not counted)."""
        index = start
        for _ in range(255):
            found = self._next_cmd(index, count_jumps=False)
            if found is None or found[1].command in NAV_CMDS:
                return found
            index = found[0] + 1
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
        rover = self.kind == modes.ROVER  # Rover ModeAuto::exit_mission: NOTICE, then stops in AUTO
        self.hooks.text(SEV_NOTICE if rover else SEV_INFO, "Mission Complete")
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
        elif item.command == DO_SET_REVERSE and self.kind == modes.ROVER:  # ModeAuto::do_set_reverse
            self.set_reversed(item.param1 == 1)
        elif item.command == 179:  # DO_SET_HOME
            if item.param1 == 1 or (item.x == 0 and item.y == 0):
                self.set_home_here()
            else:
                self.set_home(item.lat_deg, item.lon_deg, item.z)
        self.hooks.run_do_command(item)

    def _start_nav(self, index: int, item: Item) -> None:
        changed = self.nav_index != index
        self.nav_index, self.nav_item = index, item
        self._watched_window = self._mission_window()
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
                self._rover_start_wp(index, item)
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
            self.hooks.text(SEV_INFO, f"Reached waypoint #{seq} dist {int(self._dist_to_target())}m")
        self.hooks.mission_item_reached(seq)
        self._advance(seq + 1)

    def _mission_window(self) -> tuple[Item | None, ...]:
        """The current nav command and the next three (what ``AP_Mission_ChangeDetector`` watches)."""
        if self.store is None or self.nav_index is None:
            return ()
        end = min(self.nav_index + 4, self.store.count())
        return tuple(self.store.read(i) for i in range(self.nav_index, end))

    def mission_changed(self) -> None:
        """A mission upload changed storage while AUTO runs (Copter and Rover ``ModeAuto``).

        When the current command or one of the next three changed and the vehicle is
        flying/driving to a waypoint, ``restart_current_nav_cmd`` re-reads the command at
        the current index: "Auto mission changed, restarted command".
        """
        if self.store is None or not self.mission_running() or self.nav_index is None:
            return
        window = self._mission_window()
        if window == getattr(self, "_watched_window", None):
            return
        self._watched_window = window
        if self.nav_item is None or self.nav_item.command not in (NAV_WAYPOINT, NAV_SPLINE_WAYPOINT):
            return
        item = window[0] if window else None
        if item is None:
            self.hooks.text(SEV_CRITICAL, "Auto mission changed but failed to restart command")
            return
        self._start_nav(self.nav_index, item)
        self.hooks.text(SEV_CRITICAL, "Auto mission changed, restarted command")
