"""Path smoothing and thinning that never leave the road.

:func:`shortcut` is the thesis' smoothing step (§4.2.1: "iterates through the path attempting
to move or add points to reduce the overall path distance") done deterministically:

1. densify the path (points every ``densify_px`` along its segments, so shortcuts can start
   and end mid-segment);
2. greedy farthest-visible shortcutting (exponential + binary search along the path);
3. corner pulling: each interior vertex slides towards the chord of its neighbours as far as
   both of its segments stay on road, and vertices whose chord is on road are dropped.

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

__all__ = ["SmoothParams", "densify", "shortcut", "thin", "pull_corners"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class SmoothParams:
    """Smoothing knobs.

    Attributes
    ----------
    densify_px : float
        Spacing of the candidate points inserted along the input path.
    pull_passes : int
        Corner-pulling passes (each is O(vertices)).
    pull_steps : tuple of float
        Fractions of the way to the chord tried for each vertex, largest first.
    """

    densify_px: float = 3.0
    pull_passes: int = 6
    pull_steps: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125, 0.0625)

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
    """Slide interior vertices towards their neighbours' chord while staying on road."""
    p = np.asarray(path, float).reshape(-1, 2).copy()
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
            target = a + t * ab
            cands = np.array([v + s * (target - v) for s in params.pull_steps])
            ok = segments_free(mask, np.repeat(a[None], len(cands), 0), cands) & segments_free(
                mask, cands, np.repeat(b[None], len(cands), 0)
            )
            if ok.any():
                c = cands[int(np.argmax(ok))]
                moved += float(np.hypot(*(c - v)))
                p[k] = c
            k += 1
        if moved < 0.05:
            break
    return p


def shortcut(
    mask: npt.NDArray[np.bool_], path: npt.ArrayLike, *, params: SmoothParams = SmoothParams()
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
    return pull_corners(mask, out, params=params)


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
