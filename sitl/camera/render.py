"""Render what the strapped-down camera sees of a world, and offline sequences along a route.

A frame is one ``cv2.warpPerspective`` of only the ortho region under the camera footprint,
taken from a pyramid level whose pixel is not finer than half the camera's ground pixel (no
aliasing), followed by mild optics (Gaussian blur, vignetting) and sensor noise.
``render_sequence`` flies a route at a fixed height taking a picture every ``spacing_m``,
writing the same files as the triggered camera (``OUT/images`` + ``OUT/truth``).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import json
import logging
import math
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from sitl.camera.fly import parse_wpl_rows
from sitl.camera.model import CameraModel, ground_homography
from sitl.world.geo import transformer, true_north_basis
from sitl.world.world import World

__all__ = [
    "RenderParams",
    "RoutePose",
    "load_route",
    "render_frame",
    "render_sequence",
    "render_view",
    "sample_route",
]

logger = logging.getLogger(__name__)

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


# --------------------------------------------------------------------------- routes
@dataclasses.dataclass(frozen=True)
class RoutePose:
    """One sampled picture position along a route."""

    lat_deg: float
    lon_deg: float
    track_deg: float
    distance_m: float


def sample_route(route_latlon: Sequence[tuple[float, float]], epsg: int, spacing_m: float) -> list[RoutePose]:
    """Sample a (lat, lon) polyline every ``spacing_m`` metres (in the projected CRS).

    The track is the true-north bearing of the segment at each sample.
    """
    if spacing_m <= 0:
        raise ValueError(f"spacing_m must be > 0, got {spacing_m}")
    pts = [(float(a), float(b)) for a, b in route_latlon]
    if len(pts) < 2:
        raise ValueError(f"route needs at least 2 points, got {len(pts)}")
    lat = np.array([p[0] for p in pts])
    lon = np.array([p[1] for p in pts])
    e, n = transformer(4326, epsg).transform(lon, lat)
    seg = np.hypot(np.diff(e), np.diff(n))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    out: list[RoutePose] = []
    for d in np.arange(0.0, cum[-1] + 1e-6, spacing_m):
        i = int(np.clip(np.searchsorted(cum, d, side="right") - 1, 0, len(seg) - 1))
        if seg[i] == 0:
            continue
        f = (d - cum[i]) / seg[i]
        pe, pn = e[i] + f * (e[i + 1] - e[i]), n[i] + f * (n[i + 1] - n[i])
        plon, plat = transformer(epsg, 4326).transform(pe, pn)
        de, dn = true_north_basis(epsg, plon, plat) @ np.array([e[i + 1] - e[i], n[i + 1] - n[i]])
        out.append(RoutePose(float(plat), float(plon), math.degrees(math.atan2(de, dn)) % 360.0, float(d)))
    return out


def load_route(path: str | pathlib.Path) -> list[tuple[float, float]]:
    """Read a route as (lat, lon): QGC WPL 110 (NAV waypoints, home skipped) or GeoJSON LineString.

    Raises
    ------
    ValueError
        Naming the file and line (or field) that is wrong.
    """
    p = pathlib.Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ValueError(f"{p}: cannot read route: {exc.strerror}") from None
    if text.lstrip().startswith("{"):
        return _geojson_route(p, text)
    return _wpl_route(p, text)


NAV_WITH_POSITION = {16, 17, 18, 19, 21, 22, 31, 82}  # WAYPOINT, LOITER_*, LAND, TAKEOFF, SPLINE


def _wpl_route(p: pathlib.Path, text: str) -> list[tuple[float, float]]:
    lines = text.splitlines()
    if not lines or not lines[0].startswith("QGC WPL"):
        raise ValueError(f"{p}: line 1: expected 'QGC WPL 110' header or GeoJSON")
    out = []
    for no, item in parse_wpl_rows(p, lines):
        seq, cmd, lat, lon = item.seq, item.command, item.x, item.y
        if seq == 0 or cmd not in NAV_WITH_POSITION or (lat == 0.0 and lon == 0.0):
            continue
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise ValueError(f"{p}: line {no}: latitude/longitude out of range ({lat}, {lon})")
        out.append((lat, lon))
    if len(out) < 2:
        raise ValueError(f"{p}: route has {len(out)} positioned NAV items, need at least 2")
    return out


def _geojson_route(p: pathlib.Path, text: str) -> list[tuple[float, float]]:
    try:
        g = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    geoms = [g]
    if g.get("type") == "FeatureCollection":
        geoms = [f.get("geometry") or {} for f in g.get("features", [])]
    elif g.get("type") == "Feature":
        geoms = [g.get("geometry") or {}]
    for geom in geoms:
        if geom.get("type") == "LineString":
            coords = geom.get("coordinates", [])
            if len(coords) >= 2:
                return [(float(c[1]), float(c[0])) for c in coords]
    raise ValueError(f"{p}: no LineString with at least 2 coordinates (field 'geometry')")


def render_sequence(
    world_dir: str | pathlib.Path,
    route_latlon: Sequence[tuple[float, float]],
    out_dir: str | pathlib.Path,
    *,
    spacing_m: float = 20.0,
    altitude_m: float = 60.0,
    seed: int = 0,
    attitude_noise_deg: float = 2.0,
    gps_noise_m: float = 0.0,
    camera: CameraModel | None = None,
    params: RenderParams = RenderParams(),
    speed_m_s: float = 5.0,
    progress: Callable[[int, int], Any] | None = None,
) -> list[pathlib.Path]:
    """Render pictures along a route; write ``OUT/images/IMG_%05d.jpg`` and ``OUT/truth/*.json``.

    Parameters
    ----------
    world_dir : path
        World folder.
    route_latlon : sequence of (lat_deg, lon_deg)
        The flight path.
    out_dir : path
        Output folder (``images/`` and ``truth/`` are made in it).
    spacing_m : float
        Distance between pictures along the route.
    altitude_m : float
        Height above ground.
    seed : int
        Attitude/GPS/sensor noise seed.
    attitude_noise_deg : float
        Standard deviation of roll, pitch and yaw-about-track noise.
    gps_noise_m : float
        Standard deviation of the horizontal error put into the EXIF position only.
    camera : CameraModel, optional
        Defaults to :class:`CameraModel()`.
    params : RenderParams
        Optics and noise.
    speed_m_s : float
        Ground speed used for the image timestamps.
    progress : callable(i, n), optional
        Called after each image.

    Returns
    -------
    list of pathlib.Path
        The images, in order (image index 1, 2, ...).
    """
    from sitl.camera.camera import CaptureEvent, TriggeredCamera

    if altitude_m <= 0:
        raise ValueError(f"altitude_m must be > 0, got {altitude_m}")
    out = pathlib.Path(out_dir)
    tc = TriggeredCamera(world_dir, out / "images", seed=seed, camera=camera, truth_dir=out / "truth",
                         params=params)
    poses = sample_route(route_latlon, tc.world.epsg, spacing_m)
    rng = np.random.default_rng(seed)
    ground = tc.world.ground_alt_m
    paths = []
    for i, pose in enumerate(poses, start=1):
        roll, pitch, dyaw = rng.normal(0.0, attitude_noise_deg, 3) if attitude_noise_deg > 0 else (0, 0, 0)
        de, dn = rng.normal(0.0, gps_noise_m, 2) if gps_noise_m > 0 else (0.0, 0.0)
        t_us = int((BASE_TIME.timestamp() + pose.distance_m / speed_m_s) * 1e6)
        ev = CaptureEvent(i, t_us, pose.lat_deg, pose.lon_deg, ground + altitude_m, altitude_m,
                          float(roll), float(pitch), float((pose.track_deg + dyaw) % 360.0))
        paths.append(tc.capture(ev, exif_offset_m=(float(de), float(dn))))
        if progress is not None:
            progress(i, len(poses))
    logger.info("render: %d images into %s", len(paths), out)
    return paths
