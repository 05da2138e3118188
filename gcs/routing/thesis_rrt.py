"""The thesis' RRT exactly as described in §4.2.1, kept as the baseline: :func:`plan_thesis_rrt`.

Uniform samples over road pixels, brute-force nearest node, a distance cap, a segment-on-road
check, a stop threshold at the goal and shortcut smoothing (see :mod:`gcs.routing.rrt`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from gcs.routing.collision import segment_free
from gcs.routing.result import PlanResult, PlanStatus, path_length_px
from gcs.routing.smooth import SmoothParams, shortcut


@dataclasses.dataclass(frozen=True, kw_only=True)
class ThesisRrtParams:
    """Knobs of :func:`plan_thesis_rrt` (the thesis' algorithm, vectorised with numpy).

    ``step_px`` is the distance cap; samples farther than it from their nearest node are
    skipped; ``goal_tol_px`` is the stop threshold.
    """

    step_px: float = 40.0
    goal_tol_px: float = 40.0
    max_iters: int = 20_000
    smooth: SmoothParams | None = dataclasses.field(default_factory=SmoothParams)


def plan_thesis_rrt(
    mask: npt.NDArray[np.bool_],
    start: tuple[int, int],
    goal: tuple[int, int],
    *,
    params: ThesisRrtParams = ThesisRrtParams(),
    rng: np.random.Generator | int | None = None,
) -> PlanResult:
    """The thesis' RRT as described in §4.2.1 (baseline for ``bench/route.py``).

    Uniform samples over road pixels; brute-force nearest node (numpy); distance cap;
    segment-on-road check; stop within ``goal_tol_px`` of the goal; shortcut smoothing.
    """
    rng = np.random.default_rng(rng)
    sx, sy, gx, gy = int(start[0]), int(start[1]), int(goal[0]), int(goal[1])
    if not (mask[sy, sx] and mask[gy, gx]):
        return PlanResult.unreachable(goal=(gx, gy), planner="thesis-rrt", reason="start or goal not on road")
    ys, xs = np.nonzero(mask)
    n_max = params.max_iters + 1
    nx = np.empty(n_max)
    ny = np.empty(n_max)
    par = np.empty(n_max, np.int64)
    nx[0], ny[0], par[0], n = sx, sy, -1, 1
    pick = rng.integers(len(xs), size=params.max_iters)
    for it in range(params.max_iters):
        x, y = float(xs[pick[it]]), float(ys[pick[it]])
        d2 = (nx[:n] - x) ** 2 + (ny[:n] - y) ** 2
        j = int(np.argmin(d2))
        if d2[j] > params.step_px**2 or not segment_free(mask, (nx[j], ny[j]), (x, y)):
            continue
        nx[n], ny[n], par[n] = x, y, j
        n += 1
        if math.hypot(x - gx, y - gy) <= params.goal_tol_px and segment_free(mask, (x, y), (gx, gy)):
            chain, k = [], n - 1
            while k >= 0:
                chain.append((nx[k], ny[k]))
                k = int(par[k])
            raw = np.asarray(chain[::-1] + [(gx, gy)], float)
            stats = {"iterations": it + 1, "nodes": n, "raw_length_px": path_length_px(raw)}
            path = shortcut(mask, raw, params=params.smooth) if params.smooth is not None else raw
            return PlanResult.from_path(PlanStatus.EXACT, path, goal=(gx, gy), planner="thesis-rrt", stats=stats)
    return PlanResult.unreachable(goal=(gx, gy), planner="thesis-rrt", reason="iteration budget spent", nodes=n)
