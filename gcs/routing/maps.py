"""Seeded generators of road rasters for tests and benchmarks.

* :func:`street_grid` - a rotated Manhattan grid with irregular block sizes, varying street
  widths and a fraction of closed street segments (blocks merge, detours appear);
* :func:`organic` - curved roads along a jittered Delaunay graph (spanning tree plus a few
  loops) with dead-end spurs, like suburbs or country roads.

Both keep only the largest 8-connected component, so any two road pixels are connected.
"""

from __future__ import annotations

import dataclasses
import itertools

import cv2
import numpy as np
import numpy.typing as npt
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import Delaunay

from gcs.routing.grid import components, drivable_mask

__all__ = ["MAP_KINDS", "make_map", "organic", "pick_endpoints", "street_grid"]

MAP_KINDS = ("grid", "organic")


def _largest_component(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    labels = components(mask)
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    if counts.max() == 0:
        return mask
    return labels == int(np.argmax(counts))


def _positions(length: int, rng: np.random.Generator, spacing_px: tuple[float, float]) -> list[float]:
    out, p = [], float(rng.uniform(0, spacing_px[0]))
    while p < length:
        out.append(p)
        p += float(rng.uniform(*spacing_px))
    return out


def street_grid(
    size_px: int,
    *,
    rng: np.random.Generator | int = 0,
    spacing_px: tuple[float, float] = (70.0, 160.0),
    width_px: tuple[int, int] = (8, 16),
    closed_frac: float = 0.2,
    max_angle_deg: float = 25.0,
) -> npt.NDArray[np.bool_]:
    """A rotated street grid ``(size_px, size_px)`` bool raster.

    Examples
    --------
    >>> m = street_grid(300, rng=1)
    >>> m.shape, bool(0.05 < m.mean() < 0.5)
    ((300, 300), True)
    """
    rng = np.random.default_rng(rng)
    big = int(size_px * 1.5) + 2
    canvas = np.zeros((big, big), np.uint8)
    xs = _positions(big, rng, spacing_px)
    ys = _positions(big, rng, spacing_px)
    wx = rng.integers(width_px[0], width_px[1] + 1, len(xs))
    wy = rng.integers(width_px[0], width_px[1] + 1, len(ys))
    for i, x in enumerate(xs):  # vertical streets, segment by segment between cross streets
        for y0, y1 in itertools.pairwise(ys):
            if rng.random() >= closed_frac:
                cv2.line(canvas, (int(x), int(y0)), (int(x), int(y1)), 255, int(wx[i]))
    for j, y in enumerate(ys):
        for x0, x1 in itertools.pairwise(xs):
            if rng.random() >= closed_frac:
                cv2.line(canvas, (int(x0), int(y)), (int(x1), int(y)), 255, int(wy[j]))
    angle = float(rng.uniform(-max_angle_deg, max_angle_deg))
    rot = cv2.getRotationMatrix2D((big / 2.0, big / 2.0), angle, 1.0)
    rot[:, 2] -= (big - size_px) / 2.0
    out = cv2.warpAffine(canvas, rot, (size_px, size_px), flags=cv2.INTER_NEAREST)
    return _largest_component(out > 127)


def _bezier(p0: np.ndarray, p1: np.ndarray, c: np.ndarray, n: int = 24) -> np.ndarray:
    t = np.linspace(0.0, 1.0, n)[:, None]
    return (1 - t) ** 2 * p0 + 2 * (1 - t) * t * c + t**2 * p1


def organic(
    size_px: int,
    *,
    rng: np.random.Generator | int = 0,
    node_spacing_px: float = 120.0,
    width_px: tuple[int, int] = (7, 14),
    loop_frac: float = 0.3,
    bend: float = 0.25,
    spur_frac: float = 0.3,
) -> npt.NDArray[np.bool_]:
    """Curved roads along a jittered Delaunay graph, ``(size_px, size_px)`` bool raster.

    Examples
    --------
    >>> m = organic(300, rng=2)
    >>> m.shape, bool(0.02 < m.mean() < 0.5)
    ((300, 300), True)
    """
    rng = np.random.default_rng(rng)
    n = max(2, round(size_px / node_spacing_px) + 1)
    g = np.linspace(0, size_px, n)
    gx, gy = np.meshgrid(g, g)
    pts = np.c_[gx.ravel(), gy.ravel()] + rng.uniform(-0.4, 0.4, (n * n, 2)) * node_spacing_px
    tri = Delaunay(pts)
    edges = set()
    for s in tri.simplices:
        for a, b in ((s[0], s[1]), (s[1], s[2]), (s[0], s[2])):
            edges.add((min(a, b), max(a, b)))
    e = np.array(sorted(edges))
    lengths = np.hypot(*(pts[e[:, 0]] - pts[e[:, 1]]).T)
    graph = coo_matrix((lengths, (e[:, 0], e[:, 1])), shape=(len(pts), len(pts))).tocsr()
    mst = minimum_spanning_tree(graph).tocoo()
    keep = {(min(a, b), max(a, b)) for a, b in zip(mst.row, mst.col)}
    for (a, b), ln in zip(map(tuple, e), lengths):
        if (a, b) not in keep and ln < 1.5 * node_spacing_px and rng.random() < loop_frac:
            keep.add((a, b))
    canvas = np.zeros((size_px, size_px), np.uint8)
    for a, b in sorted(keep):
        p0, p1 = pts[a], pts[b]
        d = p1 - p0
        normal = np.array([-d[1], d[0]])
        c = 0.5 * (p0 + p1) + normal * rng.normal(0.0, bend)
        curve = np.round(_bezier(p0, p1, c)).astype(np.int32)
        cv2.polylines(canvas, [curve], False, 255, int(rng.integers(width_px[0], width_px[1] + 1)))
    for i in np.flatnonzero(rng.random(len(pts)) < spur_frac):  # dead-end spurs
        ang = rng.uniform(0, 2 * np.pi)
        ln = rng.uniform(0.3, 0.6) * node_spacing_px
        p1 = pts[i] + ln * np.array([np.cos(ang), np.sin(ang)])
        cv2.line(canvas, tuple(np.round(pts[i]).astype(int)), tuple(np.round(p1).astype(int)), 255,
                 int(width_px[0]))
    return _largest_component(canvas > 127)


def make_map(kind: str, size_px: int, *, seed: int = 0) -> npt.NDArray[np.bool_]:
    """``street_grid`` (``kind="grid"``) or ``organic`` raster of the given size and seed."""
    if kind == "grid":
        return street_grid(size_px, rng=seed)
    if kind == "organic":
        return organic(size_px, rng=seed)
    raise ValueError(f"kind must be one of {MAP_KINDS}, got {kind!r}")


def pick_endpoints(
    mask: npt.NDArray[np.bool_],
    *,
    rng: np.random.Generator | int = 0,
    min_dist_frac: float = 0.6,
    clearance_width_px: float = 4.0,
) -> tuple[tuple[int, int], tuple[int, int]]:
    """A start and a goal road pixel at least ``min_dist_frac * size`` apart.

    Both are drawn among pixels where a vehicle ``clearance_width_px`` wide fits, so they
    are not on a road's very edge.
    """
    rng = np.random.default_rng(rng)
    ok = drivable_mask(mask, clearance_width_px)
    ys, xs = np.nonzero(ok)
    if len(xs) < 2:
        raise ValueError("mask has fewer than two drivable pixels")
    need = min_dist_frac * max(mask.shape)
    for _ in range(10000):
        i, j = rng.integers(len(xs), size=2)
        if np.hypot(xs[i] - xs[j], ys[i] - ys[j]) >= need:
            return (int(xs[i]), int(ys[i])), (int(xs[j]), int(ys[j]))
    raise ValueError(f"no two drivable pixels {need:.0f} px apart")


@dataclasses.dataclass(frozen=True)
class BenchCase:
    """A named map with start/goal pairs (used by ``bench/route.py`` and the tests)."""

    name: str
    mask: npt.NDArray[np.bool_]
    pairs: tuple[tuple[tuple[int, int], tuple[int, int]], ...]
