"""Optimal reference planner: shortest path on the 8- (or 16-) connected road grid.

The grid search runs in C through :func:`scipy.sparse.csgraph.dijkstra` (Dijkstra is A*
with a zero heuristic; a pure-Python A* heap is slower than the C Dijkstra on these rasters),
from the start pixel until the whole component is settled. The any-angle path is the grid
path pulled taut by :func:`gcs.routing.smooth.shortcut` (string pulling, as Theta*'s
line-of-sight parent updates do), so it is on road by construction.

``neighbours=16`` adds the knight moves ``(±1, ±2), (±2, ±1)``, each accepted only if its
segment's supercover is on road; its grid optimum is within 0.7 % of the Euclidean
shortest path in open space (8-connected: 8 %).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from gcs.routing.result import PlanResult, PlanStatus, path_length_px
from gcs.routing.smooth import SmoothParams, shortcut

__all__ = ["GridParams", "grid_graph", "plan_grid"]

_MOVES_8 = ((1, 0), (0, 1), (1, 1), (1, -1))
_MOVES_16 = _MOVES_8 + ((1, 2), (2, 1), (1, -2), (2, -1))


@dataclasses.dataclass(frozen=True, kw_only=True)
class GridParams:
    """Grid planner knobs.

    Attributes
    ----------
    neighbours : int
        8 or 16.
    any_angle : bool
        Pull the grid path taut (string pulling) before returning it.
    smooth : SmoothParams
        Parameters of the string pulling.
    """

    neighbours: int = 8
    any_angle: bool = True
    smooth: SmoothParams = dataclasses.field(
        default_factory=lambda: SmoothParams(densify_px=2.0, pull_passes=20))

    def __post_init__(self) -> None:
        if self.neighbours not in (8, 16):
            raise ValueError(f"neighbours must be 8 or 16, got {self.neighbours}")


def grid_graph(mask: npt.NDArray[np.bool_], neighbours: int = 8):
    """Sparse symmetric graph over road pixels; returns ``(graph, index_of_pixel, xs, ys)``.

    ``index_of_pixel`` is an ``int64`` raster (-1 off road) of node numbers.
    """
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    index = np.full(mask.shape, -1, np.int64)
    index[ys, xs] = np.arange(len(xs))
    rows, cols, wts = [], [], []
    for dx, dy in _MOVES_16 if neighbours == 16 else _MOVES_8:
        x2, y2 = xs + dx, ys + dy
        ok = (x2 >= 0) & (x2 < w) & (y2 >= 0) & (y2 < h)
        a, x2, y2 = np.flatnonzero(ok), x2[ok], y2[ok]
        b = index[y2, x2]
        keep = b >= 0
        a, b = a[keep], b[keep]
        if abs(dx) + abs(dy) == 3:  # knight move: the two cells its segment crosses must be road
            sx, sy = int(np.sign(dx)), int(np.sign(dy))
            c1 = (0, sy) if abs(dy) == 2 else (sx, 0)  # supercover of (0,0)->(dx,dy) minus its ends
            free = mask[ys[a] + c1[1], xs[a] + c1[0]] & mask[ys[a] + sy, xs[a] + sx]
            a, b = a[free], b[free]
        rows.append(a)
        cols.append(b)
        wts.append(np.full(len(a), np.hypot(dx, dy)))
    r, c, wt = np.concatenate(rows), np.concatenate(cols), np.concatenate(wts)
    n = len(xs)
    g = coo_matrix((np.r_[wt, wt], (np.r_[r, c], np.r_[c, r])), shape=(n, n)).tocsr()
    return g, index, xs, ys


def plan_grid(
    mask: npt.NDArray[np.bool_],
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    params: GridParams = GridParams(),
    status: PlanStatus = PlanStatus.EXACT,
) -> PlanResult:
    """Shortest road path from ``start`` to ``goal`` (pixels, both on ``mask``).

    Returns a :class:`PlanResult` whose ``stats`` hold ``grid_length_px`` (the grid
    optimum) and ``nodes``; ``path`` is the any-angle (pulled) path when
    ``params.any_angle``. ``ms`` is left 0 (timing is the caller's job).
    """
    name = "astar" if params.neighbours == 8 else "astar16"
    sx, sy = int(start[0]), int(start[1])
    gx, gy = int(goal[0]), int(goal[1])
    h, w = mask.shape
    for what, (x, y) in (("start", (sx, sy)), ("goal", (gx, gy))):
        if not (0 <= x < w and 0 <= y < h) or not mask[y, x]:
            return PlanResult.unreachable(goal=(gx, gy), planner=name, reason=f"{what} not on road")
    g, index, xs, ys = grid_graph(mask, params.neighbours)
    s, t = int(index[sy, sx]), int(index[gy, gx])
    dist, pred = dijkstra(g, indices=s, return_predecessors=True)
    if not np.isfinite(dist[t]):
        return PlanResult.unreachable(goal=(gx, gy), planner=name, reason="goal not connected", nodes=len(xs))
    chain = [t]
    while chain[-1] != s:
        chain.append(int(pred[chain[-1]]))
    grid_path = np.c_[xs[chain[::-1]], ys[chain[::-1]]].astype(float)
    path = shortcut(mask, grid_path, params=params.smooth) if params.any_angle else grid_path
    stats = {"grid_length_px": float(dist[t]), "nodes": len(xs), "grid_vertices": len(chain),
             "raw_length_px": path_length_px(grid_path)}
    return PlanResult.from_path(status, path, goal=(gx, gy), planner=name, stats=stats)
