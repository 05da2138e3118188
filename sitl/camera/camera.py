"""The triggered camera: one geotagged JPEG (plus ground truth) per capture event.

``TriggeredCamera(world_dir, images_dir).capture(ev)`` renders the view at the event's pose
(see :mod:`sitl.camera.render`), writes ``IMG_%05d.jpg`` (``img_idx``) with EXIF + DJI XMP
(:mod:`sitl.camera.exif`) and ``<images>/../truth/IMG_%05d.json`` (or ``truth_dir``)::

    {"image", "img_idx", "time_usec", "lat_deg", "lon_deg", "alt_msl_m", "alt_agl_m",
     "roll_deg", "pitch_deg", "yaw_deg", "exif_lat_deg", "exif_lon_deg",
     "H_ortho_to_image", "K", "image_size": [W, H], "camera": {...}, "pyramid_level"}

The height used for rendering is ``alt_rel_m`` (height above home; the world is flat and home
is on the ground), so it does not matter whether the vehicle's AMSL datum equals the world's
``ground_alt_m``. EXIF GPSAltitude is the event's ``alt_msl_m``.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import logging
import math
import os
import pathlib

import cv2
import numpy as np

from sitl.camera.exif import GeoTag, write_geotags
from sitl.camera.model import CameraModel
from sitl.camera.render import BASE_TIME, RenderParams, _level_for, render_frame
from sitl.world.geo import transformer
from sitl.world.world import World, load_world

__all__ = ["CaptureEvent", "TriggeredCamera", "event_time_utc"]

logger = logging.getLogger(__name__)

MIN_AGL_M = 1.0


@dataclasses.dataclass(frozen=True)
class CaptureEvent:
    """A picture trigger with the vehicle pose (the fields of CAMERA_FEEDBACK, in SI units)."""

    img_idx: int
    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


def event_time_utc(time_usec: int) -> dt.datetime:
    """UTC time of an event: UNIX-epoch µs as ArduPilot sends, else µs after 2026-01-01 (boot time)."""
    if time_usec >= 10**15:  # after 2001-09-09: a real epoch time
        return dt.datetime.fromtimestamp(time_usec / 1e6, tz=dt.UTC)
    return BASE_TIME + dt.timedelta(microseconds=int(max(0, time_usec)))


def _atomic_write(path: pathlib.Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class TriggeredCamera:
    """Render and store a picture per capture event.

    Parameters
    ----------
    world_dir : path
        World folder (loaded once, cached per process).
    images_dir : path
        Where ``IMG_%05d.jpg`` go (created).
    seed : int
        Sensor-noise seed; each image's noise depends only on ``(seed, img_idx)``.
    camera : CameraModel, optional
        Defaults to :class:`CameraModel()`.
    truth_dir : path, optional
        Defaults to ``images_dir/../truth``.
    params : RenderParams
        Optics and noise.
    """

    def __init__(self, world_dir: str | pathlib.Path | World, images_dir: str | pathlib.Path, *,
                 seed: int = 0, camera: CameraModel | None = None,
                 truth_dir: str | pathlib.Path | None = None, params: RenderParams = RenderParams()) -> None:
        self.world = world_dir if isinstance(world_dir, World) else load_world(world_dir, truth=False, cache=True)
        self.images_dir = pathlib.Path(images_dir)
        self.truth_dir = pathlib.Path(truth_dir) if truth_dir is not None else self.images_dir.parent / "truth"
        self.camera = camera or CameraModel()
        self.seed = int(seed)
        self.params = params
        self.images_dir.mkdir(parents=True, exist_ok=True)
        self.truth_dir.mkdir(parents=True, exist_ok=True)

    def render(self, ev: CaptureEvent):
        """Return ``(rgb_image, H_ortho_to_image, alt_agl_m)`` for an event (no files)."""
        agl = float(ev.alt_rel_m)
        if not agl >= MIN_AGL_M:
            logger.warning("camera: image %d taken %.2f m above home; rendering from %.1f m",
                           ev.img_idx, agl, MIN_AGL_M)
            agl = MIN_AGL_M
        rng = np.random.default_rng([self.seed, int(ev.img_idx) & 0xFFFFFFFF])
        img, h = render_frame(self.world, self.camera, lon_deg=ev.lon_deg, lat_deg=ev.lat_deg,
                              alt_agl_m=agl, roll_deg=ev.roll_deg, pitch_deg=ev.pitch_deg,
                              yaw_deg=ev.yaw_deg, params=self.params, rng=rng)
        return img, h, agl

    def capture(self, ev: CaptureEvent, *, exif_offset_m: tuple[float, float] = (0.0, 0.0)) -> pathlib.Path:
        """Render, geotag and write one image and its truth file; return the image path.

        ``exif_offset_m`` (east, north) shifts only the EXIF/XMP position (simulated GPS error).
        """
        img, h, agl = self.render(ev)
        ok, buf = cv2.imencode(".jpg", cv2.cvtColor(img, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, int(self.params.jpeg_quality)])
        if not ok:
            raise RuntimeError("camera: JPEG encoding failed")
        exif_lat, exif_lon = self._offset(ev.lat_deg, ev.lon_deg, exif_offset_m)
        tag = GeoTag(int(ev.img_idx), event_time_utc(int(ev.time_usec)), exif_lat, exif_lon,
                     float(ev.alt_msl_m), float(ev.alt_rel_m), float(ev.roll_deg), float(ev.pitch_deg),
                     float(ev.yaw_deg) % 360.0, self.camera)
        name = f"IMG_{int(ev.img_idx):05d}"
        path = self.images_dir / f"{name}.jpg"
        _atomic_write(path, write_geotags(buf.tobytes(), tag))
        truth = self._truth(ev, name, exif_lat, exif_lon, agl, h)
        _atomic_write(self.truth_dir / f"{name}.json", json.dumps(truth, indent=1).encode())
        return path

    def _offset(self, lat: float, lon: float, off_m: tuple[float, float]) -> tuple[float, float]:
        if off_m == (0.0, 0.0):
            return float(lat), float(lon)
        k_lat = 111_132.954 - 559.822 * math.cos(2 * math.radians(lat))
        k_lon = 111_412.84 * math.cos(math.radians(lat))
        return float(lat + off_m[1] / k_lat), float(lon + off_m[0] / k_lon)

    def _truth(self, ev: CaptureEvent, name: str, exif_lat: float, exif_lon: float, agl: float,
               h: np.ndarray) -> dict:
        cam = self.camera
        e, n = transformer(4326, self.world.epsg).transform(ev.lon_deg, ev.lat_deg)
        return {
            "image": f"{name}.jpg", "img_idx": int(ev.img_idx), "time_usec": int(ev.time_usec),
            "lat_deg": float(ev.lat_deg), "lon_deg": float(ev.lon_deg),
            "alt_msl_m": float(ev.alt_msl_m), "alt_agl_m": float(agl),
            "roll_deg": float(ev.roll_deg), "pitch_deg": float(ev.pitch_deg),
            "yaw_deg": float(ev.yaw_deg) % 360.0,
            "exif_lat_deg": exif_lat, "exif_lon_deg": exif_lon,
            "easting_m": float(e), "northing_m": float(n), "epsg": self.world.epsg,
            "H_ortho_to_image": [[float(v) for v in row] for row in h],
            "K": [[float(v) for v in row] for row in cam.K],
            "image_size": [cam.width_px, cam.height_px],
            "camera": {"focal_mm": cam.focal_mm, "sensor_w_mm": cam.sensor_w_mm,
                       "sensor_h_mm": cam.sensor_h_mm, "make": cam.make, "model": cam.model},
            "pyramid_level": _level_for(self.world, cam, agl),
            "world": str(self.world.path),
        }
