"""Per-frame road detector: pixels -> road mask connected to known road pixels.

Four modes (:class:`DetectParams.mode`):

``"thesis"``
    The original method (thesis §3.2, Appendix C): k-means on RGB with k random
    pixels as the start, re-run on every frame on all pixels, the cluster under
    the (first) seed pixel, the morphology chain, the 8-connected component
    holding the seed.
``"kmeans"``
    The same chain made repeatable and fast: k-means++ with a seeded generator on
    a pixel subsample, refitted every N frames or on drift, nearest-centre
    assignment in between; road cluster(s) voted by all seeds and by prior-road
    pixels; components kept when they hold a seed or lie on the prior road.
``"default"``
    Per-pixel features and the small MLP of :mod:`gcs.roads.classifier`, the
    prior road network as a log-odds bias, light morphology, the same
    connected-component selection.
``"learned"``
    The small encoder-decoder CNN of :mod:`gcs.roads.learned` (onnxruntime) for the
    road probability, then the default mode's prior bias, morphology and selection.

:class:`RoadDetector` carries the k-means centres across frames;
:func:`detect_roads` is the one-image convenience.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from gcs.roads.classifier import RoadModel, compute_features, load_model
from gcs.roads.kmeans import KMeansParams, KMeansTracker
from gcs.roads.learned import RoadNet, load_roadnet
from gcs.roads.morphology import MorphParams, apply_chain

logger = logging.getLogger(__name__)

__all__ = ["MODES", "DetectParams", "RoadDetector", "RoadResult", "RoadStatus", "as_bgr", "detect_roads"]

MODES = ("default", "kmeans", "thesis", "learned")


class RoadStatus(str, enum.Enum):
    """Outcome of one detection."""

    OK = "ok"
    NO_ROAD_AT_SEED = "no_road_at_seed"
    NO_SEED = "no_seed"
    EMPTY_IMAGE = "empty_image"


@dataclasses.dataclass(frozen=True, kw_only=True)
class DetectParams:
    """Detector knobs.

    Attributes
    ----------
    mode : str
        ``"default"`` | ``"kmeans"`` | ``"thesis"`` | ``"learned"``.
    kmeans : KMeansParams
        Used by ``"kmeans"`` (``"thesis"`` overrides init/subsample/refit, see
        :meth:`effective_kmeans`).
    morph : MorphParams or None
        Morphology chain; ``None`` picks the mode's default: the thesis chain for
        the k-means modes and ``clean + open + fill holes <= 80 px`` at working
        scale for ``"default"``.
    connectivity : int
        4 or 8 for the connected components.
    seed_snap_px : int
        A seed that lands just off the mask is moved to the nearest mask pixel within
        this radius (input pixels).
    min_seed_share : float
        ``"kmeans"``: a cluster is a road cluster when it holds at least this share of
        the seed votes.
    prior_weight : float
        ``"default"``: extra log-odds added on prior-road pixels (the model already
        has the prior distance as a feature; 0 by default).
    prior_keep_overlap : float
        A component not touching a seed is kept if its overlap with the prior road is at
        least this share of the smaller of the two (``inf`` disables).
    threshold : float or None
        ``"default"``: probability a road pixel must reach; ``None`` uses the model's.
    link_threshold : float or None
        ``"default"``: lower probability through which road pixels connect to the seeds
        (hysteresis); ``None`` uses the model's.
    gsd_m : float or None
        ``"default"``, ``"learned"``: ground sample distance of the frames (m/px), which sets the
        working scale; ``None`` scales the longer side to the model's ``work_px``.
    min_image_std : float
        A frame whose colour standard deviation is below this (black, blank, uniform)
        carries no road evidence: NO_ROAD_AT_SEED in every mode.
    """

    mode: str = "default"
    kmeans: KMeansParams = dataclasses.field(default_factory=KMeansParams)
    morph: MorphParams | None = None
    connectivity: int = 8
    seed_snap_px: int = 6
    min_seed_share: float = 0.2
    prior_weight: float = 0.0
    prior_keep_overlap: float = 0.25
    threshold: float | None = None
    link_threshold: float | None = None
    gsd_m: float | None = None
    min_image_std: float = 2.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"DetectParams.mode must be one of {MODES}, got {self.mode!r}")
        if self.connectivity not in (4, 8):
            raise ValueError(f"DetectParams.connectivity must be 4 or 8, got {self.connectivity}")

    def effective_kmeans(self) -> KMeansParams:
        """The k-means parameters the mode really uses."""
        if self.mode == "thesis":
            return dataclasses.replace(
                self.kmeans, init="random", subsample_step=1, refit_every=1, drift_ratio=float("inf"), max_iter=30
            )
        return self.kmeans

    def effective_morph(self) -> MorphParams:
        """The morphology chain the mode really uses."""
        if self.morph is not None:
            return self.morph
        if self.mode in ("default", "learned"):
            return MorphParams(clean=1, erode=0, spur=0, open=1, thicken=0, dilate=0, fill_holes_px=80)
        return MorphParams()


@dataclasses.dataclass(frozen=True)
class RoadResult:
    """One frame's detection.

    Attributes
    ----------
    mask : ndarray (H, W) bool
        Road pixels connected to the seeds (all False unless ``status`` is OK).
    status : RoadStatus
    road_clusters : tuple of int
        k-means modes: the clusters taken as road.
    prob : ndarray (H, W) float32 or None
        ``"default"``: road probability before the component selection.
    recalibrated : bool
        Whether the k-means centres were refitted on this frame.
    seeds_used : int
        Seeds that fell inside the image.
    message : str
        Human-readable reason when the status is not OK.
    """

    mask: npt.NDArray[np.bool_]
    status: RoadStatus
    road_clusters: tuple[int, ...] = ()
    prob: npt.NDArray[np.float32] | None = None
    recalibrated: bool = False
    seeds_used: int = 0
    message: str = ""

    @property
    def ok(self) -> bool:
        """Whether a road was found at the seeds."""
        return self.status is RoadStatus.OK


def as_bgr(image: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """Return a C-contiguous (H, W, 3) uint8 view/copy; raise ``ValueError`` naming the problem."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"image must be (H, W), (H, W, 3) or (H, W, 4), got shape {a.shape}")
    if a.dtype != np.uint8:
        if a.dtype.kind == "f" and a.size and float(np.nanmax(a)) <= 1.0:
            a = a * 255.0
        a = np.clip(np.nan_to_num(a), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a[:, :, :3])


def _seeds_inside(seeds_px: Sequence[tuple[float, float]], w: int, h: int) -> list[tuple[int, int]]:
    out = []
    for s in seeds_px:
        x, y = int(round(float(s[0]))), int(round(float(s[1])))
        if 0 <= x < w and 0 <= y < h:
            out.append((x, y))
    return out


def _snap_seeds(mask: npt.NDArray[np.bool_], seeds: list[tuple[int, int]], radius: int) -> list[tuple[int, int]]:
    """Move each seed onto the nearest set pixel within ``radius`` (dropped if none)."""
    h, w = mask.shape
    out = []
    for x, y in seeds:
        if mask[y, x]:
            out.append((x, y))
            continue
        if radius <= 0:
            continue
        y0, y1, x0, x1 = max(0, y - radius), min(h, y + radius + 1), max(0, x - radius), min(w, x + radius + 1)
        ys, xs = np.nonzero(mask[y0:y1, x0:x1])
        if ys.size:
            d2 = (ys + y0 - y) ** 2 + (xs + x0 - x) ** 2
            j = int(d2.argmin())
            if d2[j] <= radius * radius:
                out.append((int(xs[j] + x0), int(ys[j] + y0)))
    return out


def select_components(
    mask: npt.NDArray[np.bool_],
    seeds: list[tuple[int, int]],
    prior: npt.NDArray[np.bool_] | None,
    *,
    connectivity: int = 8,
    snap_px: int = 0,
    prior_keep_overlap: float = float("inf"),
) -> npt.NDArray[np.bool_]:
    """Keep the connected components of ``mask`` that hold a seed or lie on the prior road."""
    if not mask.any():
        return mask
    n, lab = cv2.connectedComponents(mask.astype(np.uint8), connectivity=connectivity, ltype=cv2.CV_32S)
    keep = np.zeros(n, bool)
    for x, y in _snap_seeds(mask, seeds, snap_px):
        keep[lab[y, x]] = True
    if prior is not None and np.isfinite(prior_keep_overlap) and prior.any():
        area = np.bincount(lab.ravel(), minlength=n)
        on_prior = np.bincount(lab[prior], minlength=n)
        # on the prior: a good share of the component, or of the prior, overlaps the other
        keep |= (on_prior > 0) & (on_prior >= prior_keep_overlap * np.minimum(area, int(prior.sum())))
    keep[0] = False
    return keep[lab]


class RoadDetector:
    """Stateful per-frame detector (the k-means centres persist across frames).

    Parameters
    ----------
    params : DetectParams
    rng : numpy.random.Generator or int
        Seed of the k-means initialisation.
    model : RoadModel, optional
        ``"default"`` mode's classifier (the packaged ``model_v1.npz`` if omitted).
    net : RoadNet, optional
        ``"learned"`` mode's network (the packaged ``roadnet_v1.onnx`` if omitted).
    """

    def __init__(
        self, params: DetectParams | None = None, *, rng: np.random.Generator | int = 0, model: RoadModel | None = None,
        net: RoadNet | None = None,
    ) -> None:
        self.params = params or DetectParams()
        self._tracker = KMeansTracker(self.params.effective_kmeans(), rng=rng)
        self._morph = self.params.effective_morph()
        self._model = model if model is not None or self.params.mode != "default" else load_model()
        self._net = net if net is not None or self.params.mode != "learned" else load_roadnet()

    @property
    def tracker(self) -> KMeansTracker:
        """The k-means tracker (its centres and refit count)."""
        return self._tracker

    def detect(
        self,
        image_bgr: npt.ArrayLike,
        seeds_px: Sequence[tuple[float, float]] = (),
        *,
        prior_mask: npt.NDArray[np.bool_] | None = None,
    ) -> RoadResult:
        """Detect the roads of one frame connected to the seeds.

        Parameters
        ----------
        image_bgr : array (H, W, 3) uint8
            The frame (BGR, as OpenCV reads it). Grey and 4-channel images are accepted.
        seeds_px : sequence of (x, y)
            Known road pixels (the rover start projected into the frame, earlier road
            pixels). Seeds outside the image are ignored.
        prior_mask : ndarray (H, W) bool, optional
            The prior road network rasterised into the frame.

        Returns
        -------
        RoadResult
            Never raises on degenerate content: uniform, black, tiny or road-free
            images give ``status`` NO_ROAD_AT_SEED / NO_SEED with an empty mask.
        """
        img = as_bgr(image_bgr)
        h, w = img.shape[:2]
        if h == 0 or w == 0:
            return RoadResult(np.zeros((h, w), bool), RoadStatus.EMPTY_IMAGE, message="image has no pixels")
        if prior_mask is not None:
            prior_mask = np.asarray(prior_mask, bool)
            if prior_mask.shape != (h, w):
                raise ValueError(f"prior_mask shape {prior_mask.shape} does not match image {(h, w)}")
            if not prior_mask.any():
                prior_mask = None
        seeds = _seeds_inside(seeds_px, w, h)
        if not seeds and prior_mask is None:
            return RoadResult(np.zeros((h, w), bool), RoadStatus.NO_SEED, message="no seed pixel inside the image")
        if float(img[:: max(1, h // 64), :: max(1, w // 64)].std()) < self.params.min_image_std:
            return RoadResult(np.zeros((h, w), bool), RoadStatus.NO_ROAD_AT_SEED,
                              message="image is uniform (no structure): no road at the seed")
        if self.params.mode == "default":
            return self._detect_default(img, seeds, prior_mask)
        if self.params.mode == "learned":
            return self._detect_learned(img, seeds, prior_mask)
        return self._detect_kmeans(img, seeds, prior_mask)

    # -- k-means modes --------------------------------------------------------------------
    def _vote_clusters(
        self, labels: npt.NDArray[np.uint8], seeds: list[tuple[int, int]], prior: npt.NDArray[np.bool_] | None
    ) -> tuple[int, ...]:
        k = self._tracker.params.k
        if self.params.mode == "thesis":
            x, y = seeds[0] if seeds else (0, 0)
            return (int(labels[y, x]),) if seeds else ()
        votes = np.zeros(k, float)
        for x, y in seeds:
            votes[labels[y, x]] += 1.0
        if prior is not None:
            # prior pixels vote by enrichment: share of a cluster on the prior vs overall
            on = np.bincount(labels[prior], minlength=k).astype(float)
            allc = np.bincount(labels.ravel(), minlength=k).astype(float)
            lift = (on / max(on.sum(), 1.0)) / np.maximum(allc / labels.size, 1e-9)
            votes[(lift > 1.5) & (on > 0)] += max(1.0, 0.5 * len(seeds))
        if votes.sum() <= 0:
            return ()
        share = votes / votes.sum()
        return tuple(int(c) for c in np.flatnonzero(share >= self.params.min_seed_share))

    def _detect_kmeans(
        self, img: npt.NDArray[np.uint8], seeds: list[tuple[int, int]], prior: npt.NDArray[np.bool_] | None
    ) -> RoadResult:
        labels, refit = self._tracker.labels(img)
        clusters = self._vote_clusters(labels, seeds, prior)
        is_road = np.zeros(256, bool)
        is_road[list(clusters)] = True
        binary = is_road[labels]
        binary = apply_chain(binary, self._morph)
        thesis = self.params.mode == "thesis"
        mask = select_components(
            binary,
            seeds[:1] if thesis else seeds,
            None if thesis else prior,
            connectivity=self.params.connectivity,
            snap_px=0 if thesis else self.params.seed_snap_px,
            prior_keep_overlap=self.params.prior_keep_overlap,
        )
        return self._result(mask, clusters=clusters, prob=None, refit=refit, n_seeds=len(seeds))

    # -- default mode ---------------------------------------------------------------------
    def _detect_default(
        self, img: npt.NDArray[np.uint8], seeds: list[tuple[int, int]], prior: npt.NDArray[np.bool_] | None
    ) -> RoadResult:
        assert self._model is not None
        m = self._model
        feats = compute_features(img, seeds, m.feature_params, gsd_m=self.params.gsd_m, prior_mask=prior)
        return self._select_prob(img.shape[:2], m.logits(feats), seeds, prior, m.threshold, m.link_threshold)

    def _detect_learned(
        self, img: npt.NDArray[np.uint8], seeds: list[tuple[int, int]], prior: npt.NDArray[np.bool_] | None
    ) -> RoadResult:
        assert self._net is not None
        out = self._net.probability(img, self.params.gsd_m)
        p = np.clip(out.prob, 1e-6, 1 - 1e-6)
        logit = np.log(p / (1 - p)).astype(np.float32)
        return self._select_prob(img.shape[:2], logit, seeds, prior, self._net.threshold, self._net.threshold)

    def _select_prob(
        self, shape: tuple[int, int], logit: npt.NDArray[np.float32], seeds: list[tuple[int, int]],
        prior: npt.NDArray[np.bool_] | None, model_thr: float, model_link: float,
    ) -> RoadResult:
        """Prior bias, hysteresis threshold, morphology and the seeds' components, at the logit's scale."""
        h, w = shape
        hs, ws = logit.shape
        s = ws / w
        prior_s = None
        if prior is not None:
            prior_s = cv2.resize(prior.astype(np.uint8), (ws, hs), interpolation=cv2.INTER_NEAREST).astype(bool)
            logit = logit + np.float32(self.params.prior_weight) * prior_s
        prob_s = 1.0 / (1.0 + np.exp(-np.clip(logit, -30.0, 30.0)))
        thr = model_thr if self.params.threshold is None else self.params.threshold
        lo = model_link if self.params.link_threshold is None else self.params.link_threshold
        binary = apply_chain(prob_s >= min(lo, thr), self._morph)
        seeds_s = [(min(ws - 1, int(x * s)), min(hs - 1, int(y * s))) for x, y in seeds]
        keep = select_components(
            binary, seeds_s, prior_s, connectivity=self.params.connectivity,
            snap_px=max(1, int(round(self.params.seed_snap_px * s))),
            prior_keep_overlap=self.params.prior_keep_overlap,
        )
        if lo < thr:
            keep &= apply_chain(prob_s >= thr, self._morph)
        if (hs, ws) != (h, w):
            mask = cv2.resize(keep.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR) >= 0.5
            prob = cv2.resize(prob_s.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        else:
            mask, prob = keep, prob_s.astype(np.float32)
        return self._result(mask, clusters=(), prob=prob, refit=False, n_seeds=len(seeds))

    @staticmethod
    def _result(
        mask: npt.NDArray[np.bool_], *, clusters: tuple[int, ...], prob: npt.NDArray[np.float32] | None,
        refit: bool, n_seeds: int,
    ) -> RoadResult:
        if mask.any():
            return RoadResult(mask, RoadStatus.OK, clusters, prob, refit, n_seeds)
        return RoadResult(
            mask, RoadStatus.NO_ROAD_AT_SEED, clusters, prob, refit, n_seeds,
            message="no road connected to the seed pixel(s)",
        )


def detect_roads(
    image_bgr: npt.ArrayLike,
    seeds_px: Sequence[tuple[float, float]],
    *,
    params: DetectParams | None = None,
    rng: np.random.Generator | int = 0,
    prior_mask: npt.NDArray[np.bool_] | None = None,
    model: RoadModel | None = None,
    net: RoadNet | None = None,
) -> RoadResult:
    """Detect the roads of a single image (a fresh :class:`RoadDetector`).

    Examples
    --------
    >>> img = np.full((40, 60, 3), 200, np.uint8); img[15:25, :] = 60   # a dark road across
    >>> r = detect_roads(img, [(30, 20)], params=DetectParams(mode="kmeans", kmeans=KMeansParams(k=2)))
    >>> r.status.value, bool(r.mask[20, 5]), bool(r.mask[5, 5])
    ('ok', True, False)
    """
    return RoadDetector(params, rng=rng, model=model, net=net).detect(image_bgr, seeds_px, prior_mask=prior_mask)
