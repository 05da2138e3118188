"""The rover's route on a road snapshot: network first, raster for new tracks, items the guard accepts.

:func:`plan_rover_route` is the daemon's planning step (pure: a snapshot in, a
:class:`~gcs.daemon.types.RoutePlan` out):

1. **on the known network** (:func:`gcs.routing.network.plan_on_network`): along the centrelines
   of the passable prior stretches;
2. **on the raster** (:func:`gcs.routing.frontier.plan_route`: RRT or grid), which also holds the
   new tracks the detector found off the network (accepted only on evidence:
   :mod:`gcs.roads.new_tracks`); it is taken only where the network has no exact route, or where
   its exact route is shorter than :data:`RASTER_GAIN` times the network's (which only a new track
   off the network can make it);
3. the chosen path becomes **items** (:func:`gcs.routing.guard.route_items`): from the rover's own
   position, every leg inside the passable road less the rover's half-width and the corner margin;
4. **the guard** (:func:`gcs.routing.guard.check_route`) checks ``rover -> item 1 -> ...`` against
   the same map; a candidate it refuses gives way to the next, and if none passes the plan
   carries ``refused`` (the daemon does not push it). Items the rover may round off the mapped
   road (a turn made at one point) are ``cautions``, told with the push.
"""

from __future__ import annotations

import math

import numpy as np

from gcs.daemon.types import RoadSnapshot, RoutePlan
from gcs.routing.result import PlanResult
from gcs.settings import Settings

__all__ = ["plan_rover_route", "resume_item", "rover_turns"]

#: The raster's exact route is taken over the network's only when it is this much shorter.
RASTER_GAIN = 0.85
#: An approximate route's frontier is chosen on the prior network with the roads within this
#: distance of a blocked stretch's centre closed (half a stretch, and some).
BLOCK_R_M = 6.0
#: A rover farther than this from passable road (m) is not driven back to it in a straight line.
#: A rover only ever stops on passable road, but the map may then draw a blocked or unknown stretch's
#: extension round where it stands (up to ``doubt_extend_m`` 12 m along the road, plus the road's
#: half-width): at 8 m a sweep world held its rover for good 14 m inside one. Beyond this, it is off
#: the road (a yard).
MAX_START_OFF_M = 20.0


def rover_turns(settings: Settings):
    """How the rover rounds its items (:class:`gcs.routing.rover_turns.RoverTurnParams`) at its speed."""
    from gcs.routing.rover_turns import RoverTurnParams

    return RoverTurnParams(wp_speed_m_s=settings.rover_speed_m_s)


def _lonlat(georef, xy: np.ndarray) -> tuple[tuple[float, float], ...]:
    lon, lat = georef.pixel_to_lonlat(xy[:, 0], xy[:, 1])
    return tuple((float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat)))


def _candidates(snapshot: RoadSnapshot, start: tuple[float, float], goal: tuple[float, float],
                settings: Settings, gsd: float) -> list[PlanResult]:
    """Plans in the order they are preferred (see the module docstring); unreachable ones left out
    unless all are."""
    from gcs.routing.frontier import RouteParams, plan_route
    from gcs.routing.network import plan_on_network

    snap_px = settings.route_snap_m / gsd
    # the raster planners keep the rover's half-width and the corner margin from the road's edge,
    # so that their path lies where the items may (route_items)
    clearance_px = (settings.rover_width_m + 2 * settings.route_corner_margin_m) / gsd
    params = RouteParams(planner=settings.route_planner, snap_px=snap_px, goal_snap_px=snap_px,
                         start_slack_px=settings.route_start_slack_m / gsd, vehicle_width_px=clearance_px)
    raster = plan_route(snapshot.road, start, goal, known=snapshot.known, params=params, rng=settings.seed)
    if snapshot.network is None:
        return [raster]
    blocked = np.zeros((0, 2))
    if snapshot.blocked_lonlat:
        ll = np.asarray(snapshot.blocked_lonlat, float).reshape(-1, 2)
        col, row = snapshot.georef.lonlat_to_pixel(ll[:, 0], ll[:, 1])
        blocked = np.column_stack([np.atleast_1d(col), np.atleast_1d(row)])
    net = plan_on_network(snapshot.network, snapshot.road, start, goal, known=snapshot.known, snap_px=snap_px,
                          goal_snap_px=snap_px, blocked_px=blocked, block_r_px=BLOCK_R_M / gsd)
    exact = [p for p in (net, raster) if p.status.value == "exact"]
    if net.status.value == "exact" and raster.status.value == "exact" and raster.length_px < RASTER_GAIN * net.length_px:
        order = [raster, net]
    elif exact:
        order = exact + [p for p in (net, raster) if p not in exact]
    else:
        order = [net, raster]
    ok = [p for p in order if p.ok]
    return ok or [net, raster]


def plan_rover_route(snapshot: RoadSnapshot, start_lonlat: tuple[float, float], goal_lonlat: tuple[float, float],
                     settings: Settings) -> RoutePlan:
    """The route the rover is to drive from ``start_lonlat`` (its position) to ``goal_lonlat``.

    ``waypoints_lonlat`` begins with the rover's own position (the mission's home, not an item),
    then the items. A plan every candidate of which the guard refused has ``refused`` set.
    """
    from gcs.routing.guard import allowed_area, check_route, route_items

    g = snapshot.georef
    gsd = float(g.gsd_m)
    px = []
    for ll in (start_lonlat, goal_lonlat):
        col, row = g.lonlat_to_pixel(ll[0], ll[1])
        px.append((float(col), float(row)))
    cands = _candidates(snapshot, px[0], px[1], settings, gsd)
    if not cands[0].ok:
        return RoutePlan("unreachable", reason=str(cands[0].stats.get("reason") or "no road path"),
                         planner=cands[0].planner)
    allowed = allowed_area(snapshot.road, snapshot.known, settings.rover_width_m / gsd)
    turns = rover_turns(settings)
    refusals = []
    for res in cands:
        items = route_items(allowed, px[0], res.array, corner_margin_px=settings.route_corner_margin_m / gsd,
                            turns=turns, res_m_px=gsd, road=snapshot.road)
        verdict = check_route(allowed, px[0], items, max_start_off_px=MAX_START_OFF_M / gsd, turns=turns,
                              res_m_px=gsd, road=snapshot.road)
        status = str(getattr(res.status, "value", res.status))
        reason = None if status == "exact" else str(res.stats.get("target_reason") or "intermediate goal")
        pts = _lonlat(g, np.vstack([np.asarray(px[0]), items]))
        plan = RoutePlan(status, pts, float(res.length_px) * gsd, reason, planner=res.planner,
                         cautions=verdict.cautions)
        if verdict.ok:
            return plan
        at = _lonlat(g, np.asarray([verdict.at_xy]))[0] if verdict.at_xy else None
        where = f" near {at[1]:.6f}, {at[0]:.6f}" if at else ""
        by = f" by {verdict.worst_px * gsd:.1f} m" if math.isfinite(verdict.worst_px) else ""
        refusals.append((plan, f"{res.planner} route refused: {verdict.reason}{by}{where}"))
    plan = refusals[0][0]
    return RoutePlan(plan.status, plan.waypoints_lonlat, plan.length_m, plan.reason, planner=plan.planner,
                     refused="; ".join(w for _, w in refusals))


def resume_item(snapshot: RoadSnapshot, rover_lonlat: tuple[float, float],
                items_lonlat: tuple[tuple[float, float], ...], settings: Settings) -> tuple[int | None, str]:
    """The item (1-based mission seq) a stopped rover is to drive to first, from where it stands *now*.

    The route was planned from where the rover was when planning began; by the time it is uploaded
    the rover has moved on (or stopped a little further), and ArduPilot drives the straight line from
    wherever it is to its current item. So the first item is chosen again from the rover's present
    position: the item at the end of the piece of route nearest the rover, or the next ones, or the
    earlier ones, whichever first gives a leg the guard accepts. ``(None, why)`` when none does.
    """
    from gcs.routing.guard import allowed_area, check_route

    g = snapshot.georef
    gsd = float(g.gsd_m)
    pts = np.asarray([rover_lonlat, *items_lonlat], float)
    col, row = g.lonlat_to_pixel(pts[:, 0], pts[:, 1])
    xy = np.column_stack([np.atleast_1d(col), np.atleast_1d(row)])
    rover, items = xy[0], xy[1:]
    if len(items) == 0:
        return None, "no items"
    allowed = allowed_area(snapshot.road, snapshot.known, settings.rover_width_m / gsd)
    line = np.vstack([items[:1], items]) if len(items) == 1 else items
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((rover - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
    near = int(np.argmin(np.hypot(*(a + ab * t[:, None] - rover).T))) + 1  # 0-based index into items
    order = list(range(near, len(items))) + list(range(near - 1, -1, -1))
    last = ""
    for j in order:
        verdict = check_route(allowed, (float(rover[0]), float(rover[1])), items[j:],
                              max_start_off_px=MAX_START_OFF_M / gsd, turns=rover_turns(settings), res_m_px=gsd,
                              road=snapshot.road)
        if verdict.ok:
            return j + 1, ""
        last = verdict.reason + (f" by {verdict.worst_px * gsd:.1f} m" if math.isfinite(verdict.worst_px) else "")
    return None, f"no item the rover can drive to on the road from where it stands ({last})"
