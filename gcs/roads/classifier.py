"""Per-pixel road features and a small numpy MLP classifier (the default detector).

Colour clustering alone confuses roofs, parking lots and shadows with roads, so
the default detector scores every pixel from local features:

* colour: CIE Lab at the pixel and its 5x5 mean;
* texture: local standard deviation of L at three scales, gradient magnitude, and
  the local colour variety (std of a and b) that marks debris;
* line response: for 8 orientations, the mean of L and of the texture along a
  line segment (roads are long, uniform bands); the maximum contrast of the
  line mean against the local mean, and the minimum texture along a line;
* seed colour: Lab distance of the 5x5 mean to the colour under the seed pixels
  (the road colour the rover's start and earlier road pixels show), with a flag
  telling whether seeds were given;
* prior road: distance to the prior (OpenStreetMap-like) road raster projected
  into the frame, clipped, with a flag telling whether a prior was given. The
  model learns from the synthetic worlds that a prior road covered by debris,
  water or trees is *not* passable road.

Features are computed at a working scale (``work_px``: the longer side), then
the probability is resized back. The model is a one-hidden-layer MLP whose
weights live in ``model_v1.npz`` beside this file (trained by
``tools/train_roads.py``); inference is pure numpy.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import pathlib
from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT_MODEL_PATH", "FEATURE_NAMES", "FeatureParams", "RoadModel", "compute_features", "load_model"]

DEFAULT_MODEL_PATH = pathlib.Path(__file__).with_name("model_v1.npz")

_N_ORIENT = 8


@dataclasses.dataclass(frozen=True, kw_only=True)
class FeatureParams:
    """Feature extraction knobs (must match the ones the model was trained with).

    Attributes
    ----------
    work_px : int
        Longer side of the working image when the input's ground sample distance is
        unknown (features are computed at this size).
    work_gsd_m : float
        Working ground sample distance when the caller gives the input's ``gsd_m``
        (the ETH CIL training tiles are ~0.3 m/px, used at 0.8 scale).
    line_len_px : int
        Length of the oriented line segments at working scale.
    seed_patch_px : int
        Side of the square around each seed pixel whose mean colour is the seed colour.
    """

    work_px: int = 320
    work_gsd_m: float = 0.4
    line_len_px: int = 21
    seed_patch_px: int = 5


FEATURE_NAMES: tuple[str, ...] = (
    "L", "a", "b", "L5", "a5", "b5",
    "std5", "std11", "std21", "grad",
    "line_contrast", "line_min_texture", "line_max_L", "line_min_L",
    "seed_dist", "has_seed",
    "L21", "sat",
    "prior_dist", "has_prior",
    "chroma_std11",
)

#: Distance (working px) beyond which the prior-road distance feature saturates.
PRIOR_CLIP_PX = 24.0


@functools.lru_cache(maxsize=8)
def _line_kernels(length: int) -> tuple[npt.NDArray[np.float32], ...]:
    ks = []
    c = length // 2
    for i in range(_N_ORIENT):
        th = np.pi * i / _N_ORIENT
        k = np.zeros((length, length), np.float32)
        dx, dy = np.cos(th), np.sin(th)
        for t in np.linspace(-c, c, 2 * length):
            k[int(round(c + t * dy)), int(round(c + t * dx))] = 1.0
        ks.append(k / k.sum())
    return tuple(ks)


def _box(x: npt.NDArray[np.float32], n: int) -> npt.NDArray[np.float32]:
    return cv2.blur(x, (n, n), borderType=cv2.BORDER_REFLECT)


def _local_std(x: npt.NDArray[np.float32], x2: npt.NDArray[np.float32], n: int) -> npt.NDArray[np.float32]:
    m = _box(x, n)
    return np.sqrt(np.maximum(_box(x2, n) - m * m, 0.0))


def _chroma_std(a: npt.NDArray[np.float32], b: npt.NDArray[np.float32], n: int) -> npt.NDArray[np.float32]:
    """Local colour variety (std of a and b together): debris piles are colourful, asphalt is not."""
    return np.sqrt(_local_std(a, a * a, n) ** 2 + _local_std(b, b * b, n) ** 2)


def _line_features(
    big_l: npt.NDArray[np.float32], std5: npt.NDArray[np.float32], l21: npt.NDArray[np.float32], length: int
) -> tuple[npt.NDArray[np.float32], ...]:
    """Oriented line means of L and texture, at half the working scale (cheap, small kernels)."""
    h, w = big_l.shape
    hh, hw = max(1, h // 2), max(1, w // 2)
    small_l = cv2.resize(big_l, (hw, hh), interpolation=cv2.INTER_AREA)
    small_t = cv2.resize(std5, (hw, hh), interpolation=cv2.INTER_AREA)
    kernels = _line_kernels(max(3, length // 2) | 1)
    line_max = line_min = min_tex = None
    for k in kernels:
        ml = cv2.filter2D(small_l, -1, k, borderType=cv2.BORDER_REFLECT)
        mt = cv2.filter2D(small_t, -1, k, borderType=cv2.BORDER_REFLECT)
        if line_max is None:
            line_max, line_min, min_tex = ml, ml.copy(), mt
        else:
            np.maximum(line_max, ml, out=line_max)
            np.minimum(line_min, ml, out=line_min)
            np.minimum(min_tex, mt, out=min_tex)
    up = [cv2.resize(a, (w, h), interpolation=cv2.INTER_LINEAR) for a in (line_max, line_min, min_tex)]
    line_max, line_min, min_tex = up
    contrast = np.maximum(line_max - l21, l21 - line_min)
    return contrast, min_tex, line_max, line_min


def work_scale(shape: tuple[int, ...], params: FeatureParams, gsd_m: float | None = None) -> float:
    """Factor from the input image to the working image.

    With ``gsd_m`` (metres per input pixel) the working image has ``params.work_gsd_m``
    per pixel (factor clipped to [0.1, 2]); without it its longer side is at most
    ``params.work_px``.
    """
    if gsd_m is not None and gsd_m > 0:
        return float(np.clip(gsd_m / params.work_gsd_m, 0.1, 2.0))
    return min(1.0, params.work_px / max(shape[0], shape[1], 1))


def seed_colour(lab5: npt.NDArray[np.float32], seeds_px: Sequence[tuple[float, float]]) -> npt.NDArray[np.float32] | None:
    """Median of the 5x5-mean Lab colour under the seed pixels (working-scale coordinates)."""
    h, w = lab5.shape[:2]
    vals = [lab5[int(round(y)), int(round(x))] for x, y in seeds_px if 0 <= round(x) < w and 0 <= round(y) < h]
    if not vals:
        return None
    return np.median(np.asarray(vals, np.float32), axis=0)


def compute_features(
    image_bgr: npt.NDArray[np.uint8],
    seeds_px: Sequence[tuple[float, float]] = (),
    params: FeatureParams | None = None,
    *,
    gsd_m: float | None = None,
    prior_mask: npt.NDArray[np.bool_] | None = None,
) -> npt.NDArray[np.float32]:
    """Per-pixel features (h, w, F) of ``image_bgr`` at working scale.

    Parameters
    ----------
    image_bgr : ndarray (H, W, 3) uint8
    seeds_px : sequence of (x, y)
        Known road pixels in *input-image* coordinates (may be empty).
    params : FeatureParams
    gsd_m : float, optional
        Ground sample distance of the input (m/px); sets the working scale.
    prior_mask : ndarray (H, W) bool, optional
        Prior road network rasterised into the input image.

    Returns
    -------
    ndarray (h, w, len(FEATURE_NAMES)) float32, with ``h, w`` the working size.
    """
    p = params or FeatureParams()
    s = work_scale(image_bgr.shape, p, gsd_m)
    img = image_bgr
    if s != 1.0:
        size = (max(1, round(image_bgr.shape[1] * s)), max(1, round(image_bgr.shape[0] * s)))
        img = cv2.resize(image_bgr, size, interpolation=cv2.INTER_AREA if s < 1.0 else cv2.INTER_LINEAR)
    lab = cv2.cvtColor(img, cv2.COLOR_BGR2LAB).astype(np.float32) * np.float32(1.0 / 255.0)
    big_l = lab[..., 0]
    lab5 = _box(lab, 5)
    l2 = big_l * big_l
    std5 = _local_std(big_l, l2, 5)
    gx = cv2.Sobel(big_l, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(big_l, cv2.CV_32F, 0, 1, ksize=3)
    grad = _box(np.sqrt(gx * gx + gy * gy), 5)
    l21 = _box(big_l, 21)
    contrast, min_tex, line_max, line_min = _line_features(big_l, std5, l21, p.line_len_px)
    hsv_s = cv2.cvtColor(img, cv2.COLOR_BGR2HSV)[..., 1].astype(np.float32) * np.float32(1.0 / 255.0)
    seeds_w = [(x * s, y * s) for x, y in seeds_px]
    sc = seed_colour(lab5, seeds_w)
    if sc is None:
        seed_dist = np.zeros_like(big_l)
        has_seed = np.zeros_like(big_l)
    else:
        seed_dist = np.sqrt(((lab5 - sc[None, None, :]) ** 2).sum(-1))
        has_seed = np.ones_like(big_l)
    hs, ws = big_l.shape
    if prior_mask is not None and np.any(prior_mask):
        pm = cv2.resize(np.asarray(prior_mask, np.uint8), (ws, hs), interpolation=cv2.INTER_NEAREST)
        prior_dist = np.minimum(cv2.distanceTransform((pm == 0).astype(np.uint8), cv2.DIST_L2, 3), PRIOR_CLIP_PX)
        prior_dist = prior_dist.astype(np.float32) * np.float32(1.0 / PRIOR_CLIP_PX)
        has_prior = np.ones_like(big_l)
    else:
        prior_dist = np.zeros_like(big_l)
        has_prior = np.zeros_like(big_l)
    feats = [
        lab[..., 0], lab[..., 1], lab[..., 2], lab5[..., 0], lab5[..., 1], lab5[..., 2],
        std5, _local_std(big_l, l2, 11), _local_std(big_l, l2, 21), grad,
        contrast, min_tex, line_max, line_min,
        seed_dist, has_seed,
        l21, hsv_s,
        prior_dist, has_prior,
        _chroma_std(lab[..., 1], lab[..., 2], 11),
    ]
    return np.moveaxis(np.stack(feats, 0).astype(np.float32, copy=False), 0, -1)


@dataclasses.dataclass(frozen=True)
class RoadModel:
    """A one-hidden-layer MLP over standardised features.

    ``logit = w2 . relu(W1 (f - mean) / std + b1) + b2``; ``threshold`` (road) and
    ``link_threshold`` (connection to the seeds, hysteresis) are the probability cuts
    chosen on the training tiles.
    """

    mean: npt.NDArray[np.float32]
    std: npt.NDArray[np.float32]
    w1: npt.NDArray[np.float32]
    b1: npt.NDArray[np.float32]
    w2: npt.NDArray[np.float32]
    b2: float
    threshold: float = 0.5
    link_threshold: float = 0.5
    feature_names: tuple[str, ...] = FEATURE_NAMES
    version: str = "v1"
    feature_params: FeatureParams = dataclasses.field(default_factory=FeatureParams)

    def logits(self, feats: npt.NDArray[np.float32]) -> npt.NDArray[np.float32]:
        """Road logit per pixel for (..., F) features (as :func:`compute_features` returns)."""
        shape = feats.shape[:-1]
        f = feats.shape[-1]
        planes = np.moveaxis(feats, -1, 0)
        if not planes.reshape(f, -1).flags.c_contiguous:  # rows layout: transpose once
            planes = np.ascontiguousarray(planes)
        x = planes.reshape(f, -1)  # (F, N), contiguous for feature planes
        # fold the standardisation into the first layer
        w1s = (self.w1 / self.std[:, None]).T.astype(np.float32)  # (hidden, F)
        b1s = (self.b1 - (self.mean / self.std) @ self.w1).astype(np.float32)
        # cv2.gemm: single-threaded and faster than a thread-spinning BLAS for these shapes
        h = cv2.gemm(np.ascontiguousarray(w1s), np.ascontiguousarray(x, np.float32), 1.0, None, 0.0)
        h += b1s[:, None]
        np.maximum(h, 0.0, out=h)
        z = cv2.gemm(self.w2.astype(np.float32)[None, :], h, 1.0, None, 0.0)[0] + np.float32(self.b2)
        return z.reshape(shape).astype(np.float32, copy=False)

    def save(self, path: str | pathlib.Path) -> None:
        """Write the model as a compressed ``.npz``."""
        fp = self.feature_params
        np.savez_compressed(
            path, mean=self.mean, std=self.std, w1=self.w1, b1=self.b1, w2=self.w2,
            b2=np.float32(self.b2), threshold=np.float32(self.threshold),
            link_threshold=np.float32(self.link_threshold),
            feature_names=np.array(self.feature_names), version=np.array(self.version),
            feature_params=np.array([fp.work_px, fp.line_len_px, fp.seed_patch_px], np.int32),
            work_gsd_m=np.float32(fp.work_gsd_m),
        )


def load_model(path: str | pathlib.Path | None = None, *,
               feature_names: tuple[str, ...] = FEATURE_NAMES) -> RoadModel:
    """Load a model file (default: the versioned ``model_v1.npz`` beside this module).

    Raises
    ------
    ValueError
        Naming the file and the missing/mismatched field.
    """
    path = pathlib.Path(path) if path is not None else DEFAULT_MODEL_PATH
    return _load_cached(str(path.resolve()), tuple(feature_names))


@functools.lru_cache(maxsize=4)
def _load_cached(path: str, expected: tuple[str, ...] = FEATURE_NAMES) -> RoadModel:
    try:
        z = np.load(path, allow_pickle=False)
        names = tuple(str(n) for n in z["feature_names"])
        fp = z["feature_params"]
        model = RoadModel(
            mean=z["mean"].astype(np.float32), std=z["std"].astype(np.float32),
            w1=z["w1"].astype(np.float32), b1=z["b1"].astype(np.float32),
            w2=z["w2"].astype(np.float32), b2=float(z["b2"]), threshold=float(z["threshold"]),
            link_threshold=float(z["link_threshold"]) if "link_threshold" in z else float(z["threshold"]),
            feature_names=names, version=str(z["version"]),
            feature_params=FeatureParams(work_px=int(fp[0]), line_len_px=int(fp[1]), seed_patch_px=int(fp[2]),
                                         work_gsd_m=float(z["work_gsd_m"])),
        )
    except (OSError, KeyError, ValueError) as exc:
        raise ValueError(f"road model {path}: cannot read ({exc})") from exc
    if names != expected:
        raise ValueError(f"road model {path}: feature_names {names} do not match this code's {expected}")
    return model
