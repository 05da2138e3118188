"""Geometry of several rovers' routes: arc-length samples, conflict zones, hold points, prefixes.

Pure numpy/scipy functions used by :mod:`gcs.routing.traffic` (read its docstring for the model).
Everything is in metres in the routes' local frame; a route is a polyline from the rover's position
to its goal, sampled every ``step_m`` along its arc (:class:`Samples`).
"""

from __future__ import annotations

import dataclasses
import enum
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

__all__ = ["Samples", "Zone", "ZoneKind", "hold_point", "pair_zones", "position_cut", "raster_half_width",
           "route_prefix", "sample_route"]

FloatArr = npt.NDArray[np.float64]
HalfWidthFn = Callable[[FloatArr], FloatArr]


class ZoneKind(str, enum.Enum):
    """How two routes meet in a zone (mean cosine between their directions at the close samples)."""

    HEAD_ON = "head-on"  # opposite directions (cosine < -0.5)
    CROSSING = "crossing"  # across each other (a junction)
    FOLLOW = "follow"  # the same direction (cosine > 0.5): one behind the other


@dataclasses.dataclass(frozen=True, eq=False)
class Samples:
    """A route sampled along its arc.

    Attributes
    ----------
    xy_m : (N, 2) float array
        The samples, the rover's position first, every original vertex kept.
    s_m : (N,) float array
        Arc length of each sample from the rover's position.
    tangent : (N, 2) float array
        Unit direction of travel at each sample.
    tree : scipy.spatial.cKDTree
        Over ``xy_m``, for nearest distances.
    """

    xy_m: FloatArr
    s_m: FloatArr
    tangent: FloatArr
    tree: cKDTree

    @property
    def length_m(self) -> float:
        """The route's length."""
        return float(self.s_m[-1])


def sample_route(xy_m: tuple[float, float], route_m: npt.ArrayLike, step_m: float) -> Samples:
    """Samples every ``step_m`` (at most) of ``xy_m -> route_m`` (the position is prepended when the
    route does not start there).

    Examples
    --------
    >>> s = sample_route((0.0, 0.0), [[0.0, 0.0], [2.0, 0.0]], 0.5)
    >>> s.s_m.tolist(), s.length_m
    ([0.0, 0.5, 1.0, 1.5, 2.0], 2.0)
    """
    if step_m <= 0:
        raise ValueError(f"step_m must be > 0, got {step_m}")
    r = np.asarray(route_m, float).reshape(-1, 2)
    p = np.asarray(xy_m, float).reshape(1, 2)
    if len(r) == 0 or float(np.hypot(*(r[0] - p[0]))) > 1e-6:
        r = np.vstack([p, r])
    seg = np.hypot(*np.diff(r, axis=0).T)
    keep = np.r_[True, seg > 1e-9]
    r, seg = r[keep], seg[seg > 1e-9]
    n = np.maximum(1, np.ceil(seg / step_m)).astype(np.int64)  # pieces per segment
    k = np.repeat(np.arange(len(seg)), n)
    t = (np.arange(len(k)) - np.repeat(np.cumsum(n) - n, n) + 1) / n[k]  # (0, 1] along each segment
    xy = np.vstack([r[:1], r[k] + (r[k + 1] - r[k]) * t[:, None]])
    s = np.r_[0.0, np.r_[0.0, np.cumsum(seg)][k] + seg[k] * t]
    d = np.diff(xy, axis=0)
    tan = np.vstack([d, d[-1:]]) if len(d) else np.array([[1.0, 0.0]])
    tan = tan / np.maximum(np.hypot(*tan.T), 1e-12)[:, None]
    return Samples(xy, s, tan, cKDTree(xy))


@dataclasses.dataclass(frozen=True, eq=False)
class Zone:
    """A piece of route ``a`` and a piece of route ``b`` that come within ``clear_m`` of each other.

    Attributes
    ----------
    a, b : str
        The rovers (``a`` before ``b`` in the caller's order).
    ia, ib : (int, int)
        First and last sample index of the piece on each route (:class:`Samples`).
    s_a, s_b : (float, float)
        The same as arc lengths (m) from each rover's position; a piece starting at 0 means the rover
        is inside the zone (it stands within ``clear_m`` of the other's route).
    kind : ZoneKind
    clear_m : float
        The centre distance the zone is drawn at (gap + both half-widths + margin).
    free_width_m : float
        Twice the smallest free half-width along both pieces (nan without a ``half_width_at``).
    narrow : bool
        ``free_width_m`` is less than both rovers' widths + the gap: a one-lane stretch, where
        offsetting the routes cannot make room (the controller reserves every zone either way).
    xy_m : (M, 2) float array
        The pieces' samples (both routes), to recognise the zone in the next call.
    """

    a: str
    b: str
    ia: tuple[int, int]
    ib: tuple[int, int]
    s_a: tuple[float, float]
    s_b: tuple[float, float]
    kind: ZoneKind
    clear_m: float
    free_width_m: float
    narrow: bool
    xy_m: FloatArr

    def inside(self, rover: str) -> bool:
        """Whether ``rover`` stands inside the zone (its piece starts at its position)."""
        return (self.ia if rover == self.a else self.ib)[0] == 0

    def start_m(self, rover: str) -> float:
        """Arc length from ``rover``'s position to where its piece begins."""
        return (self.s_a if rover == self.a else self.s_b)[0]

    def other(self, rover: str) -> str:
        """The zone's other rover."""
        return self.b if rover == self.a else self.a


def _runs(idx: npt.NDArray[np.int64]) -> list[tuple[int, int]]:
    """Runs of consecutive integers in the sorted unique ``idx`` as (first, last)."""
    cut = np.flatnonzero(np.diff(idx) > 1)
    starts, ends = np.r_[0, cut + 1], np.r_[cut, len(idx) - 1]
    return [(int(idx[i]), int(idx[j])) for i, j in zip(starts, ends)]


def _groups(pairs: npt.NDArray[np.int64]) -> list[tuple[tuple[int, int], tuple[int, int]]]:
    """Close sample pairs ``(i, j)`` grouped into zones: runs of ``i`` and of ``j`` joined by a pair,
    then pieces whose index ranges overlap on either route merged; each as ((i0, i1), (j0, j1))."""
    ra, rb = _runs(np.unique(pairs[:, 0])), _runs(np.unique(pairs[:, 1]))
    la = np.searchsorted([r[0] for r in ra], pairs[:, 0], side="right") - 1
    lb = np.searchsorted([r[0] for r in rb], pairs[:, 1], side="right") - 1
    parent = list(range(len(ra) + len(rb)))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for u, v in set(zip(la.tolist(), (lb + len(ra)).tolist())):
        parent[find(u)] = find(v)
    boxes: dict[int, list[int]] = {}
    for n, (lo, hi) in enumerate(ra + rb):
        box = boxes.setdefault(find(n), [10**12, -1, 10**12, -1])
        k = 0 if n < len(ra) else 2
        box[k], box[k + 1] = min(box[k], lo), max(box[k + 1], hi)
    return _merge_overlapping([((b[0], b[1]), (b[2], b[3])) for b in boxes.values()])


def _merge_overlapping(zs: list[tuple[tuple[int, int], tuple[int, int]]]):
    zs = sorted(zs)
    merged = True
    while merged:
        merged, out = False, []
        for z in zs:
            for k, y in enumerate(out):
                if z[0][0] <= y[0][1] and y[0][0] <= z[0][1] or z[1][0] <= y[1][1] and y[1][0] <= z[1][1]:
                    out[k] = ((min(y[0][0], z[0][0]), max(y[0][1], z[0][1])),
                              (min(y[1][0], z[1][0]), max(y[1][1], z[1][1])))
                    merged = True
                    break
            else:
                out.append(z)
        zs = out
    return sorted(zs)


def _kind(ta: FloatArr, tb: FloatArr) -> ZoneKind:
    cos = float(np.mean(np.einsum("ij,ij->i", ta, tb)))
    return ZoneKind.HEAD_ON if cos < -0.5 else ZoneKind.FOLLOW if cos > 0.5 else ZoneKind.CROSSING


def pair_zones(a: str, sa: Samples, hw_a: float, b: str, sb: Samples, hw_b: float, *, gap_m: float,
               margin_m: float, half_width_at: HalfWidthFn | None = None) -> list[Zone]:
    """The zones where routes ``sa`` and ``sb`` come within ``gap_m + hw_a + hw_b + margin_m``.

    Examples
    --------
    Two routes crossing at right angles meet in one crossing zone round the junction:

    >>> ea = sample_route((-10.0, 0.0), [[10.0, 0.0]], 0.5)
    >>> nb = sample_route((0.0, -10.0), [[0.0, 10.0]], 0.5)
    >>> [z] = pair_zones("a", ea, 0.5, "b", nb, 0.5, gap_m=3.0, margin_m=0.5)
    >>> z.kind.value, z.s_a, z.s_b
    ('crossing', (6.0, 14.0), (6.0, 14.0))
    """
    clear = gap_m + hw_a + hw_b + margin_m
    close = sa.tree.sparse_distance_matrix(sb.tree, clear, output_type="ndarray")
    if len(close) == 0:
        return []
    pairs = np.column_stack([close["i"], close["j"]]).astype(np.int64)
    pairs = pairs[close["v"] < clear]
    if len(pairs) == 0:
        return []
    out = []
    for (i0, i1), (j0, j1) in _groups(pairs):
        sel = (pairs[:, 0] >= i0) & (pairs[:, 0] <= i1)
        pa, pb = sa.xy_m[i0:i1 + 1], sb.xy_m[j0:j1 + 1]
        both = np.vstack([pa, pb])
        free = float("nan") if half_width_at is None else 2.0 * float(np.min(half_width_at(both)))
        out.append(Zone(a, b, (i0, i1), (j0, j1), (float(sa.s_m[i0]), float(sa.s_m[i1])),
                        (float(sb.s_m[j0]), float(sb.s_m[j1])),
                        _kind(sa.tangent[pairs[sel, 0]], sb.tangent[pairs[sel, 1]]), clear, free,
                        bool(free < 2 * (hw_a + hw_b) + gap_m), both))
    return out


def hold_point(w: Samples, zone_start: int, other: Samples, clear_m: float,
               other_end: int | None = None) -> int | None:
    """The farthest sample of ``w`` at or before ``zone_start`` at least ``clear_m`` from every sample
    of ``other`` (the holder's remaining route, up to its sample ``other_end`` when given); None when
    there is none.

    Examples
    --------
    >>> w = sample_route((0.0, 5.0), [[0.0, 0.0]], 1.0)          # heads south onto a road
    >>> road = sample_route((-10.0, 0.0), [[10.0, 0.0]], 1.0)
    >>> hold_point(w, 4, road, 3.0), hold_point(w, 4, road, 6.0), hold_point(w, 4, road, 6.0, other_end=3)
    (2, None, 4)
    """
    tree = other.tree if other_end is None else cKDTree(other.xy_m[:other_end + 1])
    d, _ = tree.query(w.xy_m[:zone_start + 1])
    ok = np.flatnonzero(d >= clear_m)
    return int(ok[-1]) if len(ok) else None


def position_cut(w: Samples, other_xy: FloatArr, clear_m: float) -> int:
    """The last sample of ``w`` the rover may reach without coming within ``clear_m`` of a rover
    standing at ``other_xy``; from a position already nearer, without coming nearer than it is.

    Examples
    --------
    >>> w = sample_route((0.0, 0.0), [[10.0, 0.0]], 1.0)
    >>> position_cut(w, np.array([8.0, 0.0]), 4.5), position_cut(w, np.array([0.0, 9.0]), 4.5)
    (3, 10)
    """
    d = np.hypot(*(w.xy_m - other_xy).T)
    limit = min(clear_m, float(d[0]))
    bad = np.flatnonzero(d[1:] < limit - 1e-9)
    return int(bad[0]) if len(bad) else len(d) - 1


def route_prefix(w: Samples, k: int) -> FloatArr:
    """The route from the rover's position to sample ``k``: the original vertices up to it, then it.

    Examples
    --------
    >>> w = sample_route((0.0, 0.0), [[2.0, 0.0], [2.0, 2.0]], 1.0)
    >>> route_prefix(w, 3).tolist()
    [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]]
    """
    pts = w.xy_m[:k + 1]
    if len(pts) <= 2:
        return pts.copy()
    t = w.tangent[:k]  # direction of travel leaving each sample before k
    turn = np.r_[True, np.einsum("ij,ij->i", t[1:], t[:-1]) < 1 - 1e-9, True]
    return pts[turn]


def raster_half_width(road: npt.NDArray[np.bool_], m_per_px: float,
                      xy_to_px: Callable[[FloatArr], FloatArr]) -> HalfWidthFn:
    """A ``half_width_at`` backed by a road raster: at each point, the distance (m) from its pixel to the
    nearest pixel off the road (0 off the raster). On a road's centreline that is its free half-width;
    off the centreline less, so a stretch is called one-lane more readily (informative only: every
    zone is reserved either way).

    Parameters
    ----------
    road : (H, W) bool array
        The routable road (the routing raster).
    m_per_px : float
    xy_to_px : callable
        ``(M, 2)`` metres in the routes' frame -> ``(M, 2)`` pixel ``(col, row)``.

    Examples
    --------
    >>> road = np.zeros((20, 40), bool); road[7:13, :] = True      # 6 px = 3 m wide at 0.5 m/px
    >>> hw = raster_half_width(road, 0.5, lambda xy: np.asarray(xy) / 0.5)
    >>> [round(float(v), 1) for v in hw(np.array([[10.0, 5.0], [10.0, 3.0], [30.0, 5.0]]))]
    [1.5, 0.0, 0.0]
    """
    dist = cv2.distanceTransform(np.pad(road, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1] * m_per_px
    h, w = dist.shape

    def half_width_at(xy: FloatArr) -> FloatArr:
        px = np.rint(np.asarray(xy_to_px(np.asarray(xy, float)), float).reshape(-1, 2)).astype(np.int64)
        inside = (px[:, 0] >= 0) & (px[:, 0] < w) & (px[:, 1] >= 0) & (px[:, 1] < h)
        out = np.zeros(len(px))
        out[inside] = dist[px[inside, 1], px[inside, 0]]
        return out

    return half_width_at
