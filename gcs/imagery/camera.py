"""Pinhole intrinsics of a frame: from EXIF, from a named profile, or given.

Order of preference in :func:`intrinsics_for`: an explicit camera (``--camera``),
a built-in profile matching the EXIF model, EXIF focal length with focal-plane
resolution, EXIF 35 mm-equivalent focal length (by the image diagonal), and last
a 60 degree horizontal field of view (logged as a guess).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import pathlib

import numpy as np
import numpy.typing as npt

from gcs.imagery.exif import GeoTag

__all__ = ["PROFILES", "Camera", "CameraProfile", "intrinsics_for", "parse_camera_arg"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics in pixels for one image size.

    Examples
    --------
    >>> c = Camera(fx_px=500.0, fy_px=500.0, cx_px=320.0, cy_px=240.0, width_px=640, height_px=480)
    >>> c.scaled(0.5).fx_px, c.scaled(0.5).cx_px
    (250.0, 159.75)
    """

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    source: str = "given"

    def __post_init__(self) -> None:
        if not (self.fx_px > 0 and self.fy_px > 0 and self.width_px > 0 and self.height_px > 0):
            raise ValueError(f"camera: focal lengths and size must be positive, got {self}")

    @property
    def K(self) -> npt.NDArray[np.float64]:
        """The 3x3 intrinsic matrix."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> Camera:
        """Intrinsics of the image resized by ``factor`` (pixel-centre convention)."""
        f = float(factor)
        return dataclasses.replace(
            self,
            fx_px=self.fx_px * f,
            fy_px=self.fy_px * f,
            cx_px=(self.cx_px + 0.5) * f - 0.5,
            cy_px=(self.cy_px + 0.5) * f - 0.5,
            width_px=max(1, round(self.width_px * f)),
            height_px=max(1, round(self.height_px * f)),
        )

    def for_size(self, width_px: int, height_px: int) -> Camera:
        """Rescale to another image width (same field of view)."""
        if width_px == self.width_px and height_px == self.height_px:
            return self
        return self.scaled(width_px / self.width_px)


@dataclasses.dataclass(frozen=True)
class CameraProfile:
    """A camera body: sensor width in mm (for the full image width) and focal length."""

    sensor_width_mm: float
    focal_mm: float | None = None


#: Known cameras by EXIF ``Model``. FC300S = DJI Phantom 3 (1/2.3", 6.17 mm wide).
PROFILES: dict[str, CameraProfile] = {
    "FC300S": CameraProfile(sensor_width_mm=6.17, focal_mm=3.61),
    "FC300X": CameraProfile(sensor_width_mm=6.17, focal_mm=3.61),
    "FC330": CameraProfile(sensor_width_mm=6.17, focal_mm=3.61),
    "FC6310": CameraProfile(sensor_width_mm=13.2, focal_mm=8.8),
}


def _centred(f_px: float, w: int, h: int, source: str) -> Camera:
    return Camera(f_px, f_px, (w - 1) / 2.0, (h - 1) / 2.0, w, h, source)


def intrinsics_for(
    tag: GeoTag, width_px: int, height_px: int, *, camera: Camera | CameraProfile | None = None
) -> Camera:
    """Return the intrinsics of an image of ``width_px x height_px``.

    Parameters
    ----------
    tag : GeoTag
        The frame's EXIF fields (focal length, focal-plane resolution, model).
    width_px, height_px : int
        The decoded image size (the EXIF dimensions may be stale).
    camera : Camera or CameraProfile, optional
        Overrides EXIF (``--camera``).

    Returns
    -------
    Camera
    """
    w, h = int(width_px), int(height_px)
    if isinstance(camera, Camera):
        return camera.for_size(w, h)
    profile = camera if isinstance(camera, CameraProfile) else PROFILES.get(tag.model.upper())
    if profile is not None and (profile.focal_mm or tag.focal_mm):
        f_mm = tag.focal_mm or profile.focal_mm or 0.0
        return _centred(f_mm / profile.sensor_width_mm * w, w, h, f"profile {tag.model or 'given'}")
    if tag.focal_mm and tag.focal_plane_px_per_mm:
        ex_w = tag.width_px or w
        fx = tag.focal_mm * tag.focal_plane_px_per_mm[0] * w / ex_w
        fy = tag.focal_mm * tag.focal_plane_px_per_mm[1] * w / ex_w
        return Camera(fx, fy, (w - 1) / 2.0, (h - 1) / 2.0, w, h, "exif focal plane")
    if tag.focal35_mm:
        return _centred(tag.focal35_mm / 43.27 * math.hypot(w, h), w, h, "exif 35mm equivalent")
    logger.warning("camera: no focal length in EXIF (model %r); assuming a 60 deg horizontal FOV", tag.model)
    return _centred(w / 2.0 / math.tan(math.radians(30.0)), w, h, "guess 60deg hfov")


def parse_camera_arg(text: str) -> Camera | CameraProfile:
    """Parse ``--camera``: a profile name, ``fx,fy,cx,cy,W,H``, ``sensor_mm:6.17`` or a JSON file.

    Raises
    ------
    ValueError
        The text is none of those; the message says what was expected.
    """
    t = text.strip()
    if t.upper() in PROFILES:
        return PROFILES[t.upper()]
    if t.lower().startswith("sensor_mm:"):
        return CameraProfile(sensor_width_mm=float(t.split(":", 1)[1]))
    parts = t.split(",")
    if len(parts) == 6:
        fx, fy, cx, cy = (float(p) for p in parts[:4])
        return Camera(fx, fy, cx, cy, int(parts[4]), int(parts[5]), "--camera")
    p = pathlib.Path(t)
    if p.suffix.lower() == ".json" and p.is_file():
        d = json.loads(p.read_text())
        if "sensor_width_mm" in d:
            return CameraProfile(float(d["sensor_width_mm"]), d.get("focal_mm"))
        return Camera(float(d["fx_px"]), float(d["fy_px"]), float(d["cx_px"]), float(d["cy_px"]),
                      int(d["width_px"]), int(d["height_px"]), str(p))
    raise ValueError(
        f"--camera {text!r}: expected a profile ({', '.join(PROFILES)}), 'fx,fy,cx,cy,W,H', "
        "'sensor_mm:WIDTH' or a .json file"
    )
