"""Render what the strapped-down camera sees of a world.

A frame is one ``cv2.warpPerspective`` of only the ortho region under the camera footprint,
taken from a pyramid level whose pixel is not finer than half the camera's ground pixel (no
aliasing), followed by mild optics (Gaussian blur, vignetting) and sensor noise.
Offline sequences along a route are in :mod:`sitl.camera.sequence`.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import math

import cv2
import numpy as np
import numpy.typing as npt

from sitl.camera.model import CameraModel, ground_homography
from sitl.world.world import World

__all__ = [
    "RenderParams",
    "render_frame",
    "render_view",
]

F64 = npt.NDArray[np.float64]
BASE_TIME = dt.datetime(2026, 1, 1, tzinfo=dt.UTC)


@dataclasses.dataclass(frozen=True)
class RenderParams:
    """Optics and sensor knobs of a rendered frame."""

    blur_sigma_px: float = 0.6
    noise_sigma: float = 2.0
    vignetting: float = 0.15  # relative darkening in the image corners
    jpeg_quality: int = 90
    fill_rgb: tuple[int, int, int] = (96, 112, 70)  # outside the world


def _level_for(world: World, cam: CameraModel, alt_agl_m: float) -> int:
    ratio = cam.gsd_m(alt_agl_m) / world.gsd_m
    if ratio < 2.0:
        return 0
    return int(min(math.floor(math.log2(ratio)), 6))


def _roi(h_img_from_ortho: F64, cam: CameraModel, shape_hw: tuple[int, int], scale: float,
         centre_px: tuple[float, float], alt_px: float) -> tuple[int, int, int, int] | None:
    w, h = cam.width_px, cam.height_px
    corners = np.array([[-2, -2, 1], [w + 1, -2, 1], [w + 1, h + 1, 1], [-2, h + 1, 1]], float).T
    g = np.linalg.inv(h_img_from_ortho) @ corners
    if np.any(g[2] <= 1e-12):  # the view reaches the horizon: clamp to a box around the camera
        cx, cy = centre_px
        xs = np.array([cx - 6 * alt_px, cx + 6 * alt_px])
        ys = np.array([cy - 6 * alt_px, cy + 6 * alt_px])
    else:
        xs, ys = g[0] / g[2], g[1] / g[2]
    x0 = max(0, int(math.floor(xs.min() / scale)) - 2)
    y0 = max(0, int(math.floor(ys.min() / scale)) - 2)
    x1 = min(shape_hw[1], int(math.ceil(xs.max() / scale)) + 3)
    y1 = min(shape_hw[0], int(math.ceil(ys.max() / scale)) + 3)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def render_view(world: World, cam: CameraModel, h_ortho_to_image: F64, alt_agl_m: float,
                centre_px: tuple[float, float], fill_rgb: tuple[int, int, int] = (96, 112, 70)
                ) -> npt.NDArray[np.uint8]:
    """Warp the ortho into the camera image (RGB, no noise) under a ground homography."""
    level = _level_for(world, cam, alt_agl_m)
    src = world.level(level)
    scale = float(2**level)
    roi = _roi(h_ortho_to_image, cam, src.shape[:2], scale, centre_px, alt_agl_m / world.gsd_m)
    if roi is None:
        return np.full((cam.height_px, cam.width_px, 3), fill_rgb, np.uint8)
    x0, y0, x1, y1 = roi
    # roi pixel (u, v) -> level pixel (u + x0, v + y0) -> level-0 pixel * scale
    s = np.array([[scale, 0, scale * x0], [0, scale, scale * y0], [0, 0, 1.0]])
    h = h_ortho_to_image @ s
    return cv2.warpPerspective(src[y0:y1, x0:x1], h, (cam.width_px, cam.height_px),
                               flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                               borderValue=tuple(int(v) for v in fill_rgb))


@functools.lru_cache(maxsize=8)
def _vignette(w: int, h: int, strength: float) -> npt.NDArray[np.uint8]:
    """Per-pixel gain (x255) that darkens the corners by ``strength``."""
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((x - (w - 1) / 2) ** 2 + (y - (h - 1) / 2) ** 2) / (((w - 1) / 2) ** 2 + ((h - 1) / 2) ** 2)
    g = np.round(255.0 * (1.0 - strength * r2)).astype(np.uint8)
    return cv2.merge([g, g, g])


NOISE_BANK = 6
NOISE_PAD = 48


@functools.lru_cache(maxsize=4)
def _noise_bank(w: int, h: int, sigma: float) -> npt.NDArray[np.int16]:
    """A few fixed Gaussian noise fields; frames use one at a random offset (fast, seeded)."""
    rng = np.random.default_rng(12345)
    return np.round(rng.normal(0.0, sigma, (NOISE_BANK, h + NOISE_PAD, w + NOISE_PAD, 3))).astype(np.int16)


def finish(img: npt.NDArray[np.uint8], params: RenderParams, rng: np.random.Generator) -> npt.NDArray[np.uint8]:
    """Apply blur, vignetting and sensor noise (returns a new image)."""
    h, w = img.shape[:2]
    out = img
    if params.blur_sigma_px > 0:
        k = max(3, int(round(params.blur_sigma_px * 3)) * 2 + 1) if params.blur_sigma_px > 0.8 else 3
        out = cv2.GaussianBlur(out, (k, k), params.blur_sigma_px)
    if params.vignetting > 0:
        out = cv2.multiply(out, _vignette(w, h, float(params.vignetting)), scale=1.0 / 255)
    if params.noise_sigma > 0:
        bank = _noise_bank(w, h, float(params.noise_sigma))
        k, dx, dy = (int(v) for v in rng.integers(0, [NOISE_BANK, NOISE_PAD, NOISE_PAD]))
        out = cv2.add(out, bank[k, dy:dy + h, dx:dx + w], dtype=cv2.CV_8U)
    return out if out is not img else img.copy()


def render_frame(
    world: World,
    cam: CameraModel,
    *,
    lon_deg: float,
    lat_deg: float,
    alt_agl_m: float,
    roll_deg: float,
    pitch_deg: float,
    yaw_deg: float,
    params: RenderParams = RenderParams(),
    rng: np.random.Generator | int | None = 0,
) -> tuple[npt.NDArray[np.uint8], F64]:
    """Render one RGB frame; returns ``(image, H_ortho_to_image)``.

    Parameters
    ----------
    world : World
        A loaded world (:func:`sitl.world.load_world`).
    cam : CameraModel
        The camera.
    lon_deg, lat_deg : float
        Camera position.
    alt_agl_m : float
        Height above the (flat) ground.
    roll_deg, pitch_deg, yaw_deg : float
        Body attitude (INTERFACES.md §3 convention; the camera is strapped to the body).
    params : RenderParams
        Optics and noise.
    rng : Generator or int or None
        Noise source.
    """
    rng = np.random.default_rng(rng)
    h = ground_homography(cam, world.georef, lon_deg, lat_deg, alt_agl_m, roll_deg, pitch_deg, yaw_deg)
    c, r = world.lonlat_to_px(lon_deg, lat_deg)
    view = render_view(world, cam, h, alt_agl_m, (float(c), float(r)), params.fill_rgb)
    return finish(view, params, rng), h
