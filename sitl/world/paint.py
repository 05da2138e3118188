"""Rasterise the synthetic disaster world: land cover, roads, paint, cars, houses, trees, shadows.

Pure over arrays (no files): every function draws into a :class:`Canvas` with ``cv2`` on the
full-resolution raster; textures are made at low resolution and upscaled, and the final noise
pass runs in row strips so memory stays near one RGB raster plus two masks.
Colours are RGB. Geometry comes in raster metres (see :mod:`sitl.world.roads`).

The painting is split by layer, and every public name is re-exported here:
:mod:`sitl.world.canvas` (:class:`Canvas`, :class:`Palette`, the fixed-point constants),
:mod:`sitl.world.paint_ground` (land cover and roads) and :mod:`sitl.world.paint_objects`
(cars, houses, trees and blockages); this module holds the finishing passes (shadows,
texture) and :func:`paint_world`, which runs them all in order.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sitl.world.canvas import (
    OCC_GSD_M,  # noqa: F401 - public, re-exported
    ONE,  # noqa: F401 - public, re-exported
    SHIFT,  # noqa: F401 - public, re-exported
    Canvas,
    Color,  # noqa: F401 - public, re-exported
    FloatArr,  # noqa: F401 - public, re-exported
    Palette,
    make_palette,
)
from sitl.world.obstacles import new_layer
from sitl.world.paint_ground import background, paint_roads
from sitl.world.paint_objects import (
    CAR_COLORS,  # noqa: F401 - public, re-exported
    paint_blockages,
    paint_cars,
    paint_houses,
    paint_trees,
)
from sitl.world.roads import Blockage, RoadNetwork, polyline_length_m

__all__ = ["Canvas", "Palette", "make_palette", "paint_world"]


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
                np.zeros(forest.shape, np.uint8), gsd_m, pal.sun_az_rad, pal.shadow_len,
                obst=new_layer((w_px * gsd_m, h_px * gsd_m)))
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
