"""Road raster -> centrelines, polygons, GeoJSON (lon/lat) and prior-road coverage.

Pure functions over arrays plus a :class:`gcs.geo.GeoReference`; no files.
Skeletons use Zhang-Suen thinning (vectorised with a 256-entry table), traced
into polylines between end points / junctions.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from gcs.geo.georef import GeoReference

__all__ = [
    "CoverageStats",
    "mask_polygons",
    "polyline_length_m",
    "prior_coverage",
    "prior_lines_px",
    "roads_geojson",
    "skeletonize",
    "trace_polylines",
]

# neighbour bit order: P2 (N), P3 (NE), P4 (E), P5 (SE), P6 (S), P7 (SW), P8 (W), P9 (NW)
_BITS = np.array([[128, 1, 2], [64, 0, 4], [32, 16, 8]], np.float32)
_OFFS = [(-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1)]


def _zs_tables() -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    t1 = np.zeros(256, bool)
    t2 = np.zeros(256, bool)
    for code in range(256):
        p = [(code >> i) & 1 for i in range(8)]  # P2..P9
        b = sum(p)
        a = sum(1 for i in range(8) if p[i] == 0 and p[(i + 1) % 8] == 1)
        if not (2 <= b <= 6 and a == 1):
            continue
        p2, p4, p6, p8 = p[0], p[2], p[4], p[6]
        t1[code] = p2 * p4 * p6 == 0 and p4 * p6 * p8 == 0
        t2[code] = p2 * p4 * p8 == 0 and p2 * p6 * p8 == 0
    return t1, t2


_T1, _T2 = _zs_tables()


def skeletonize(mask: npt.ArrayLike, max_iter: int = 500) -> npt.NDArray[np.bool_]:
    """One-pixel-wide 8-connected skeleton of a bool mask (Zhang-Suen thinning)."""
    img = np.pad(np.asarray(mask, bool), 1).astype(np.uint8)
    for _ in range(max_iter):
        changed = False
        for table in (_T1, _T2):
            code = cv2.filter2D(img.astype(np.float32), -1, _BITS, borderType=cv2.BORDER_CONSTANT).astype(np.uint8)
            kill = (img == 1) & table[code]
            if kill.any():
                img[kill] = 0
                changed = True
        if not changed:
            break
    return img[1:-1, 1:-1].astype(bool)


def trace_polylines(skel: npt.ArrayLike, min_len_px: float = 3.0) -> list[npt.NDArray[np.float64]]:
    """Split a skeleton into polylines ((N, 2) x, y arrays) between end points and junctions."""
    sk = np.asarray(skel, bool)
    pts = {(int(y), int(x)) for y, x in np.argwhere(sk)}
    nb = {p: [(p[0] + dy, p[1] + dx) for dy, dx in _OFFS if (p[0] + dy, p[1] + dx) in pts] for p in pts}
    nodes = {p for p, n in nb.items() if len(n) != 2}
    used: set[frozenset[tuple[int, int]]] = set()
    lines: list[list[tuple[int, int]]] = []

    def walk(start: tuple[int, int], nxt: tuple[int, int]) -> list[tuple[int, int]]:
        path = [start, nxt]
        used.add(frozenset((start, nxt)))
        prev, cur = start, nxt
        while cur not in nodes:
            cands = [q for q in nb[cur] if q != prev and frozenset((cur, q)) not in used]
            if not cands:
                break
            prev, cur = cur, cands[0]
            used.add(frozenset((prev, cur)))
            path.append(cur)
            if cur == start:
                break
        return path

    for n0 in sorted(nodes):
        for q in nb[n0]:
            if frozenset((n0, q)) not in used:
                lines.append(walk(n0, q))
    for p in sorted(pts):  # loops without nodes
        for q in nb[p]:
            if frozenset((p, q)) not in used:
                lines.append(walk(p, q))
    out = []
    for ln in lines:
        a = np.array([(x, y) for y, x in ln], float)
        if len(a) >= 2 and float(np.hypot(*np.diff(a, axis=0).T).sum()) >= min_len_px:
            simp = cv2.approxPolyDP(a.astype(np.float32).reshape(-1, 1, 2), 1.0, False).reshape(-1, 2)
            out.append(simp.astype(float))
    return out


def mask_polygons(mask: npt.ArrayLike, min_area_px: float = 20.0, eps_px: float = 1.5) -> list[list[npt.NDArray[np.float64]]]:
    """Road area polygons: each a list of rings ((N, 2) x, y), shell first, then holes."""
    m = np.asarray(mask, bool).astype(np.uint8)
    if not m.any():
        return []
    contours, hier = cv2.findContours(m, cv2.RETR_CCOMP, cv2.CHAIN_APPROX_SIMPLE)
    polys: list[list[npt.NDArray[np.float64]]] = []
    hier = hier[0]
    for i, c in enumerate(contours):
        if hier[i][3] != -1 or cv2.contourArea(c) < min_area_px:
            continue
        rings = [cv2.approxPolyDP(c, eps_px, True).reshape(-1, 2).astype(float)]
        j = hier[i][2]
        while j != -1:
            if cv2.contourArea(contours[j]) >= min_area_px:
                rings.append(cv2.approxPolyDP(contours[j], eps_px, True).reshape(-1, 2).astype(float))
            j = hier[j][0]
        if all(len(r) >= 3 for r in rings[:1]):
            polys.append([r for r in rings if len(r) >= 3])
    return polys


def polyline_length_m(xy_px: npt.ArrayLike, georef: GeoReference) -> float:
    """Ground length (m) of a pixel polyline."""
    a = np.asarray(xy_px, float)
    if len(a) < 2:
        return 0.0
    e, n = georef.pixel_to_crs(a[:, 0], a[:, 1])
    return float(np.hypot(np.diff(e), np.diff(n)).sum())


def _ring_lonlat(ring: npt.NDArray[np.float64], georef: GeoReference, close: bool) -> list[list[float]]:
    lon, lat = georef.pixel_to_lonlat(ring[:, 0], ring[:, 1])
    coords = [[round(float(a), 8), round(float(b), 8)] for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat))]
    if close and coords and coords[0] != coords[-1]:
        coords.append(coords[0])
    return coords


def roads_geojson(
    centrelines_px: Sequence[npt.NDArray[np.float64]],
    polygons_px: Sequence[Sequence[npt.NDArray[np.float64]]],
    georef: GeoReference,
    *,
    properties: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """GeoJSON FeatureCollection (lon/lat): ``centreline`` LineStrings and ``road_area`` Polygons."""
    feats: list[dict[str, Any]] = []
    for i, ln in enumerate(centrelines_px):
        feats.append({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": _ring_lonlat(ln, georef, False)},
            "properties": {"kind": "centreline", "id": i, "length_m": round(polyline_length_m(ln, georef), 2)},
        })
    for i, rings in enumerate(polygons_px):
        feats.append({
            "type": "Feature",
            "geometry": {"type": "Polygon", "coordinates": [_ring_lonlat(r, georef, True) for r in rings]},
            "properties": {"kind": "road_area", "id": i},
        })
    fc: dict[str, Any] = {"type": "FeatureCollection", "features": feats}
    if properties:
        fc["properties"] = properties
    return fc


@dataclasses.dataclass(frozen=True)
class CoverageStats:
    """Prior road network coverage (kilometres)."""

    prior_km: float
    seen_km: float
    passable_km: float
    blocked_km: float

    def to_dict(self) -> dict[str, float]:
        """Rounded dict for JSON."""
        return {k: round(v, 4) for k, v in dataclasses.asdict(self).items()}


def prior_lines_px(prior_geojson: dict[str, Any], georef: GeoReference) -> list[tuple[npt.NDArray[np.float64], float]]:
    """Prior LineStrings (lon/lat GeoJSON) as ``(xy_px (N, 2), width_m)`` in the raster of ``georef``."""
    out = []
    for f in prior_geojson.get("features", []):
        g = f.get("geometry") or {}
        parts: Iterable[Any]
        if g.get("type") == "LineString":
            parts = [g.get("coordinates", [])]
        elif g.get("type") == "MultiLineString":
            parts = g.get("coordinates", [])
        else:
            continue
        width = float((f.get("properties") or {}).get("width_m", 6.0) or 6.0)
        for coords in parts:
            a = np.asarray(coords, float)
            if a.ndim != 2 or len(a) < 2:
                continue
            x, y = georef.lonlat_to_pixel(a[:, 0], a[:, 1])
            out.append((np.stack([x, y], -1), width))
    return out


def _densify(xy: npt.NDArray[np.float64], step_px: float) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Points every ~step along a polyline and the length (px) each stands for."""
    pts, wts = [], []
    for a, b in zip(xy[:-1], xy[1:]):
        seg = float(np.hypot(*(b - a)))
        n = max(1, int(math.ceil(seg / step_px)))
        t = (np.arange(n) + 0.5) / n
        pts.append(a[None, :] + t[:, None] * (b - a)[None, :])
        wts.append(np.full(n, seg / n))
    if not pts:
        return np.zeros((0, 2)), np.zeros(0)
    return np.concatenate(pts), np.concatenate(wts)


def prior_coverage(
    prior_px: Sequence[tuple[npt.NDArray[np.float64], float]],
    road: npt.NDArray[np.bool_],
    seen: npt.NDArray[np.bool_],
    georef: GeoReference,
    *,
    tolerance_m: float = 3.0,
) -> CoverageStats:
    """km of the prior network that was seen, found passable (road within ``tolerance_m``), or blocked.

    A prior point is *seen* when its pixel lies in an observed frame footprint, *passable*
    when a detected road pixel is within ``tolerance_m`` and *blocked* when seen but not
    passable. Rasters are in the pixel grid of ``georef``.
    """
    gsd = georef.gsd_m if georef.width else float(np.hypot(*georef.matrix[:2, 0]))
    tol_px = max(1, int(round(tolerance_m / max(gsd, 1e-9))))
    near = cv2.dilate(road.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * tol_px + 1,) * 2)) > 0
    h, w = road.shape
    total = seen_m = pass_m = 0.0
    for xy, _width in prior_px:
        pts, wts = _densify(np.asarray(xy, float), 2.0)
        if not len(pts):
            continue
        e, n = georef.pixel_to_crs(pts[:, 0], pts[:, 1])
        seg_m = np.hypot(np.diff(e), np.diff(n))
        per = np.full(len(pts), float(seg_m.mean()) if len(seg_m) else 0.0)
        if len(pts) > 1:
            per = wts * polyline_length_m(xy, georef) / max(float(wts.sum()), 1e-9)
        xi, yi = np.round(pts[:, 0]).astype(int), np.round(pts[:, 1]).astype(int)
        inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
        s = np.zeros(len(pts), bool)
        p = np.zeros(len(pts), bool)
        s[inside] = seen[yi[inside], xi[inside]]
        p[inside] = near[yi[inside], xi[inside]]
        total += float(per.sum())
        seen_m += float(per[s].sum())
        pass_m += float(per[s & p].sum())
    return CoverageStats(total / 1000.0, seen_m / 1000.0, pass_m / 1000.0, (seen_m - pass_m) / 1000.0)
