"""Offline picture sequences along a route: no vehicle, the same files as the triggered camera.

``render_sequence`` flies a route at a fixed height taking a picture every ``spacing_m``,
writing the same files as the triggered camera (``OUT/images`` + ``OUT/truth``); the route
comes from ``load_route`` (QGC WPL 110 or GeoJSON) and is sampled by ``sample_route``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pathlib
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sitl.camera.camera import CaptureEvent, TriggeredCamera
from sitl.camera.fly import parse_wpl_rows
from sitl.camera.model import CameraModel
from sitl.camera.render import BASE_TIME, RenderParams
from sitl.world.geo import transformer, true_north_basis

__all__ = [
    "RoutePose",
    "load_route",
    "render_sequence",
    "sample_route",
]

logger = logging.getLogger(__name__)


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
