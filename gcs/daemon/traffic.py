"""The fleet's rovers on one map: each route pushed only as far as the traffic allows.

:class:`FleetTraffic` wraps :class:`gcs.routing.traffic.TrafficController` for the daemon. Every router
asks it, right before a push, how much of its fresh route its rover may drive now (:meth:`allow`): the
whole route, or the part up to a hold point clear of another rover's way (a one-lane stretch it holds,
a crossing, a rover ahead). The rover then drives that prefix and stops at its end (an ArduPilot rover
holds at the end of its mission). :meth:`run` looks again every ``check_s`` with every rover's live
position and remaining route, and asks a rover's router to plan and push again when what it may drive
changed: released, its hold point moved on (a leader went ahead) or back (a new conflict).

Routes and positions are in one local metric frame (:class:`gcs.geo.crs.LocalFrame`); a rover's
remaining route is its last pushed full route from the point nearest where it stands. A rover that has
no route yet (planning its first, or none found) stands where it is: the others keep clear of it. Every zone is
reserved whatever the road's width there (the controller shortens routes, it never moves them aside),
so the road's free half-width, which only names a zone "narrow", is not computed (a distance transform
of the whole map per snapshot, in the daemon's own process).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from gcs.daemon.context import Context
from gcs.daemon.types import RoadSnapshot

__all__ = ["FleetTraffic", "TrafficGate", "remaining_route"]

logger = logging.getLogger(__name__)

LonLat = tuple[float, float]

#: A hold point that moved on by more than this (m) is pushed again (the rover drives on to it).
MOVED_ON_M = 8.0
#: ... or back by more than this (a new conflict nearer the rover).
MOVED_BACK_M = 2.0
#: A rover with less than this left of its route stands at its end (its goal, or a frontier).
PARKED_M = 3.0

#: ``make_way(name, avoid lonlat or None, other lonlat or None)``: see :class:`FleetTraffic`.
MakeWay = Callable[[str, "Sequence[LonLat] | None", "LonLat | None"], None]


def remaining_route(route_xy: np.ndarray, pos_xy: Sequence[float]) -> np.ndarray:
    """The part of ``route_xy`` ahead of the point nearest ``pos_xy``, starting at ``pos_xy``.

    >>> remaining_route(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]]), (4.0, 1.0)).tolist()
    [[4.0, 1.0], [10.0, 0.0], [10.0, 10.0]]
    """
    import shapely
    from shapely.ops import substring

    route = np.asarray(route_xy, float).reshape(-1, 2)
    if len(route) < 2:
        return np.vstack([np.asarray(pos_xy, float)[None, :], route])
    line = shapely.LineString(route)
    s = line.project(shapely.Point(pos_xy))
    ahead = substring(line, s, line.length)
    pts = np.asarray(ahead.coords, float).reshape(-1, 2)
    return np.vstack([np.asarray(pos_xy, float)[None, :], pts[1:]]) if len(pts) > 1 else \
        np.vstack([np.asarray(pos_xy, float)[None, :], route[-1:]])


@dataclasses.dataclass
class TrafficGate:
    """What one rover was last allowed to drive (what its router pushed)."""

    full: bool = True
    hold_xy: tuple[float, float] | None = None


class FleetTraffic:
    """Traffic control for the daemon's rovers (see the module docstring).

    Parameters
    ----------
    ctx : Context
    rovers : sequence of (name, position) pairs
        ``position()`` -> the rover's (lon, lat) or None.
    snapshot : callable
        ``snapshot()`` -> the latest :class:`RoadSnapshot` (its road raster: the free half-widths).
    replan : callable
        ``replan(name)``: plan and push that rover's route again now.
    make_way : callable, optional
        ``make_way(name, avoid, other_at)``: rover ``name``, standing at the end of its route on
        another's way, drives aside off ``avoid`` (that rover's remaining route, (lon, lat)s; it
        stands at ``other_at``) and waits; ``make_way(name, None, None)``: it may drive back.
    hold : callable, optional
        ``hold(name, why)``: stop rover ``name`` where it stands, now. Called when a check finds that
        a rover must stop sooner than the route it drives (a new conflict), before ``replan``: a
        plan on a big map may take many seconds, and the rover would drive on into the conflict
        meanwhile (in a demo one drove 1.4 m past another during such a plan).
    """

    def __init__(self, ctx: Context, rovers: Sequence[tuple[str, Callable[[], LonLat | None]]], *,
                 snapshot: Callable[[], RoadSnapshot | None], replan: Callable[[str], None],
                 check_s: float = 2.0, make_way: MakeWay | None = None,
                 hold: Callable[[str, str], None] | None = None):
        from gcs.routing.traffic import TrafficController, TrafficParams

        self.ctx = ctx
        self.positions = dict(rovers)
        self.snapshot = snapshot
        self.replan = replan
        self.check_s = check_s
        self.controller = TrafficController(TrafficParams(gap_m=3.0))
        self.routes: dict[str, np.ndarray] = {}  # each rover's last full route (local metres)
        self.gates: dict[str, TrafficGate] = {name: TrafficGate() for name, _ in rovers}
        self._frame: Any = None
        self._half: tuple[int, Any] | None = None  # (snapshot frames, half_width_at)
        #: Also tell which zones are one-lane (a distance transform of the map per snapshot).
        self.with_widths = False
        self.make_way = make_way
        self.hold = hold
        self._stops: dict[str, tuple[float, float]] = {}  # rovers the last check stops: their hold points
        self._parked_checks: dict[tuple[str, str], int] = {}  # (waiter, parked) -> checks in a row
        #: Rovers making way: name -> (the rover it makes way for, where it stood (local m)).
        self.making_way: dict[str, tuple[str, tuple[float, float]]] = {}
        self._asides: list[tuple[str, Any, Any]] = []  # the make-way calls of the last check

    # -- geometry ----------------------------------------------------------------------------------
    def _xy(self, lonlat: Sequence[LonLat]) -> np.ndarray:
        from gcs.geo.crs import LocalFrame

        ll = np.asarray(lonlat, float).reshape(-1, 2)
        if self._frame is None:
            self._frame = LocalFrame.around(float(ll[0, 0]), float(ll[0, 1]))
        x, y = self._frame.to_xy(ll[:, 0], ll[:, 1])
        return np.column_stack([x, y]).astype(float)

    def _lonlat(self, xy: np.ndarray) -> list[LonLat]:
        lon, lat = self._frame.to_lonlat(xy[:, 0], xy[:, 1])
        return [(float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat))]

    def _half_width(self) -> Any:
        """The road's free half-width along the routes (only when ``with_widths``: informative)."""
        if not self.with_widths:
            return None
        snap = self.snapshot()
        if snap is None or snap.georef is None or self._frame is None:
            return None
        if self._half is None or self._half[0] != snap.frames:
            from gcs.routing.traffic_geom import raster_half_width

            g, frame = snap.georef, self._frame

            def xy_to_px(xy: np.ndarray) -> np.ndarray:
                lon, lat = frame.to_lonlat(xy[:, 0], xy[:, 1])
                col, row = g.lonlat_to_pixel(np.asarray(lon), np.asarray(lat))
                return np.column_stack([col, row])

            self._half = (snap.frames, raster_half_width(np.asarray(snap.road, bool), float(g.gsd_m), xy_to_px))
        return self._half[1]

    def _plans(self, fresh: dict[str, np.ndarray]) -> list[Any]:
        from gcs.routing.traffic import RoverPlan

        s = self.ctx.settings
        plans = []
        for name in self.positions:
            got = (self._here(name), fresh[name]) if name in fresh else self._remaining(name)
            if got is None or got[0] is None:
                continue
            xy, ahead = got
            plans.append(RoverPlan(rover_id=name, xy_m=(float(xy[0]), float(xy[1])), route_m=ahead,
                                   half_width_m=s.rover_width_m / 2, speed_m_s=s.rover_speed_m_s))
        return plans

    # -- what the routers ask ----------------------------------------------------------------------
    def allow(self, name: str, position: LonLat, route_lonlat: Sequence[LonLat]) -> tuple[list[LonLat], str | None]:
        """How much of ``route_lonlat`` rover ``name``, at ``position``, may drive now: the prefix from
        ``position`` (the route itself when it may drive all of it) and why it stops short (None: it
        does not). The route, from ``position`` on, is kept as the rover's route for the other rovers.
        Blocking (a worker thread)."""
        route = self._xy(route_lonlat)
        if len(route) > 1:  # from where it stands (planned from where it stood: it may have driven on since)
            route = remaining_route(route, self._xy([position])[0])
        self.routes[name] = route
        plan = self.controller.step(self._plans({name: route}), self._half_width())
        a = plan.allowances.get(name)
        if a is None or a.status.value == "go":
            self.gates[name] = TrafficGate(full=True)
            return list(route_lonlat), None
        why = "; ".join(w.reason for w in a.waits[:1]) or f"yields to {', '.join(a.yields_to)}"
        self.gates[name] = TrafficGate(full=False, hold_xy=a.hold_xy_m)
        for cycle in plan.deadlocks:
            if name in cycle:
                self.ctx.error(f"traffic: {' and '.join(cycle)} wait for each other")
        return self._lonlat(np.asarray(a.prefix_m, float)), why

    # -- the task ----------------------------------------------------------------------------------
    async def run(self) -> None:
        """Every ``check_s``: ask a router to push again when what its rover may drive changed."""
        while not await self.ctx.sleep(self.check_s):
            if not self.routes or len(self.positions) < 2:  # a rover without a route still stands in the way
                continue
            try:
                changed = await asyncio.to_thread(self.check)
            except Exception as exc:  # noqa: BLE001 - published; the next check tries again
                logger.exception("traffic check failed")
                self.ctx.error(f"traffic: {type(exc).__name__}: {exc}")
                continue
            stops, self._stops = self._stops, {}
            for name, why in changed:
                self.ctx.store.note(f"traffic: {name} {why}")
                if name in stops and self.hold is not None:  # stopped now, then pushed as far as it may go
                    self.gates[name] = TrafficGate(full=False, hold_xy=stops[name])
                    self.hold(name, why)
                self.replan(name)
            asides, self._asides = self._asides, []
            for name, avoid, other in asides:
                if self.make_way is not None:
                    self.make_way(name, avoid, other)

    def check(self) -> list[tuple[str, str]]:
        """The rovers whose allowance changed since their last push, and how (blocking). Also
        decides who makes way (called from :meth:`run`)."""
        plan = self.controller.step(self._plans({}), self._half_width())
        if self.make_way is not None:
            self._asides.extend(self._make_way_calls(plan))
        out = []
        for name, a in plan.allowances.items():
            gate = self.gates.get(name, TrafficGate())
            go = a.status.value == "go"
            if gate.full and not go:
                out.append((name, f"must wait: {'; '.join(w.reason for w in a.waits[:1])}"))
                self._stops[name] = a.hold_xy_m
            elif not gate.full and go:
                out.append((name, "may go on"))
            elif not gate.full and gate.hold_xy is not None:
                moved = float(np.hypot(a.hold_xy_m[0] - gate.hold_xy[0], a.hold_xy_m[1] - gate.hold_xy[1]))
                pos = self.positions[name]()
                if pos is None:
                    continue
                here = self._xy([pos])[0]
                ahead_new = np.hypot(*(np.asarray(a.hold_xy_m) - here))
                ahead_old = np.hypot(*(np.asarray(gate.hold_xy) - here))
                if moved > MOVED_ON_M and ahead_new > ahead_old:
                    out.append((name, "may drive on to a farther hold point"))
                elif moved > MOVED_BACK_M and ahead_new < ahead_old:
                    out.append((name, "must stop sooner"))
                    self._stops[name] = a.hold_xy_m
        return out

    # -- making way --------------------------------------------------------------------------------
    def _here(self, name: str) -> np.ndarray | None:
        """Rover ``name``'s position (local metres), or None."""
        pos = self.positions[name]() if name in self.positions else None
        return None if pos is None else self._xy([pos])[0]

    def _remaining(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """Rover ``name``'s position and remaining route (local metres), or None. A rover without a
        route yet (its first plan, or none found) stands where it is, on the road: its route is that
        point."""
        here = self._here(name)
        if here is None:
            return None
        route = self.routes.get(name)
        return here, (np.array([here, here]) if route is None else remaining_route(route, here))

    def _make_way_calls(self, plan: Any) -> list[tuple[str, Any, Any]]:
        """Who is to drive aside now (a rover that waits, on two checks in a row, for one standing at
        the end of its route on its way) and who may drive back (the rover it made way for has left
        the place it stood clear). ``(name, avoid lonlat or None, other lonlat or None)`` each."""
        from gcs.routing.traffic_geom import sample_route

        clear = self.controller.params.gap_m + self.ctx.settings.rover_width_m + self.controller.params.margin_m
        calls: list[tuple[str, Any, Any]] = []
        for name, (other, spot) in list(self.making_way.items()):
            got = self._remaining(other)
            ahead = None if got is None else sample_route(got[0], got[1], 0.5)
            if ahead is None or ahead.length_m < PARKED_M or float(ahead.tree.query(spot)[0]) > clear + 1.0:
                del self.making_way[name]
                calls.append((name, None, None))
        seen: dict[tuple[str, str], int] = {}
        for waiter, a in plan.allowances.items():
            if a.status.value == "go":
                continue
            for parked in a.yields_to:
                if parked in self.making_way or waiter in self.making_way:
                    continue
                got = self._remaining(parked)
                if got is None or sample_route(got[0], got[1], 0.5).length_m >= PARKED_M:
                    continue
                key = (waiter, parked)
                seen[key] = self._parked_checks.get(key, 0) + 1
                mine = self._remaining(waiter)
                if seen[key] >= 2 and mine is not None:
                    self.making_way[parked] = (waiter, (float(got[0][0]), float(got[0][1])))
                    self.ctx.store.note(f"traffic: {parked} makes way for {waiter} (it stands at the end of its "
                                        f"route, on {waiter}'s way)")
                    calls.append((parked, self._lonlat(mine[1]), self._lonlat(mine[0][None, :])[0]))
        self._parked_checks = seen
        return calls
