"""Nadir correction and geotag placement (thesis §5.1.1).

The camera of INTERFACES.md §3 is strapped to the body: image x = body +y,
image y = body -x, optical axis = body +z (down). With body attitude
``R_world_body = Rz(yaw) Ry(pitch) Rx(roll)`` (NED), a virtual camera with the
same yaw but no roll/pitch sees pixel ``p`` at

    p' ~ K · C^T · Ry(pitch) · Rx(roll) · C · K^-1 · p,     C = R_body_cam,

which is :func:`nadir_homography`. The nadir image then maps to the ground by a
similarity: scale ``alt_agl / f``, rotation by the yaw, and the camera's
position (:func:`nadir_to_global`).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

__all__ = ["R_BODY_CAM", "apply_h", "nadir_homography", "nadir_to_global", "rot_x", "rot_y", "rot_z"]

#: Camera axes in body coordinates (columns: image x, image y, optical axis).
R_BODY_CAM = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def rot_x(deg: float) -> npt.NDArray[np.float64]:
    """Rotation about x by ``deg`` degrees (right-handed)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(deg: float) -> npt.NDArray[np.float64]:
    """Rotation about y by ``deg`` degrees (right-handed)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(deg: float) -> npt.NDArray[np.float64]:
    """Rotation about z by ``deg`` degrees (right-handed)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def nadir_homography(K: npt.ArrayLike, roll_deg: float, pitch_deg: float) -> npt.NDArray[np.float64]:
    """Return the image -> nadir-image homography that removes roll and pitch.

    Examples
    --------
    >>> K = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    >>> bool(np.allclose(nadir_homography(K, 0.0, 0.0), np.eye(3)))
    True
    >>> H = nadir_homography(K, 0.0, 5.0)   # nose up: the image centre looked ahead
    >>> p = H @ [320, 240, 1]; round(float(p[1] / p[2]), 1)   # so it moves up in the nadir image
    196.3
    """
    k = np.asarray(K, float)
    r = R_BODY_CAM.T @ rot_y(pitch_deg) @ rot_x(roll_deg) @ R_BODY_CAM
    h = k @ r @ np.linalg.inv(k)
    return h / h[2, 2]


def nadir_to_global(
    K: npt.ArrayLike,
    *,
    yaw_deg: float,
    alt_agl_m: float,
    east_m: float,
    north_m: float,
    origin_en_m: tuple[float, float],
    res_m_px: float,
) -> npt.NDArray[np.float64]:
    """Return the nadir-image -> global-px similarity of a camera at a position.

    The global grid is north-up with pixel ``(x, y) = ((E - E0) / res, (N0 - N) / res)``.

    Examples
    --------
    >>> K = [[500, 0, 320], [0, 500, 240], [0, 0, 1]]
    >>> H = nadir_to_global(K, yaw_deg=90.0, alt_agl_m=50.0, east_m=10.0, north_m=0.0,
    ...                     origin_en_m=(0.0, 0.0), res_m_px=0.1)
    >>> [round(float(v), 3) for v in apply_h(H, [[320, 240], [320, 140]])[:, 0]]   # heading east
    [100.0, 200.0]
    """
    k = np.asarray(K, float)
    fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    c, s = math.cos(math.radians(yaw_deg)), math.sin(math.radians(yaw_deg))
    # nadir px -> body (forward, right) metres on the ground: fwd = -(v-cy)h/fy, right = (u-cx)h/fx
    to_body = np.array([[0.0, -alt_agl_m / fy, alt_agl_m * cy / fy], [alt_agl_m / fx, 0.0, -alt_agl_m * cx / fx], [0, 0, 1]])
    # body (fwd, right) -> (north, east) offsets
    to_ne = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    e0, n0 = origin_en_m
    # (north, east) offset -> global px
    to_px = np.array([[0.0, 1.0 / res_m_px, (east_m - e0) / res_m_px], [-1.0 / res_m_px, 0.0, (n0 - north_m) / res_m_px], [0, 0, 1]])
    return to_px @ to_ne @ to_body


def apply_h(H: npt.ArrayLike, pts: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """Apply a 3x3 homography to ``(N, 2)`` points."""
    h = np.asarray(H, float)
    p = np.asarray(pts, float).reshape(-1, 2)
    q = p @ h[:2, :2].T + h[:2, 2]
    w = p @ h[2, :2] + h[2, 2]
    return q / w[:, None]
