"""Where a rover standing on another rover's way waits aside, on the road network.

A rover that has reached its goal (or stopped at the end of its route) may stand on the only way
another rover has to its own goal: two demo rovers had one goal on the other's road, and the
second waited for good, since no road is wide enough to pass a rover 3 m off. The parked rover
makes way instead: it drives, along roads it may use, to the nearest place that is at least
``clear`` from the other rover's remaining route (a side road, the far side of a junction), waits
there until the other has gone by, and drives back.

:func:`make_way_target` is pure (raster pixels of one road snapshot).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import shapely
from scipy.sparse.csgraph import dijkstra

from gcs.routing.network import RoadGraph, _matrix, near_points

__all__ = ["make_way_target"]

FloatArr = npt.NDArray[np.float64]


def make_way_target(graph: RoadGraph, ok: npt.NDArray[np.bool_], start: tuple[float, float],
                    avoid: npt.ArrayLike, clear_px: float, *, other_at: tuple[float, float] | None = None,
                    snap_px: float = 30.0) -> tuple[float, float] | None:
    """The node nearest ``start`` along the usable network (edges on ``ok``) that lies at least
    ``clear_px`` from the polyline ``avoid`` (the other rover's remaining route), reached without
    passing within ``clear_px`` of ``other_at`` (where that rover stands); None when there is none.

    Parameters
    ----------
    graph : RoadGraph
    ok : (H, W) bool
        The routable raster of the snapshot (passable and mapped).
    start : (x, y)
        Where the rover that makes way stands (px).
    avoid : (K, 2)
        The other rover's remaining route (px).
    clear_px : float
        The distance to keep from it (the traffic's zone distance and a stopping margin).
    other_at : (x, y), optional
        The other rover's position: no edge that comes within ``clear_px`` of it is driven.
    snap_px : float
        ``start`` joins the nearest usable edge within this distance.

    Examples
    --------
    A T: the rover stands on the stem's road at (50, 0), which the other rover drives along; the
    side road leaves at (60, 0) to (60, 40).

    >>> g = RoadGraph.build([np.array([[0.0, 0.0], [100.0, 0.0]]), np.array([[60.0, 0.0], [60.0, 40.0]])])
    >>> ok = np.ones((50, 110), bool)
    >>> x, y = make_way_target(g, ok, (50.0, 0.0), [[0.0, 0.0], [100.0, 0.0]], 12.0)
    >>> bool(x == 60.0 and y >= 12.0)
    True
    """
    usable = graph.usable(np.asarray(ok, bool))
    if other_at is not None:
        usable &= ~near_points(graph, [other_at], clear_px)
    es, ds, ps = graph.nearest_on(start, usable)
    if es < 0 or ds > snap_px:
        return None
    a, b = (int(v) for v in graph.edges[es])
    dist = dijkstra(_matrix(graph, usable), indices=[a, b])
    cost = np.minimum(dist[0] + math.dist(ps, graph.xy[a]), dist[1] + math.dist(ps, graph.xy[b]))
    reach = np.flatnonzero(np.isfinite(cost))
    if len(reach) == 0:
        return None
    line = np.asarray(avoid, float).reshape(-1, 2)
    geom = shapely.LineString(line) if len(line) > 1 else shapely.Point(line[0])
    far = shapely.distance(geom, shapely.points(graph.xy[reach])) >= clear_px
    if not far.any():
        return None
    best = reach[far][np.argmin(cost[reach[far]])]
    return float(graph.xy[best, 0]), float(graph.xy[best, 1])
