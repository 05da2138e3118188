"""The router: plan the rover route on the latest road snapshot, guard it, push and drive it.

:class:`RoverRouter` routes one rover (a :class:`Rover`: a :class:`gcs.daemon.vehicles.VehicleAgent`)
on the road snapshots it is given (:meth:`~RoverRouter.set_snapshot`), through the rover's agent;
when the map does not reach the goal it asks a :class:`Replanner` (the survey coordinator) for a
flight replan. The rover's agent tells it, through callbacks, of a route restored, adopted after a
crash or to drive again after a reboot.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from autopilot_bridge.missionfile import MissionFile
from autopilot_bridge.types import MissionItem
from gcs.daemon.context import Context
from gcs.daemon.make_way import MAKE_WAY_GAP_M, WayAside
from gcs.daemon.router_parts import Replanner, Rover, Traffic
from gcs.daemon.types import (
    MIN_ROUTE_M,
    VEHICLE_TYPE_ROVER,
    RoadSnapshot,
    RoutePlan,
    Stages,
    TaskBoard,
    export_mission,
    finite_lonlat,
    route_geojson,
    route_mission_items,
    wait_reporter,
    write_atomic,
)

__all__ = ["HOLD_SETTLE_S", "STOPPED_M_S", "Replanner", "Rover", "RoverRouter"]

logger = logging.getLogger(__name__)

#: A route is planned again at most every PLAN_BUDGET times as long as its last plan took.
PLAN_BUDGET = 3.0

#: After HOLD, wait up to this long for the rover to stop before its new mission is uploaded.
HOLD_SETTLE_S = 5.0
STOPPED_M_S = 0.3


class RoverRouter:
    """Routes one rover to the goal on the road snapshots it is given.

    Parameters
    ----------
    ctx : Context
    stages : Stages
        ``plan_route``.
    rover : Rover
    replanner : Replanner
    images_pending : callable
        ``images_pending() -> int`` (run in a worker thread): images not in the road map yet.
    mission : str
        The name of the rover's mission (store, exports).
    name : str
        The rover's name ("rover", "rover2", ...: its task in ``/status``, its notes).
    goal_lonlat, start_lonlat : (lon, lat), optional
        Its goal, and where it starts before it reports a position (default: the settings'
        ``rover_goal_lonlat`` / ``rover_start_lonlat``).
    primary : bool
        The fleet's first rover: its route is also the pipeline's ``route_*`` summary.
    files_suffix : str
        Appended to its output files' names (``route<suffix>.geojson``, ``route_history<suffix>.jsonl``).
    traffic : Traffic, optional
        A fleet's traffic control: only the part of a route the rover may drive now is pushed (it
        stops at the end of it, a hold point clear of another rover's way), the rest when released.

    Attributes
    ----------
    snapshot : RoadSnapshot or None
        The road map routes are planned on.
    last_status : str or None
        The last route's status ("exact", "approximate", "unreachable", "refused"; journaled).
    uploaded_route : tuple of MissionItem, or None
        The route the rover holds and drives (None: the next route is uploaded and started).
    """

    def __init__(self, ctx: Context, stages: Stages, rover: Rover, *, replanner: Replanner,
                 images_pending: Callable[[], int], mission: str = "rover_route", name: str = "rover",
                 goal_lonlat: tuple[float, float] | None = None, start_lonlat: tuple[float, float] | None = None,
                 primary: bool = True, files_suffix: str = "", traffic: Traffic | None = None):
        self.ctx = ctx
        self.stages = stages
        self.rover = rover
        self.replanner = replanner
        self.images_pending = images_pending
        self.mission = mission
        self.name = name
        self.goal_lonlat = goal_lonlat or ctx.settings.rover_goal_lonlat
        self.start_lonlat = start_lonlat or ctx.settings.rover_start_lonlat
        self.files_suffix = files_suffix
        self.traffic = traffic
        #: The last route planned, whole (the traffic may let the rover drive only part of it).
        self.planned_lonlat: list[tuple[float, float]] | None = None
        self.publish = TaskBoard(ctx.store, name, "route", "route_", primary=primary, mission=mission,
                                 goal_lonlat=self.goal_lonlat)
        self.snapshot: RoadSnapshot | None = None
        self.last_status: str | None = None
        self.uploaded_route: tuple[MissionItem, ...] | None = None
        self._request = asyncio.Event()
        #: Held while a route is planned and pushed, or the rover is backed out of a place it got
        #: stuck in (:mod:`gcs.daemon.stuck`): one mission at a time goes to the rover.
        self.push_lock = asyncio.Lock()
        #: Places the rover touched (centre (lon, lat), radius m), closed on the map it is routed on.
        self.closed: list[tuple[tuple[float, float], float]] = []
        self._closed_snapshot: tuple[Any, int, Any] | None = None
        self._plan_s = 0.0  # how long the last plan took
        self._last_route_at = -math.inf
        #: Set by the traffic when the rover, standing at the end of its route, is on another's way.
        self.aside = WayAside(clear_m=MAKE_WAY_GAP_M + ctx.settings.rover_width_m)
        self._holds: set[asyncio.Task[None]] = set()

    @property
    def _route_name(self) -> str:
        """"route " for the one rover, "rover2 route " in a fleet (the notes)."""
        return "route " if self.name == "rover" else f"{self.name} route "

    # -- asked from elsewhere --------------------------------------------------------------------
    def set_snapshot(self, snapshot: RoadSnapshot) -> None:
        """Route on this road map now."""
        self.snapshot = snapshot
        self.ctx.store.update_pipeline(map_frames=snapshot.frames)
        self._request.set()

    def replan_now(self) -> None:
        """Plan the route again at once (not after ``replan_min_interval_s``)."""
        self._last_route_at = -math.inf
        self._request.set()

    def hold_now(self, why: str) -> None:
        """The traffic found a new conflict ahead: stop where it stands at once (the plan that then
        pushes the part it may drive can take many seconds on a big map)."""
        task = asyncio.get_running_loop().create_task(self._hold_for_traffic(why))
        self._holds.add(task)
        task.add_done_callback(self._holds.discard)

    def make_way(self, avoid_lonlat: Sequence[tuple[float, float]] | None,
                 other_lonlat: tuple[float, float] | None = None) -> None:
        """Drive aside, off ``avoid_lonlat`` (another rover's remaining route, that rover at
        ``other_lonlat``), and wait there; ``None``: back to the goal."""
        if avoid_lonlat is None:
            self.aside.release()
        else:
            self.aside.request(avoid_lonlat, other_lonlat)
        self.replan_now()

    def restore(self, uploaded_route: tuple[MissionItem, ...] | None, last_status: str | None) -> None:
        """The route the rover held and the last status, as the journal kept them (on resume)."""
        self.uploaded_route = uploaded_route
        self.last_status = last_status

    def close_place(self, centre_lonlat: tuple[float, float], radius_m: float) -> None:
        """Route round this place from now on (the rover touched something there)."""
        self.closed.append((centre_lonlat, radius_m))

    def planning_snapshot(self):
        """The snapshot routes are planned on: the road map inside the operating area
        (``operating_area_lonlat``, :mod:`gcs.routing.area`), with the :attr:`closed` places taken out."""
        snap = self.snapshot
        area = self.ctx.settings.operating_area_lonlat
        if snap is None or (not self.closed and area is None):
            return snap
        memo = self._closed_snapshot
        if memo is not None and memo[0] is snap and memo[1] == len(self.closed):
            return memo[2]
        import dataclasses

        from gcs.routing.area import keep_inside
        from gcs.routing.stuck import close_discs

        road = close_discs(keep_inside(snap.road, snap.georef, area), snap.georef, self.closed)
        out = dataclasses.replace(snap, road=road)
        self._closed_snapshot = (snap, len(self.closed), out)
        return out

    def rover_lonlat(self) -> tuple[float, float] | None:
        """Where the rover is (its last position, else ``rover_start_lonlat``)."""
        return finite_lonlat(self.rover.status()) or self.start_lonlat

    def survey_flight_done(self) -> None:
        """A survey flight ended: map further if the route does not reach the goal."""
        status = self.publish.get("route_status")
        if status in ("approximate", "unreachable") or (status in ("uploaded", "driving")
                                                         and self.last_status == "approximate"):
            start, snap = self.rover_lonlat(), self.snapshot
            if start is not None and snap is not None:
                self.replanner.request_flight_replan(start, snap, goal_lonlat=self.goal_lonlat)

    # -- the rover agent's hooks -----------------------------------------------------------------
    def mission_restored(self, why: str) -> None:
        """The rover's route was uploaded again: it may have finished the other mission (AUTO stays
        stopped on a new one)."""
        self._drive_again("its route was restored")

    def mission_adopted(self, items: tuple[MissionItem, ...]) -> None:
        """The upload under way at a crash had completed: the rover holds ``items``."""
        self.uploaded_route = items

    async def rebooted(self, vehicle: Any) -> None:
        """The rover rebooted (its mission re-verified): drive the route again if it was driving one."""
        # sent a route and not there yet (route_status may be "planning" this very moment)
        driving = self.uploaded_route is not None and self.publish.get("route_status") != "arrived"
        if driving and self.ctx.settings.drive_rover:
            self.ctx.store.note(f"{self.name}: driving the route again after its reboot")
            if await self._start_rover(vehicle, self.uploaded_route):
                self.publish(route_status="driving")

    # -- the task --------------------------------------------------------------------------------
    async def run(self) -> None:
        """The route task: plan and push on every request, at most every ``replan_min_interval_s`` (and
        every ``PLAN_BUDGET`` times the last planning's duration: on a big map with several rovers, plans
        on every new snapshot would keep a core busy for maps that are stale by the time they are
        driven; :meth:`replan_now` is not held back)."""
        s, stopping = self.ctx.settings, self.ctx.stop
        while not stopping.is_set():
            ev = asyncio.ensure_future(self._request.wait())
            stop = asyncio.ensure_future(stopping.wait())
            await asyncio.wait({ev, stop}, return_when=asyncio.FIRST_COMPLETED)
            ev.cancel()
            stop.cancel()
            if stopping.is_set():
                return
            every = max(s.replan_min_interval_s, PLAN_BUDGET * self._plan_s)
            wait = self._last_route_at + every - time.monotonic()
            if wait > 0 and await self.ctx.sleep(wait):
                return
            self._request.clear()
            self._last_route_at = time.monotonic()
            async with self.push_lock:
                await self.plan_and_push()

    async def plan_and_push(self) -> None:
        """Plan the route from the rover's position on the snapshot, publish it, push it if it passes."""
        s, store = self.ctx.settings, self.ctx.store
        snapshot = await asyncio.to_thread(self.planning_snapshot)
        start = self.rover_lonlat()
        if snapshot is None or start is None:
            why = "no road map yet" if snapshot is None else "no rover position yet"
            self.publish(route_status="waiting", route_reason=why)
            return
        self.publish(route_status="planning", route_reason=None)
        t0 = time.monotonic()
        aside = await asyncio.to_thread(self.aside.target, snapshot, start) if self.aside.active else None
        if self.aside.active and aside is None:
            store.note(f"{self.name} cannot make way: no place on the map off the other rover's way")
            self.aside.release()
        plan = await asyncio.to_thread(self.stages.plan_route, snapshot, start, aside or self.goal_lonlat)
        self._plan_s = time.monotonic() - t0
        if self.publish.primary:
            store.update_pipeline(route_frames=snapshot.frames)
        geo = route_geojson(plan, goal_lonlat=self.goal_lonlat)
        route_file = f"route{self.files_suffix}.geojson"
        path = await asyncio.to_thread(write_atomic, s.out_dir / route_file, json.dumps(geo).encode())
        store.set_artifact(route_file, path)
        pending = await asyncio.to_thread(self.images_pending)
        if not plan.ok:
            self.last_status = "unreachable"
            reason = plan.reason if not pending else f"{plan.reason} (not final: {pending} images still to process)"
            self.publish(route_status="unreachable", route_reason=reason, route_length_m=None)
            store.note(f"{self._route_name}unreachable: {reason}")
            # while the survey flies, or pictures wait to be processed, the map is still growing
            if self.replanner.finished() and not pending and aside is None:
                self.replanner.request_flight_replan(start, snapshot, goal_lonlat=self.goal_lonlat)
            return
        if plan.refused:
            await self._refuse_route(plan)
            return
        self.last_status = plan.status
        self.publish(route_status=plan.status, route_length_m=plan.length_m, route_reason=plan.reason)
        if plan.status == "approximate" and self.replanner.finished() and not pending and aside is None:
            # the map ends before the goal: map further
            self.replanner.request_flight_replan(start, snapshot, goal_lonlat=self.goal_lonlat)
        if (plan.length_m or 0.0) < MIN_ROUTE_M:  # already there (goal, intermediate goal, aside)
            self.publish(route_status="making way" if aside else "arrived" if plan.status == "exact" else plan.status)
            return
        waypoints = list(plan.waypoints_lonlat)
        self.planned_lonlat = waypoints
        if self.traffic is not None:  # from where it stands now (it may have driven on while this was planned)
            here = self.rover_lonlat() or start
            waypoints, held = await asyncio.to_thread(self.traffic.allow, self.name, here, waypoints)
            if held is not None:
                self.publish(route_reason=f"traffic: {held}")
                if _polyline_m(waypoints) < MIN_ROUTE_M:  # its hold point is where it stands
                    await self._hold_for_traffic(held)
                    return
        rs = self.rover.status()
        home_alt = rs.alt_msl_m if rs is not None and rs.alt_msl_m is not None else 0.0
        items = route_mission_items(waypoints, home_lonlat=start, home_alt_msl_m=home_alt)
        mf = MissionFile.from_items(items, vehicle_type=VEHICLE_TYPE_ROVER)
        store.set_mission(self.mission, mf, vehicle_type=VEHICLE_TYPE_ROVER)
        await asyncio.to_thread(export_mission, s.out_dir, self.mission, mf, None, VEHICLE_TYPE_ROVER)
        await self.push_route(mf.items, plan)

    async def _hold_for_traffic(self, why: str) -> None:
        """Stop where it stands until the traffic lets it on (the check asks for a new push then)."""
        from autopilot_bridge import BridgeError

        self.publish(route_status="holding", route_reason=f"traffic: {why}")
        rover = self.rover.vehicle
        if rover is None or rover.state.mode != "AUTO" or not rover.state.armed:
            return
        try:
            await rover.set_mode("HOLD", timeout=self.ctx.settings.arm_timeout_s)
        except (BridgeError, TimeoutError) as exc:
            self.ctx.error(f"{self.name} not held for the traffic ({type(exc).__name__}: {exc})")
            return
        self.uploaded_route = None  # the next route is uploaded and started
        self.ctx.store.note(f"{self.name}: holds for the traffic: {why}")

    async def _refuse_route(self, plan: RoutePlan) -> None:
        """The guard refused every candidate: nothing is pushed, and a rover driving an older route
        holds where it is (that route was planned on an older map) until a route passes."""
        self.last_status = "refused"
        self.publish(route_status="refused", route_reason=plan.refused, route_length_m=None)
        self.ctx.store.note(f"{self.name} route not pushed: {plan.refused}")
        rover = self.rover.vehicle
        if rover is None or self.uploaded_route is None or rover.state.mode != "AUTO":
            return
        from autopilot_bridge import BridgeError

        try:
            await rover.set_mode("HOLD", timeout=self.ctx.settings.arm_timeout_s)
        except (BridgeError, TimeoutError) as exc:
            self.ctx.error(f"{self.name} not held after a refused route ({type(exc).__name__}: {exc})")
            return
        self.uploaded_route = None  # the next route that passes is uploaded and started
        self.ctx.store.note(f"{self.name}: held until a route passes the guard")

    async def push_route(self, items: tuple[MissionItem, ...], plan: RoutePlan) -> None:
        """Upload ``items`` (the route ``plan``) to the rover through its agent and start it; a
        driving rover holds first. Skipped when the rover holds this route already."""
        from autopilot_bridge import BridgeError

        rover = self.rover.vehicle
        if rover is None:
            self.ctx.store.note(f"route planned; {self.name} not connected, not uploaded")
            return
        if self.uploaded_route is not None and _same_route(self.uploaded_route, items):
            return
        try:
            if self.ctx.settings.drive_rover:
                await self._hold_rover(rover)
            await self.rover.upload_mission(rover, items, vehicle_type=VEHICLE_TYPE_ROVER)
        except (BridgeError, TimeoutError) as exc:  # e.g. DENIED: another GCS holds the rover's mission
            # no new road map may come to ask again: ask now (planned again after replan_min_interval_s)
            self.ctx.error(f"{self.name} route not uploaded ({type(exc).__name__}: {exc}); trying again")
            self._request.set()
            return
        self.uploaded_route = items
        await asyncio.to_thread(_log_route, self.ctx.settings.out_dir / f"route_history{self.files_suffix}.jsonl",
                                plan, items)
        self.publish(route_status="uploaded")
        note = self.ctx.store.note
        note(f"{self.name} route uploaded: {len(items) - 1} items, {plan.length_m or 0:.0f} m ({plan.status})")
        for caution in plan.cautions:
            note(f"{self.name} route: {caution}")
        if self.ctx.settings.drive_rover and await self._start_rover(rover, items):
            self.publish(route_status="driving")

    async def _hold_rover(self, rover) -> None:
        """Stop a driving rover before its mission is replaced.

        ArduPilot writes an uploaded mission into storage while AUTO runs and then restarts the
        current command: the rover turns at once towards the *new* mission's item at its old
        index, wherever that is, and drives the straight line to it until told otherwise (in a
        demo world that leg ran 40 m across yards). Held, it waits on the road for the new route,
        which then starts from where it stands (:meth:`_start_rover`).
        """
        if rover.state.mode != "AUTO" or not rover.state.armed:
            return
        waiting = wait_reporter(self.ctx.store, self.name, "route_status", "route_reason", self.publish)
        await rover.set_mode("HOLD", timeout=self.ctx.settings.arm_timeout_s, on_wait=waiting("HOLD"))
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        while loop.time() - t0 < HOLD_SETTLE_S:
            speed = getattr(rover.state, "groundspeed_m_s", math.nan)
            if speed < STOPPED_M_S or (not math.isfinite(speed) and loop.time() - t0 > 1.0):
                return
            await asyncio.sleep(0.05)

    async def _start_rover(self, rover, items: Sequence[MissionItem]) -> bool:
        """Drive the new route from the item the guard accepts from where the rover stands now.

        The first item is chosen again from the rover's live position
        (:func:`gcs.daemon.route_plan.resume_item`): where no leg from there stays on passable road,
        the rover is not started (it holds) and the route is planned again from where it is.
        ArduPilot does not restart a finished mission on MISSION_SET_CURRENT alone
        (AP_Mission only records the index while the mission is stopped), so an
        AUTO rover goes through HOLD and back to AUTO, which resumes at the new
        current item. A disarmed rover takes AUTO at once (``Mode::enter`` skips the
        position checks while disarmed) and is then armed; a freshly booted one refuses
        until its EKF has a position, so arming is retried for ``arm_timeout_s`` with each
        reason in ``route_reason`` ("rover: waiting for pre-arm: Arm: Need Position
        Estimate"). After the timeout the start fails with the vehicle's own text and the
        route is uploaded and started again on the next route request.
        """
        from autopilot_bridge import NotReadyError

        timeout = self.ctx.settings.arm_timeout_s

        waiting = wait_reporter(self.ctx.store, self.name, "route_status", "route_reason", self.publish)

        seq = await self._first_item(rover, items)
        if seq is None:
            return False
        try:
            await rover.set_current(seq)
            if rover.state.mode == "AUTO":
                await rover.set_mode("HOLD", timeout=timeout, on_wait=waiting("HOLD"))
            await rover.set_mode("AUTO", timeout=timeout, on_wait=waiting("AUTO"))
            if not rover.state.armed:  # in AUTO: set again if the vehicle left it (its start-up's end)
                await rover.arm_when_ready(timeout_s=timeout, on_wait=waiting("pre-arm"), mode="AUTO")
        except NotReadyError as exc:
            self.uploaded_route = None  # not driving it: the next request uploads and starts it again
            self.publish(route_status="failed", route_reason=f"{self.name}: {exc}")
            raise
        if (self.publish.get("route_reason") or "").startswith(f"{self.name}: waiting for"):
            self.publish(route_reason=None)
        return True

    async def _first_item(self, rover, items: Sequence[MissionItem]) -> int | None:
        """The mission seq to start at (see :meth:`_start_rover`); None (and a replan) when none passes."""
        from gcs.daemon.route_plan import resume_item

        nav = [it for it in items[1:] if it.command == 16]
        here = (rover.state.lon_deg, rover.state.lat_deg)
        snapshot = await asyncio.to_thread(self.planning_snapshot)
        if snapshot is None or not all(math.isfinite(v) for v in here) or not nav:
            return nav[0].seq if nav else None
        items = tuple((it.y, it.x) for it in nav)
        fn = getattr(self.stages, "resume_item", None)
        k, why = await (asyncio.to_thread(fn, snapshot, here, items) if fn is not None else
                        asyncio.to_thread(resume_item, snapshot, here, items, self.ctx.settings))
        if k is None:
            self.uploaded_route = None
            self.publish(route_status="refused", route_reason=f"{self.name} not started: {why}")
            self.ctx.store.note(f"{self.name} not started on its new route: {why}; planning again from where it is")
            self._request.set()
            return None
        if k > 1:
            self.ctx.store.note(f"{self.name} starts its new route at item {k} (it stands past the first ones)")
        return nav[k - 1].seq

    def _drive_again(self, why: str) -> None:
        """Replan the route from where the rover is, upload it and start it (the route task).

        For a rover whose mission was replaced under it: a finished AUTO mission is not started
        again by MISSION_SET_CURRENT alone, and the rover may have been taken off its route.
        """
        if (self.uploaded_route is None or self.publish.get("route_status") == "arrived"
                or not self.ctx.settings.drive_rover):
            return
        self.ctx.store.note(f"{self.name}: {why}; replanning its route from where it is and driving it")
        self.uploaded_route = None  # pushed and started even if the plan is the same
        self._last_route_at = -math.inf
        self._request.set()


def _polyline_m(lonlat: Sequence[tuple[float, float]]) -> float:
    """Length (m) of a (lon, lat) polyline."""
    from gcs.routing.push import distance_m

    return sum(distance_m(a, b) for a, b in zip(lonlat, lonlat[1:]))


def _same_route(a: Sequence[MissionItem], b: Sequence[MissionItem]) -> bool:
    from autopilot_bridge.types import items_equal

    return len(a) == len(b) and all(items_equal(x, y) for x, y in zip(a[1:], b[1:]))


def _log_route(path, plan: RoutePlan, items: Sequence[MissionItem]) -> None:
    """Append the route just pushed to ``route_history.jsonl``: when, from where (the home item: the
    rover's position), its items (lon, lat), status, planner and length, so a drive can be replayed."""
    rec = {"t": time.time(), "status": plan.status, "planner": plan.planner, "length_m": plan.length_m,
           "rover_lonlat": [items[0].y, items[0].x] if items else None,
           "items_lonlat": [[it.y, it.x] for it in items[1:] if it.command == 16]}
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(rec) + "\n")
