"""The thesis' modified RRT (§4.2.1), and a version of it that is reliable on large maps.

Thesis algorithm (:func:`plan_thesis_rrt`): sample a random *road* pixel; connect it to its
nearest tree node if that node is within a distance cap and the connecting segment crosses
no non-road pixel; stop when a node is within a threshold of the goal and the segment to the
goal is on road; smooth the path.

Reliable version (:func:`plan_rrt`), same ingredients, organised so that no sample is wasted:

* **Dynamic-domain sampling, sampled directly.** The thesis rejects samples farther than the
  cap from the tree; on a 2000² map almost all uniform road samples are rejected. The
  accepted samples are uniform over road pixels within the cap of the tree, and that is what
  is drawn: the raster is cut into buckets of ``cap / 3``; each tree keeps its *frontier*
  (road buckets next to a bucket it occupies, but not occupied yet); a sample is a uniform
  road pixel of a uniformly chosen frontier bucket. Every sample is within the cap of the
  tree and explores new ground, so the tree spreads over the road network like a wavefront.
* **Spatial index.** Nodes are hashed in the same buckets; the nearest nodes of a sample
  are looked up in the 5x5 buckets around it (the cap), not in the whole tree.
* **Vectorised segment checks** (:mod:`gcs.routing.collision`): the few nearest candidates
  are checked in one call and the nearest one with an on-road segment is the parent, so a
  road on the other side of a kerb does not block growth.
* **Goal bias**: with probability ``goal_bias`` the frontier bucket closest to the other
  tree's root (or the goal) is expanded instead of a random one.
* **Parent choice by cost** (RRT*'s choose-parent, without rewiring): among the candidates
  with an on-road segment the one giving the least cost-to-root is the parent, so tree costs
  track road distances; with ``rewire`` the neighbours that are cheaper through the new node
  adopt it as parent (RRT*'s rewiring, Karaman & Frazzoli 2011, doi:10.1177/0278364911406761).
* **Connect-style bidirectional growth**: a tree grows from the start and one from the goal,
  alternately; after each new node the other tree's nearby nodes are tried; once a segment
  joins them, growth goes on for ``extra_growth`` more and the cheapest junction wins (``bidirectional=False`` gives the thesis' stop-within-a-
  threshold-of-the-goal rule).
* A bucket whose samples keep failing (``max_bucket_failures``) leaves the frontier until a
  neighbouring bucket is newly reached. When both frontiers are empty the component is
  exhausted and the result is ``unreachable`` (the route front-end checks connectivity first).

References: S. M. LaValle, "Rapidly-exploring random trees", TR 98-11, 1998; J. J. Kuffner and
S. M. LaValle, "RRT-Connect", ICRA 2000, doi:10.1109/ROBOT.2000.844730; A. Yershova et al.,
"Dynamic-domain RRTs", ICRA 2005, doi:10.1109/ROBOT.2005.1570709.

The search structures (road buckets, trees with their frontiers, the sampler) live in
:mod:`gcs.routing.rrt_tree`, and the thesis' plain algorithm in :mod:`gcs.routing.thesis_rrt`;
:class:`ThesisRrtParams` and :func:`plan_thesis_rrt` are re-exported here.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from gcs.routing.collision import OffsetTable, offset_table, segment_free
from gcs.routing.result import PlanResult, PlanStatus, path_length_px
from gcs.routing.rrt_tree import _best_free, _Buckets, _free_near, _Sampler, _Tree
from gcs.routing.smooth import SmoothParams, pull_corners, shortcut
from gcs.routing.thesis_rrt import ThesisRrtParams, plan_thesis_rrt

__all__ = ["RrtParams", "ThesisRrtParams", "plan_rrt", "plan_thesis_rrt"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class RrtParams:
    """Knobs of :func:`plan_rrt`.

    Attributes
    ----------
    step_px : float
        Distance cap between a node and its parent (the thesis' node-distance criterion).
    goal_bias : float
        Probability of expanding the frontier bucket nearest the target instead of a random one.
    goal_tol_px : float
        Single-tree mode: stop when a node is this close to the goal and sees it.
    bidirectional : bool
        Grow from both ends (RRT-Connect style) instead of a single tree.
    neighbours : int
        Nearest candidates tried (one vectorised segment check) for each sample.
    max_bucket_failures : int
        Failed samples after which a frontier bucket is dropped (until a neighbour is reached).
    max_iters : int
        Sample budget.
    extra_growth : float
        After the trees first meet, keep growing for this fraction of the iterations spent so
        far and return the cheapest junction found (route choice, not just the first one).
    rewire : bool
        RRT*-style rewiring of the new node's on-road neighbours (no cost propagation to
        descendants: their stored costs only over-estimate, which keeps the tree acyclic).
    route_candidates : int
        Junctions (at least ``2 * step_px`` apart, tree cost within ``candidate_cost_ratio``
        of the cheapest) whose paths are smoothed; the shortest smoothed path is returned.
    smooth : SmoothParams or None
        Shortcut smoothing of the raw tree path (``None``: return the raw path).
    """

    step_px: float = 45.0
    goal_bias: float = 0.05
    goal_tol_px: float = 45.0
    bidirectional: bool = True
    neighbours: int = 10
    max_bucket_failures: int = 4
    max_iters: int = 200_000
    extra_growth: float = 0.6
    rewire: bool = True
    route_candidates: int = 4
    candidate_cost_ratio: float = 1.15
    smooth: SmoothParams | None = dataclasses.field(default_factory=lambda: SmoothParams(pull_passes=6))

    def __post_init__(self) -> None:
        if not self.step_px >= 3:
            raise ValueError(f"step_px must be >= 3, got {self.step_px}")
        if not 0.0 <= self.goal_bias <= 1.0:
            raise ValueError(f"goal_bias must be in [0, 1], got {self.goal_bias}")
        if self.neighbours < 1 or self.max_iters < 1 or self.max_bucket_failures < 1:
            raise ValueError("neighbours, max_iters and max_bucket_failures must be >= 1")


def _grow(mask, table: OffsetTable, tree: _Tree, bk: _Buckets, smp: _Sampler, p: RrtParams) -> int:
    """One sample for ``tree``; returns the new node index, -1 on failure, -2 when exhausted."""
    if not tree.frontier:
        return -2
    b = tree.nearest_to_target() if smp.u() < p.goal_bias else None
    if b is None:
        b = tree.frontier[int(smp.u() * len(tree.frontier))]
    i = bk.start_l[b] + int(smp.u() * bk.count_l[b])
    x, y = int(bk.xs[i]), int(bk.ys[i])
    ids, d = _free_near(mask, table, tree, x, y, p.neighbours, p.step_px)
    if len(ids) == 0:
        tree.fail(b)
        return -1
    costs = tree.C[ids] + d
    best = int(np.argmin(costs))
    k = tree.add(x, y, int(ids[best]))
    if p.rewire:  # RRT*-style: neighbours that are cheaper through the new node adopt it
        through = tree.C[k] + d
        better = through < tree.C[ids] - 1e-9
        if better.any():
            for c in ids[better].tolist():
                tree.parent[c] = k  # descendants keep their (over-estimated) costs
            tree.C[ids[better]] = through[better]
    return k


def _finish(mask, raws: list[list[tuple[float, float]]], goal, p, stats: dict,
            planner: str = "rrt") -> PlanResult:
    """Shortcut each candidate raw path, corner-pull the shortest, return it."""
    sp = p.smooth
    best: tuple[float, np.ndarray, np.ndarray] | None = None
    for raw in raws:
        raw_arr = np.asarray(raw, float)
        path = shortcut(mask, raw_arr, params=sp, pull=False) if sp is not None else raw_arr
        length = path_length_px(path)
        if best is None or length < best[0]:
            best = (length, path, raw_arr)
    assert best is not None
    path = pull_corners(mask, best[1], params=sp) if sp is not None else best[1]
    stats = {**stats, "raw_length_px": path_length_px(best[2]), "raw_vertices": len(best[2]),
             "candidates": len(raws)}
    return PlanResult.from_path(PlanStatus.EXACT, path, goal=goal, planner=planner, stats=stats)


def plan_rrt(
    mask: npt.NDArray[np.bool_],
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    params: RrtParams = RrtParams(),
    rng: np.random.Generator | int | None = None,
) -> PlanResult:
    """Plan a road path from ``start`` to ``goal`` (road pixels ``(x, y)``) with the RRT.

    Parameters
    ----------
    mask : ndarray of bool, shape (H, W)
        Drivable pixels.
    start, goal : (int, int)
        Pixel coordinates; must be road pixels.
    params : RrtParams
    rng : numpy Generator or seed
        The only source of randomness.

    Returns
    -------
    PlanResult
        ``exact`` with the smoothed path, or ``unreachable`` (``stats['reason']``).
    """
    rng = np.random.default_rng(rng)
    h, w = mask.shape
    sx, sy, gx, gy = int(start[0]), int(start[1]), int(goal[0]), int(goal[1])
    for what, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
        if not (0 <= x < w and 0 <= y < h) or not mask[y, x]:
            return PlanResult.unreachable(goal=(gx, gy), planner="rrt", reason=f"{what} not on road")
    if segment_free(mask, (sx, sy), (gx, gy)):
        return _finish(mask, [[(sx, sy), (gx, gy)]], (gx, gy), params, {"iterations": 0, "nodes": 2})
    bk = _Buckets(mask, max(1, int(params.step_px // 3)))
    table = offset_table(math.ceil(params.step_px))
    trees = [_Tree(bk, (sx, sy), (gx, gy), params.max_bucket_failures)]
    if params.bidirectional:
        trees.append(_Tree(bk, (gx, gy), (sx, sy), params.max_bucket_failures))
    mask_p = np.pad(mask, table.r, mode="constant", constant_values=False)
    hit, joins, it, exhausted = _search(mask_p, table, trees, bk, _Sampler(rng), params, (gx, gy))
    nodes = sum(len(t.xs) for t in trees)
    if hit >= 0:
        stats = {"iterations": it, "nodes": nodes}
        return _finish(mask, [trees[0].branch(hit)[::-1] + [(gx, gy)]], (gx, gy), params, stats)
    if joins:
        stats = {"iterations": it, "nodes": nodes, "joins": len(joins), "tree_cost_px": min(joins)[0]}
        return _finish(mask, _candidate_routes(trees, joins, params), (gx, gy), params, stats)
    reason = "road component exhausted" if exhausted else "iteration budget spent"
    return PlanResult.unreachable(goal=(gx, gy), planner="rrt", reason=reason, nodes=nodes)


def _search(mask, table: OffsetTable, trees: list[_Tree], bk: _Buckets, smp: _Sampler, p: RrtParams,
            goal: tuple[int, int]) -> tuple[int, list[tuple[float, int, int, int]], int, bool]:
    """Grow the trees alternately.

    Returns ``(hit, joins, iterations, exhausted)``: ``hit`` is the single tree's node that
    sees the goal (-1 otherwise); ``joins`` the ``(cost, tree, node, other node)`` junctions
    of the two trees; ``exhausted`` whether every frontier ran empty.
    """
    gx, gy = goal
    exhausted = [False] * len(trees)
    joins: list[tuple[float, int, int, int]] = []
    stop_at, it = p.max_iters, 0
    while it < stop_at:
        it += 1
        ti = it % len(trees)
        if exhausted[ti]:
            ti = 1 - ti
        tree = trees[ti]
        k = _grow(mask, table, tree, bk, smp, p)
        if k == -2:
            exhausted[ti] = True
            if all(exhausted):
                break
            continue
        if k < 0:
            continue
        x, y = tree.xs[k], tree.ys[k]
        if len(trees) == 1:
            if math.hypot(x - gx, y - gy) <= p.goal_tol_px and segment_free(
                    mask, (x + table.r, y + table.r), (gx + table.r, gy + table.r)):
                return k, joins, it, False
            continue
        j, c = _best_free(mask, table, trees[1 - ti], x, y, p.neighbours, p.step_px)
        if j >= 0:
            if not joins:  # keep growing a while to find cheaper junctions
                stop_at = min(p.max_iters, int(it * (1.0 + p.extra_growth)) + 1)
            joins.append((c + float(tree.C[k]), ti, k, j))
    return -1, joins, it, all(exhausted)


def _candidate_routes(trees: list[_Tree], joins: list[tuple[float, int, int, int]],
                      p: RrtParams) -> list[list[tuple[float, float]]]:
    """Raw paths through the cheapest junctions that are at least ``2 * step_px`` apart."""
    out: list[list[tuple[float, float]]] = []
    seen: list[tuple[int, int]] = []
    best = min(joins)[0]
    for cost, ti, k, j in sorted(joins):
        if len(out) >= p.route_candidates or cost > best * p.candidate_cost_ratio:
            break
        tree, other = trees[ti], trees[1 - ti]
        xy = (tree.xs[k], tree.ys[k])
        if any(math.dist(xy, q) < 2 * p.step_px for q in seen):
            continue
        seen.append(xy)
        a, b = (tree.branch(k), other.branch(j)) if ti == 0 else (other.branch(j), tree.branch(k))
        out.append(a[::-1] + b)
    return out
