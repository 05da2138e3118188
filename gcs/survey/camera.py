"""Camera model for survey planning: GSD, footprint, trigger distance, lane spacing.

The formulas are QGroundControl's ``CameraCalc::_recalcTriggerDistance`` (also
Mission Planner's ``GridUI.getFOV`` and ODM's ``gsd.calculate_gsd``):

* ``GSD (cm/px) = H * Sw * 100 / (Iw * f)``
* footprint across track ``= Iw * GSD / 100`` = ``Sw * H / f`` (m) and along
  track ``= Ih * GSD / 100`` = ``Sh * H / f`` in landscape (the image's long side
  across the flight direction; portrait swaps them),
* trigger distance ``= footprint_along * (1 - overlap)``,
* lane spacing ``= footprint_across * (1 - sidelap)``,
* time between shots ``= trigger distance / cruise speed``, checked against the
  camera's minimum trigger interval.

Our camera is strapped to the body with image x (right) = body +y and image y
(down) = body -x (``INTERFACES.md`` §3), so image *width* lies across track.

Examples
--------
>>> cam = CAMERAS["DJI FC6310"]      # Phantom 4 Pro: 13.2 x 8.8 mm, f 8.8 mm, 5472 px wide
>>> round(gsd_cm(cam, 100.0), 2)     # ODM's doctest vector
2.74
>>> g = survey_geometry(cam, alt_m=100.0, overlap=0.75, sidelap=0.70, speed_m_s=8.0)
>>> round(g.trigger_distance_m, 6), round(g.lane_spacing_m, 6)
(25.0, 45.0)
"""

from __future__ import annotations

import dataclasses
import logging
import math

__all__ = [
    "CAMERAS",
    "SITL_CAMERA",
    "Camera",
    "CameraGeometry",
    "altitude_for_gsd",
    "camera_by_name",
    "custom_camera",
    "gsd_cm",
    "sitl_camera",
    "survey_geometry",
]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Camera:
    """A pinhole camera's sensor and lens.

    Parameters
    ----------
    name : str
        Display / canonical name (stored in ``.plan`` ``CameraCalc.CameraName``).
    sensor_w_mm, sensor_h_mm : float
        Sensor width and height in millimetres.
    focal_mm : float
        Focal length in millimetres.
    image_w_px, image_h_px : int
        Image size in pixels.
    min_interval_s : float
        Shortest time between two shots the camera can sustain (0 = unknown).
    landscape : bool
        Image width across track (True, the default) or along track.
    """

    name: str
    sensor_w_mm: float
    sensor_h_mm: float
    focal_mm: float
    image_w_px: int
    image_h_px: int
    min_interval_s: float = 0.0
    landscape: bool = True

    def __post_init__(self) -> None:
        for field in ("sensor_w_mm", "sensor_h_mm", "focal_mm", "image_w_px", "image_h_px"):
            value = getattr(self, field)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"camera {self.name!r}: {field} must be a positive number, got {value!r}")
        if self.min_interval_s < 0:
            raise ValueError(f"camera {self.name!r}: min_interval_s must be >= 0, got {self.min_interval_s}")


# Values from QGroundControl's built-in camera list (CameraInfoSettings /
# FirmwarePlugin::cameraList) and the makers' spec sheets.
_BUILTIN = (
    Camera("DJI FC300S", 6.17, 4.55, 3.61, 4000, 3000, 2.0),  # Phantom 3 Advanced/Professional
    Camera("DJI FC6310", 13.2, 8.8, 8.8, 5472, 3648, 2.0),  # Phantom 4 Pro (ODM's GSD test vector)
    Camera("Sony RX100 II", 13.2, 8.8, 10.4, 5472, 3648, 0.0),  # QGC "Sony RX100 II 28mm"
    Camera("Sony a6000 16mm", 23.5, 15.6, 16.0, 6000, 4000, 2.0),  # QGC, min interval 2 s
    Camera("MicaSense RedEdge", 4.8, 3.6, 5.5, 1280, 960, 1.0),  # 1 capture/s
    Camera("GoPro Hero 4", 6.17, 4.55, 2.98, 4000, 3000, 0.5),
)

#: The simulator's triggered camera (``sitl/camera/camera.py``, EXIF Model "SimCam 640").
SITL_CAMERA = Camera("SimCam 640", 6.17, 4.6275, 4.5, 640, 480, 0.0)

#: Built-in cameras by name (plus the simulator's as ``"sitl"``).
CAMERAS: dict[str, Camera] = {c.name: c for c in _BUILTIN} | {"sitl": SITL_CAMERA}

_ALIASES = {
    "phantom3": "DJI FC300S",
    "phantom 3": "DJI FC300S",
    "phantom4pro": "DJI FC6310",
    "phantom 4 pro": "DJI FC6310",
    "rx100": "Sony RX100 II",
    "a6000": "Sony a6000 16mm",
    "rededge": "MicaSense RedEdge",
    "gopro": "GoPro Hero 4",
    "gopro hero 4": "GoPro Hero 4",
    "simcam 640": "sitl",
}


def sitl_camera() -> Camera:
    """Return the simulator's camera (``sitl/camera/model.py``'s default, kept as data here).

    The GCS does not import the simulator: it knows this camera as it knows any other
    real one. 640x480 px, a 1/2.3" sensor's 4:3 window of 6.17 x 4.6275 mm (square
    pixels), f 4.5 mm.
    """
    return SITL_CAMERA


def camera_by_name(name: str) -> Camera:
    """Look up a built-in camera by name or alias (case-insensitive).

    Raises
    ------
    KeyError
        With the list of known names.
    """
    key = name.strip()
    if key.lower() in ("sitl", "simcam 640"):
        return sitl_camera()
    by_lower = {k.lower(): v for k, v in CAMERAS.items()}
    alias = _ALIASES.get(key.lower())
    cam = by_lower.get(key.lower()) or (by_lower.get(alias.lower()) if alias else None)
    if cam is None:
        known = ", ".join(sorted(CAMERAS))
        raise KeyError(f"unknown camera {name!r}; known: {known}")
    return cam


def custom_camera(
    sensor_mm: tuple[float, float], focal_mm: float, image_px: tuple[int, int], *, name: str = "Custom Camera"
) -> Camera:
    """Build a camera from user-given sensor size (mm), focal length (mm) and image size (px)."""
    return Camera(name, float(sensor_mm[0]), float(sensor_mm[1]), float(focal_mm), int(image_px[0]), int(image_px[1]))


def gsd_cm(camera: Camera, alt_m: float) -> float:
    """Ground sample distance in cm/px at height ``alt_m`` above ground.

    Examples
    --------
    >>> round(gsd_cm(Camera("x", 13.2, 8.8, 8.8, 5472, 3648), 100.0), 4)
    2.7412
    """
    if not alt_m > 0:
        raise ValueError(f"alt_m must be > 0, got {alt_m}")
    return alt_m * camera.sensor_w_mm * 100.0 / (camera.image_w_px * camera.focal_mm)


def altitude_for_gsd(camera: Camera, gsd_cm_px: float) -> float:
    """Height above ground (m) that gives ``gsd_cm_px`` (QGC's inverse formula).

    Examples
    --------
    >>> round(altitude_for_gsd(Camera("x", 13.2, 8.8, 8.8, 5472, 3648), 2.7412), 1)
    100.0
    """
    if not gsd_cm_px > 0:
        raise ValueError(f"gsd must be > 0 cm/px, got {gsd_cm_px}")
    return camera.image_w_px * gsd_cm_px * camera.focal_mm / (camera.sensor_w_mm * 100.0)


@dataclasses.dataclass(frozen=True)
class CameraGeometry:
    """What a camera sees and how often it must fire at one altitude.

    Attributes
    ----------
    gsd_cm : float
        Ground sample distance (cm/px).
    footprint_across_m, footprint_along_m : float
        Image footprint on flat ground across and along the flight direction.
    trigger_distance_m : float
        Distance between shots for the wanted front overlap.
    lane_spacing_m : float
        Distance between parallel lanes for the wanted side overlap.
    shot_interval_s : float
        Time between shots at the cruise speed.
    warnings : tuple of str
        E.g. the shot interval is below the camera's minimum.
    look_margin_m : float
        Taken off :attr:`cover_radius_m`: how far the image centre may land from the aircraft
        (a camera without a gimbal, pitched at the ends of legs) when a point must be seen with
        room around it (a road stretch to look at again). 0 for a plain survey.
    """

    camera: Camera
    alt_m: float
    overlap: float
    sidelap: float
    speed_m_s: float
    gsd_cm: float
    footprint_across_m: float
    footprint_along_m: float
    trigger_distance_m: float
    lane_spacing_m: float
    shot_interval_s: float
    warnings: tuple[str, ...] = ()
    look_margin_m: float = 0.0

    @property
    def cover_radius_m(self) -> float:
        """Radius around a point on the flight line that some image surely covers.

        Shots are ``trigger_distance_m`` apart along the path, so any path point is
        within ``trigger/2`` of a shot; the disc of radius ``min(footprint)/2`` around
        a shot is inside its footprint whatever the heading. Hence a ground point
        within ``(min(footprint) - trigger) / 2`` of the path is imaged.
        """
        short = min(self.footprint_across_m, self.footprint_along_m)
        return max(0.5 * (short - self.trigger_distance_m) - self.look_margin_m, 0.05 * short)


def _check_fraction(name: str, value: float) -> None:
    if not (0.0 <= value < 1.0):
        raise ValueError(f"{name} must be a fraction in [0, 1), got {value} (use 0.5 for 50 %)")


def survey_geometry(
    camera: Camera, *, alt_m: float, overlap: float = 0.5, sidelap: float = 0.3, speed_m_s: float = 8.0
) -> CameraGeometry:
    """Compute GSD, footprint, trigger distance and lane spacing for one flight height.

    Parameters
    ----------
    camera : Camera
    alt_m : float
        Height above ground in metres.
    overlap, sidelap : float
        Front and side overlap as fractions (0.5 = 50 %).
    speed_m_s : float
        Cruise ground speed; used for the time between shots.

    Returns
    -------
    CameraGeometry
        With a warning when the time between shots is below the camera's minimum interval.
    """
    _check_fraction("overlap", overlap)
    _check_fraction("sidelap", sidelap)
    if not speed_m_s > 0:
        raise ValueError(f"speed_m_s must be > 0, got {speed_m_s}")
    gsd = gsd_cm(camera, alt_m)
    width_m = camera.image_w_px * gsd / 100.0
    height_m = camera.image_h_px * gsd / 100.0
    across, along = (width_m, height_m) if camera.landscape else (height_m, width_m)
    trigger = along * (1.0 - overlap)
    lanes = across * (1.0 - sidelap)
    interval = trigger / speed_m_s
    warnings: list[str] = []
    if camera.min_interval_s > 0 and interval < camera.min_interval_s:
        msg = (
            f"time between shots {interval:.2f} s at {speed_m_s:g} m/s is below the {camera.name} minimum "
            f"interval {camera.min_interval_s:g} s: fly slower than {trigger / camera.min_interval_s:.1f} m/s, "
            f"higher or with less overlap"
        )
        warnings.append(msg)
        logger.warning("camera: %s", msg)
    return CameraGeometry(camera, alt_m, overlap, sidelap, speed_m_s, gsd, across, along, trigger, lanes,
                          interval, tuple(warnings))
