"""Pinhole camera strapped to the vehicle body, and the ground-plane homography it sees.

Attitude convention (INTERFACES.md §3, exact for this simulator): body attitude roll φ,
pitch θ, yaw ψ in degrees, ZYX aerospace, NED, yaw from *true* north;
``R_world_body = Rz(ψ)·Ry(θ)·Rx(φ)``. The camera's axes in the body frame are: image x
(right) = body +y, image y (down) = body −x (top of the image = forward), optical axis =
body +z (down). At zero attitude the image is north-up with east to the right.

Default camera: a 1/2.3" sensor (6.17 mm wide; the 4:3 image uses 6.17 x 4.6275 mm so the
pixels are square, 9.64 µm) with a 4.5 mm lens at 640x480 pixels, i.e. fx = fy = 466.8 px,
a 68.9° x 54.4° field of view; from 60 m it covers 82 x 62 m at 0.129 m/px.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from sitl.world.geo import Georef, transformer, true_north_basis

__all__ = ["CAM_FROM_BODY", "CameraModel", "ground_homography", "rotation_world_body"]

F64 = npt.NDArray[np.float64]

#: Maps body-frame vectors to camera-frame vectors (x_cam = y_body, y_cam = -x_body, z_cam = z_body).
CAM_FROM_BODY = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """Ideal pinhole camera (principal point at the image centre, square pixels).

    Examples
    --------
    >>> cam = CameraModel()
    >>> round(cam.fx_px, 1), round(cam.hfov_deg, 1), round(cam.gsd_m(60.0), 3)
    (466.8, 68.9, 0.129)
    """

    width_px: int = 640
    height_px: int = 480
    sensor_w_mm: float = 6.17
    sensor_h_mm: float = 4.6275  # 4:3 window of a 6.17 x 4.55 mm 1/2.3" sensor: square pixels
    focal_mm: float = 4.5
    make: str = "ArduSim"
    model: str = "SimCam 640"

    def __post_init__(self) -> None:
        if self.width_px < 16 or self.height_px < 16:
            raise ValueError(f"camera image size too small: {self.width_px}x{self.height_px}")
        if min(self.sensor_w_mm, self.sensor_h_mm, self.focal_mm) <= 0:
            raise ValueError("camera sensor size and focal length must be positive")

    @property
    def fx_px(self) -> float:
        """Focal length in pixels along x."""
        return self.focal_mm * self.width_px / self.sensor_w_mm

    @property
    def fy_px(self) -> float:
        """Focal length in pixels along y."""
        return self.focal_mm * self.height_px / self.sensor_h_mm

    @property
    def K(self) -> F64:
        """3x3 intrinsic matrix (pixel centres at integer coordinates)."""
        return np.array([[self.fx_px, 0.0, (self.width_px - 1) / 2],
                         [0.0, self.fy_px, (self.height_px - 1) / 2], [0.0, 0.0, 1.0]])

    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view."""
        return math.degrees(2 * math.atan(self.sensor_w_mm / 2 / self.focal_mm))

    @property
    def pixels_per_mm(self) -> tuple[float, float]:
        """Focal-plane resolution (x, y) in pixels per millimetre."""
        return self.width_px / self.sensor_w_mm, self.height_px / self.sensor_h_mm

    @property
    def focal_35mm(self) -> int:
        """35 mm equivalent focal length (by the diagonal)."""
        return int(round(self.focal_mm * math.hypot(36, 24) / math.hypot(self.sensor_w_mm, self.sensor_h_mm)))

    def gsd_m(self, alt_agl_m: float) -> float:
        """Ground size of a pixel at nadir from ``alt_agl_m``."""
        return alt_agl_m / self.fx_px


def _rx(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]], float)


def _ry(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]], float)


def _rz(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)


def rotation_world_body(roll_deg: float, pitch_deg: float, yaw_deg: float) -> F64:
    """``R_world_body = Rz(yaw)·Ry(pitch)·Rx(roll)`` (body -> NED).

    Examples
    --------
    >>> r = rotation_world_body(0, 0, 90)
    >>> [round(float(v), 6) for v in r @ [1, 0, 0]]   # body forward points east
    [0.0, 1.0, 0.0]
    """
    return _rz(math.radians(yaw_deg)) @ _ry(math.radians(pitch_deg)) @ _rx(math.radians(roll_deg))


def ground_homography(
    cam: CameraModel,
    georef: Georef,
    lon_deg: float,
    lat_deg: float,
    alt_agl_m: float,
    roll_deg: float,
    pitch_deg: float,
    yaw_deg: float,
) -> F64:
    """Homography from ortho pixels (col, row) of a flat world to image pixels (x, y).

    The camera centre is at ``(lon_deg, lat_deg)``, ``alt_agl_m`` above the ground plane.
    The projected CRS is related to true north at the camera by :func:`true_north_basis`
    (grid convergence and scale), so yaw is applied against true north exactly.

    Raises
    ------
    ValueError
        When the altitude is not positive.
    """
    if not alt_agl_m > 0.1:
        raise ValueError(f"camera altitude above ground must be > 0.1 m, got {alt_agl_m!r}")
    e0, n0 = transformer(4326, georef.epsg).transform(lon_deg, lat_deg)
    b = true_north_basis(georef.epsg, lon_deg, lat_deg)
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])  # (east, north) -> (north, east)
    g = georef.matrix
    a = swap @ b @ g[:2, :2]
    t = swap @ b @ (g[:2, 2] - np.array([e0, n0]))
    ortho_to_ne = np.array([[a[0, 0], a[0, 1], t[0]], [a[1, 0], a[1, 1], t[1]], [0.0, 0.0, 1.0]])
    r = rotation_world_body(roll_deg, pitch_deg, yaw_deg)
    plane = np.diag([1.0, 1.0, alt_agl_m])  # (n, e, 1) -> vector from camera to ground point
    h = cam.K @ CAM_FROM_BODY @ r.T @ plane @ ortho_to_ne
    return h / h[2, 2]
