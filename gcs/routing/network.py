"""Routing on the known road network: the prior centrelines as a graph, usable where the map says passable.

The rover is routed along the centrelines of the roads a responder knew before the disaster,
not across the raster between them: the raster planners (RRT, grid) find the shortest path
through *any* road pixels, so a passable corridor painted a little wide, or a stray detected
pixel in a yard, lets their path cut the inside of a curve. Here:

1. :meth:`RoadGraph.build` nodes the prior lines (every vertex, every crossing and every road
   end that meets another road within ``junction_tol_px``; at most ``node_spacing_px`` between
   nodes), so each edge is a straight piece of one road's centreline;
2. :meth:`RoadGraph.usable` marks an edge usable when every sample of its centreline lies on
   the routable raster (passable corridors, less blocked and unknown stretches with their
   extensions: :func:`gcs.roads.routable.routing_layers`), so the verdicts of the stretches,
   the blockages of crossing roads and the operator's overrides all act through one raster;
3. :func:`plan_on_network` joins the start and the goal to the nearest usable edge and runs
   Dijkstra (scipy csgraph). A goal not on the usable network gives an *approximate* route to
   a frontier node: a usable node where the road goes on into unmapped (unknown) ground, never
   into a blockage. Of those it takes the one with the shortest *optimistic* way to the goal
   (:func:`optimistic_to_goal`): the drive to it on usable road plus the rest along the prior
   network as if the roads not yet mapped were open (at ``unknown_cost`` times their length),
   less the blocked stretches; the frontier nearest the goal as the crow flies only when no such
   way is left. The nearest frontier may well lie at the end of a road that only leads on to the
   goal round a long detour, and the rover drove there and back.

Pure numpy/scipy/shapely, pixel coordinates ``(x, y)`` of the routing raster.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gcs.routing.result import PlanResult, PlanStatus

__all__ = ["NetworkParams", "RoadGraph", "optimistic_to_goal", "plan_on_network"]

FloatArr = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True, kw_only=True)
class NetworkParams:
    """Graph geometry (pixels of the routing raster).

    Attributes
    ----------
    node_spacing_px : float
        At most this far between consecutive nodes along a road (a finer graph lets a route
        start and stop closer to where the usable network begins and ends).
    junction_tol_px : float
        A road end this close to another road joins it there.
    sample_px : float
        Spacing of the centreline samples that decide whether an edge is usable.
    """

    node_spacing_px: float = 10.0
    junction_tol_px: float = 3.0
    sample_px: float = 0.5

    def __post_init__(self) -> None:
        if self.node_spacing_px <= 0 or self.sample_px <= 0 or self.junction_tol_px < 0:
            raise ValueError("node_spacing_px and sample_px must be > 0, junction_tol_px >= 0")


class _Union:
    def __init__(self, n: int) -> None:
        self.parent = list(range(n))

    def find(self, i: int) -> int:
        while self.parent[i] != i:
            self.parent[i] = self.parent[self.parent[i]]
            i = self.parent[i]
        return i

    def join(self, a: int, b: int) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def _arclen(p: FloatArr) -> FloatArr:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def _at(p: FloatArr, s: FloatArr, t: FloatArr) -> FloatArr:
    """Points at arc positions ``t`` along polyline ``p`` (arc positions ``s`` of its vertices)."""
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


def _junctions(lines: list[FloatArr], tol: float) -> list[tuple[int, float, int, float]]:
    """``(road_i, s_i, road_j, s_j)`` for every crossing or shared point, and every road end within
    ``tol`` of another road (joined at its projection there)."""
    import shapely
    from shapely.strtree import STRtree

    geoms = [shapely.LineString(p) for p in lines]
    tree = STRtree(geoms)
    out: list[tuple[int, float, int, float]] = []
    for i, gi in enumerate(geoms):
        for j in tree.query(gi.buffer(max(tol, 1e-6))):
            j = int(j)
            if j <= i:
                continue
            gj = geoms[j]
            for c in _points_of(gi.intersection(gj)):
                pt = shapely.Point(c)
                out.append((i, float(gi.project(pt)), j, float(gj.project(pt))))
            for a, ga, b, gb in ((i, gi, j, gj), (j, gj, i, gi)):  # ends of a near the line b
                for end_s in (0.0, ga.length):
                    end = ga.interpolate(end_s)
                    if 0 < gb.distance(end) <= tol:
                        out.append((a, end_s, b, float(gb.project(end))))
    return out


def _points_of(geom) -> list[tuple[float, float]]:
    """The points of an intersection: its points, and the ends of any shared piece of line."""
    if geom.is_empty:
        return []
    if geom.geom_type == "Point":
        return [geom.coords[0]]
    if geom.geom_type == "LineString":
        return [geom.coords[0], geom.coords[-1]]
    return [c for g in getattr(geom, "geoms", []) for c in _points_of(g)]


@dataclasses.dataclass(frozen=True)
class RoadGraph:
    """The prior roads as straight edges between nodes (see the module docstring).

    Attributes
    ----------
    xy : ndarray (N, 2)
        Node positions (px).
    edges : ndarray (E, 2) int
        Node pairs; each edge is a straight piece of road ``edge_road``.
    edge_road : ndarray (E,) int
    length : ndarray (E,)
        Edge lengths (px).
    segments : ndarray (E, 4)
        Edge geometry: x0, y0, x1, y1 of the road's own piece (before the junction merge).
    """

    xy: FloatArr
    edges: npt.NDArray[np.int64]
    edge_road: npt.NDArray[np.int64]
    length: FloatArr
    segments: FloatArr
    params: NetworkParams = NetworkParams()

    @classmethod
    def build(cls, lines: Sequence[npt.ArrayLike], params: NetworkParams = NetworkParams()) -> RoadGraph:
        """Node the polylines ``lines`` (each ``(N, 2)`` px) into a graph."""
        roads = [np.asarray(p, float).reshape(-1, 2) for p in lines]
        roads = [p for p in roads if len(p) >= 2 and _arclen(p)[-1] > 1e-9]
        junc = _junctions(roads, params.junction_tol_px) if len(roads) > 1 else []
        extra: list[list[float]] = [[] for _ in roads]
        for i, si, j, sj in junc:
            extra[i].append(si)
            extra[j].append(sj)
        pos: list[FloatArr] = []
        for k, p in enumerate(roads):
            s = _arclen(p)
            t = np.unique(np.concatenate([s, np.asarray(extra[k], float)]))
            fill = [t]
            for a, b in zip(t[:-1], t[1:]):
                n = int(math.ceil((b - a) / params.node_spacing_px))
                if n > 1:
                    fill.append(np.linspace(a, b, n + 1)[1:-1])
            t = np.unique(np.concatenate(fill))
            keep = np.concatenate([[True], np.diff(t) > 1e-6])
            pos.append(t[keep])
        offsets = np.cumsum([0] + [len(t) for t in pos])
        xy = np.vstack([_at(p, _arclen(p), t) for p, t in zip(roads, pos)]) if roads else np.zeros((0, 2))
        uf = _Union(len(xy))
        for i, si, j, sj in junc:
            a = offsets[i] + int(np.argmin(np.abs(pos[i] - si)))
            b = offsets[j] + int(np.argmin(np.abs(pos[j] - sj)))
            uf.join(int(a), int(b))
        root = np.array([uf.find(i) for i in range(len(xy))], np.int64)
        edges, edge_road = [], []
        for k, t in enumerate(pos):
            ids = root[offsets[k]:offsets[k + 1]]
            edges.append(np.column_stack([ids[:-1], ids[1:]]))
            edge_road.append(np.full(len(t) - 1, k))
        e = np.vstack(edges).astype(np.int64) if edges else np.zeros((0, 2), np.int64)
        # the edge geometry is the road's own piece (its end points before the junction merge)
        starts = np.concatenate([np.arange(offsets[k], offsets[k + 1] - 1) for k in range(len(pos))]) \
            if pos else np.zeros(0, np.int64)
        seg = np.column_stack([xy[starts], xy[starts + 1]]) if len(starts) else np.zeros((0, 4))
        er = np.concatenate(edge_road).astype(np.int64) if edge_road else np.zeros(0, np.int64)
        keep = e[:, 0] != e[:, 1]
        seg = seg[keep]
        return cls(xy, e[keep], er[keep], np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]), seg, params)

    def shifted(self, dx: float, dy: float) -> RoadGraph:
        """The same graph with every position moved by ``(dx, dy)`` px (another raster origin)."""
        d = np.array([dx, dy], float)
        return dataclasses.replace(self, xy=self.xy + d, segments=self.segments + np.tile(d, 2))

    def _samples(self) -> tuple[FloatArr, npt.NDArray[np.int64]]:
        """Centreline samples of every edge (``sample_px`` apart, both ends included) and their edge."""
        cached = getattr(self, "_cached_samples", None)
        if cached is None:
            cached = self._make_samples()
            object.__setattr__(self, "_cached_samples", cached)
        return cached

    def _make_samples(self) -> tuple[FloatArr, npt.NDArray[np.int64]]:
        seg = self.segments
        n = np.maximum(2, np.ceil(self.length / self.params.sample_px).astype(np.int64) + 1)
        idx = np.repeat(np.arange(len(seg)), n)
        first = np.concatenate([[0], np.cumsum(n)[:-1]])
        t = (np.arange(int(n.sum())) - np.repeat(first, n)) / np.repeat(n - 1, n)
        a, b = seg[idx, :2], seg[idx, 2:]
        return a + (b - a) * t[:, None], idx

    def usable(self, ok: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
        """Edges every centreline sample of which lies on ``ok`` (``(H, W)`` bool; outside it: not ok)."""
        pts, idx = self._samples()
        good = _on(ok, pts)
        bad = np.zeros(len(self.edges), bool)
        np.logical_or.at(bad, idx, ~good)
        return ~bad

    def frontier_nodes(self, usable: npt.NDArray[np.bool_], ok: npt.NDArray[np.bool_],
                       known: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
        """Nodes of usable edges where an unusable edge leads on into unknown ground (``~known``) or off
        the raster: walking from the node, the first sample of that edge off ``ok`` is not known. Where a
        blockage or a junction's other road stops it first, the node is no frontier."""
        usable_node = np.zeros(len(self.xy), bool)
        usable_node[self.edges[usable].ravel()] = True
        pts, idx = self._samples()
        bad = ~_on(ok, pts)
        unknown = ~_on(known, pts)
        lo = np.searchsorted(idx, np.arange(len(self.edges)), "left")
        hi = np.searchsorted(idx, np.arange(len(self.edges)), "right")
        out = [np.zeros(0, np.int64)]
        for e in np.flatnonzero(~usable):
            sel = np.arange(lo[e], hi[e])
            for side, order in ((0, sel), (1, sel[::-1])):
                node = int(self.edges[e, side])
                if not usable_node[node]:
                    continue
                first = order[np.argmax(bad[order])]
                if unknown[first]:
                    out.append(np.array([node]))
        return np.unique(np.concatenate(out))

    def nearest_on(self, xy: tuple[float, float], usable: npt.NDArray[np.bool_]) -> tuple[int, float, FloatArr]:
        """The usable edge nearest ``xy``: (edge index, distance, the nearest point); (-1, inf, xy) if none."""
        ids = np.flatnonzero(usable)
        if len(ids) == 0:
            return -1, math.inf, np.asarray(xy, float)
        seg = self.segments[ids]
        a, b = seg[:, :2], seg[:, 2:]
        p = np.asarray(xy, float)
        ab = b - a
        t = np.clip(((p - a) * ab).sum(1) / np.maximum((ab * ab).sum(1), 1e-12), 0.0, 1.0)
        q = a + ab * t[:, None]
        d = np.hypot(*(q - p).T)
        k = int(np.argmin(d))
        return int(ids[k]), float(d[k]), q[k]


def _on(mask: npt.NDArray[np.bool_], pts: FloatArr) -> npt.NDArray[np.bool_]:
    h, w = mask.shape
    c, r = np.rint(pts[:, 0]).astype(np.int64), np.rint(pts[:, 1]).astype(np.int64)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    out = np.zeros(len(pts), bool)
    out[inside] = mask[r[inside], c[inside]]
    return out


def _matrix(graph: RoadGraph, usable: npt.NDArray[np.bool_], weight: FloatArr | None = None):
    """Symmetric sparse adjacency of the usable edges (the shortest of parallel edges), weighted by
    their length or ``weight``."""
    e, length = graph.edges[usable], (graph.length if weight is None else weight)[usable]
    lo, hi = np.minimum(e[:, 0], e[:, 1]), np.maximum(e[:, 0], e[:, 1])
    order = np.lexsort((length, hi, lo))
    lo, hi, length = lo[order], hi[order], length[order]
    first = np.concatenate([[True], (np.diff(lo) != 0) | (np.diff(hi) != 0)]) if len(lo) else np.zeros(0, bool)
    lo, hi, length = lo[first], hi[first], np.maximum(length[first], 1e-9)
    n = len(graph.xy)
    return coo_matrix((np.r_[length, length], (np.r_[lo, hi], np.r_[hi, lo])), shape=(n, n)).tocsr()


def near_points(graph: RoadGraph, points_px: npt.ArrayLike, radius_px: float) -> npt.NDArray[np.bool_]:
    """Edges with a centreline sample within ``radius_px`` of any of ``points_px`` ((K, 2))."""
    pts = np.asarray(points_px, float).reshape(-1, 2)
    if len(pts) == 0 or radius_px <= 0 or len(graph.edges) == 0:
        return np.zeros(len(graph.edges), bool)
    from scipy.spatial import cKDTree

    samples, idx = graph._samples()
    d, _ = cKDTree(pts).query(samples, distance_upper_bound=radius_px)
    out = np.zeros(len(graph.edges), bool)
    np.logical_or.at(out, idx, np.isfinite(d))
    return out


def optimistic_to_goal(graph: RoadGraph, usable: npt.NDArray[np.bool_], goal: tuple[float, float], *,
                       blocked_px: npt.ArrayLike = (), block_r_px: float = 0.0,
                       unknown_cost: float = 1.2) -> FloatArr:
    """Per node, the length of its shortest way to ``goal`` along the prior network where every edge
    is open but those near a blocked stretch (``blocked_px``, within ``block_r_px``); an edge not
    ``usable`` (not mapped passable yet) counts ``unknown_cost`` times its length. ``inf`` where no
    such way is left (then every node's is)."""
    open_ = ~near_points(graph, blocked_px, block_r_px)
    eg, dg, pg = graph.nearest_on(goal, open_)
    if eg < 0:
        return np.full(len(graph.xy), math.inf)
    weight = np.where(usable, graph.length, graph.length * unknown_cost)
    a, b = (int(v) for v in graph.edges[eg])
    dist = dijkstra(_matrix(graph, open_, weight), indices=[a, b])
    return np.minimum(dist[0] + math.dist(pg, graph.xy[a]), dist[1] + math.dist(pg, graph.xy[b])) + dg


def _walk(pred: npt.NDArray[np.int64], node: int) -> list[int]:
    out = [node]
    while pred[out[-1]] >= 0:
        out.append(int(pred[out[-1]]))
    return out[::-1]


def plan_on_network(graph: RoadGraph, ok: npt.NDArray[np.bool_], start: tuple[float, float],
                    goal: tuple[float, float], *, known: npt.NDArray[np.bool_] | None = None,
                    snap_px: float = 30.0, goal_snap_px: float = 10.0, blocked_px: npt.ArrayLike = (),
                    block_r_px: float = 0.0, unknown_cost: float = 1.2) -> PlanResult:
    """Route from ``start`` to ``goal`` (px) along the usable prior centrelines.

    Parameters
    ----------
    graph : RoadGraph
    ok : ndarray (H, W) bool
        The routable raster (``road``): an edge is usable where all of its centreline is on it
        (and on ``known``).
    known : ndarray (H, W) bool, optional
        The mapped area (``None``: all of the raster); an approximate route ends where a road goes
        on into ground outside it.
    snap_px, goal_snap_px : float
        The start (goal) joins the nearest usable edge within this distance.
    blocked_px, block_r_px, unknown_cost
        How an approximate route picks its frontier node (:func:`optimistic_to_goal`): the centres
        of the blocked stretches, how near them an edge is closed, and the weight of unmapped road.

    Returns
    -------
    PlanResult
        ``planner="network"``; ``exact``, ``approximate`` (to the frontier node with the shortest
        optimistic way on to the goal) or
        ``unreachable`` (``stats['reason']``).
    """
    known_m = np.ones_like(ok, bool) if known is None else np.asarray(known, bool)
    usable = graph.usable(np.asarray(ok, bool) & known_m)
    g = (float(goal[0]), float(goal[1]))
    es, ds, ps = graph.nearest_on(start, usable)
    if es < 0 or ds > snap_px:
        return PlanResult.unreachable(goal=g, planner="network",
                                      reason=f"start is not within {snap_px:g} px of a usable road of the network")
    a, b = (int(v) for v in graph.edges[es])
    dist, pred = dijkstra(_matrix(graph, usable), indices=[a, b], return_predecessors=True)
    via = np.stack([dist[0] + math.dist(ps, graph.xy[a]), dist[1] + math.dist(ps, graph.xy[b])])
    src = np.argmin(via, axis=0)
    cost = via.min(axis=0)
    h, w = known_m.shape
    gi = (round(g[0]), round(g[1]))
    goal_known = 0 <= gi[0] < w and 0 <= gi[1] < h and bool(known_m[gi[1], gi[0]])
    eg, dg, pg = graph.nearest_on(g, usable) if goal_known else (-1, math.inf, None)
    stats = {"start_snapped": [float(ps[0]), float(ps[1])], "usable_edges": int(usable.sum())}
    if eg >= 0 and dg <= goal_snap_px:
        best, path = math.inf, None
        if eg == es:  # along the one edge
            best, path = math.dist(ps, pg), [ps, pg]
        for n in (int(v) for v in graph.edges[eg]):
            c = cost[n] + math.dist(pg, graph.xy[n])
            if c < best:
                best = c
                path = [ps, *graph.xy[_walk(pred[src[n]], n)], pg]
        if path is not None and math.isfinite(best):
            return PlanResult.from_path(PlanStatus.EXACT, _dedupe(path), goal=(float(pg[0]), float(pg[1])),
                                        planner="network", stats=stats)
    front = graph.frontier_nodes(usable, np.asarray(ok, bool) & known_m, known_m)
    front = front[np.isfinite(cost[front])]
    if len(front) == 0:
        return PlanResult.unreachable(goal=g, planner="network", reason=(
            "goal is not connected to the start on the usable network and no road from the start leaves "
            "the mapped area"))
    rest = optimistic_to_goal(graph, usable, g, blocked_px=blocked_px, block_r_px=block_r_px,
                              unknown_cost=unknown_cost)[front]
    if np.isfinite(rest).any():
        f = int(front[np.argmin(cost[front] + rest)])
        stats["frontier_choice"] = "optimistic way to the goal"
    else:  # every way on is blocked as far as the map knows: the crow flies
        f = int(front[np.argmin(np.hypot(*(graph.xy[front] - np.asarray(g)).T))])
        stats["frontier_choice"] = "nearest the goal"
    path = [ps, *graph.xy[_walk(pred[src[f]], f)]]
    stats["target_reason"] = "intermediate goal on the map frontier (network)"
    return PlanResult.from_path(PlanStatus.APPROXIMATE, _dedupe(path), goal=tuple(graph.xy[f]), planner="network",
                                stats=stats)


def _dedupe(path: Sequence[npt.ArrayLike]) -> FloatArr:
    p = np.asarray([np.asarray(q, float) for q in path]).reshape(-1, 2)
    keep = np.concatenate([[True], np.hypot(*np.diff(p, axis=0).T) > 1e-6])
    out = p[keep]
    return out if len(out) >= 2 else np.vstack([p[0], p[-1]])
