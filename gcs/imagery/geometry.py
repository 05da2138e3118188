"""Small plane-geometry helpers of the mosaic: robust model fits and shape measures of homographies."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

from gcs.imagery.nadir import apply_h, nadir_homography

__all__ = ["Tilt", "distinct_points", "fit_model", "fit_tilt", "local_similarity", "rms_corner_shift", "shape_dev",
           "umeyama", "wrap_deg"]

Mat = npt.NDArray[np.float64]


def wrap_deg(a: float) -> float:
    """Wrap an angle to ``[-180, 180)`` degrees.

    Examples
    --------
    >>> wrap_deg(190.0), wrap_deg(-181.0)
    (-170.0, 179.0)
    """
    return (a + 180.0) % 360.0 - 180.0


def rms_corner_shift(a: Mat, b: Mat, w: int, h: int) -> float:
    """RMS distance between the image corners mapped by ``a`` and by ``b``."""
    c = [[0, 0], [w, 0], [w, h], [0, h]]
    return float(np.sqrt(np.mean(np.sum((apply_h(a, c) - apply_h(b, c)) ** 2, axis=1))))


def umeyama(src: Mat, dst: Mat) -> Mat:
    """Least-squares similarity (rotation, uniform scale, shift) ``src -> dst`` as a 3x3 matrix.

    Examples
    --------
    >>> s = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    >>> np.round(umeyama(s, 2 * s + 3), 6)[:2].tolist()
    [[2.0, 0.0, 3.0], [0.0, 2.0, 3.0]]
    """
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    u, sig, vt = np.linalg.svd(b.T @ a / len(a))
    d = np.diag([1.0, float(np.sign(np.linalg.det(u @ vt)) or 1.0)])
    r = u @ d @ vt
    scale = float(np.trace(np.diag(sig) @ d) / (a**2).sum(1).mean())
    m = np.eye(3)
    m[:2, :2] = scale * r
    m[:2, 2] = md - scale * r @ ms
    return m


def local_similarity(H: Mat, x: float, y: float) -> tuple[float, float]:
    """Return (scale, rotation deg) of ``H`` around ``(x, y)``."""
    p = apply_h(H, [[x, y], [x + 1.0, y], [x, y + 1.0]])
    jx, jy = p[1] - p[0], p[2] - p[0]
    scale = math.sqrt(abs(jx[0] * jy[1] - jx[1] * jy[0]))
    return scale, math.degrees(math.atan2(jx[1], jx[0]))


def shape_dev(H: Mat, w: int, h: int) -> float:
    """Corner misfit of ``H`` against its best similarity, relative to the mapped diagonal."""
    return shape_dev_on(H, np.array([[0, 0], [w, 0], [w, h], [0, h]], float))


@dataclasses.dataclass(frozen=True)
class Tilt:
    """A homography of a frame without attitude split into its camera's tilt and a similarity.

    ``H = S · nadir_homography(K, roll_deg, pitch_deg)``: the tilt the frame was taken with (the
    roll/pitch of :mod:`gcs.imagery.nadir`) and ``S``, its nadir image -> global px; ``shape``:
    what is left of ``S`` off a similarity (:func:`shape_dev`); ``nadir_px``: where ``S`` puts the
    principal point, the ground under the camera (its GPS position), wherever the tilt pointed it.
    """

    roll_deg: float
    pitch_deg: float
    shape: float
    S: Mat
    nadir_px: tuple[float, float]

    @property
    def tilt_deg(self) -> float:
        """The optical axis' angle off the vertical."""
        c = math.cos(math.radians(self.roll_deg)) * math.cos(math.radians(self.pitch_deg))
        return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def fit_tilt(H: Mat, K: npt.ArrayLike, w: int, h: int, *, max_tilt_deg: float = 45.0) -> Tilt:
    """The camera tilt (roll, pitch within ``max_tilt_deg``) that leaves ``H`` closest to a similarity.

    A frame taken without attitude (a banked fixed-wing turn, a camera without a gimbal) registers
    by a homography that still holds its tilt: from a tilted camera the ground is seen in
    perspective, its footprint a trapezium well off the nadir point. Removing the best tilt tells
    a true oblique view (a similarity is left) from a wrong match (no tilt makes it one).

    Examples
    --------
    >>> K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    >>> S = np.array([[0.8, -0.6, 1000.0], [0.6, 0.8, 500.0], [0, 0, 1]]) * 0.5
    >>> S[2, 2] = 1.0
    >>> t = fit_tilt(S @ nadir_homography(K, 28.0, -6.0), K, 640, 480)
    >>> round(t.roll_deg, 1), round(t.pitch_deg, 1), t.shape < 1e-3
    (28.0, -6.0, True)
    """
    from scipy.optimize import minimize

    k = np.asarray(K, float)
    Hm = np.asarray(H, float)
    src = np.array([[0, 0], [w, 0], [w, h], [0, h]], float)
    dst = apply_h(Hm, src)

    def split(x: npt.ArrayLike) -> Mat:
        return Hm @ np.linalg.inv(nadir_homography(k, float(x[0]), float(x[1])))

    def cost(x: npt.ArrayLike) -> float:
        if math.hypot(x[0], x[1]) > max_tilt_deg:
            return 1e6 + math.hypot(x[0], x[1])
        # the similarity part's misfit on the ground footprint the frame covers
        n = apply_h(nadir_homography(k, float(x[0]), float(x[1])), src)
        m = umeyama(n, dst)
        return float(np.sum((apply_h(m, n) - dst) ** 2))

    best = None
    for r0 in (-30.0, -15.0, 0.0, 15.0, 30.0):
        for p0 in (-15.0, 0.0, 15.0):
            c = cost((r0, p0))
            if best is None or c < best[0]:
                best = (c, (r0, p0))
    assert best is not None
    res = minimize(cost, np.array(best[1]), method="Nelder-Mead",
                   options={"xatol": 0.01, "fatol": 1e-9, "maxiter": 400})
    roll, pitch = float(res.x[0]), float(res.x[1])
    S = split((roll, pitch))
    S = S / S[2, 2]
    c = apply_h(S, [[k[0, 2], k[1, 2]]])[0]
    n = apply_h(nadir_homography(k, roll, pitch), src)
    shape = shape_dev_on(S, n)
    return Tilt(roll, pitch, shape, S, (float(c[0]), float(c[1])))


def shape_dev_on(H: Mat, src: Mat) -> float:
    """:func:`shape_dev` over the quadrilateral ``src`` (and its centroid) instead of an image's corners."""
    src = np.vstack([np.asarray(src, float), np.asarray(src, float).mean(0)]).astype(np.float32)
    dst = apply_h(H, src).astype(np.float32)
    if not np.all(np.isfinite(dst)):
        return float("inf")
    m, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.LMEDS)
    if m is None:
        return float("inf")
    fit = src @ m[:, :2].T + m[:, 2]
    diag = float(np.hypot(*(dst.max(0) - dst.min(0)))) or 1.0
    return float(np.max(np.linalg.norm(fit - dst, axis=1)) / diag)


def distinct_points(pts: Mat) -> int:
    """Number of distinct points after rounding to whole pixels (many queries on one target fit anything)."""
    if len(pts) == 0:
        return 0
    return len(np.unique(np.round(pts), axis=0))


def fit_model(src: Mat, dst: Mat, thresh_px: float, model: str, *, max_iters: int = 2000) -> tuple[Mat | None, npt.NDArray[np.bool_]]:
    """MAGSAC fit of ``model`` (homography | affine | similarity) ``src -> dst``; ``(H, inlier mask)``.

    A similarity is refined by least squares (Umeyama) on the MAGSAC inliers of an affine fit.
    Returns ``(None, all False)`` for fewer than 6 points or a degenerate fit.
    """
    if len(src) < 6:
        return None, np.zeros(len(src), bool)
    s, d = src.astype(np.float32), dst.astype(np.float32)
    if model == "homography":
        h, mask = cv2.findHomography(s, d, cv2.USAC_MAGSAC, thresh_px, maxIters=max_iters, confidence=0.999)
    else:
        a, mask = cv2.estimateAffine2D(s, d, method=cv2.USAC_MAGSAC, ransacReprojThreshold=thresh_px,
                                       maxIters=max_iters, confidence=0.999)
        h = None if a is None else np.vstack([a, [0.0, 0.0, 1.0]])
    if h is None or mask is None or not np.all(np.isfinite(h)) or abs(h[2, 2]) < 1e-12:
        return None, np.zeros(len(src), bool)
    inl = mask.ravel().astype(bool)
    if model == "similarity" and inl.sum() >= 3:
        h = umeyama(src[inl], dst[inl])
    return h / h[2, 2], inl
