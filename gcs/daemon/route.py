"""The route task: plan the rover route on the latest road snapshot, push and drive it."""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from collections.abc import Sequence

from autopilot_bridge.missionfile import MissionFile
from autopilot_bridge.types import MissionItem
from gcs.daemon.types import (
    MIN_ROUTE_M,
    VEHICLE_TYPE_ROVER,
    RoutePlan,
    route_geojson,
    route_mission_items,
    wait_reporter,
    write_atomic,
)

logger = logging.getLogger(__name__)

#: After HOLD, wait up to this long for the rover to stop before its new mission is uploaded.
HOLD_SETTLE_S = 5.0
STOPPED_M_S = 0.3


class RouteTasks:
    """Mixin of :class:`gcs.daemon.core.Daemon`: the route task: plan the rover route on the latest road snapshot, push and drive it."""

    async def _route_task(self) -> None:
        s = self.settings
        while not self._stop.is_set():
            ev = asyncio.ensure_future(self._route_request.wait())
            stop = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait({ev, stop}, return_when=asyncio.FIRST_COMPLETED)
            ev.cancel()
            stop.cancel()
            if self._stop.is_set():
                return
            wait = self._last_route_at + s.replan_min_interval_s - time.monotonic()
            if wait > 0 and await self._sleep(wait):
                return
            self._route_request.clear()
            self._last_route_at = time.monotonic()
            await self._plan_and_push_route()

    async def _plan_and_push_route(self) -> None:
        s = self.settings
        snapshot = self._snapshot
        start = self._rover_lonlat()
        if snapshot is None or start is None:
            why = "no road map yet" if snapshot is None else "no rover position yet"
            self.store.update_pipeline(route_status="waiting", route_reason=why)
            return
        self.store.update_pipeline(route_status="planning", route_reason=None)
        plan = await asyncio.to_thread(self.stages.plan_route, snapshot, start, s.rover_goal_lonlat)
        self.store.update_pipeline(route_frames=snapshot.frames)
        geo = route_geojson(plan, goal_lonlat=s.rover_goal_lonlat)
        path = await asyncio.to_thread(write_atomic, s.out_dir / "route.geojson", json.dumps(geo).encode())
        self.store.set_artifact("route.geojson", path)
        pending = await asyncio.to_thread(self._images_pending)
        if not plan.ok:
            self._last_route_status = "unreachable"
            reason = plan.reason if not pending else f"{plan.reason} (not final: {pending} images still to process)"
            self.store.update_pipeline(route_status="unreachable", route_reason=reason, route_length_m=None)
            self.store.note(f"route unreachable: {reason}")
            # while the survey flies, or pictures wait to be processed, the map is still growing
            if self._survey_finished() and not pending:
                self._request_flight_replan(start, snapshot)
            return
        if plan.refused:
            await self._refuse_route(plan)
            return
        self._last_route_status = plan.status
        self.store.update_pipeline(route_status=plan.status, route_length_m=plan.length_m, route_reason=plan.reason)
        if plan.status == "approximate" and self._survey_finished() and not pending:
            self._request_flight_replan(start, snapshot)  # the map ends before the goal: map further
        if (plan.length_m or 0.0) < MIN_ROUTE_M:  # already there (goal or intermediate goal)
            self.store.update_pipeline(route_status="arrived" if plan.status == "exact" else plan.status)
            return
        rs = self._vehicle_status("rover")
        home_alt = rs.alt_msl_m if rs is not None and rs.alt_msl_m is not None else 0.0
        items = route_mission_items(plan.waypoints_lonlat, home_lonlat=start, home_alt_msl_m=home_alt)
        mf = MissionFile.from_items(items, vehicle_type=VEHICLE_TYPE_ROVER)
        self.store.set_mission("rover_route", mf, vehicle_type=VEHICLE_TYPE_ROVER)
        await asyncio.to_thread(self._export_mission, "rover_route", mf, None, VEHICLE_TYPE_ROVER)
        await self._push_route(mf.items, plan)

    async def _refuse_route(self, plan: RoutePlan) -> None:
        """The guard refused every candidate: nothing is pushed, and a rover driving an older route
        holds where it is (that route was planned on an older map) until a route passes."""
        self._last_route_status = "refused"
        self.store.update_pipeline(route_status="refused", route_reason=plan.refused, route_length_m=None)
        self.store.note(f"rover route not pushed: {plan.refused}")
        rover = self._vehicles.get("rover")
        if rover is None or self._uploaded_route is None or rover.state.mode != "AUTO":
            return
        from autopilot_bridge import BridgeError

        try:
            await rover.set_mode("HOLD", timeout=self.settings.arm_timeout_s)
        except (BridgeError, TimeoutError) as exc:
            self._error(f"rover not held after a refused route ({type(exc).__name__}: {exc})")
            return
        self._uploaded_route = None  # the next route that passes is uploaded and started
        self.store.note("rover: held until a route passes the guard")

    async def _push_route(self, items: tuple[MissionItem, ...], plan: RoutePlan) -> None:
        from autopilot_bridge import BridgeError

        rover = self._vehicles.get("rover")
        if rover is None:
            self.store.note("route planned; rover not connected, not uploaded")
            return
        if self._uploaded_route is not None and _same_route(self._uploaded_route, items):
            return
        try:
            if self.settings.drive_rover:
                await self._hold_rover(rover)
            await self._upload_mission("rover", rover, items, vehicle_type=VEHICLE_TYPE_ROVER)
        except (BridgeError, TimeoutError) as exc:  # e.g. DENIED: another GCS holds the rover's mission
            # no new road map may come to ask again: ask now (planned again after replan_min_interval_s)
            self._error(f"rover route not uploaded ({type(exc).__name__}: {exc}); trying again")
            self._route_request.set()
            return
        self._uploaded_route = items
        await asyncio.to_thread(_log_route, self.settings.out_dir / "route_history.jsonl", plan, items)
        self.store.update_pipeline(route_status="uploaded")
        self.store.note(f"rover route uploaded: {len(items) - 1} items, {plan.length_m or 0:.0f} m ({plan.status})")
        for caution in plan.cautions:
            self.store.note(f"rover route: {caution}")
        if self.settings.drive_rover and await self._start_rover(rover, items):
            self.store.update_pipeline(route_status="driving")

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
        waiting = wait_reporter(self.store, "rover", "route_status", "route_reason")
        await rover.set_mode("HOLD", timeout=self.settings.arm_timeout_s, on_wait=waiting("HOLD"))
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

        timeout = self.settings.arm_timeout_s

        waiting = wait_reporter(self.store, "rover", "route_status", "route_reason")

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
            self._uploaded_route = None  # not driving it: the next request uploads and starts it again
            self.store.update_pipeline(route_status="failed", route_reason=f"rover: {exc}")
            raise
        if (self.store.snapshot.pipeline.route_reason or "").startswith("rover: waiting for"):
            self.store.update_pipeline(route_reason=None)
        return True

    async def _first_item(self, rover, items: Sequence[MissionItem]) -> int | None:
        """The mission seq to start at (see :meth:`_start_rover`); None (and a replan) when none passes."""
        from gcs.daemon.route_plan import resume_item

        nav = [it for it in items[1:] if it.command == 16]
        here = (rover.state.lon_deg, rover.state.lat_deg)
        snapshot = self._snapshot
        if snapshot is None or not all(math.isfinite(v) for v in here) or not nav:
            return nav[0].seq if nav else None
        k, why = await asyncio.to_thread(resume_item, snapshot, here, tuple((it.y, it.x) for it in nav),
                                         self.settings)
        if k is None:
            self._uploaded_route = None
            self.store.update_pipeline(route_status="refused", route_reason=f"rover not started: {why}")
            self.store.note(f"rover not started on its new route: {why}; planning again from where it is")
            self._route_request.set()
            return None
        if k > 1:
            self.store.note(f"rover starts its new route at item {k} (it stands past the first ones)")
        return nav[k - 1].seq

    def _drive_again(self, why: str) -> None:
        """Replan the route from where the rover is, upload it and start it (the route task).

        For a rover whose mission was replaced under it: a finished AUTO mission is not started
        again by MISSION_SET_CURRENT alone, and the rover may have been taken off its route.
        """
        p = self.store.snapshot.pipeline
        if self._uploaded_route is None or p.route_status == "arrived" or not self.settings.drive_rover:
            return
        self.store.note(f"rover: {why}; replanning its route from where it is and driving it")
        self._uploaded_route = None  # pushed and started even if the plan is the same
        self._last_route_at = -math.inf
        self._route_request.set()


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
