"""The roads worth photographing between a start and a goal (thesis §4.1.1) and footprint pruning.

:func:`build_corridor` snaps start and goal onto the prior road network, runs
Dijkstra between them (``scipy.sparse.csgraph.dijkstra``), densifies every road
into points ``spacing_m`` apart and keeps the points within ``corridor_m`` of
the start-goal segment ("a box in the direction of the goal") plus every point
of the shortest path. :func:`prune_covered` then drops points that another
waypoint's image already covers (thesis §4.1.2 and §5.1.3: "the field of view
area can eliminate intermediate planned locations").

Examples
--------
>>> import numpy as np
>>> pts = np.array([[0, 0], [5, 0], [10, 0], [30, 0]], float)
>>> prune_covered(pts, np.zeros(2), cover_radius_m=12.0).tolist()
[0, 3]
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import numpy.typing as npt
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from gcs.survey.roadnet import RoadNetwork, RoadNetworkError, Snap

__all__ = [
    "Corridor",
    "CorridorParams",
    "build_corridor",
    "densify",
    "prune_covered",
    "segment_distance",
    "thin_path",
]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class CorridorParams:
    """Corridor knobs.

    Parameters
    ----------
    corridor_m : float
        Half-width of the box around the start-goal segment whose road points are kept.
    spacing_m : float
        Distance between densified road points.
    max_snap_m : float
        Start/goal farther than this from any road is an error.
    require_path : bool
        Raise when start and goal are not connected (False: keep the box points only).
    main_network_fallback : bool
        When start and goal snap to different pieces of the network, snap both to its largest
        piece instead (a prior map whose start lies on a stray fragment). A replan from the rover,
        with blocked roads taken out, sets it False: there a different piece means the rover is cut
        off, and a path from a road elsewhere is no way for it.
    """

    corridor_m: float = 150.0
    spacing_m: float = 10.0
    max_snap_m: float = 300.0
    require_path: bool = True
    main_network_fallback: bool = True


@dataclasses.dataclass(frozen=True, eq=False)
class Corridor:
    """The survey area: snapped ends, the shortest road path and the road points to image.

    Attributes
    ----------
    network : RoadNetwork
        The network with nodes at the snapped start and goal.
    start_xy_m, goal_xy_m : (2,) arrays
        Snapped start and goal.
    start_snap, goal_snap : Snap
    path_xy_m : (k, 2) array
        The Dijkstra path as a polyline (empty when not connected).
    path_length_m : float
        Its road length (``inf`` when not connected).
    points_xy_m : (N, 2) array
        Densified road points kept.
    on_path : (N,) bool array
        Which of them lie on the shortest path.
    """

    network: RoadNetwork
    start_xy_m: npt.NDArray[np.float64]
    goal_xy_m: npt.NDArray[np.float64]
    start_snap: Snap
    goal_snap: Snap
    path_xy_m: npt.NDArray[np.float64]
    path_length_m: float
    points_xy_m: npt.NDArray[np.float64]
    on_path: npt.NDArray[np.bool_]
    corridor_m: float

    @property
    def connected(self) -> bool:
        """Whether a road path joins start and goal."""
        return bool(np.isfinite(self.path_length_m))


def segment_distance(p: npt.ArrayLike, a: npt.ArrayLike, b: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Distance of points ``p`` (n, 2) to the segment ``a``-``b``.

    Examples
    --------
    >>> segment_distance([[0, 1], [2, 0], [-3, 4]], [0, 0], [1, 0]).tolist()
    [1.0, 1.0, 5.0]
    """
    P = np.atleast_2d(np.asarray(p, float))
    A, B = np.asarray(a, float), np.asarray(b, float)
    ab = B - A
    den = float(ab @ ab)
    t = np.zeros(len(P)) if den == 0 else np.clip((P - A) @ ab / den, 0.0, 1.0)
    return np.hypot(*(P - (A + t[:, None] * ab)).T)


def densify(
    network: RoadNetwork, spacing_m: float
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Points along every edge at most ``spacing_m`` apart (nodes included once).

    Returns
    -------
    xy_m : (N, 2) array
    edge : (N,) int array
        The edge an inner point lies on (-1 for nodes).
    node : (N,) int array
        The node a point is (-1 for inner points).
    """
    if not spacing_m > 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    lengths = network.lengths_m
    counts = np.maximum(np.ceil(lengths / spacing_m).astype(np.int64), 1)  # segments per edge
    inner = counts - 1
    edge_idx = np.repeat(np.arange(network.n_edges), inner)
    starts = np.repeat(np.cumsum(inner) - inner, inner)
    k = np.arange(edge_idx.size) - starts + 1
    t = k / counts[edge_idx]
    a = network.xy_m[network.edges[edge_idx, 0]]
    b = network.xy_m[network.edges[edge_idx, 1]]
    pts = a + t[:, None] * (b - a)
    used = np.zeros(network.n_nodes, bool)
    used[network.edges.ravel()] = True
    nodes = np.flatnonzero(used)
    xy = np.vstack((network.xy_m[nodes], pts))
    edge = np.concatenate((np.full(nodes.size, -1), edge_idx))
    node = np.concatenate((nodes, np.full(edge_idx.size, -1)))
    return xy, edge, node


def _snap_checked(network: RoadNetwork, xy: npt.NDArray[np.float64], what: str, max_snap_m: float) -> Snap:
    snap = network.snap(xy)
    if snap.distance_m > max_snap_m:
        raise RoadNetworkError(
            f"{what} is {snap.distance_m:.0f} m from the nearest road (limit {max_snap_m:.0f} m); "
            f"is it inside the road file's area?",
            path=network.source or None,
        )
    return snap


def _snap_pair(network: RoadNetwork, start: npt.NDArray[np.float64], goal: npt.NDArray[np.float64],
               params: CorridorParams) -> tuple[RoadNetwork, int, int, Snap, Snap]:
    s_snap = _snap_checked(network, start, "start", params.max_snap_m)
    g_snap = _snap_checked(network, goal, "goal", params.max_snap_m)
    labels = network.components()
    s_comp = labels[network.edges[s_snap.edge, 0]]
    g_comp = labels[network.edges[g_snap.edge, 0]]
    if s_comp != g_comp and params.main_network_fallback:
        big = int(np.bincount(labels).argmax())
        sub = network.without_edges(labels[network.edges[:, 0]] != big)
        s2, g2 = sub.snap(start), sub.snap(goal)
        if max(s2.distance_m, g2.distance_m) <= params.max_snap_m:
            logger.warning("corridor: start/goal snapped to different road pieces; using the main network "
                           "(snap %.0f m / %.0f m)", s2.distance_m, g2.distance_m)
            s_snap = _map_snap(network, sub, s2)
            g_snap = _map_snap(network, sub, g2)
    net, s_node = network.with_node_at(s_snap)
    g_snap = _resnap_after_split(net, g_snap)
    net, g_node = net.with_node_at(g_snap)
    return net, s_node, g_node, s_snap, g_snap


def _map_snap(full: RoadNetwork, sub: RoadNetwork, snap: Snap) -> Snap:
    """Translate a snap on ``sub`` (a subset of ``full``'s edges) back to ``full``'s edge index."""
    u, v = sub.edges[snap.edge]
    k = int(np.flatnonzero((full.edges[:, 0] == u) & (full.edges[:, 1] == v))[0])
    return Snap(k, snap.t, snap.xy_m, snap.distance_m)


def _resnap_after_split(net: RoadNetwork, snap: Snap) -> Snap:
    """The goal's edge may have been split by the start's node: snap again, on the same spot."""
    s = net.snap(np.asarray(snap.xy_m))
    return Snap(s.edge, s.t, s.xy_m, snap.distance_m)


def _path_polyline(net: RoadNetwork, s: int, g: int) -> tuple[npt.NDArray[np.float64], float, npt.NDArray[np.int64]]:
    dist, pred = dijkstra(net.graph(), directed=False, indices=s, return_predecessors=True)
    if not np.isfinite(dist[g]):
        return np.zeros((0, 2)), float("inf"), np.zeros(0, np.int64)
    nodes = [g]
    while nodes[-1] != s:
        nodes.append(int(pred[nodes[-1]]))
    nodes.reverse()
    return net.xy_m[nodes], float(dist[g]), np.asarray(nodes, np.int64)


def _path_edge_mask(net: RoadNetwork, nodes: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
    if nodes.size < 2:
        return np.zeros(net.n_edges, bool)
    pairs = {(min(a, b), max(a, b)) for a, b in zip(nodes[:-1].tolist(), nodes[1:].tolist())}
    return np.array([(int(u), int(v)) in pairs for u, v in net.edges], bool)


def build_corridor(
    network: RoadNetwork,
    start_xy_m: npt.ArrayLike,
    goal_xy_m: npt.ArrayLike,
    *,
    params: CorridorParams = CorridorParams(),
) -> Corridor:
    """Select the road points to survey between start and goal.

    Raises
    ------
    RoadNetworkError
        Empty network, start or goal farther than ``max_snap_m`` from a road, or
        (with ``require_path``) start and goal on disconnected parts of the network.
    """
    start, goal = np.asarray(start_xy_m, float), np.asarray(goal_xy_m, float)
    net, s_node, g_node, s_snap, g_snap = _snap_pair(network, start, goal, params)
    path_xy, path_len, path_nodes = _path_polyline(net, s_node, g_node)
    if not np.isfinite(path_len) and params.require_path:
        labels = net.components()
        raise RoadNetworkError(
            f"start and goal are on disconnected parts of the road network "
            f"({np.bincount(labels)[labels[s_node]]} and {np.bincount(labels)[labels[g_node]]} nodes; "
            f"{labels.max() + 1} pieces)",
            path=network.source or None,
        )
    xy, edge, node_idx = densify(net, params.spacing_m)
    s_xy, g_xy = net.xy_m[s_node], net.xy_m[g_node]
    in_box = segment_distance(xy, s_xy, g_xy) <= params.corridor_m
    node_on_path = np.zeros(net.n_nodes, bool)
    node_on_path[path_nodes] = True
    edge_on_path = _path_edge_mask(net, path_nodes)
    on_path = np.where(edge >= 0, edge_on_path[np.maximum(edge, 0)], False)
    on_path |= (edge < 0) & node_on_path[np.maximum(node_idx, 0)]
    keep = in_box | on_path
    logger.info("corridor: %d of %d road points (path %.0f m)", int(keep.sum()), xy.shape[0], path_len)
    return Corridor(net, s_xy, g_xy, s_snap, g_snap, path_xy, path_len, xy[keep], on_path[keep],
                    params.corridor_m)


def prune_covered(
    points_xy_m: npt.ArrayLike, start_xy_m: npt.ArrayLike, *, cover_radius_m: float
) -> npt.NDArray[np.int64]:
    """Indices of the points to keep as waypoints; every dropped point is within ``cover_radius_m`` of a kept one.

    Points are visited nearest-first from the start (a greedy r-net), so the kept
    set follows the traveling wave's priority.
    """
    P = np.asarray(points_xy_m, float)
    if P.shape[0] == 0:
        return np.zeros(0, np.int64)
    if not cover_radius_m > 0:
        raise ValueError(f"cover_radius_m must be > 0, got {cover_radius_m}")
    order = np.argsort(np.hypot(*(P - np.asarray(start_xy_m, float)).T), kind="stable")
    tree = cKDTree(P)
    covered = np.zeros(P.shape[0], bool)
    keep: list[int] = []
    for i in order.tolist():
        if covered[i]:
            continue
        keep.append(i)
        covered[tree.query_ball_point(P[i], cover_radius_m)] = True
    return np.sort(np.asarray(keep, np.int64))


def thin_path(
    path_xy_m: npt.ArrayLike, points_xy_m: npt.ArrayLike, *, cover_radius_m: float
) -> npt.NDArray[np.int64]:
    """Indices of the path vertices to keep so every point near the path stays within ``cover_radius_m`` of it.

    The camera fires all along the flight line, so a waypoint is needed only where
    the line bends away from the roads: walking the path, a vertex ``b`` between the
    last kept vertex ``a`` and the next one ``c`` is dropped when every point within
    ``cover_radius_m`` of ``a-b`` or ``b-c`` is within ``cover_radius_m`` of ``a-c``.
    The first and last vertices are always kept.

    Examples
    --------
    >>> path = np.array([[0, 0], [10, 1], [20, 0], [20, 30]], float)
    >>> pts = np.array([[5, 0], [15, 0], [20, 15]], float)
    >>> thin_path(path, pts, cover_radius_m=3.0).tolist()
    [0, 2, 3]
    """
    P = np.asarray(path_xy_m, float)
    Q = np.asarray(points_xy_m, float)
    n = P.shape[0]
    if n <= 2 or Q.shape[0] == 0:
        return np.arange(n, dtype=np.int64)
    tree = cKDTree(Q)
    keep = [0]
    for i in range(1, n - 1):
        a, b, c = P[keep[-1]], P[i], P[i + 1]
        reach = max(np.hypot(*(b - a)), np.hypot(*(c - b))) + cover_radius_m
        cand = Q[tree.query_ball_point(b, reach)]
        if cand.shape[0]:
            near = (segment_distance(cand, a, b) <= cover_radius_m) | (segment_distance(cand, b, c) <= cover_radius_m)
            if np.any(segment_distance(cand[near], a, c) > cover_radius_m):
                keep.append(i)
    keep.append(n - 1)
    return np.asarray(keep, np.int64)
