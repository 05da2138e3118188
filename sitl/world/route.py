"""Choose the suggested rover start and goal: a pair whose route must detour around a blockage.

Candidates come from shortest paths on the road graph before (prior) and after (truth) the
blockages; the pick is then checked on rasters with an 8-connected grid shortest path over the
passable-road mask versus the prior road mask (both at 1 m cells).
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from sitl.world.roads import Blockage, RoadNetwork, road_graph

__all__ = ["PairStats", "RoverRoute", "choose_rover_route", "grid_graph", "grid_path_length_m", "pair_stats"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class RoverRoute:
    """The suggested start/goal (raster metres) with the route lengths that justify it."""

    start_m: tuple[float, float]
    goal_m: tuple[float, float]
    graph_prior_m: float
    graph_truth_m: float
    grid_prior_m: float
    grid_truth_m: float
    detour: bool


def _snap(mask: npt.NDArray[np.bool_], x: int, y: int, r: int = 6) -> tuple[int, int] | None:
    h, w = mask.shape
    y0, y1, x0, x1 = max(0, y - r), min(h, y + r + 1), max(0, x - r), min(w, x + r + 1)
    ys, xs = np.nonzero(mask[y0:y1, x0:x1])
    if len(xs) == 0:
        return None
    k = int(np.argmin((xs + x0 - x) ** 2 + (ys + y0 - y) ** 2))
    return int(xs[k] + x0), int(ys[k] + y0)


def grid_path_length_m(mask: npt.NDArray[np.bool_], start_px: tuple[int, int],
                       goal_px: tuple[int, int], cell_m: float) -> float:
    """Shortest 8-connected path length (metres) between two cells over ``mask``; ``inf`` if none.

    Examples
    --------
    >>> m = np.zeros((5, 9), bool); m[2, :] = True
    >>> grid_path_length_m(m, (0, 2), (8, 2), 1.0)
    8.0
    >>> m[2, 4] = False
    >>> grid_path_length_m(m, (0, 2), (8, 2), 1.0)
    inf
    """
    s = _snap(mask, *start_px)
    g = _snap(mask, *goal_px)
    if s is None or g is None:
        return math.inf
    idx, graph = grid_graph(mask)
    d = dijkstra(graph, directed=False, indices=int(idx[s[1], s[0]]))
    return float(d[idx[g[1], g[0]]]) * cell_m


def grid_graph(mask: npt.NDArray[np.bool_]) -> tuple[npt.NDArray[np.int64], csr_matrix]:
    """The 8-connected graph (cell steps, 1 or sqrt 2) over the set cells of ``mask``.

    Returns
    -------
    idx : (H, W) int64
        Node index of each set cell (-1 elsewhere).
    graph : scipy.sparse.csr_matrix
        Upper-triangular adjacency (use it undirected).
    """
    h, w = mask.shape
    idx = -np.ones(mask.shape, np.int64)
    ys, xs = np.nonzero(mask)
    idx[ys, xs] = np.arange(len(xs))
    rows, cols, vals = [], [], []
    for dy, dx, cost in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, math.sqrt(2)), (1, -1, math.sqrt(2))):
        c0, c1 = max(0, -dx), w - max(0, dx)
        a = idx[0:h - dy, c0:c1]
        b = idx[dy:h, c0 + dx:c1 + dx]
        ok = (a >= 0) & (b >= 0)
        rows.append(a[ok])
        cols.append(b[ok])
        vals.append(np.full(int(ok.sum()), cost))
    n = len(xs)
    graph = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                       shape=(n, n)).tocsr()
    return idx, graph


@dataclasses.dataclass(frozen=True)
class PairStats:
    """Graph route lengths between the candidate nodes (intersections 25 m inside the world).

    ``i[k], j[k]`` index ``nodes`` (pair ``k``, ``i < j``); ``dp``/``dt`` are the prior and the
    passable (blocked roads removed) shortest route lengths, ``score`` is finite for pairs
    whose passable route is a real detour (longer), ``-inf`` otherwise.
    """

    nodes: list[int]
    i: npt.NDArray[np.intp]
    j: npt.NDArray[np.intp]
    dp: npt.NDArray[np.float64]
    dt: npt.NDArray[np.float64]
    score: npt.NDArray[np.float64]


def pair_stats(net: RoadNetwork, blocks: list[Blockage]) -> PairStats | None:
    """Prior and passable route lengths between every two candidate nodes (None if < 2 nodes)."""
    roads = net.routable_roads()
    n = len(net.nodes_m)
    nodes = sorted({r.u for r in roads} | {r.v for r in roads})
    nodes = [k for k in nodes if net.inside(net.nodes_m[k], 25.0)]
    if len(nodes) < 2:
        return None
    d_prior = dijkstra(road_graph(roads, n), directed=False, indices=nodes)[:, nodes]
    d_truth = dijkstra(road_graph(roads, n, {b.road_id for b in blocks}), directed=False,
                       indices=nodes)[:, nodes]
    diag = math.hypot(*net.size_m)
    i, j = np.triu_indices(len(nodes), 1)
    dp, dt = d_prior[i, j], d_truth[i, j]
    ok = np.isfinite(dp) & np.isfinite(dt) & (dp >= min(300.0, 0.3 * diag)) & (dt >= 1.15 * dp + 30.0)
    score = np.where(ok, (dt - dp) / np.maximum(dp, 1.0) + dp / diag, -np.inf)
    return PairStats(nodes, i, j, dp, dt, score)


def _candidates(net: RoadNetwork, blocks: list[Blockage], rng: np.random.Generator):
    st = pair_stats(net, blocks)
    if st is None:
        nodes = sorted({r.u for r in net.routable_roads()} | {r.v for r in net.routable_roads()})
        return [], [k for k in nodes if net.inside(net.nodes_m[k], 25.0)], None, None
    nodes, i, j, dp, dt, score = st.nodes, st.i, st.j, st.dp, st.dt, st.score
    order = np.argsort(-score)
    order = order[np.isfinite(score[order])]
    top = order[: max(1, min(40, len(order)))]
    picks = rng.permutation(top) if len(order) else np.array([], int)
    pairs = [(nodes[i[k]], nodes[j[k]], float(dp[k]), float(dt[k])) for k in picks]
    return pairs, nodes, None, (i, j, dp, dt)


def choose_rover_route(
    net: RoadNetwork,
    blocks: list[Blockage],
    truth_lo: npt.NDArray[np.bool_],
    prior_lo: npt.NDArray[np.bool_],
    cell_m: float,
    rng: np.random.Generator,
) -> RoverRoute:
    """Pick start/goal intersections whose route is forced around a blockage.

    Parameters
    ----------
    net, blocks
        The road network and its blockages.
    truth_lo, prior_lo : (H, W) bool
        Passable-road and pre-disaster road masks at ``cell_m`` metres per cell.
    cell_m : float
        Cell size of the masks.
    rng : numpy.random.Generator
        Tie-breaking among good candidates.

    Returns
    -------
    RoverRoute
        ``detour`` is False only when no pair with a verified detour exists (e.g. no
        blockages); then the longest prior route is suggested.
    """
    pairs, nodes, _, stats = _candidates(net, blocks, rng)

    def cell(k: int) -> tuple[int, int]:
        p = net.nodes_m[k] / cell_m - 0.5
        return int(round(p[0])), int(round(p[1]))

    for a, b, dp, dt in pairs[:12]:
        gp = grid_path_length_m(prior_lo, cell(a), cell(b), cell_m)
        gt = grid_path_length_m(truth_lo, cell(a), cell(b), cell_m)
        if math.isfinite(gp) and math.isfinite(gt) and gt > 1.1 * gp + 20.0:
            return RoverRoute(tuple(net.nodes_m[a]), tuple(net.nodes_m[b]), dp, dt, gp, gt, True)
        logger.debug("world: candidate %d-%d rejected by grid check (%.0f vs %.0f m)", a, b, gp, gt)
    logger.warning("world: no start/goal pair with a verified detour; suggesting the longest route")
    if stats is None:
        c = np.array(net.size_m) / 2
        return RoverRoute(tuple(c), tuple(c), 0.0, 0.0, 0.0, 0.0, False)
    i, j, dp, dt = stats
    finite = np.where(np.isfinite(dt), dp, -1.0)
    k = int(np.argmax(finite))
    a, b = nodes[i[k]], nodes[j[k]]
    gp = grid_path_length_m(prior_lo, cell(a), cell(b), cell_m)
    gt = grid_path_length_m(truth_lo, cell(a), cell(b), cell_m)
    return RoverRoute(tuple(net.nodes_m[a]), tuple(net.nodes_m[b]), float(dp[k]), float(dt[k]),
                      gp, gt, False)
