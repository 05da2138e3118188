"""Ground layers of the synthetic world: land cover, and roads with their wear, patches and paint.

Part of :mod:`sitl.world.paint`.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from sitl.world.canvas import OCC_GSD_M, SHIFT, Canvas, Color, FloatArr, Palette, _rect
from sitl.world.roads import (
    Road,
    RoadNetwork,
    offset_polyline,
    point_at,
    resample_polyline,
    trim_polyline,
)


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
