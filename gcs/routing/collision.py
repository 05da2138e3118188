"""Exact, vectorised segment-on-road checks.

Pixel ``(x, y)`` is the unit cell ``[x - 0.5, x + 0.5) x [y - 0.5, y + 0.5)`` (pixel centres
at integer coordinates, as in :class:`gcs.geo.GeoReference`). A segment is *on road* when
every cell its interior passes through (its supercover) is a road pixel. Passing exactly
through a cell corner does not touch the two diagonal cells, so the 8-connected grid moves
between road pixels are on road.

The cells are found without sampling: the segment's parameters where it crosses a cell
boundary (``x = k + 0.5`` or ``y = k + 0.5``) are sorted per segment, and each interval
between consecutive crossings lies in exactly one cell, found by rounding its midpoint.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

__all__ = [
    "OffsetTable",
    "first_blocked_segment",
    "offset_table",
    "path_free",
    "segment_cells",
    "segment_free",
    "segments_free",
]


def _crossings(a0: np.ndarray, a1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per segment: integer ``k`` with ``k + 0.5`` strictly between ``a0`` and ``a1``.

    Returns (segment index, k) flat arrays.
    """
    lo = np.minimum(a0, a1)
    hi = np.maximum(a0, a1)
    k0 = np.floor(lo - 0.5).astype(np.int64) + 1
    k1 = np.ceil(hi - 0.5).astype(np.int64) - 1
    n = np.maximum(k1 - k0 + 1, 0)
    seg = np.repeat(np.arange(len(a0)), n)
    if len(seg) == 0:
        return seg, seg
    offsets = np.cumsum(n) - n
    k = k0[seg] + (np.arange(len(seg)) - offsets[seg])
    return seg, k


def segment_cells(p0: npt.ArrayLike, p1: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells of the supercovers of segments ``p0[i] -> p1[i]``.

    Parameters
    ----------
    p0, p1 : array_like, shape (M, 2) or (2,)
        Segment end points ``(x, y)`` in pixels.

    Returns
    -------
    seg, cx, cy : ndarray of int64
        For every visited cell, the segment index and the cell's column/row
        (a cell visited twice by one segment is listed once per visit).

    Examples
    --------
    >>> s, cx, cy = segment_cells([0, 0], [2, 1])
    >>> [(int(x), int(y)) for x, y in zip(cx, cy)]
    [(0, 0), (1, 0), (1, 1), (2, 1)]
    """
    p0 = np.asarray(p0, float).reshape(-1, 2)
    p1 = np.asarray(p1, float).reshape(-1, 2)
    if p0.shape != p1.shape:
        raise ValueError(f"p0 and p1 must have the same shape, got {p0.shape} and {p1.shape}")
    m = len(p0)
    d = p1 - p0
    parts_t = [np.zeros(m), np.ones(m)]
    parts_s = [np.arange(m), np.arange(m)]
    for axis in (0, 1):
        seg, k = _crossings(p0[:, axis], p1[:, axis])
        if len(seg):
            parts_t.append((k + 0.5 - p0[seg, axis]) / d[seg, axis])
            parts_s.append(seg)
    t = np.concatenate(parts_t)
    s = np.concatenate(parts_s)
    order = np.lexsort((t, s))
    t = t[order]
    s = s[order]
    same = (s[1:] == s[:-1]) & (t[1:] - t[:-1] > 1e-12)
    # every segment has t = 0 and t = 1, so a zero-length one still yields its own cell
    tm = 0.5 * (t[1:] + t[:-1])[same]
    sm = s[1:][same]
    pts = p0[sm] + tm[:, None] * d[sm]
    cells = np.floor(pts + 0.5).astype(np.int64)
    return sm, cells[:, 0], cells[:, 1]


def segments_free(mask: npt.NDArray[np.bool_], p0: npt.ArrayLike, p1: npt.ArrayLike) -> np.ndarray:
    """Whether each segment ``p0[i] -> p1[i]`` lies on road pixels of ``mask``.

    Same cells as :func:`segment_cells`, computed on padded ``(M, K)`` arrays (fast for the
    short batches the planners check). Cells outside the raster count as non-road.

    Examples
    --------
    >>> m = np.zeros((3, 3), bool); m[1, :] = True
    >>> segments_free(m, [[0, 1], [0, 0]], [[2, 1], [2, 2]]).tolist()
    [True, False]
    """
    p0 = np.asarray(p0, float).reshape(-1, 2)
    p1 = np.asarray(p1, float).reshape(-1, 2)
    m = len(p0)
    if m == 0:
        return np.ones(0, bool)
    d = p1 - p0
    k0 = np.floor(np.minimum(p0, p1) - 0.5) + 1.0
    n = np.ceil(np.maximum(p0, p1) - 0.5) - k0  # crossings of x = k + 0.5 (y likewise)
    kmax = max(int(n.max()), 0)
    ar = np.arange(kmax, dtype=float)
    t = (k0[:, :, None] + (ar + 0.5) - p0[:, :, None]) / np.where(d == 0, 1.0, d)[:, :, None]
    t[np.broadcast_to(ar, t.shape) >= n[:, :, None]] = 1.0
    t = np.concatenate([np.zeros((m, 1)), t.reshape(m, 2 * kmax), np.ones((m, 1))], axis=1)
    t.sort(axis=1)
    mid = 0.5 * (t[:, 1:] + t[:, :-1])
    cx = np.floor(p0[:, 0:1] + mid * d[:, 0:1] + 0.5).astype(np.intp)
    cy = np.floor(p0[:, 1:2] + mid * d[:, 1:2] + 0.5).astype(np.intp)
    h, w = mask.shape
    if cx.min() >= 0 and cy.min() >= 0 and cx.max() < w and cy.max() < h:
        ok = mask[cy, cx]
    else:
        inside = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
        ok = mask[np.clip(cy, 0, h - 1), np.clip(cx, 0, w - 1)] & inside
    ok |= (t[:, 1:] - t[:, :-1]) <= 1e-12
    return ok.all(axis=1)


def segment_free(mask: npt.NDArray[np.bool_], p0: npt.ArrayLike, p1: npt.ArrayLike) -> bool:
    """Whether one segment lies on road pixels."""
    return bool(segments_free(mask, p0, p1)[0])


def path_free(mask: npt.NDArray[np.bool_], path: npt.ArrayLike) -> bool:
    """Whether every segment of polyline ``path`` (N, 2) lies on road pixels."""
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) == 0:
        return False
    if len(p) == 1:
        return segment_free(mask, p[0], p[0])
    return bool(segments_free(mask, p[:-1], p[1:]).all())


def first_blocked_segment(mask: npt.NDArray[np.bool_], path: npt.ArrayLike) -> int:
    """Index of the first segment of ``path`` not on road, or -1 if all are."""
    p = np.asarray(path, float).reshape(-1, 2)
    if len(p) < 2:
        return -1 if len(p) == 1 and segment_free(mask, p[0], p[0]) else (0 if len(p) else -1)
    free = segments_free(mask, p[:-1], p[1:])
    bad = np.flatnonzero(~free)
    return int(bad[0]) if len(bad) else -1


class OffsetTable:
    """Supercover cells of every integer segment ``(0, 0) -> (dx, dy)`` with ``|dx|, |dy| <= r``.

    The planners' tree nodes are pixel centres, so a short segment's cells are a table
    lookup shifted by its start pixel: :meth:`free` checks M segments with a handful of
    array operations. Cells are padded with the start cell (always checked anyway).

    Examples
    --------
    >>> m = np.zeros((3, 3), bool); m[1, :] = True
    >>> OffsetTable(2).free(m, np.array([[0, 1], [0, 0]]), np.array([[2, 1], [2, 2]])).tolist()
    [True, False]
    """

    def __init__(self, radius_px: int) -> None:
        r = int(radius_px)
        if r < 1:
            raise ValueError(f"radius_px must be >= 1, got {radius_px}")
        self.r = r
        side = 2 * r + 1
        dy, dx = np.mgrid[-r : r + 1, -r : r + 1]
        ends = np.c_[dx.ravel(), dy.ravel()].astype(float)
        seg, cx, cy = segment_cells(np.zeros_like(ends), ends)
        counts = np.bincount(seg, minlength=len(ends))
        width = int(counts.max())
        pos = np.arange(len(seg)) - np.repeat(np.cumsum(counts) - counts, counts)
        self.ox = np.zeros((side * side, width), np.intp)
        self.oy = np.zeros((side * side, width), np.intp)
        self.ox[seg, pos] = cx
        self.oy[seg, pos] = cy
        self.side = side

    def free_padded(self, mask_p: npt.NDArray[np.bool_], x0: np.ndarray, y0: np.ndarray,
                    dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        """Like :meth:`free` for segments ``(x0, y0) -> (x0 + dx, y0 + dy)`` on a mask padded by
        ``r`` pixels on every side (``np.pad(mask, r)``), so no bounds checks are needed.
        ``|dx|, |dy| <= r`` is required."""
        k = (dy + self.r) * self.side + (dx + self.r)
        cx = self.ox[k] + (x0 + self.r)[:, None]
        cy = self.oy[k] + (y0 + self.r)[:, None]
        return mask_p[cy, cx].all(axis=1)

    def free(self, mask: npt.NDArray[np.bool_], p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Whether integer segments ``p0[i] -> p1[i]`` (``|p1 - p0| <= r`` per axis) are on road."""
        d = p1 - p0
        if len(d) and np.abs(d).max() > self.r:
            return segments_free(mask, p0, p1)
        k = (d[:, 1] + self.r) * self.side + (d[:, 0] + self.r)
        cx = self.ox[k] + p0[:, 0:1]
        cy = self.oy[k] + p0[:, 1:2]
        h, w = mask.shape
        if cx.min() >= 0 and cy.min() >= 0 and cx.max() < w and cy.max() < h:
            return mask[cy, cx].all(axis=1)
        inside = (cx >= 0) & (cx < w) & (cy >= 0) & (cy < h)
        return (mask[np.clip(cy, 0, h - 1), np.clip(cx, 0, w - 1)] & inside).all(axis=1)


@functools.lru_cache(maxsize=8)
def offset_table(radius_px: int) -> OffsetTable:
    """A shared (cached, read-only) :class:`OffsetTable` of the given radius."""
    return OffsetTable(radius_px)
