"""Getting a stuck rover out: it stood against something the map did not show (see :mod:`gcs.routing.stuck`).

One :class:`StuckMonitor` per routed rover watches its state (every ``telemetry_interval_s / 2``).
When :class:`gcs.routing.stuck.StuckWatch` says it is stuck, the monitor, holding the router's
``push_lock`` so that no route is pushed meanwhile:

1. notes it (events, ``/status``: the route's reason "stuck at ...");
2. closes the place it touched on the router's map (:meth:`RoverRouter.close_place`);
3. uploads ``home, DO_SET_REVERSE 1, the way back along its own track, DO_SET_REVERSE 0`` and
   drives it (HOLD, then AUTO from item 1), until it stands at the end or ``back_timeout_s``;
4. sets it forward again (COMMAND DO_SET_REVERSE 0: a mission replaced before its last item
   would leave it reversed) and asks the router for a new route from where it is.

With FS_CRASH_CHECK set, the rover's own crash check ("Crash: Going to HOLD", then HOLD, or
disarmed with 2) says it first: a new crash text while it drives a route starts the same rescue
at once (re-armed if it was disarmed). A HOLD without one is the operator's, and left alone.

Stuck again near the same place, it backs out twice as far, then three times; a fourth time
the route is marked "stuck" and the operator is told (the rover holds).
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from typing import Any

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem
from gcs.routing.stuck import StuckParams, StuckWatch, TrackMemory, back_out_points, contact_point

__all__ = ["StuckMonitor"]

logger = logging.getLogger(__name__)

DO_SET_REVERSE = 194
VEHICLE_TYPE_ROVER = 10
ATTEMPTS = 3
SAME_PLACE_M = 4.0
BACK_SPEED_M_S = 0.5  # the slowest a backing rover is allowed for (the timeout)


class StuckMonitor:
    """Watches one rover for being stuck and backs it out (see the module).

    Parameters
    ----------
    ctx : gcs.daemon.context.Context
    router : gcs.daemon.route.RoverRouter
        The rover's router: its agent (``router.rover``), route, push lock, closed places.
    params : StuckParams, optional
        Default: ``settings.rover_stuck_s`` as the window.
    """

    def __init__(self, ctx: Any, router: Any, params: StuckParams | None = None):
        self.ctx = ctx
        self.router = router
        self.params = params or StuckParams(window_s=ctx.settings.rover_stuck_s)
        self.watch = StuckWatch(self.params)
        self.track = TrackMemory(step_m=0.5, keep_m=max(30.0, 4 * ATTEMPTS * self.params.back_m))
        self.attempts: list[tuple[tuple[float, float], int]] = []  # (contact, attempt)
        self.backing = False
        self._crashes_seen: int | None = None  # the vehicle's crash_count when last looked at

    async def run(self) -> None:
        if self.params.window_s <= 0:
            return
        period = max(0.05, self.ctx.settings.telemetry_interval_s / 2)
        while not self.ctx.stop.is_set():
            if await self.ctx.sleep(period):
                return
            try:
                await self.tick()
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a failed back-out is reported; the watch goes on
                self.backing = False
                self.ctx.error(f"{self.router.name} stuck watch: {type(exc).__name__}: {exc}")

    # -- watching ---------------------------------------------------------------------------------
    def _target_m(self, st: Any) -> float:
        """Distance (m) from the rover to the item it drives to (inf: not known)."""
        from gcs.routing.push import distance_m

        route = self.router.uploaded_route
        if route is None or st.mission_seq < 1:
            return math.inf
        for it in route:
            if it.seq == st.mission_seq and it.command == int(MavCmd.NAV_WAYPOINT):
                return distance_m((st.lon_deg, st.lat_deg), (it.y, it.x))
        return math.inf

    async def tick(self) -> None:
        vehicle = self.router.rover.vehicle
        if vehicle is None or self.backing:
            return
        st = vehicle.state
        here = (st.lon_deg, st.lat_deg)
        if not all(map(math.isfinite, here)):
            return
        self.track.add(here)
        on_route = (self.router.uploaded_route is not None and self.ctx.settings.drive_rover
                    and self.router.publish.get("route_status") == "driving")
        if self._crashes_seen is None or not on_route:
            self._crashes_seen = st.crash_count
        elif st.crash_count > self._crashes_seen and st.mode != "AUTO":
            # FS_CRASH_CHECK set: the rover's own crash check held (or disarmed) it against something
            # (its HEARTBEAT may follow the text: until it shows the new mode, wait)
            self._crashes_seen = st.crash_count
            self.watch.reset()
            await self.rescue(vehicle, here, st.heading_deg, self._target_m(st), why=st.last_crash_text)
            return
        driving = on_route and st.armed and st.mode == "AUTO"
        target_m = self._target_m(st) if driving else math.inf
        if self.watch.sample(time.monotonic(), here, st.heading_deg, driving, target_m):
            self.watch.reset()
            await self.rescue(vehicle, here, st.heading_deg, target_m)

    # -- getting out -------------------------------------------------------------------------------
    def _attempt(self, contact: tuple[float, float]) -> int:
        from gcs.routing.push import distance_m

        n = 1 + max((k for c, k in self.attempts if distance_m(c, contact) < SAME_PLACE_M), default=0)
        self.attempts.append((contact, n))
        return n

    async def rescue(self, vehicle: Any, here: tuple[float, float], heading_deg: float, target_m: float,
                     why: str | None = None) -> None:
        """Back the rover out and have it routed round the place it touched (see the module); ``why``:
        the vehicle's own crash text, when its crash check stopped it."""
        p, r, store = self.params, self.router, self.ctx.store
        contact = contact_point(here, heading_deg if math.isfinite(heading_deg) else 0.0, p.ahead_m)
        attempt = self._attempt(contact)
        where = f"{here[1]:.6f}, {here[0]:.6f}"
        far = f"{target_m:.0f} m from its next item" if math.isfinite(target_m) else "short of its next item"
        why = (f"stuck at {where}: {why!r}, {far}" if why else
               f"stuck at {where}: armed in AUTO, not moving for {p.window_s:g} s, {far}")
        if attempt > ATTEMPTS:
            r.publish(route_status="stuck", route_reason=f"{r.name} {why}; backed out {ATTEMPTS} times: "
                      "needs the operator")
            store.note(f"{r.name} {why}; backed out {ATTEMPTS} times already: holding, needs the operator")
            async with r.push_lock:
                await vehicle.set_mode("HOLD", timeout=self.ctx.settings.arm_timeout_s)
                r.uploaded_route = None
            return
        back_m = p.back_m * attempt
        back = back_out_points(self.track.points[:-1], here, heading_deg, back_m)
        r.close_place(contact, p.closed_r_m)
        store.note(f"{r.name} {why}; backing {back_m:g} m along its track, then routing round the place it "
                   f"touched ({contact[1]:.6f}, {contact[0]:.6f})")
        r.publish(route_status="backing", route_reason=f"{r.name} {why}: backing out")
        self.backing = True
        try:
            async with r.push_lock:
                await self._back_out(vehicle, here, back)
        finally:
            self.backing = False
            self.track.clear()
        r.replan_now()

    async def _back_out(self, vehicle: Any, here: tuple[float, float], back: list[tuple[float, float]]) -> None:
        r, s = self.router, self.ctx.settings
        alt = vehicle.state.alt_msl_m if math.isfinite(vehicle.state.alt_msl_m) else 0.0
        items = [MissionItem(seq=0, command=int(MavCmd.NAV_WAYPOINT), frame=int(MavFrame.GLOBAL), current=1,
                             x=here[1], y=here[0], z=alt),
                 MissionItem(seq=1, command=DO_SET_REVERSE, frame=int(MavFrame.MISSION), param1=1.0)]
        for lon, lat in back:
            items.append(MissionItem(seq=len(items), command=int(MavCmd.NAV_WAYPOINT),
                                     frame=int(MavFrame.GLOBAL_RELATIVE_ALT), x=lat, y=lon, z=0.0))
        items.append(MissionItem(seq=len(items), command=DO_SET_REVERSE, frame=int(MavFrame.MISSION), param1=0.0))
        if vehicle.state.mode == "AUTO":
            await vehicle.set_mode("HOLD", timeout=s.arm_timeout_s)
        await r.rover.upload_mission(vehicle, tuple(items), vehicle_type=VEHICLE_TYPE_ROVER)
        r.uploaded_route = None  # the next route is uploaded and started
        await vehicle.set_current(1)
        await vehicle.set_mode("AUTO", timeout=s.arm_timeout_s)
        if not vehicle.state.armed:  # FS_CRASH_CHECK 2 disarmed it
            await vehicle.arm_when_ready(timeout_s=s.arm_timeout_s, mode="AUTO")
        end, last_nav = back[-1], items[-2].seq
        from gcs.routing.push import distance_m

        length = sum(distance_m(a, b) for a, b in zip([here, *back], back))
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        timeout = 10.0 + length / BACK_SPEED_M_S
        while loop.time() - t0 < timeout:
            st = vehicle.state
            done = st.mission_seq > last_nav or (distance_m((st.lon_deg, st.lat_deg), end) < 1.0
                                                 and st.groundspeed_m_s < 0.1)
            if done or st.mode != "AUTO":
                break
            if await self.ctx.sleep(0.1):
                return
        st = vehicle.state
        self.ctx.store.note(f"{r.name} backed {distance_m(here, (st.lon_deg, st.lat_deg)):.1f} m out "
                            f"({loop.time() - t0:.1f} s); planning its route from there")
        try:
            await vehicle.command_long(DO_SET_REVERSE, 0.0)
        except Exception as exc:  # noqa: BLE001 - reported; the next route's start holds it anyway
            self.ctx.error(f"{r.name}: forward again not acknowledged ({type(exc).__name__}: {exc})")
        if vehicle.state.mode == "AUTO":
            await vehicle.set_mode("HOLD", timeout=s.arm_timeout_s)
