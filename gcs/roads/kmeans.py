"""Deterministic colour k-means with nearest-centre reuse (thesis §3.2.3).

The thesis re-runs k-means only every N-th frame and assigns the pixels of the
frames in between to the nearest existing centre. :class:`KMeansTracker` does
that, and also refits early when the assignment drifts (the mean distance of
a pixel subsample to its centre grows past a factor of the value at the last
fit), which the thesis names as its weak point under changing light.

Everything is seeded through an injected ``numpy.random.Generator``; empty
clusters are re-seeded with the worst-fitting point instead of raising.
"""

from __future__ import annotations

import dataclasses
import logging

import cv2
import numpy as np
import numpy.typing as npt

logger = logging.getLogger(__name__)

__all__ = [
    "KMeansFit",
    "KMeansParams",
    "KMeansTracker",
    "assign_lut",
    "assign_nearest",
    "build_lut",
    "fit_kmeans",
    "subsample_pixels",
]


@dataclasses.dataclass(frozen=True, kw_only=True)
class KMeansParams:
    """Tuning knobs of the colour k-means.

    Attributes
    ----------
    k : int
        Number of clusters (the thesis uses 4).
    subsample_step : int
        Fit on every ``subsample_step``-th pixel in x and y (4 -> 1/16 of the pixels).
        1 fits on all pixels (the thesis).
    max_iter : int
        Lloyd iterations at most.
    tol : float
        Stop when no centre moves more than this (colour units, 0..255).
    init : str
        ``"kmeans++"`` (deterministic for a seed) or ``"random"`` (k random pixels, the
        thesis's MATLAB-style random start).
    refit_every : int
        Refit the centres every this many frames (the thesis: 10); 1 refits every frame.
    drift_ratio : float
        Refit early when the subsample's mean distance to its centre exceeds this
        factor times the value at the last fit. ``inf`` disables it.
    """

    k: int = 4
    subsample_step: int = 4
    max_iter: int = 20
    tol: float = 0.5
    init: str = "kmeans++"
    refit_every: int = 10
    drift_ratio: float = 1.5

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"KMeansParams.k must be >= 1, got {self.k}")
        if self.subsample_step < 1:
            raise ValueError(f"KMeansParams.subsample_step must be >= 1, got {self.subsample_step}")
        if self.refit_every < 1:
            raise ValueError(f"KMeansParams.refit_every must be >= 1, got {self.refit_every}")
        if self.init not in ("kmeans++", "random"):
            raise ValueError(f"KMeansParams.init must be 'kmeans++' or 'random', got {self.init!r}")


@dataclasses.dataclass(frozen=True)
class KMeansFit:
    """Result of one fit: ``centres`` (k, C) float32 and the fit's mean distance."""

    centres: npt.NDArray[np.float32]
    mean_dist: float
    iterations: int


def subsample_pixels(image: npt.NDArray[np.generic], step: int) -> npt.NDArray[np.float32]:
    """Every ``step``-th pixel of an (H, W, C) image in x and y as an (N, C) float32 array."""
    sub = image[::step, ::step]
    return np.ascontiguousarray(sub.reshape(-1, sub.shape[-1]), dtype=np.float32)


def _sq_dist(x: npt.NDArray[np.float32], c: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
    """Squared distances (N, k) between points and centres.

    Uses ``cv2.gemm`` rather than numpy's matmul: a (N, 3) x (3, k) product is too thin
    for a multi-threaded BLAS, whose spinning threads cost several times the work.
    """
    x = np.ascontiguousarray(x, np.float32)
    c = np.ascontiguousarray(c, np.float32)
    d = cv2.gemm(x, c, -2.0, None, 0.0, flags=cv2.GEMM_2_T)
    d += np.einsum("ij,ij->i", x, x)[:, None]
    d += np.einsum("ij,ij->i", c, c)[None, :]
    return np.maximum(d, 0.0, out=d)


def _init_centres(x: npt.NDArray[np.float32], k: int, init: str, rng: np.random.Generator) -> npt.NDArray[np.float32]:
    n = x.shape[0]
    if init == "random":
        return x[rng.choice(n, size=k, replace=n < k)].copy()
    centres = np.empty((k, x.shape[1]), np.float32)
    centres[0] = x[rng.integers(n)]
    d2 = _sq_dist(x, centres[:1])[:, 0]
    for i in range(1, k):
        total = float(d2.sum())
        j = int(rng.integers(n)) if total <= 0.0 else int(rng.choice(n, p=d2 / total))
        centres[i] = x[j]
        d2 = np.minimum(d2, _sq_dist(x, centres[i : i + 1])[:, 0])
    return centres


def fit_kmeans(x: npt.NDArray[np.float32], params: KMeansParams, rng: np.random.Generator) -> KMeansFit:
    """Fit ``params.k`` centres to the points ``x`` (N, C) with Lloyd's algorithm.

    An empty cluster is re-seeded with the point farthest from its centre, so the
    result always has ``k`` finite centres (duplicates if there are fewer distinct
    colours than ``k``).

    Parameters
    ----------
    x : ndarray (N, C)
        Points (pixel colours); N >= 1.
    params : KMeansParams
    rng : numpy.random.Generator

    Returns
    -------
    KMeansFit
    """
    x = np.asarray(x, np.float32)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"fit_kmeans needs a non-empty (N, C) array, got shape {x.shape}")
    k = params.k
    centres = _init_centres(x, k, params.init, rng)
    it = 0
    labels = np.full(x.shape[0], -1, np.intp)
    for it in range(1, params.max_iter + 1):
        d2 = _sq_dist(x, centres)
        new_labels = d2.argmin(1)
        if np.array_equal(new_labels, labels):  # no point changed cluster: converged (as MATLAB's kmeans)
            break
        labels = new_labels
        counts = np.bincount(labels, minlength=k)
        sums = np.zeros_like(centres)
        _sum_by_label(sums, labels, x)
        new = centres.copy()
        full = counts > 0
        new[full] = sums[full] / counts[full, None]
        if not full.all():  # empty clusters: take the worst-fitting points
            worst = np.argsort(d2[np.arange(x.shape[0]), labels])[::-1]
            for j, c in enumerate(np.flatnonzero(~full)):
                new[c] = x[worst[j % worst.size]]
        shift = float(np.abs(new - centres).max())
        centres = new
        if shift <= params.tol and full.all():
            break
    d2 = _sq_dist(x, centres)
    mean_dist = float(np.sqrt(d2.min(1)).mean())
    return KMeansFit(centres=centres.astype(np.float32), mean_dist=mean_dist, iterations=it)


def _sum_by_label(sums: npt.NDArray[np.float32], labels: npt.NDArray[np.intp], x: npt.NDArray[np.float32]) -> None:
    for ch in range(x.shape[1]):
        sums[:, ch] = np.bincount(labels, weights=x[:, ch], minlength=sums.shape[0])


def assign_nearest(image: npt.NDArray[np.generic], centres: npt.NDArray[np.float32]) -> npt.NDArray[np.uint8]:
    """Label every pixel of an (H, W, C) image with the index of its nearest centre (exact)."""
    h, w = image.shape[:2]
    x = image.reshape(-1, image.shape[-1]).astype(np.float32)
    return _sq_dist(x, np.asarray(centres, np.float32)).argmin(1).astype(np.uint8).reshape(h, w)


_LUT_BITS = 5
_LUT_GRID = (np.arange(1 << _LUT_BITS, dtype=np.float32) + 0.5) * (1 << (8 - _LUT_BITS))


def build_lut(centres: npt.NDArray[np.float32]) -> npt.NDArray[np.uint8]:
    """Nearest-centre table over a 32x32x32 colour grid (index ``c0<<10 | c1<<5 | c2``)."""
    g = _LUT_GRID
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return _sq_dist(grid, np.asarray(centres, np.float32)).argmin(1).astype(np.uint8)


def assign_lut(image: npt.NDArray[np.uint8], lut: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """Nearest-centre labels of a uint8 3-channel image through a :func:`build_lut` table.

    Colours are quantised to 5 bits per channel (error <= 4 levels), which is what
    makes the between-refit frames cheap (~3 ms at 640x480 on one core).
    """
    q = (image >> (8 - _LUT_BITS)).astype(np.uint16)
    idx = q[..., 0] << (2 * _LUT_BITS)
    idx |= q[..., 1] << _LUT_BITS
    idx |= q[..., 2]
    return np.take(lut, idx)


class KMeansTracker:
    """Colour k-means refitted every ``refit_every`` frames or on drift.

    Parameters
    ----------
    params : KMeansParams
    rng : numpy.random.Generator or int
        Source of the initial centres (seeded: the same frames give the same labels).
    """

    def __init__(self, params: KMeansParams | None = None, *, rng: np.random.Generator | int = 0) -> None:
        self.params = params or KMeansParams()
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self._fit: KMeansFit | None = None
        self._lut: npt.NDArray[np.uint8] | None = None
        self._since_fit = 0
        self.n_refits = 0

    @property
    def centres(self) -> npt.NDArray[np.float32] | None:
        """Current centres (k, C) or ``None`` before the first frame."""
        return None if self._fit is None else self._fit.centres

    def reset(self) -> None:
        """Forget the centres; the next frame refits."""
        self._fit = None

    def _drifted(self, sample: npt.NDArray[np.float32]) -> bool:
        assert self._fit is not None
        if not np.isfinite(self.params.drift_ratio):
            return False
        d = float(np.sqrt(_sq_dist(sample, self._fit.centres).min(1)).mean())
        return d > self.params.drift_ratio * max(self._fit.mean_dist, 1.0)

    def labels(self, image: npt.NDArray[np.generic]) -> tuple[npt.NDArray[np.uint8], bool]:
        """Return ``(labels (H, W) uint8, refitted)`` for one frame."""
        p = self.params
        sample = subsample_pixels(image, p.subsample_step)
        refit = self._fit is None or self._since_fit >= p.refit_every
        if not refit and self._drifted(sample[::4]):
            logger.debug("k-means drift: refitting early after %d frames", self._since_fit)
            refit = True
        if refit:
            self._fit = fit_kmeans(sample, p, self._rng)
            self._lut = build_lut(self._fit.centres) if sample.shape[1] == 3 else None
            self._since_fit = 0
            self.n_refits += 1
        self._since_fit += 1
        assert self._fit is not None
        if self._lut is not None and image.dtype == np.uint8:
            return assign_lut(image, self._lut), refit
        return assign_nearest(image, self._fit.centres), refit
