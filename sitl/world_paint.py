"""Rasterise the synthetic disaster world: land cover, roads, paint, cars, houses, trees, shadows.

Pure over arrays (no files): every function draws into a :class:`Canvas` with ``cv2`` on the
full-resolution raster; textures are made at low resolution and upscaled, and the final noise
pass runs in row strips so memory stays near one RGB raster plus two masks.
Colours are RGB. Geometry comes in raster metres (see :mod:`sitl.world_roads`).
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

from sitl.world_roads import (
    Blockage,
    Road,
    RoadNetwork,
    blob_polygon,
    offset_polyline,
    point_at,
    polyline_length_m,
    resample_polyline,
    trim_polyline,
)

__all__ = ["Canvas", "Palette", "make_palette", "paint_world"]

SHIFT = 4
ONE = 1 << SHIFT
OCC_GSD_M = 1.0
FloatArr = npt.NDArray[np.float64]
Color = tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class Palette:
    """Per-seed colours and lighting."""

    grass: FloatArr
    dry: FloatArr
    soil: FloatArr
    forest: FloatArr
    asphalt_lo: float
    asphalt_hi: float
    dirt: FloatArr
    paint_center: Color
    concrete: Color
    roofs: tuple[Color, ...]
    sun_az_rad: float
    shadow_len: float
    shadow_strength: float


def make_palette(rng: np.random.Generator) -> Palette:
    """Draw the world's colours and sun from ``rng``."""

    def jit(c, s):
        return np.clip(np.asarray(c, float) + rng.normal(0, s, 3), 0, 255)

    roofs_all = [(150, 70, 50), (175, 95, 65), (95, 95, 100), (120, 120, 118), (70, 72, 78),
                 (160, 160, 155), (110, 80, 60), (80, 95, 120), (60, 90, 70), (190, 185, 175),
                 (135, 50, 45)]
    pick = rng.choice(len(roofs_all), size=int(rng.integers(5, 9)), replace=False)
    roofs = tuple(tuple(int(v) for v in jit(roofs_all[i], 8)) for i in pick)
    # always at least one asphalt-like grey roof
    roofs = roofs + (tuple(int(v) for v in jit((88, 90, 92), 6)),)
    yellow = rng.random() < 0.5
    return Palette(
        grass=jit((82, 118, 52), 10), dry=jit((152, 148, 88), 10), soil=jit((138, 112, 84), 10),
        forest=jit((50, 72, 38), 6), asphalt_lo=float(rng.uniform(52, 70)),
        asphalt_hi=float(rng.uniform(105, 135)), dirt=jit((150, 126, 96), 12),
        paint_center=(225, 190, 60) if yellow else (228, 228, 222), concrete=(176, 172, 164),
        roofs=roofs, sun_az_rad=float(rng.uniform(0, 2 * math.pi)),
        shadow_len=float(1.0 / math.tan(math.radians(rng.uniform(38, 62)))),
        shadow_strength=float(rng.uniform(0.38, 0.55)),
    )


@dataclasses.dataclass(eq=False)
class Canvas:
    """Full-resolution RGB raster, passable-road mask, shadow mask and a 1 m occupancy grid."""

    img: npt.NDArray[np.uint8]
    truth: npt.NDArray[np.uint8]
    shadow: npt.NDArray[np.uint8]
    occ: npt.NDArray[np.uint8]
    gsd_m: float
    sun_az_rad: float = 0.0
    shadow_len: float = 1.0
    top: list = dataclasses.field(default_factory=list)  # deferred draws above the shadows

    def px(self, pts_m: npt.ArrayLike) -> npt.NDArray[np.int32]:
        """Metres -> fixed-point pixel coordinates for cv2 (``shift=SHIFT``)."""
        p = np.asarray(pts_m, float).reshape(-1, 2)
        return np.round((p / self.gsd_m - 0.5) * ONE).astype(np.int32).reshape(-1, 1, 2)

    def thick(self, width_m: float) -> int:
        """Line thickness in pixels."""
        return max(1, int(round(width_m / self.gsd_m)))

    def occ_px(self, pts_m: npt.ArrayLike) -> npt.NDArray[np.int32]:
        """Metres -> fixed-point occupancy-grid coordinates."""
        p = np.asarray(pts_m, float).reshape(-1, 2)
        return np.round((p / OCC_GSD_M - 0.5) * ONE).astype(np.int32).reshape(-1, 1, 2)

    def poly(self, pts_m: FloatArr, color: Color | int, img: np.ndarray | None = None) -> None:
        """Fill a polygon given in metres."""
        cv2.fillPoly(self.img if img is None else img, [self.px(pts_m)], color, cv2.LINE_AA
                     if img is None else cv2.LINE_8, SHIFT)

    def line(self, pts_m: FloatArr, color: Color | int, width_m: float, img=None, aa=True) -> None:
        """Draw a polyline given in metres."""
        cv2.polylines(self.img if img is None else img, [self.px(pts_m)], False, color,
                      self.thick(width_m), cv2.LINE_AA if aa else cv2.LINE_8, SHIFT)


# --------------------------------------------------------------------------- background
def _fbm(rng: np.random.Generator, shape_hw: tuple[int, int], cells_px: list[float],
         weights: list[float]) -> npt.NDArray[np.float32]:
    h, w = shape_hw
    acc = np.zeros((h, w), np.float32)
    for cell, wt in zip(cells_px, weights):
        gh, gw = max(2, int(h / cell) + 2), max(2, int(w / cell) + 2)
        g = rng.standard_normal((gh, gw)).astype(np.float32)
        acc += wt * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
    return acc


def _sig(x: np.ndarray) -> np.ndarray:
    return (1.0 / (1.0 + np.exp(-x))).astype(np.float32)


def background(rng: np.random.Generator, size_px: tuple[int, int], gsd_m: float, pal: Palette):
    """Land cover at low resolution (grass, dry grass, soil, forest floor), upscaled.

    Returns the full-resolution RGB raster and the low-resolution forest weight (at
    ``OCC_GSD_M``) used to place forest trees.
    """
    w_px, h_px = size_px
    bg_gsd = max(gsd_m, 0.5)
    bw, bh = max(4, int(round(w_px * gsd_m / bg_gsd))), max(4, int(round(h_px * gsd_m / bg_gsd)))
    m = 1.0 / bg_gsd  # bg px per metre
    dry = _sig(np.float32(3.0) * (_fbm(rng, (bh, bw), [220 * m, 70 * m, 20 * m], [1.0, 0.5, 0.25]) - 0.2))
    soil = _sig(4.0 * (_fbm(rng, (bh, bw), [130 * m, 40 * m, 12 * m], [1.0, 0.45, 0.3]) - 0.9))
    forest = _sig(5.0 * (_fbm(rng, (bh, bw), [160 * m, 50 * m], [1.0, 0.4]) - 0.75))
    f32 = np.float32
    grass, dryc, soilc, forc = (x.astype(f32)[None, None] for x in (pal.grass, pal.dry, pal.soil, pal.forest))
    col = grass + (dryc - grass) * dry[..., None]
    col += (soilc - col) * soil[..., None]
    col += (forc - col) * forest[..., None]
    bright = f32(1.0) + f32(0.09) * _fbm(rng, (bh, bw), [9 * m, 3.5 * m, 1.5 * m], [1.0, 0.7, 0.5])
    col *= bright[..., None]
    col += rng.normal(0, 3.0, (bh, bw, 1)).astype(f32)
    small = np.clip(col, 0, 255).astype(np.uint8)
    img = cv2.resize(small, (w_px, h_px), interpolation=cv2.INTER_LINEAR)
    ow, oh = int(math.ceil(w_px * gsd_m / OCC_GSD_M)), int(math.ceil(h_px * gsd_m / OCC_GSD_M))
    forest_occ = cv2.resize(forest.astype(np.float32), (ow, oh), interpolation=cv2.INTER_AREA)
    return img, forest_occ


# --------------------------------------------------------------------------- roads
def _node_widths(net: RoadNetwork) -> FloatArr:
    w = np.zeros(len(net.nodes_m))
    for r in net.roads:
        w[r.u] = max(w[r.u], r.width_m)
        w[r.v] = max(w[r.v], r.width_m)
    return w


def _trimmed(r: Road, node_w: FloatArr) -> FloatArr | None:
    return trim_polyline(r.pts_m, node_w[r.u] / 2 + 1.5, node_w[r.v] / 2 + 1.5)


def _dashes(pts: FloatArr, dash_m: float, gap_m: float, phase_m: float) -> list[FloatArr]:
    fine = resample_polyline(pts, 0.5)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fine, axis=0).T))])
    on = ((s + phase_m) % (dash_m + gap_m)) < dash_m
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    return [fine[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= 2]


def _asphalt_color(rng: np.random.Generator, pal: Palette) -> Color:
    g = rng.uniform(pal.asphalt_lo, pal.asphalt_hi)
    return (int(g + rng.uniform(-3, 4)), int(g + rng.uniform(-3, 3)), int(g + rng.uniform(-2, 7)))


def _paint_dirt(cv: Canvas, r: Road, rng: np.random.Generator, pal: Palette) -> None:
    base = np.clip(pal.dirt + rng.normal(0, 8, 3), 0, 255)
    for k in range(3):
        off = rng.normal(0, 0.25)
        c = tuple(int(v) for v in np.clip(base + rng.normal(0, 6, 3), 0, 255))
        cv.line(offset_polyline(r.pts_m, off), c, r.width_m * rng.uniform(0.85, 1.0))
    dark = tuple(int(v) for v in base * 0.82)
    for side in (-1, 1):
        cv.line(offset_polyline(r.pts_m, side * min(0.9, r.width_m / 4)), dark, 0.45)


def _paint_asphalt(cv: Canvas, r: Road, rng: np.random.Generator, pal: Palette,
                   node_w: FloatArr) -> None:
    col = _asphalt_color(rng, pal)
    cv.line(r.pts_m, col, r.width_m)
    inner = _trimmed(r, node_w)
    if inner is None:
        return
    wear = tuple(max(0, v - int(rng.uniform(4, 10))) for v in col)
    for side in (-1, 1):
        cv.line(offset_polyline(inner, side * r.width_m / 4), wear, min(1.2, r.width_m / 6))
    _patches(cv, r, rng, col)
    _lane_paint(cv, r, inner, rng, pal)


def _patches(cv: Canvas, r: Road, rng: np.random.Generator, col: Color) -> None:
    n = int(rng.poisson(r.length_m / 70.0))
    for _ in range(n):
        p, hd = point_at(r.pts_m, float(rng.uniform(0.05, 0.95)))
        p = p + rng.normal(0, r.width_m / 6, 2)
        d = int(rng.choice([-1, 1]) * rng.uniform(8, 20))
        c = tuple(int(np.clip(v + d, 0, 255)) for v in col)
        cv.poly(_rect(p, hd + rng.normal(0, 0.1), rng.uniform(1.2, 5.0), rng.uniform(0.8, 2.5)), c)


def _lane_paint(cv: Canvas, r: Road, inner: FloatArr, rng: np.random.Generator, pal: Palette) -> None:
    white = (int(rng.uniform(205, 240)),) * 3
    if r.kind == "main":
        for side in (-1, 1):
            cv.line(offset_polyline(inner, side * (r.width_m / 2 - 0.35)), white, 0.15)
        segs = _dashes(inner, 3.0, 5.0, float(rng.uniform(0, 8)))
    elif r.kind == "local" and rng.random() < 0.55:
        segs = _dashes(inner, 2.5, 6.0, float(rng.uniform(0, 8)))
    else:
        return
    if segs:
        cv2.polylines(cv.img, [cv.px(s) for s in segs], False, pal.paint_center, cv.thick(0.15),
                      cv2.LINE_AA, SHIFT)


def paint_roads(cv: Canvas, net: RoadNetwork, rng: np.random.Generator, pal: Palette) -> None:
    """Draw sidewalks, road bodies, wear, patches and paint; fill truth and occupancy."""
    node_w = _node_widths(net)
    order = sorted(net.roads, key=lambda r: (r.surface == "asphalt", r.width_m))
    for r in order:
        if (r.kind == "main" and rng.random() < 0.6) or (r.kind == "local" and rng.random() < 0.2):
            cv.line(r.pts_m, pal.concrete, r.width_m + 2 * rng.uniform(1.5, 2.5))
    for r in order:
        if r.surface == "dirt":
            _paint_dirt(cv, r, rng, pal)
        else:
            _paint_asphalt(cv, r, rng, pal, node_w)
        cv.line(r.pts_m, 255, r.width_m, img=cv.truth, aa=False)
        cv2.polylines(cv.occ, [cv.occ_px(r.pts_m)], False, 255,
                      max(1, int(round((r.width_m + 3.0) / OCC_GSD_M))), cv2.LINE_8, SHIFT)


# --------------------------------------------------------------------------- objects
def _rect(c: FloatArr, heading: float, length: float, width: float) -> FloatArr:
    co, si = math.cos(heading), math.sin(heading)
    box = np.array([[-length / 2, -width / 2], [length / 2, -width / 2],
                    [length / 2, width / 2], [-length / 2, width / 2]])
    return c + box @ np.array([[co, si], [-si, co]])


CAR_COLORS: tuple[Color, ...] = ((235, 235, 235), (30, 30, 35), (172, 174, 178), (110, 112, 116),
                                 (165, 32, 30), (40, 62, 132), (40, 80, 55), (200, 185, 150),
                                 (225, 225, 228))


def _car(cv: Canvas, c: FloatArr, hd: float, rng: np.random.Generator) -> None:
    length, width = rng.uniform(3.9, 4.9), rng.uniform(1.7, 1.95)
    col = CAR_COLORS[int(rng.integers(len(CAR_COLORS)))]
    sv = _shadow_vec_m(cv, 1.2)
    cv.poly(_rect(c + sv, hd, length, width), 255, img=cv.shadow)
    u = np.array([math.cos(hd), math.sin(hd)])

    def draw() -> None:
        cv.poly(_rect(c, hd, length, width), col)
        cv.poly(_rect(c + u * length * 0.17, hd, length * 0.2, width * 0.82), (38, 42, 52))
        cv.poly(_rect(c - u * length * 0.3, hd, length * 0.12, width * 0.78), (45, 48, 58))

    cv.top.append(draw)


def paint_cars(cv: Canvas, net: RoadNetwork, rng: np.random.Generator, blocks: list[Blockage]) -> int:
    """Park cars along asphalt streets and put a few in the lanes of main roads."""
    n = 0
    for r in net.roads:
        if r.surface != "asphalt" or r.width_m < 5.5:
            continue
        count = int(rng.poisson(r.length_m / (28.0 if r.kind != "main" else 45.0)))
        for _ in range(count):
            p, hd = point_at(r.pts_m, float(rng.uniform(0.12, 0.88)))
            if any(np.hypot(*(p - b.centre_m)) < 25.0 for b in blocks):
                continue
            side = rng.choice([-1.0, 1.0])
            lane = r.kind == "main" and rng.random() < 0.5
            off = side * (r.width_m / 4 if lane else r.width_m / 2 - 1.25)
            normal = np.array([-math.sin(hd), math.cos(hd)])
            _car(cv, p + normal * off, hd + (math.pi if side < 0 else 0.0), rng)
            n += 1
    return n


def _shadow_vec_m(cv: Canvas, height_m: float) -> FloatArr:
    az, k = cv.sun_az_rad, cv.shadow_len
    return -height_m * k * np.array([math.cos(az), math.sin(az)])


def _occ_free(cv: Canvas, poly_m: FloatArr) -> bool:
    p = cv.occ_px(poly_m)
    x0, y0 = np.maximum(p.reshape(-1, 2).min(0) // ONE - 1, 0)
    x1, y1 = p.reshape(-1, 2).max(0) // ONE + 2
    h, w = cv.occ.shape
    if x0 >= w or y0 >= h or x1 <= 0 or y1 <= 0:
        return False
    win = cv.occ[y0:y1, x0:x1]
    tmp = np.zeros_like(win)
    cv2.fillPoly(tmp, [p - np.array([x0, y0]) * ONE], 255, cv2.LINE_8, SHIFT)
    return not bool((win & tmp).any())


def _occ_mark(cv: Canvas, poly_m: FloatArr) -> None:
    cv2.fillPoly(cv.occ, [cv.occ_px(poly_m)], 255, cv2.LINE_8, SHIFT)


def _shade(c: Color, f: float) -> Color:
    return tuple(int(np.clip(v * f, 0, 255)) for v in c)


def _house(cv: Canvas, c: FloatArr, hd: float, front: float, depth: float,
           rng: np.random.Generator, pal: Palette, big: bool) -> None:
    roof = pal.roofs[int(rng.integers(len(pal.roofs)))]
    height = rng.uniform(6.0, 12.0) if big else rng.uniform(3.5, 7.0)
    poly = _rect(c, hd, front, depth)
    if rng.random() < 0.07:
        _rubble(cv, c, max(front, depth) / 2, rng)
        return
    sv = _shadow_vec_m(cv, height)
    hull = cv2.convexHull(np.vstack([poly, poly + sv]).astype(np.float32)).reshape(-1, 2)
    cv.poly(hull.astype(float), 255, img=cv.shadow)
    sub = np.random.default_rng(int(rng.integers(2**32)))
    cv.top.append(lambda: _roof(cv, c, hd, front, depth, sub, pal, big, roof))


def _roof(cv: Canvas, c: FloatArr, hd: float, front: float, depth: float,
          rng: np.random.Generator, pal: Palette, big: bool, roof: Color) -> None:
    poly = _rect(c, hd, front, depth)
    edge = _shade(roof, 0.7)
    cv.poly(poly, edge)
    inner = _rect(c, hd, front - 0.5, depth - 0.5)
    if big or rng.random() < 0.15:
        cv.poly(inner, roof)
        for _ in range(int(rng.integers(0, 4))):
            q = c + rng.uniform(-0.3, 0.3, 2) * np.array([front, depth])
            cv.poly(_rect(q, hd, rng.uniform(1, 2.5), rng.uniform(1, 2)), _shade(roof, 1.25))
    else:
        _gable(cv, c, hd, front - 0.5, depth - 0.5, roof, pal)
    if rng.random() < 0.05:
        q = c + rng.uniform(-0.2, 0.2, 2) * np.array([front, depth])
        cv.poly(_rect(q, hd + rng.normal(0, 0.2), front * 0.4, depth * 0.35), (40, 90, 175))


def _gable(cv: Canvas, c: FloatArr, hd: float, front: float, depth: float, roof: Color,
           pal: Palette) -> None:
    n = np.array([-math.sin(hd), math.cos(hd)])  # across the ridge (depth direction)
    sun = np.array([math.cos(pal.sun_az_rad), math.sin(pal.sun_az_rad)])
    lit = float(np.dot(n, sun))
    for side in (-1, 1):
        half = _rect(c + side * n * depth / 4, hd, front, depth / 2)
        cv.poly(half, _shade(roof, 1.0 + 0.16 * side * np.sign(lit + 1e-9)))
    u = np.array([math.cos(hd), math.sin(hd)])
    cv.line(np.array([c - u * front / 2, c + u * front / 2]), _shade(roof, 1.3), 0.2)


def _rubble(cv: Canvas, c: FloatArr, radius: float, rng: np.random.Generator) -> None:

    cv.poly(blob_polygon(rng, c, radius * 0.8, radius * 1.05), (128, 118, 104))
    _debris_pieces(cv, c, radius, rng, int(radius * radius * 0.9))


def _debris_pieces(cv: Canvas, c: FloatArr, radius: float, rng: np.random.Generator, n: int) -> None:
    cols = [(175, 170, 160), (150, 80, 62), (112, 82, 52), (62, 60, 58), (200, 195, 185), (96, 96, 90)]
    r = radius * np.sqrt(rng.uniform(0, 1, n))
    a = rng.uniform(0, 2 * math.pi, n)
    for k in range(n):
        p = c + r[k] * np.array([math.cos(a[k]), math.sin(a[k])])
        col = cols[int(rng.integers(len(cols)))]
        if rng.random() < 0.15:
            d = rng.uniform(1.5, 4.0) * np.array([math.cos(a[k] * 3), math.sin(a[k] * 3)])
            cv.line(np.array([p - d / 2, p + d / 2]), col, rng.uniform(0.15, 0.3))
        else:
            cv.poly(_rect(p, rng.uniform(0, 3.2), rng.uniform(0.3, 1.8), rng.uniform(0.3, 1.4)), col)


def paint_houses(cv: Canvas, net: RoadNetwork, rng: np.random.Generator, pal: Palette) -> int:
    """Put houses (with yards, driveways and shadows) along the streets."""
    n = 0
    w, h = net.size_m
    centre = np.array([w / 2, h / 2])
    for r in net.roads:
        step = rng.uniform(15.0, 24.0) * (2.5 if r.surface == "dirt" else 1.0)
        for t in np.arange(step / 2, r.length_m - step / 2, step) / max(r.length_m, 1e-9):
            for side in (-1.0, 1.0):
                p, hd = point_at(r.pts_m, float(t))
                town = math.exp(-np.hypot(*(p - centre)) / (0.6 * max(w, h)))
                if rng.random() > 0.35 + 0.55 * town:
                    continue
                n += _try_house(cv, r, p, hd, side, rng, pal)
    return n


def _try_house(cv: Canvas, r: Road, p: FloatArr, hd: float, side: float,
               rng: np.random.Generator, pal: Palette) -> int:
    big = rng.random() < 0.1
    front = rng.uniform(18, 32) if big else rng.uniform(8, 15)
    depth = rng.uniform(14, 26) if big else rng.uniform(7, 12)
    setback = rng.uniform(4.0, 12.0)
    normal = np.array([-math.sin(hd), math.cos(hd)]) * side
    c = p + normal * (r.width_m / 2 + setback + depth / 2)
    hd2 = hd + rng.normal(0, 0.04)
    yard = _rect(c - normal * (setback / 2 - 1.0), hd2, front + rng.uniform(3, 8), depth + setback)
    if not _occ_free(cv, _rect(c, hd2, front + 3, depth + 3)):
        return 0
    _occ_mark(cv, _rect(c, hd2, front + 2, depth + 2))
    lawn = tuple(int(v) for v in np.clip(pal.grass * rng.uniform(0.88, 1.1) + rng.normal(0, 4, 3), 0, 255))
    if rng.random() < 0.4:  # watered lawns (greener than the dry land around)
        cv.poly(yard, lawn)
    if rng.random() < 0.55:
        a = p + normal * (r.width_m / 2 - 0.3)
        b = c - normal * (depth / 2)
        u = np.array([math.cos(hd), math.sin(hd)]) * rng.uniform(-0.3, 0.3) * front
        col = pal.concrete if rng.random() < 0.6 else _asphalt_color(rng, pal)
        cv.line(np.array([a + u, b + u]), col, rng.uniform(2.5, 3.5))
    _house(cv, c, hd2, front, depth, rng, pal, big)
    for _ in range(int(rng.integers(0, 3))):
        q = c + normal * rng.uniform(depth / 2 + 2, depth / 2 + 6) + rng.normal(0, front / 3, 2)
        _tree(cv, q, rng.uniform(1.5, 3.5), rng)
    return 1


def _tree(cv: Canvas, c: FloatArr, radius: float, rng: np.random.Generator) -> None:
    height = radius * rng.uniform(2.0, 3.2)
    sv = _shadow_vec_m(cv, height * 0.75)
    r_px = int(round(radius / cv.gsd_m * ONE))
    a, b = cv.px(c + sv * 0.35).reshape(2), cv.px(c + sv).reshape(2)
    cv2.line(cv.shadow, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 255,
             max(1, int(round(2 * radius / cv.gsd_m))), cv2.LINE_8, SHIFT)
    g = rng.uniform(0.75, 1.25)
    base = (int(42 * g + rng.integers(-6, 7)), int(70 * g + rng.integers(-8, 9)), int(32 * g))
    cc = cv.px(c).reshape(2)
    sun = -_shadow_vec_m(cv, 1.0)
    sun = sun / max(np.hypot(*sun), 1e-9)
    hc = cv.px(c + sun * radius * 0.3).reshape(2)
    light = _shade(base, 1.3)

    def draw() -> None:
        cv2.circle(cv.img, (int(cc[0]), int(cc[1])), r_px, base, -1, cv2.LINE_AA, SHIFT)
        cv2.circle(cv.img, (int(hc[0]), int(hc[1])), int(r_px * 0.6), light, -1, cv2.LINE_AA, SHIFT)

    cv.top.append(draw)


def paint_trees(cv: Canvas, net: RoadNetwork, forest: np.ndarray, rng: np.random.Generator) -> int:
    """Forest stands (jittered grid where the forest weight is high) and street trees."""
    w, h = net.size_m
    spacing = 5.0
    xs, ys = np.meshgrid(np.arange(spacing / 2, w, spacing), np.arange(spacing / 2, h, spacing))
    pts = np.stack([xs.ravel(), ys.ravel()], 1) + rng.uniform(-2.0, 2.0, (xs.size, 2))
    pts = np.clip(pts, 0, [w - 0.01, h - 0.01])
    ix = (pts / OCC_GSD_M).astype(int)
    f = forest[np.minimum(ix[:, 1], forest.shape[0] - 1), np.minimum(ix[:, 0], forest.shape[1] - 1)]
    o = cv.occ[np.minimum(ix[:, 1], cv.occ.shape[0] - 1), np.minimum(ix[:, 0], cv.occ.shape[1] - 1)]
    keep = (rng.uniform(0, 1, len(pts)) < f * 1.2 - 0.1) & (o == 0)
    n = 0
    for p in pts[keep]:
        _tree(cv, p, rng.uniform(1.8, 4.2), rng)
        n += 1
    for r in net.roads:
        if rng.random() > 0.25:
            continue
        step = rng.uniform(9.0, 15.0)
        for t in np.arange(0.05, 0.95, step / max(r.length_m, 1.0)):
            p, hd = point_at(r.pts_m, float(t))
            for side in (-1.0, 1.0):
                off = side * (r.width_m / 2 + rng.uniform(0.5, 2.5))
                _tree(cv, p + off * np.array([-math.sin(hd), math.cos(hd)]), rng.uniform(2.0, 4.0), rng)
                n += 1
    return n


# --------------------------------------------------------------------------- blockages
def paint_blockages(cv: Canvas, blocks: list[Blockage], rng: np.random.Generator) -> None:
    """Draw debris, flood water and fallen trees, and cut them out of the truth mask."""

    for b in blocks:
        if b.kind == "flood":
            rim = b.centre_m + (b.polygon_m - b.centre_m) * 1.12
            cv.poly(rim, (92, 84, 66))
            water = tuple(int(v) for v in rng.choice([[78, 86, 80], [62, 76, 92], [96, 92, 78]]) + rng.integers(-6, 7, 3))
            cv.poly(b.polygon_m, water)
            inner = b.centre_m + (b.polygon_m - b.centre_m) * 0.6
            cv.poly(inner, _shade(water, 0.9))
        elif b.kind == "debris":
            cv.poly(b.polygon_m, (134, 124, 110))
            rad = float(np.hypot(*(b.polygon_m - b.centre_m).T).mean())
            _debris_pieces(cv, b.centre_m, rad, rng, int(rad * rad * 2.5))
        else:
            _fallen_trees(cv, b, rng)
        cv.poly(b.polygon_m, 0, img=cv.truth)
        _occ_mark(cv, b.polygon_m)


def _fallen_trees(cv: Canvas, b: Blockage, rng: np.random.Generator) -> None:

    u = np.array([math.cos(b.heading_rad), math.sin(b.heading_rad)])
    nrm = np.array([-u[1], u[0]])
    half_across = float(np.abs((b.polygon_m - b.centre_m) @ nrm).max())
    half_along = float(np.abs((b.polygon_m - b.centre_m) @ u).max())
    for k in range(int(rng.integers(2, 4))):
        c = b.centre_m + u * rng.uniform(-0.6, 0.6) * half_along
        ang = b.heading_rad + math.pi / 2 + rng.normal(0, 0.35)
        d = np.array([math.cos(ang), math.sin(ang)]) * half_across * 1.1
        for j in range(5):
            q = c + d * rng.uniform(-0.8, 0.9)
            cv.poly(blob_polygon(rng, q, 1.2, rng.uniform(1.8, 3.2)), (int(rng.uniform(38, 60)), int(rng.uniform(62, 88)), 34))
        cv.line(np.array([c - d, c + d]), (96, 72, 48), rng.uniform(0.5, 0.8))


# --------------------------------------------------------------------------- finishing
def apply_shadows(cv: Canvas, strength: float, rows: int = 1024) -> None:
    """Darken the raster where the shadow mask is set (row strips, in place)."""
    for y in range(0, cv.img.shape[0], rows):
        m = cv.shadow[y:y + rows]
        if not m.any():
            continue
        g = (255 - (m.astype(np.uint16) * int(strength * 256) >> 8)).astype(np.uint8)
        strip = cv.img[y:y + rows]
        cv2.multiply(strip, cv2.merge([g, g, g]), dst=strip, scale=1.0 / 255)


def add_texture(cv: Canvas, seed: int, *, fine_sigma: float = 5.0, mid_sigma: float = 6.0,
                rows: int = 1024) -> None:
    """Add sensor-like fine noise and 0.3 m luminance grain, in row strips (in place)."""
    h, w = cv.img.shape[:2]
    k = max(1, int(round(0.3 / cv.gsd_m)))
    for i, y in enumerate(range(0, h, rows)):
        strip = cv.img[y:y + rows]
        sh = strip.shape[0]
        cv2.setRNGSeed(int(seed) * 7919 + i)
        noise = np.empty((sh, w, 3), np.int16)
        half = fine_sigma * math.sqrt(3.0)  # uniform noise with this standard deviation
        cv2.randu(noise, -half, half + 1)
        small = np.empty((sh // k + 2, w // k + 2), np.float32)
        cv2.randn(small, 0, mid_sigma)
        mid = cv2.resize(small, None, fx=k, fy=k, interpolation=cv2.INTER_LINEAR)[:sh, :w]
        mid16 = mid.astype(np.int16)
        noise += mid16[..., None]
        cv2.add(strip, noise, dst=strip, dtype=cv2.CV_8U)


def paint_world(net: RoadNetwork, blocks: list[Blockage], size_px: tuple[int, int], gsd_m: float,
                rng: np.random.Generator, seed: int) -> tuple[Canvas, dict[str, int]]:
    """Paint the whole world; returns the canvas and object counts."""
    pal = make_palette(rng)
    img, forest = background(rng, size_px, gsd_m, pal)
    w_px, h_px = size_px
    cv = Canvas(img, np.zeros((h_px, w_px), np.uint8), np.zeros((h_px, w_px), np.uint8),
                np.zeros(forest.shape, np.uint8), gsd_m, pal.sun_az_rad, pal.shadow_len)
    paint_roads(cv, net, rng, pal)
    n_cars = paint_cars(cv, net, rng, blocks)
    paint_blockages(cv, blocks, rng)
    n_houses = paint_houses(cv, net, rng, pal)
    n_trees = paint_trees(cv, net, forest, rng)
    # shadows fall on the ground, roads and blockages; cars, roofs and canopies go on top
    apply_shadows(cv, pal.shadow_strength)
    for draw in cv.top:
        draw()
    cv.top.clear()
    add_texture(cv, seed)
    return cv, {"cars": n_cars, "houses": n_houses, "trees": n_trees, "length_m": int(sum(
        polyline_length_m(r.pts_m) for r in net.roads))}
