"""Small plane-geometry helpers of the mosaic: robust model fits and shape measures of homographies."""

from __future__ import annotations

import math

import cv2
import numpy as np
import numpy.typing as npt

from gcs.imagery.nadir import apply_h

__all__ = ["distinct_points", "fit_model", "local_similarity", "rms_corner_shift", "shape_dev", "umeyama", "wrap_deg"]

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
    src = np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], np.float32)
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
