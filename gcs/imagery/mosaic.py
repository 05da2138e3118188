"""Incremental mosaic: geotag-predicted, feature-refined placement in one global grid.

For each new frame (:meth:`Mosaicker.add`):

1. **Predict** its placement from the geotag: the nadir correction
   ``K·R·K⁻¹`` (:func:`gcs.imagery.nadir.nadir_homography`) and the similarity
   from the nadir image to the global grid given by position, altitude above
   ground and yaw, corrected by the running offset between GPS and the mosaic
   seen on the previous frames.
2. **Pick neighbours**: previously placed frames whose footprints overlap the
   predicted one (ranked by overlap), whatever their age, so a frame matches
   the map and not only its predecessor (no chain drift, and loops close).
3. **Coarse match** (ratio test, only features inside the predicted overlap,
   only matches landing within ``gate_m`` of the prediction) and a MAGSAC
   homography; then **guided match**: every feature looks only within
   ``guided_radius_px`` of where the coarse model puts it, in each neighbour
   separately, and a final MAGSAC fit.
4. **Sanity-check** the result against the prediction (shift, scale,
   rotation, shape); on failure, too few inliers or no overlap the frame is
   placed from its geotag with ``status="geotag"`` and the reason in ``error``.

Features are kept in global mosaic coordinates per frame (positions + ORB
descriptors + a KD-tree), so matching against several neighbours is cheap.
The global grid is north-up and metric: ``x = (E - E0) / res``,
``y = (N0 - N) / res`` in the UTM zone of the first frame. It is only the
working frame; the georeference of the output is *fitted* by
:mod:`gcs.imagery.georef_fit`.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import cv2
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcs.geo.crs import LocalFrame
from gcs.imagery.camera import Camera
from gcs.imagery.exif import GeoTag
from gcs.imagery.features import FeatureParams, Features, detect, match_guided, match_ratio
from gcs.imagery.nadir import apply_h, nadir_homography, nadir_to_global
from gcs.imagery.window import TravellingWindow, footprint_bbox

__all__ = ["Frame", "FrameResult", "MosaicParams", "Mosaicker", "PlacedFrame"]

logger = logging.getLogger(__name__)

Mat = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class MosaicParams:
    """Knobs of the incremental mosaic (metres, pixels of the global grid)."""

    res_m_px: float | None = None
    window_px: tuple[int, int] = (1920, 1080)
    features: FeatureParams = dataclasses.field(default_factory=FeatureParams)
    max_neighbours: int = 5
    coarse_features: int = 300
    gate_m: float = 15.0
    coarse_ratio: float = 0.8
    coarse_thresh_px: float = 5.0
    guided_radius_px: float = 5.0
    fine_thresh_px: float = 2.0
    min_inliers: int = 20
    model: str = "similarity"
    max_shift_m: float = 30.0
    max_scale_dev: float = 0.25
    max_rot_dev_deg: float = 20.0
    max_shape_dev: float = 0.06
    bias_alpha: float = 0.3
    default_agl_m: float = 60.0
    feather_px: int = 24
    keep_window: bool = True

    def __post_init__(self) -> None:
        if self.model not in ("homography", "affine", "similarity"):
            raise ValueError(f"MosaicParams.model must be 'homography', 'affine' or 'similarity', got {self.model!r}")
        if self.res_m_px is not None and not self.res_m_px > 0:
            raise ValueError(f"MosaicParams.res_m_px must be positive, got {self.res_m_px}")


@dataclasses.dataclass(frozen=True)
class Frame:
    """One decoded frame with its geotag and intrinsics (``camera`` matches the image size)."""

    name: str
    image_bgr: npt.NDArray[np.uint8]
    tag: GeoTag
    camera: Camera


@dataclasses.dataclass(frozen=True)
class FrameResult:
    """Where a frame went.

    ``H_img_to_global`` maps the *nadir-corrected* frame's pixels to global px
    (INTERFACES.md §5); ``H_raw_to_global = H_img_to_global @ H_nadir`` maps the
    file's own pixels. ``centre_global_px`` is the nadir point (principal point
    of the nadir image).
    """

    name: str
    status: str
    H_img_to_global: Mat
    H_nadir: Mat
    inliers: int
    n_matches: int
    error: str | None
    centre_global_px: tuple[float, float]
    predicted_centre_px: tuple[float, float]
    neighbours: tuple[str, ...]
    attitude_known: bool
    yaw_source: str = "exif"

    @property
    def H_raw_to_global(self) -> Mat:
        """File pixels -> global px."""
        return self.H_img_to_global @ self.H_nadir


@dataclasses.dataclass
class PlacedFrame:
    """A placed frame's stored state: transform, footprint and features in global px."""

    result: FrameResult
    tag: GeoTag
    en_m: tuple[float, float]
    size_px: tuple[int, int]
    bbox: tuple[float, float, float, float]
    pos: npt.NDArray[np.float64]
    desc: npt.NDArray[np.uint8]
    tree: cKDTree | None
    yaw_deg: float


@dataclasses.dataclass(frozen=True)
class _Prediction:
    H_nadir: Mat
    H_pred: Mat
    H_pred_raw: Mat
    en_m: tuple[float, float]
    yaw_deg: float
    attitude_known: bool
    yaw_source: str = "exif"


class _RegFailed(Exception):
    """Registration failed: args are (reason, inliers, matches, neighbour names[, measured yaw deg])."""


def _rms_corner_shift(a: Mat, b: Mat, w: int, h: int) -> float:
    c = [[0, 0], [w, 0], [w, h], [0, h]]
    return float(np.sqrt(np.mean(np.sum((apply_h(a, c) - apply_h(b, c)) ** 2, axis=1))))


def _umeyama(src: Mat, dst: Mat) -> Mat:
    """Least-squares similarity (rotation, uniform scale, shift) src -> dst."""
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


def _local_similarity(H: Mat, x: float, y: float) -> tuple[float, float]:
    """Return (scale, rotation deg) of ``H`` around ``(x, y)``."""
    p = apply_h(H, [[x, y], [x + 1.0, y], [x, y + 1.0]])
    jx, jy = p[1] - p[0], p[2] - p[0]
    scale = math.sqrt(abs(jx[0] * jy[1] - jx[1] * jy[0]))
    return scale, math.degrees(math.atan2(jx[1], jx[0]))


def _shape_dev(H: Mat, w: int, h: int) -> float:
    """Corner misfit of ``H`` against its best similarity, relative to the mapped diagonal."""
    src = np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], np.float32)
    dst = apply_h(H, src).astype(np.float32)
    m, _ = cv2.estimateAffinePartial2D(src, dst, method=cv2.LMEDS)
    if m is None:
        return float("inf")
    fit = src @ m[:, :2].T + m[:, 2]
    diag = float(np.hypot(*(dst.max(0) - dst.min(0)))) or 1.0
    return float(np.max(np.linalg.norm(fit - dst, axis=1)) / diag)


class Mosaicker:
    """Incremental mosaic of geotagged frames into one global north-up grid.

    Parameters
    ----------
    params : MosaicParams

    Examples
    --------
    >>> m = Mosaicker(MosaicParams(window_px=(800, 600)))
    >>> m.n_frames
    0
    """

    def __init__(self, params: MosaicParams = MosaicParams()) -> None:
        self.params = params
        self.frames: list[PlacedFrame] = []
        self.local: LocalFrame | None = None
        self.origin_en_m: tuple[float, float] = (0.0, 0.0)
        self.res_m_px: float = params.res_m_px or 0.0
        self.window = TravellingWindow(params.window_px, feather_px=params.feather_px) if params.keep_window else None
        self._bias_px = np.zeros(2)
        self._ground_msl_m: float | None = None
        self._last_yaw_deg = 0.0
        self._prefer_image_yaw = False

    # -- public -----------------------------------------------------------------------
    @property
    def n_frames(self) -> int:
        """Frames placed so far."""
        return len(self.frames)

    @property
    def epsg(self) -> int:
        """EPSG code of the projected CRS of the global grid."""
        if self.local is None:
            raise RuntimeError("Mosaicker: no frame added yet")
        return self.local.epsg

    @property
    def canvas(self) -> tuple[npt.NDArray[np.uint8], tuple[int, int]] | None:
        """The travelling window raster and its offset ``(x0, y0)`` in global px."""
        if self.window is None or self.window.offset_px is None:
            return None
        return self.window.canvas, self.window.offset_px

    def results(self) -> list[FrameResult]:
        """The placement of every frame so far, in order."""
        return [f.result for f in self.frames]

    def extent_px(self) -> tuple[int, int, int, int]:
        """Integer global-px box ``(x0, y0, x1, y1)`` holding every placed frame."""
        if not self.frames:
            raise RuntimeError("Mosaicker: no frame added yet")
        b = np.array([f.bbox for f in self.frames])
        return (math.floor(b[:, 0].min()), math.floor(b[:, 1].min()), math.ceil(b[:, 2].max()) + 1, math.ceil(b[:, 3].max()) + 1)

    def global_px_to_en(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Nominal (GPS-grid) easting/northing of global px; the fitted georef supersedes it."""
        e0, n0 = self.origin_en_m
        return e0 + np.asarray(x, float) * self.res_m_px, n0 - np.asarray(y, float) * self.res_m_px

    def add(self, frame: Frame) -> FrameResult:
        """Place one frame, update the feature map and the travelling window.

        Parameters
        ----------
        frame : Frame
            Needs ``tag.lat_deg``/``lon_deg``; attitude and altitude may be missing.

        Returns
        -------
        FrameResult

        Raises
        ------
        ValueError
            The frame has no position or no pixels (the caller reports it and goes on).
        """
        if not frame.tag.has_position:
            raise ValueError(f"{frame.name}: no position (lat/lon) to place the frame from")
        if frame.image_bgr.ndim != 3 or frame.image_bgr.shape[0] < 16 or frame.image_bgr.shape[1] < 16:
            raise ValueError(f"{frame.name}: image must be HxWx3 and at least 16x16, got {frame.image_bgr.shape}")
        self._init_grid(frame)
        hyps = self._hypotheses(frame)
        pred = hyps[0]
        gray = cv2.cvtColor(frame.image_bgr, cv2.COLOR_BGR2GRAY)
        feats = detect(gray, self.params.features)
        nadir_pts = apply_h(pred.H_nadir, feats.pts_px) if len(feats) else np.zeros((0, 2))
        h, w = frame.image_bgr.shape[:2]
        result, pred = self._place(frame, hyps, feats, nadir_pts, (w, h))
        self._store(frame, pred, result, feats, nadir_pts, (w, h))
        if self.window is not None:
            self.window.add(frame.image_bgr, result.H_raw_to_global)
        return result

    # -- prediction -------------------------------------------------------------------
    def _init_grid(self, frame: Frame) -> None:
        if self.local is not None:
            return
        t = frame.tag
        assert t.lon_deg is not None and t.lat_deg is not None
        self.local = LocalFrame.around(t.lon_deg, t.lat_deg)
        e, n = self.local.to_xy(t.lon_deg, t.lat_deg)
        self.origin_en_m = (float(e), float(n))
        if not self.res_m_px:
            agl = self._agl_m(t)
            self.res_m_px = agl / math.sqrt(frame.camera.fx_px * frame.camera.fy_px)
            logger.info("mosaic: global grid EPSG:%d, %.4f m/px (first frame GSD)", self.local.epsg, self.res_m_px)

    def _agl_m(self, tag: GeoTag) -> float:
        if tag.alt_rel_m is not None:
            if tag.alt_msl_m is not None and self._ground_msl_m is None:
                self._ground_msl_m = tag.alt_msl_m - tag.alt_rel_m
            return tag.alt_rel_m
        if tag.alt_msl_m is not None and self._ground_msl_m is not None:
            return max(1.0, tag.alt_msl_m - self._ground_msl_m)
        if self.frames:
            return self.frames[-1].tag.alt_rel_m or self.params.default_agl_m
        return self.params.default_agl_m

    def _convergence_deg(self, lon_deg: float, lat_deg: float) -> float:
        """Angle of true north clockwise from grid north at a point."""
        assert self.local is not None
        e, n = self.local.to_xy([lon_deg, lon_deg], [lat_deg, min(lat_deg + 1e-4, 90.0)])
        return math.degrees(math.atan2(float(e[1] - e[0]), float(n[1] - n[0])))

    def _predict(self, frame: Frame, yaw_deg: float | None = None) -> _Prediction:
        """Geotag placement; ``yaw_deg`` (grid yaw) overrides the tag's yaw."""
        assert self.local is not None
        t = frame.tag
        att = t.camera_attitude_deg
        roll, pitch, yaw = att if att is not None else (0.0, 0.0, self._last_yaw_deg)
        e, n = self.local.to_xy(t.lon_deg, t.lat_deg)
        # yaw tags are from true north; the grid is UTM: add the meridian convergence
        yaw = yaw + self._convergence_deg(t.lon_deg, t.lat_deg) if yaw_deg is None else yaw_deg
        k = frame.camera.K
        h_nadir = nadir_homography(k, roll, pitch)
        h_raw = nadir_to_global(
            k, yaw_deg=yaw, alt_agl_m=self._agl_m(t), east_m=float(e), north_m=float(n),
            origin_en_m=self.origin_en_m, res_m_px=self.res_m_px,
        )
        shift = np.array([[1.0, 0.0, self._bias_px[0]], [0.0, 1.0, self._bias_px[1]], [0.0, 0.0, 1.0]])
        return _Prediction(h_nadir, shift @ h_raw, h_raw, (float(e), float(n)), yaw, att is not None,
                           "exif" if att is not None and yaw_deg is None else "previous frame")

    # -- registration -----------------------------------------------------------------
    def _neighbours(self, bbox: tuple[float, float, float, float]) -> list[PlacedFrame]:
        if not self.frames:
            return []
        b = np.array([f.bbox for f in self.frames])
        ix = np.clip(np.minimum(b[:, 2], bbox[2]) - np.maximum(b[:, 0], bbox[0]), 0, None)
        iy = np.clip(np.minimum(b[:, 3], bbox[3]) - np.maximum(b[:, 1], bbox[1]), 0, None)
        area = ix * iy
        # a frame with almost no features (water, blur) is no reference for anything
        order = [i for i in np.argsort(-area, kind="stable")
                 if area[i] > 0 and len(self.frames[i].pos) >= self.params.min_inliers]
        # frames placed only from their geotag (off by the GPS error) are used when nothing better overlaps
        trusted = [i for i in order if i == 0 or self.frames[i].result.status == "registered"]
        return [self.frames[i] for i in (trusted or order)[: self.params.max_neighbours]]

    def _coarse(self, nb: PlacedFrame, q_pred: Mat, desc: npt.NDArray[np.uint8], bbox: tuple[float, ...], gate_px: float,
                n_query: int | None) -> tuple[Mat, Mat]:
        """Ratio-test matches of the strongest features against one neighbour, gated by the prediction."""
        x0, y0, x1, y1 = bbox[0] - gate_px, bbox[1] - gate_px, bbox[2] + gate_px, bbox[3] + gate_px
        inside = (nb.pos[:, 0] > x0) & (nb.pos[:, 0] < x1) & (nb.pos[:, 1] > y0) & (nb.pos[:, 1] < y1)
        ti_all = np.flatnonzero(inside)
        bx0, by0, bx1, by1 = nb.bbox
        q_in = np.flatnonzero((q_pred[:, 0] > bx0 - gate_px) & (q_pred[:, 0] < bx1 + gate_px)
                              & (q_pred[:, 1] > by0 - gate_px) & (q_pred[:, 1] < by1 + gate_px))
        q_in = q_in[:n_query]
        qi, ti = match_ratio(desc[q_in], nb.desc[ti_all], ratio=self.params.coarse_ratio)
        qi, ti = q_in[qi], ti_all[ti]
        ok = np.linalg.norm(q_pred[qi] - nb.pos[ti], axis=1) < gate_px
        return qi[ok], nb.pos[ti[ok]]

    def _fit(self, src: Mat, dst: Mat, thresh_px: float, model: str | None = None) -> tuple[Mat | None, npt.NDArray[np.bool_]]:
        model = model or self.params.model
        if len(src) < 6:
            return None, np.zeros(len(src), bool)
        s, d = src.astype(np.float32), dst.astype(np.float32)
        if model == "homography":
            h, mask = cv2.findHomography(s, d, cv2.USAC_MAGSAC, thresh_px, maxIters=2000, confidence=0.999)
        else:
            a, mask = cv2.estimateAffine2D(s, d, method=cv2.USAC_MAGSAC, ransacReprojThreshold=thresh_px,
                                           maxIters=2000, confidence=0.999)
            h = None if a is None else np.vstack([a, [0.0, 0.0, 1.0]])
        if h is None or mask is None or not np.all(np.isfinite(h)):
            return None, np.zeros(len(src), bool)
        inl = mask.ravel().astype(bool)
        if model == "similarity" and inl.sum() >= 3:
            h = _umeyama(src[inl], dst[inl])
        return h / h[2, 2], inl

    def _guided(self, nbrs: list[PlacedFrame], q_pos: Mat, desc: npt.NDArray[np.uint8]) -> tuple[npt.NDArray[np.intp], Mat]:
        src_i, dst = [], []
        r = self.params.guided_radius_px
        for nb in nbrs:
            bx0, by0, bx1, by1 = nb.bbox
            q_in = np.flatnonzero((q_pos[:, 0] > bx0 - r) & (q_pos[:, 0] < bx1 + r)
                                  & (q_pos[:, 1] > by0 - r) & (q_pos[:, 1] < by1 + r))
            qi, ti = match_guided(q_pos[q_in], desc[q_in], nb.pos, nb.desc, radius_px=r, tree=nb.tree)
            src_i.append(q_in[qi])
            dst.append(nb.pos[ti])
        return np.concatenate(src_i), np.concatenate(dst)

    def _register(self, pred: _Prediction, feats: Features, nadir_pts: Mat, size: tuple[int, int]) -> tuple[Mat, int, int, tuple[str, ...]]:
        p = self.params
        bbox = footprint_bbox(pred.H_pred, *size)
        gate_px = p.gate_m / self.res_m_px * (1.0 if pred.attitude_known else 2.0)
        nbrs = self._neighbours((bbox[0] - gate_px, bbox[1] - gate_px, bbox[2] + gate_px, bbox[3] + gate_px))
        names = tuple(nb.result.name for nb in nbrs)
        if not nbrs:
            raise _RegFailed("no placed frame overlaps the predicted footprint", 0, 0, names)
        if len(feats) < p.min_inliers:
            raise _RegFailed(f"only {len(feats)} features detected (blank, blurred or water?)", 0, 0, names)
        q_pred = apply_h(pred.H_pred, nadir_pts)
        h_c, inl, qi = None, np.zeros(0, bool), np.zeros(0, np.intp)
        need = max(8, p.min_inliers // 2)
        # the strongest features against the best-overlapping neighbour; then all of them; then the next neighbour
        tries = [(nb, n) for nb in nbrs[:2] for n in (p.coarse_features, None)]
        for nb, n_query in tries:
            qi, dst = self._coarse(nb, q_pred, feats.desc, bbox, gate_px, n_query)
            h_c, inl = self._fit(nadir_pts[qi], dst, p.coarse_thresh_px)
            # count distinct reference points: many queries on one train feature fit anything
            if h_c is not None and len(np.unique(np.round(dst[inl]), axis=0)) >= need:
                break
        if h_c is None or len(np.unique(np.round(dst[inl]), axis=0)) < need:
            raise _RegFailed(f"coarse match: {int(inl.sum())} inliers of {len(qi)} ratio-test matches", int(inl.sum()), len(qi), names)
        qg, dg = self._guided(nbrs, apply_h(h_c, nadir_pts), feats.desc)
        # without attitude the frame's tilt is still in it: let a homography take it up
        h_f, inl_f = self._fit(nadir_pts[qg], dg, p.fine_thresh_px, None if pred.attitude_known else "homography")
        n_in = int(inl_f.sum())
        if h_f is None or n_in < p.min_inliers:
            raise _RegFailed(f"guided match: {n_in} inliers of {len(qg)} (need {p.min_inliers})", n_in, len(qg), names)
        self._sanity(h_f, pred, size, n_in, len(qg), names)
        return h_f, n_in, len(qg), names

    def _sanity(self, H: Mat, pred: _Prediction, size: tuple[int, int], n_in: int, n_m: int, names: tuple[str, ...]) -> None:
        p = self.params
        w, h = size
        cx, cy = w / 2.0, h / 2.0
        c_reg, c_pred = apply_h(H, [[cx, cy]])[0], apply_h(pred.H_pred, [[cx, cy]])[0]
        shift_m = float(np.linalg.norm(c_reg - c_pred)) * self.res_m_px
        s_reg, r_reg = _local_similarity(H, cx, cy)
        s_pred, r_pred = _local_similarity(pred.H_pred, cx, cy)
        dr = (r_reg - r_pred + 180.0) % 360.0 - 180.0
        problems = []
        if shift_m > p.max_shift_m:
            problems.append(f"shift {shift_m:.1f} m from the geotag > {p.max_shift_m} m")
        if abs(math.log(s_reg / s_pred)) > math.log1p(p.max_scale_dev):
            problems.append(f"scale {s_reg / s_pred:.2f}x the altitude's")
        rot_only = not problems
        if pred.attitude_known and abs(dr) > p.max_rot_dev_deg:
            problems.append(f"rotation {dr:.1f} deg off the yaw")
        else:
            rot_only = False
        dev = _shape_dev(H, w, h)
        if dev > p.max_shape_dev:
            problems.append(f"shape {dev:.3f} off a similarity (skew/perspective)")
        if problems:
            raise _RegFailed("homography rejected: " + "; ".join(problems), n_in, n_m, names,
                             (r_reg + 360.0) % 360.0 if rot_only and len(problems) == 1 else None)

    def _hypotheses(self, frame: Frame) -> list[_Prediction]:
        """The tag's yaw, and the previous frame's image yaw when it differs (untrustworthy yaw tags)."""
        first = self._predict(frame)
        if not self.frames or not first.attitude_known:
            return [first]
        if abs((self._last_yaw_deg - first.yaw_deg + 180.0) % 360.0 - 180.0) < 10.0:
            return [first]
        alt = self._predict(frame, self._last_yaw_deg)
        return [alt, first] if self._prefer_image_yaw else [first, alt]

    def _place(self, frame: Frame, hyps: list[_Prediction], feats: Features, nadir_pts: Mat,
               size: tuple[int, int]) -> tuple[FrameResult, _Prediction]:
        cam = frame.camera
        centre = (cam.cx_px, cam.cy_px)
        pred = hyps[0]
        if not self.frames:
            hm, status, n_in, n_m, err, names = pred.H_pred, "geotag", 0, 0, None, ()
        else:
            errors: list[tuple[object, ...]] = []
            for hyp in hyps:
                try:
                    hm, n_in, n_m, names = self._register(hyp, feats, nadir_pts, size)
                    status, err, pred = "registered", None, hyp
                    break
                except cv2.error as exc:  # degenerate point sets: treat as a failed registration
                    errors.append((f"OpenCV: {str(exc).strip().splitlines()[-1]}", 0, 0, ()))
                    continue
                except _RegFailed as exc:
                    errors.append(exc.args)
                    measured = exc.args[4] if len(exc.args) > 4 else None
                    if measured is not None and len(hyps) < 4:  # consistent matches, only the yaw tag disagrees
                        hyps.append(dataclasses.replace(self._predict(frame, measured), yaw_source="image (yaw tag off)"))
            else:
                err, n_in, n_m, names = errors[0]
                if len(errors) > 1:
                    err = "; ".join(f"{e[0]} (yaw from {h.yaw_source})" for e, h in zip(errors, hyps))
                hm, status = pred.H_pred, "geotag"
                logger.info("mosaic: %s placed from its geotag: %s", frame.name, err)
        c = tuple(float(v) for v in apply_h(hm, [centre])[0])
        c_pred = tuple(float(v) for v in apply_h(pred.H_pred, [centre])[0])
        res = FrameResult(frame.name, status, hm, pred.H_nadir, int(n_in), int(n_m), err, c, c_pred,  # type: ignore[arg-type]
                          names, pred.attitude_known, pred.yaw_source)
        return res, pred

    # -- bookkeeping ------------------------------------------------------------------
    def _store(self, frame: Frame, pred: _Prediction, res: FrameResult, feats: Features, nadir_pts: Mat, size: tuple[int, int]) -> None:
        pos = apply_h(res.H_img_to_global, nadir_pts) if len(feats) else np.zeros((0, 2))
        # the nadir image's +x axis points along global angle `rot`, which equals the camera yaw
        _, rot = _local_similarity(res.H_img_to_global, size[0] / 2.0, size[1] / 2.0)
        if res.status == "registered" or not self.frames:
            self._last_yaw_deg = (rot + 360.0) % 360.0
        if res.status == "registered":
            self._prefer_image_yaw = res.yaw_source != "exif"
        if res.status == "registered":
            c_raw = apply_h(pred.H_pred_raw, [[frame.camera.cx_px, frame.camera.cy_px]])[0]
            a = self.params.bias_alpha
            self._bias_px = (1 - a) * self._bias_px + a * (np.asarray(res.centre_global_px) - c_raw)
        self.frames.append(
            PlacedFrame(res, frame.tag, pred.en_m, size, footprint_bbox(res.H_raw_to_global, *size), pos,
                        feats.desc, cKDTree(pos) if len(pos) else None, self._last_yaw_deg)
        )
