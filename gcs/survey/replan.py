"""Replanning during the mission (thesis §4.1.3): a new survey from the rover's position.

When the mapped roads do not (yet) join the rover to its goal, the daemon asks
for a new flight: the traveling wave is re-run from the rover's current
position, roads known to be blocked are taken out of the prior network (so the
shortest path, and with it the corridor, goes round them, and the aircraft does
not re-photograph them), and road points inside the already mapped area are
left out.

Examples
--------
>>> import json, shapely
>>> from gcs.survey.roadnet import parse_geojson_roads
>>> from gcs.survey.camera import SITL_CAMERA, survey_geometry
>>> roads = {"type": "LineString", "coordinates": [[10.0, 48.0], [10.01, 48.0]]}
>>> net = parse_geojson_roads(json.dumps(roads))
>>> geo = survey_geometry(SITL_CAMERA, alt_m=60.0)
>>> mapped = shapely.box(9.99, 47.99, 10.005, 48.01)      # west half already mapped
>>> plan = replan_survey(net, current_lonlat=(10.004, 48.0), goal_lonlat=(10.01, 48.0),
...                      geometry=geo, mapped_lonlat=mapped)
>>> first, *rest = plan.waypoints_lonlat()      # the flight starts over the rover ...
>>> round(first[0], 4), round(first[1], 4)
(10.004, 48.0)
>>> bool(rest) and all(lon > 10.005 for lon, _ in rest)   # ... then maps only the unmapped half
True
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from gcs.survey.camera import CameraGeometry
from gcs.survey.corridor import build_corridor
from gcs.survey.planner import SurveyParams, SurveyPlan, plan_from_corridor
from gcs.survey.roadnet import RoadNetwork

__all__ = ["Deciding", "ReplanParams", "blocked_edge_mask", "deciding_stretches", "project_geometry",
           "replan_survey"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class ReplanParams:
    """Replanning knobs.

    Parameters
    ----------
    blocked_radius_m : float
        Road edges within this distance of a blocked point/polygon are removed.
    revisit_radius_m : float
        Mapped road points this close to a point to look at again are kept in the survey.
    piece_m : float
        Before blocked roads are taken out, the network's edges are cut into pieces at most this
        long: a blocked stretch takes its own piece of road out, not the whole segment between two
        vertices of the prior map (which may be a street hundreds of metres long, and hold the rover).
    """

    blocked_radius_m: float = 15.0
    revisit_radius_m: float = 12.0
    piece_m: float = 8.0


def project_geometry(network: RoadNetwork, geom_lonlat: object) -> object:
    """Project a shapely geometry from (lon, lat) degrees to the network's metres."""
    import shapely

    return shapely.transform(geom_lonlat, lambda ll: network.to_xy(ll[:, 0], ll[:, 1]))


def blocked_edge_mask(network: RoadNetwork, blocked_xy: object, radius_m: float) -> npt.NDArray[np.bool_]:
    """Edges that pass within ``radius_m`` of the blocked geometry (metres)."""
    import shapely

    if blocked_xy is None or shapely.is_empty(blocked_xy) or network.n_edges == 0:
        return np.zeros(network.n_edges, bool)
    a, b = network.xy_m[network.edges[:, 0]], network.xy_m[network.edges[:, 1]]
    lines = shapely.linestrings(np.stack((a, b), axis=1))
    return np.asarray(shapely.dwithin(lines, blocked_xy, radius_m), bool)


def replan_survey(
    network: RoadNetwork,
    *,
    current_lonlat: tuple[float, float],
    goal_lonlat: tuple[float, float],
    geometry: CameraGeometry,
    mapped_lonlat: object | None = None,
    blocked_lonlat: Sequence[object] = (),
    revisit_lonlat: Sequence[tuple[float, float]] = (),
    params: SurveyParams = SurveyParams(),
    replan: ReplanParams = ReplanParams(),
) -> SurveyPlan:
    """Plan a new survey from the rover's current position.

    Parameters
    ----------
    network : RoadNetwork
        The prior road network.
    current_lonlat, goal_lonlat : (lon, lat)
        The rover's position now and its goal.
    geometry : CameraGeometry
    mapped_lonlat : shapely geometry (lon, lat), optional
        Area already imaged and mapped (e.g. the union of image footprints): its road points are left out.
    blocked_lonlat : sequence of shapely geometries (lon, lat)
        Blocked spots (points or polygons): nearby roads are removed from the network.
    revisit_lonlat : sequence of (lon, lat)
        Points to photograph again although they are in the mapped area (road stretches whose
        passability is still unknown): corridor road points within ``replan.revisit_radius_m``
        of one are kept.
    params : SurveyParams
        ``corridor.require_path`` is ignored: when blockages cut start from goal the
        plan keeps the corridor box only (``plan.corridor.connected`` is False).

    Returns
    -------
    SurveyPlan
        With ``excluded_points`` (mapped points left out) and ``blocked_edges`` set.
    """
    import shapely

    net = network
    blocked_n = 0
    if blocked_lonlat:
        blocked_xy = project_geometry(network, shapely.union_all(list(blocked_lonlat)))
        pieces = network.subdivided(replan.piece_m)
        mask = blocked_edge_mask(pieces, blocked_xy, replan.blocked_radius_m)
        blocked_n = int(mask.sum())
        net = pieces.without_edges(mask)
    start = network.to_xy(*current_lonlat)
    goal = network.to_xy(*goal_lonlat)
    # from the rover itself: cut off by the roads taken out, it has no path (never one from a road elsewhere)
    cparams = dataclasses.replace(params.corridor, require_path=False, main_network_fallback=False)
    corridor = build_corridor(net, start, goal, params=cparams)
    excluded = 0
    if mapped_lonlat is not None:
        mapped_xy = project_geometry(network, mapped_lonlat)
        pts = corridor.points_xy_m
        inside = np.zeros(0, bool)
        if pts.size:
            inside = np.asarray(shapely.contains_xy(mapped_xy, pts[:, 0], pts[:, 1]), bool)
            if len(revisit_lonlat) and inside.any():
                rv = network.to_xy(*np.asarray(revisit_lonlat, float).reshape(-1, 2).T).reshape(-1, 2)
                d2 = ((pts[:, None, :] - rv[None, :, :]) ** 2).sum(-1).min(1)
                inside &= d2 > replan.revisit_radius_m ** 2
        excluded = int(inside.sum())
        corridor = dataclasses.replace(corridor, points_xy_m=pts[~inside], on_path=corridor.on_path[~inside])
    logger.info("replan: %d blocked edges removed, %d mapped points left out, connected=%s",
                blocked_n, excluded, corridor.connected)
    return plan_from_corridor(corridor, geometry, params=params, excluded_points=excluded, blocked_edges=blocked_n)


@dataclasses.dataclass(frozen=True)
class Deciding:
    """The stretches an operator's verdict would open the way on (see :func:`deciding_stretches`).

    Attributes
    ----------
    lonlat : tuple of (lon, lat)
        The doubtful stretches (in the order given) that the shortest way round the blocked ones
        passes over: confirmed passable, they give the rover that way; empty when no way is left
        even through every doubtful stretch (the blockages alone cut the rover off).
    length_m : float or None
        That way's length on the prior network (None: no way).
    """

    lonlat: tuple[tuple[float, float], ...] = ()
    length_m: float | None = None


def deciding_stretches(
    network: RoadNetwork,
    *,
    current_lonlat: tuple[float, float],
    goal_lonlat: tuple[float, float],
    blocked_lonlat: Sequence[tuple[float, float]] = (),
    doubt_lonlat: Sequence[tuple[float, float]] = (),
    area_lonlat: Sequence[tuple[float, float]] | None = None,
    replan: ReplanParams = ReplanParams(),
) -> Deciding:
    """Which doubtful stretches stand between the rover and its goal once the survey has nothing left to fly.

    The daemon goes round stretches still unknown after every look (a canopy over the road, a
    driveway's grey touching it: the evidence leans one way, not far enough), and when that cuts
    the rover off it stops rather than drive over what it cannot see. A person looking at the
    picture can often tell; this names what to look at: the shortest way on the prior network
    round the ``blocked_lonlat`` stretches only, and the ``doubt_lonlat`` ones on it (within
    ``replan.blocked_radius_m`` of its road, as the replan takes them out). With ``area_lonlat``
    (the area of operations the rover's routes keep to) the way keeps to it as well: a stretch
    past it has no picture to judge it by, and no route would use it.
    """
    import shapely

    if not len(doubt_lonlat):
        return Deciding()
    net = network.subdivided(replan.piece_m)
    if len(blocked_lonlat):
        blocked_xy = project_geometry(network, shapely.MultiPoint([tuple(p) for p in blocked_lonlat]))
        net = net.without_edges(blocked_edge_mask(net, blocked_xy, replan.blocked_radius_m))
    if area_lonlat is not None and len(area_lonlat) >= 3:
        ring = np.asarray(area_lonlat, float).reshape(-1, 2)
        area = shapely.Polygon(network.to_xy(ring[:, 0], ring[:, 1]).reshape(-1, 2))
        ends = net.xy_m[net.edges.reshape(-1)]
        inside = np.asarray(shapely.contains_xy(area, ends[:, 0], ends[:, 1]), bool).reshape(-1, 2).all(1)
        net = net.without_edges(~inside)
    cparams = dataclasses.replace(SurveyParams().corridor, require_path=False, main_network_fallback=False)
    corridor = build_corridor(net, network.to_xy(*current_lonlat), network.to_xy(*goal_lonlat), params=cparams)
    if not corridor.connected or len(corridor.path_xy_m) < 2:
        return Deciding()
    path = shapely.LineString(corridor.path_xy_m)
    ll = np.asarray(doubt_lonlat, float).reshape(-1, 2)
    pts = network.to_xy(ll[:, 0], ll[:, 1]).reshape(-1, 2)
    near = np.asarray(shapely.dwithin(path, shapely.points(pts), replan.blocked_radius_m), bool)
    on = tuple((float(a), float(b)) for (a, b), k in zip(doubt_lonlat, near) if k)
    return Deciding(on, round(float(corridor.path_length_m), 1)) if on else Deciding()
