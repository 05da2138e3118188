"""Objects of the synthetic world: parked cars, houses with yards, trees, and the blockages.

Objects cast shadows into the canvas's shadow mask and queue their own drawing on
``Canvas.top`` (painted above the shadows). Part of :mod:`sitl.world.paint`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sitl.world import obstacles as obst
from sitl.world.canvas import OCC_GSD_M, ONE, SHIFT, Canvas, Color, FloatArr, Palette, _rect
from sitl.world.paint_ground import _asphalt_color
from sitl.world.roads import Blockage, Road, RoadNetwork, blob_polygon, point_at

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
    obst.mark_polygon(cv.obst, poly, obst.BUILDING)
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


def _tree(cv: Canvas, c: FloatArr, radius: float, rng: np.random.Generator, *, wood: bool = False) -> None:
    obst.mark_disc(cv.obst, c, radius * obst.WOOD_FRACTION if wood else obst.TRUNK_M, obst.TREES)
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
        _tree(cv, p, rng.uniform(1.8, 4.2), rng, wood=True)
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
        obst.mark_polygon(cv.obst, b.polygon_m, obst.BLOCKAGE_CLASS.get(b.kind, obst.DEBRIS))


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
