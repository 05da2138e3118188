"""Path smoothing and thinning that never leave the road.

:func:`shortcut` is the thesis' smoothing step (§4.2.1: "iterates through the path attempting
to move or add points to reduce the overall path distance") done deterministically:

1. densify the path (points every ``densify_px`` along its segments, so shortcuts can start
   and end mid-segment);
2. greedy farthest-visible shortcutting (exponential + binary search along the path);
3. corner pulling: each interior vertex moves (towards the chord of its neighbours or along
   its segments) while that shortens the path and both its segments stay on road, and
   vertices whose neighbours see each other are dropped.

Every accepted change is checked with :func:`gcs.routing.collision.segments_free`, so an
on-road input path gives an on-road output path, never longer than the input.

:func:`thin` keeps the *fewest* vertices of a polyline such that every new segment is on road
(breadth-first search over the forward visibility graph of the vertices).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt

from gcs.routing.collision import segment_free, segments_free

__all__ = ["SmoothParams", "densify", "greedy_indices", "pull_corners", "shortcut", "thin"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SmoothParams:
    """Smoothing knobs.

    Attributes
    ----------
    densify_px : float
        Spacing of the candidate points inserted along the input path.
    pull_passes : int
        Corner-pulling passes (each is O(vertices)).
    pull_steps_px : tuple of float
        Step lengths a vertex tries towards the chord and towards each neighbour.
    """

    densify_px: float = 3.0
    pull_passes: int = 12
    pull_steps_px: tuple[float, ...] = (16.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25)

    def __post_init__(self) -> None:
        if not self.densify_px > 0:
            raise ValueError(f"densify_px must be > 0, got {self.densify_px}")
        if self.pull_passes < 0:
            raise ValueError(f"pull_passes must be >= 0, got {self.pull_passes}")


def densify(path: npt.ArrayLike, spacing_px: float) -> npt.NDArray[np.float64]:
    """Insert points so that no segment is longer than ``spacing_px`` (end points kept)."""
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) < 2:
        return p.copy()
    seg = np.diff(p, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(*seg.T) / spacing_px).astype(int))
    idx = np.repeat(np.arange(len(seg)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = p[idx] + frac[:, None] * seg[idx]
    return np.vstack([out, p[-1:]])


def _farthest_visible(mask: npt.NDArray[np.bool_], p: np.ndarray, i: int) -> int:
    """Largest j > i (found by exponential then binary search) with p[i]->p[j] on road."""
    n = len(p)
    good, step = i + 1, 1
    while True:
        j = min(n - 1, i + 2 * step)
        if j <= good:
            return good
        if segment_free(mask, p[i], p[j]):
            good, step = j, 2 * step
            if j == n - 1:
                return good
        else:
            bad = j
            break
    while bad - good > 1:
        mid = (good + bad) // 2
        if segment_free(mask, p[i], p[mid]):
            good = mid
        else:
            bad = mid
    return good


def greedy_indices(mask: npt.NDArray[np.bool_], path: npt.ArrayLike) -> list[int]:
    """Indices of vertices of ``path`` (first and last kept), each the farthest one the previous sees
    on ``mask`` (exponential then binary search: O(n log n) segment checks, where :func:`thin` is
    O(n · window)). Consecutive vertices are always kept, so a path that leaves ``mask`` keeps its
    vertices there."""
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) <= 2:
        return list(range(len(p)))
    out = [0]
    while out[-1] < len(p) - 1:
        out.append(_farthest_visible(mask, p, out[-1]))
    return out


def _greedy(mask: npt.NDArray[np.bool_], p: np.ndarray) -> np.ndarray:
    out = [0]
    i = 0
    while i < len(p) - 1:
        i = _farthest_visible(mask, p, i)
        out.append(i)
    return p[out]


def pull_corners(
    mask: npt.NDArray[np.bool_], path: npt.ArrayLike, *, params: SmoothParams = SmoothParams()
) -> npt.NDArray[np.float64]:
    """Move interior vertices to shorten the path while both their segments stay on road.

    Each vertex tries steps of ``params.pull_steps_px`` towards its neighbours' chord, towards
    the previous and towards the next vertex, and takes the candidate giving the shortest
    two-segment length; a vertex whose neighbours see each other is dropped. Repeated for
    ``pull_passes`` passes or until nothing moves.
    """
    p = np.asarray(path, float).reshape(-1, 2).copy()
    steps = np.asarray(params.pull_steps_px, float)
    for _ in range(params.pull_passes):
        moved = 0.0
        k = 1
        while k < len(p) - 1:
            a, v, b = p[k - 1], p[k], p[k + 1]
            if segment_free(mask, a, b):  # vertex not needed at all
                p = np.delete(p, k, axis=0)
                moved += 1.0
                continue
            ab = b - a
            t = float(np.clip(np.dot(v - a, ab) / max(np.dot(ab, ab), 1e-12), 0.0, 1.0))
            cands = []
            for target in (a + t * ab, a, b):
                dv = target - v
                dist = float(np.hypot(*dv))
                if dist < 1e-9:
                    continue
                s = steps[steps < dist]
                cands.append(v + (s / dist)[:, None] * dv[None, :])
            if not cands:
                k += 1
                continue
            c = np.vstack(cands)
            length = np.hypot(*(c - a).T) + np.hypot(*(b - c).T)
            better = length < np.hypot(*(v - a)) + np.hypot(*(b - v)) - 1e-9
            c, length = c[better], length[better]
            if len(c):
                ok = segments_free(mask, np.repeat(a[None], len(c), 0), c) & segments_free(
                    mask, c, np.repeat(b[None], len(c), 0))
                if ok.any():
                    i = int(np.argmin(np.where(ok, length, np.inf)))
                    moved += float(np.hypot(*(c[i] - v)))
                    p[k] = c[i]
            k += 1
        if moved < 0.05:
            break
    return p


def shortcut(
    mask: npt.NDArray[np.bool_], path: npt.ArrayLike, *, params: SmoothParams = SmoothParams(),
    pull: bool = True,
) -> npt.NDArray[np.float64]:
    """Shorten an on-road path without leaving the road (see the module docstring).

    Examples
    --------
    >>> m = np.zeros((5, 20), bool); m[1:4, :] = True
    >>> shortcut(m, [[0, 2], [5, 1], [10, 3], [19, 2]]).tolist()
    [[0.0, 2.0], [19.0, 2.0]]
    """
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) < 3:
        return p.copy()
    dense = densify(p, params.densify_px)
    out = _greedy(mask, dense)
    return pull_corners(mask, out, params=params) if pull else out


def thin(mask: npt.NDArray[np.bool_], path: npt.ArrayLike, *, max_window: int = 400) -> npt.NDArray[np.float64]:
    """Fewest vertices of ``path`` (first and last kept) whose segments all stay on road.

    Breadth-first search over edges ``i -> j`` (j > i, at most ``max_window`` ahead) whose
    segment is on road; consecutive input vertices are always connected, so the input
    must itself be on road.

    Examples
    --------
    >>> m = np.zeros((5, 5), bool); m[0, :] = True; m[:, 4] = True
    >>> thin(m, [[0, 0], [2, 0], [4, 0], [4, 2], [4, 4]]).tolist()
    [[0.0, 0.0], [4.0, 0.0], [4.0, 4.0]]
    """
    p = np.asarray(path, float).reshape(-1, 2)
    n = len(p)
    if n <= 2:
        return p.copy()
    hops = np.full(n, np.iinfo(np.int64).max)
    prev = np.full(n, -1)
    hops[0] = 0
    for i in range(n - 1):  # vertices in path order = topological order of the DAG
        j = np.arange(i + 1, min(n, i + 1 + max_window))
        free = segments_free(mask, np.repeat(p[i : i + 1], len(j), 0), p[j])
        free[0] = True
        better = free & (hops[j] > hops[i] + 1)
        hops[j[better]] = hops[i] + 1
        prev[j[better]] = i
    out = [n - 1]
    while out[-1] != 0:
        out.append(int(prev[out[-1]]))
    return p[out[::-1]]
