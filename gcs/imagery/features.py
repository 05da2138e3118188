"""Binary features and position-constrained matching.

Detection is ORB on a (possibly downscaled) grey image with few pyramid
levels, since the frames' scale is known from altitude. Matching has two
forms:

* :func:`match_ratio`: brute-force Hamming k=2 with Lowe's ratio test, then
  kept only where the match lands within ``gate_px`` of where the prediction
  puts it (the coarse, wide search);
* :func:`match_guided`: for every query feature, only the train features
  within ``radius_px`` of its predicted global position are candidates (a
  KD-tree query), the best Hamming distance wins if it is clearly better than
  the runner-up. This is the constrained search that makes ORB match like SIFT.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

__all__ = ["FeatureParams", "Features", "detect", "match_guided", "match_ratio"]

_BF = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=False)


@dataclasses.dataclass(frozen=True)
class FeatureParams:
    """ORB detection knobs."""

    n_features: int = 3000
    max_side_px: int = 800
    n_levels: int = 3
    scale_factor: float = 1.3
    fast_threshold: int = 12
    patch_size: int = 31
    subpixel: bool = False


@dataclasses.dataclass(frozen=True)
class Features:
    """Keypoints in full-resolution image pixels and their 256-bit descriptors, strongest first."""

    pts_px: npt.NDArray[np.float64]
    desc: npt.NDArray[np.uint8]

    def __len__(self) -> int:
        return int(self.pts_px.shape[0])

    def subset(self, idx: npt.ArrayLike) -> Features:
        """Return the features at ``idx``."""
        i = np.asarray(idx)
        return Features(self.pts_px[i], self.desc[i])


def _orb(params: FeatureParams) -> cv2.ORB:
    return cv2.ORB_create(
        nfeatures=params.n_features,
        scaleFactor=params.scale_factor,
        nlevels=params.n_levels,
        edgeThreshold=params.patch_size,
        patchSize=params.patch_size,
        fastThreshold=params.fast_threshold,
    )


def detect(gray: npt.NDArray[np.uint8], params: FeatureParams = FeatureParams()) -> Features:
    """Detect ORB features on ``gray`` (downscaled to ``max_side_px`` first).

    Parameters
    ----------
    gray : (H, W) uint8 array
    params : FeatureParams

    Returns
    -------
    Features
        Coordinates are in ``gray``'s full-resolution pixels.
    """
    if gray.ndim != 2:
        raise ValueError(f"detect: gray must be 2-D, got shape {gray.shape}")
    h, w = gray.shape
    scale = min(1.0, params.max_side_px / max(h, w))
    img = gray if scale >= 1.0 else cv2.resize(gray, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
    kps, desc = _orb(params).detectAndCompute(img, None)
    if desc is None or not kps:
        return Features(np.zeros((0, 2)), np.zeros((0, 32), np.uint8))
    resp = np.array([k.response for k in kps])
    order = np.argsort(-resp, kind="stable")
    pts = np.array([k.pt for k in kps], float)
    # ORB scales pyramid-level coordinates by the level's scale; pixel centres map as (x + 0.5) s - 0.5
    lev_scale = params.scale_factor ** np.array([k.octave for k in kps], float)
    pts = (pts + 0.5 * (lev_scale - 1.0)[:, None])[order]
    desc = desc[order]
    if params.subpixel:
        p32 = pts.astype(np.float32).reshape(-1, 1, 2)
        cv2.cornerSubPix(img, p32, (3, 3), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 10, 0.05))
        moved = np.linalg.norm(p32.reshape(-1, 2) - pts, axis=1)
        pts = np.where((moved < 1.5)[:, None], p32.reshape(-1, 2).astype(float), pts)
    if scale < 1.0:
        pts = (pts + 0.5) / scale - 0.5
    return Features(pts, desc)


def match_ratio(
    q_desc: npt.NDArray[np.uint8],
    t_desc: npt.NDArray[np.uint8],
    *,
    ratio: float = 0.8,
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Brute-force Hamming matches passing the ratio test; returns ``(q_idx, t_idx)``.

    Not one-to-one: ORB finds the same corner at two pyramid levels, and both matches are right.
    """
    if len(q_desc) == 0 or len(t_desc) < 2:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    pairs = _BF.knnMatch(q_desc, t_desc, k=2)
    qi, ti = [], []
    for p in pairs:
        if len(p) == 2 and p[0].distance < ratio * p[1].distance:
            qi.append(p[0].queryIdx)
            ti.append(p[0].trainIdx)
    return np.asarray(qi, np.intp), np.asarray(ti, np.intp)


def _hamming(q: npt.NDArray[np.uint64], t: npt.NDArray[np.uint64]) -> npt.NDArray[np.int64]:
    return np.bitwise_count(q ^ t).sum(axis=-1, dtype=np.int64)


def match_guided(
    q_pos: npt.NDArray[np.float64],
    q_desc: npt.NDArray[np.uint8],
    t_pos: npt.NDArray[np.float64],
    t_desc: npt.NDArray[np.uint8],
    *,
    radius_px: float,
    k: int = 12,
    max_hamming: int = 80,
    ratio: float = 0.9,
    tree: cKDTree | None = None,
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Match each query to the best train feature within ``radius_px`` of its predicted position.

    Parameters
    ----------
    q_pos : (N, 2) array
        Predicted global positions of the query features.
    q_desc : (N, 32) uint8 array
    t_pos : (M, 2) array
        Global positions of the train features.
    t_desc : (M, 32) uint8 array
    radius_px : float
        Search radius around each prediction.
    k : int
        At most this many nearest train features are candidates.
    max_hamming : int
        Reject best distances above this (of 256 bits).
    ratio : float
        The best must beat the runner-up within the radius by this ratio.
    tree : cKDTree, optional
        A prebuilt tree over ``t_pos``.

    Returns
    -------
    q_idx, t_idx : int arrays
        One-to-one matches (a train feature claimed twice goes to the closer descriptor).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> d = rng.integers(0, 256, (50, 32), dtype=np.uint8)
    >>> p = rng.uniform(0, 500, (50, 2))
    >>> qi, ti = match_guided(p + 1.0, d, p, d, radius_px=5.0)
    >>> bool(np.all(qi == ti)), len(qi)
    (True, 50)
    """
    n_t = len(t_pos)
    if len(q_pos) == 0 or n_t == 0:
        return np.zeros(0, np.intp), np.zeros(0, np.intp)
    tree = tree if tree is not None else cKDTree(t_pos)
    k = min(k, n_t)
    _, idx = tree.query(q_pos, k=k, distance_upper_bound=radius_px)
    idx = np.asarray(idx).reshape(len(q_pos), k)
    valid = idx < n_t
    t64 = np.vstack([np.ascontiguousarray(t_desc), np.zeros((1, 32), np.uint8)]).view(np.uint64)
    q64 = np.ascontiguousarray(q_desc).view(np.uint64)
    dist = _hamming(q64[:, None, :], t64[np.where(valid, idx, n_t)])
    dist[~valid] = 10_000
    order = np.argsort(dist, axis=1)
    rows = np.arange(len(q_pos))
    best = dist[rows, order[:, 0]]
    second = dist[rows, order[:, 1]] if k > 1 else np.full(len(q_pos), 10_000)
    ok = (best <= max_hamming) & (best < ratio * second)
    qi = rows[ok]
    ti = idx[rows, order[:, 0]][ok]
    return _unique_train(qi, ti, best[ok])


def _unique_train(
    qi: npt.NDArray[np.intp], ti: npt.NDArray[np.intp], dist: npt.NDArray[np.int64]
) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    order = np.lexsort((dist, ti))
    ti_s = ti[order]
    first = np.ones(len(ti_s), bool)
    first[1:] = ti_s[1:] != ti_s[:-1]
    keep = order[first]
    return qi[keep], ti[keep]
