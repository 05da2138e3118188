"""Incremental mosaic: metadata-predicted, feature-registered, globally adjusted placement in one grid.

For each new frame (:meth:`Mosaicker.add`):

1. **Predict** its placement (:mod:`gcs.imagery.predict`): the nadir
   correction from the tagged attitude (none without one), position, height
   above ground and heading, the last two estimated when the tag lacks them
   (heading from the GPS track with its 180 degree ambiguity, height from the
   home/ground altitude or from the registered frames' image scale), shifted
   by the running offset between GPS and the mosaic.
2. **Register** it (:mod:`gcs.imagery.register`): guided by each heading
   hypothesis; when all fail, ungated (rotation- and scale-tolerant) against
   the GPS-nearest frames. Only when that fails too is the frame placed from
   GPS (``status="geotag"``, the reason in ``error``). An exception inside
   matching is a defect, never a rejection: the frame is placed from GPS and
   the error names it.
3. **Store** its features in global coordinates and its feature links to
   every neighbour it matched (also across flight lines).
4. **Adjust** (:mod:`gcs.imagery.adjuster`): all frames over all links plus
   GPS priors, every frame while the mosaic is small, later every
   ``every_frames`` frames in a background thread; the adjusted transforms
   replace the stored ones (and a first adjustment re-scales a grid that was
   started from an assumed height).

The global grid is north-up and metric: ``x = (E - E0) / res``,
``y = (N0 - N) / res`` in the UTM zone of the first frame. It is only the
working frame; the georeference of the output is *fitted* by
:mod:`gcs.imagery.georef_fit`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable

import cv2
import numpy as np
import numpy.typing as npt

from gcs.geo.crs import LocalFrame
from gcs.imagery.adjust import AdjustResult
from gcs.imagery.adjuster import AdjustJob, LiveAdjuster, adjusted_homographies
from gcs.imagery.features import detect
from gcs.imagery.framestore import Frame, FrameResult, PlacedFrame
from gcs.imagery.geometry import fit_tilt, local_similarity, wrap_deg
from gcs.imagery.gps_lag import exposure_positions
from gcs.imagery.nadir import apply_h, nadir_homography, nadir_to_global
from gcs.imagery.params import AdjustParams, MosaicParams
from gcs.imagery.predict import Prediction, Prior, PriorParams, banked_heading
from gcs.imagery.register import RegFailed, Registrar, Registration
from gcs.imagery.window import TravellingWindow

__all__ = ["AdjustParams", "BadFrame", "Frame", "FrameResult", "MosaicParams", "Mosaicker", "PlacedFrame"]

logger = logging.getLogger(__name__)

Mat = npt.NDArray[np.float64]
_TRUSTED_AGL = ("relative altitude", "ground altitude")


class BadFrame(ValueError):
    """The input cannot be placed at all (no position, no pixels): a rejection, not a defect."""


class Mosaicker:
    """Incremental mosaic of geotagged frames into one global north-up grid.

    Parameters
    ----------
    params : MosaicParams

    Attributes
    ----------
    version : int
        Bumped whenever stored transforms change after the fact (an adjustment).
    listeners : list of callable
        Each is called with the indices of the frames whose transforms an
        adjustment changed (after it is applied).

    Examples
    --------
    >>> m = Mosaicker(MosaicParams(window_px=(800, 600)))
    >>> m.n_frames
    0
    """

    def __init__(self, params: MosaicParams | None = None) -> None:
        params = params or MosaicParams()
        self.params = params
        self.frames: list[PlacedFrame] = []
        self.local: LocalFrame | None = None
        self.origin_en_m: tuple[float, float] = (0.0, 0.0)
        self.res_m_px: float = params.res_m_px or 0.0
        self.window = TravellingWindow(params.window_px, feather_px=params.feather_px) if params.keep_window else None
        self.prior = Prior(PriorParams(default_agl_m=params.default_agl_m, ground_msl_m=params.ground_msl_m))
        self.registrar = Registrar(params, self.frames)
        self.adjuster = LiveAdjuster(params.adjust)
        self.version = 0
        self.listeners: list[Callable[[list[int]], None]] = []
        self.rescales = 0
        self._grid_trusted = params.res_m_px is not None
        self._bias_px = np.zeros(2)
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
        """The placement of every frame so far, in order (adjusted where an adjustment ran)."""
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

    def gps_px(self, f: PlacedFrame) -> tuple[float, float]:
        """A frame's GPS position in nominal global px."""
        e0, n0 = self.origin_en_m
        return (f.en_m[0] - e0) / self.res_m_px, (n0 - f.en_m[1]) / self.res_m_px

    @property
    def gps_lag_s(self) -> float:
        """The time offset between the GPS and the exposures the last adjustment found (0: none)."""
        last = self.adjuster.last
        return last.gps_lag_s if last is not None else 0.0

    def exposure_en_m(self) -> Mat:
        """Every frame's GPS position (E, N) at its exposure (:func:`gcs.imagery.gps_lag.exposure_positions`)."""
        t = [np.nan if f.tag.time_s is None else f.tag.time_s for f in self.frames]
        return exposure_positions(t, [f.en_m for f in self.frames], [f.result.centre_global_px for f in self.frames],
                                  self.res_m_px, self.gps_lag_s)

    def add(self, frame: Frame) -> FrameResult:
        """Place one frame, update the feature map, the travelling window and (when due) the adjustment.

        Parameters
        ----------
        frame : Frame
            Needs ``tag.lat_deg``/``lon_deg``; attitude and altitudes may be missing.

        Returns
        -------
        FrameResult
            Its placement (already adjusted when an adjustment ran right after it).

        Raises
        ------
        BadFrame
            The frame has no position or no pixels (the caller reports it and goes on).
        """
        if not frame.tag.has_position:
            raise BadFrame(f"{frame.name}: no position (lat/lon) to place the frame from")
        if frame.image_bgr.ndim != 3 or frame.image_bgr.shape[0] < 16 or frame.image_bgr.shape[1] < 16:
            raise BadFrame(f"{frame.name}: image must be HxWx3 and at least 16x16, got {frame.image_bgr.shape}")
        self._init_grid(frame)
        hyps = self._hypotheses(frame)
        gray = cv2.cvtColor(frame.image_bgr, cv2.COLOR_BGR2GRAY)
        feats = detect(gray, self.params.features)
        nadir_pts = apply_h(hyps[0].H_nadir, feats.pts_px) if len(feats) else np.zeros((0, 2))
        h, w = frame.image_bgr.shape[:2]
        q = Registrar.query(feats, nadir_pts, (w, h), hyps[0].en_m, frame.camera.K)
        reg, pred, err = None, hyps[0], None
        if self.frames:
            try:
                reg, pred = self._register(frame, hyps, q)
                extra = self.registrar.extra_links(reg.H, q, {lk.other for lk in reg.links})
                if extra:
                    reg = dataclasses.replace(reg, links=reg.links + tuple(extra))
            except RegFailed as exc:
                err = exc
            except Exception as exc:  # a defect in matching: never a rejection, place from GPS and say so
                logger.exception("mosaic: internal error registering %s", frame.name)
                err = RegFailed(f"internal error in registration: {type(exc).__name__}: {exc}")
        result = self._result(frame, pred, reg, err)
        self._store(frame, pred, result, reg, feats, nadir_pts, (w, h))
        idx = len(self.frames) - 1
        try:  # the frame is placed: a defect past this point must not lose it
            if self.window is not None:
                self.window.add(frame.image_bgr, result.H_raw_to_global)
            self.adjuster.after_add(self, self._apply)
        except Exception:
            logger.exception("mosaic: internal error after placing %s (window or adjustment); frame kept", frame.name)
        return self.frames[idx].result

    def adjust_now(self) -> AdjustResult | None:
        """Adjust every linked frame now (waits for a running background job first)."""
        return self.adjuster.run_now(self, self._apply)

    def restore(self, frame: Frame, result: FrameResult, *, links: list | tuple = (),
                params: npt.NDArray[np.float64] | None = None) -> FrameResult:
        """Put back a frame placed by an earlier run (resume after a crash) at its stored ``result``.

        No prediction, no registration and no adjustment: the features are detected again
        (deterministic) so later frames register against it, ``links`` (its
        :class:`~gcs.imagery.framestore.Link` values as stored) and ``params`` (its adjustment
        parameters) are kept for the next adjustment. Frames must come back in their original order.
        """
        self._init_grid(frame)
        gray = cv2.cvtColor(frame.image_bgr, cv2.COLOR_BGR2GRAY)
        feats = detect(gray, self.params.features)
        nadir_pts = apply_h(result.H_nadir, feats.pts_px) if len(feats) else np.zeros((0, 2))
        h, w = frame.image_bgr.shape[:2]
        assert self.local is not None
        e, n = self.local.to_xy(frame.tag.lon_deg, frame.tag.lat_deg)
        _, rot = local_similarity(result.H_img_to_global, w / 2.0, h / 2.0)
        yaw = (rot + 360.0) % 360.0
        registered = result.status == "registered"
        self.prior.observe_frame(frame.tag, (float(e), float(n)),
                                 image_yaw_deg=yaw if registered or not self.frames else None, track_deg=None)
        self.frames.append(PlacedFrame(result, frame.tag, frame.camera, (float(e), float(n)), (w, h), feats.pts_px,
                                       nadir_pts, feats.desc, yaw, result.agl_source in _TRUSTED_AGL, list(links),
                                       None if params is None else np.asarray(params, float)))
        if self.window is not None:
            self.window.add(frame.image_bgr, result.H_raw_to_global)
        return result

    def footprint_px(self, lat_deg: float, lon_deg: float, size_px: tuple[int, int],
                     camera_fx_px: float) -> tuple[float, float, float]:
        """Predicted nadir footprint of a frame taken at (lat, lon): centre (global px) and half
        side (px) of a centred square of the shorter side, at the current height estimate."""
        assert self.local is not None
        e, n = self.local.to_xy(lon_deg, lat_deg)
        agl = self.prior.last_agl_m or self.params.default_agl_m
        half = 0.5 * min(size_px) * agl / camera_fx_px / self.res_m_px
        e0, n0 = self.origin_en_m
        cx, cy = (float(e) - e0) / self.res_m_px + self._bias_px[0], (n0 - float(n)) / self.res_m_px + self._bias_px[1]
        return cx, cy, float(half)

    def coverage(self, lat_deg: float, lon_deg: float, size_px: tuple[int, int], camera_fx_px: float,
                 *, samples: int = 7) -> float:
        """Share of a frame's predicted footprint already covered by placed frames (0..1).

        The footprint is the nadir footprint at the current height estimate,
        any heading (a centred square of the shorter side), sampled on a
        ``samples x samples`` grid.
        """
        if not self.frames or self.local is None:
            return 0.0
        cx, cy, half = self.footprint_px(lat_deg, lon_deg, size_px, camera_fx_px)
        g = np.linspace(-half, half, samples)
        pts = np.array([(cx + a, cy + b) for a in g for b in g])
        covered = np.zeros(len(pts), bool)
        boxes = np.array([f.bbox for f in self.frames], float)  # the frames whose box holds a sample point
        inside = ((pts[None, :, 0] >= boxes[:, None, 0]) & (pts[None, :, 0] <= boxes[:, None, 2])
                  & (pts[None, :, 1] >= boxes[:, None, 1]) & (pts[None, :, 1] <= boxes[:, None, 3]))
        for k in np.flatnonzero(inside.any(1)):
            f = self.frames[k]
            near = ~covered & inside[k]
            if not near.any():
                continue
            u = apply_h(np.linalg.inv(f.result.H_raw_to_global), pts[near])
            w, h = f.size_px
            covered[np.flatnonzero(near)] = (u[:, 0] >= 0) & (u[:, 0] < w) & (u[:, 1] >= 0) & (u[:, 1] < h)
            if covered.all():
                break
        return float(covered.mean())

    def close(self) -> None:
        """Stop the background adjustment worker."""
        self.adjuster.close()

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
            agl, src = self.prior.agl(t)
            self._grid_trusted = src in _TRUSTED_AGL
            self.res_m_px = agl / math.sqrt(frame.camera.fx_px * frame.camera.fy_px)
            logger.info("mosaic: global grid EPSG:%d, %.4f m/px (first frame GSD, height %s)", self.local.epsg,
                        self.res_m_px, src)
        self.registrar.res_m_px = self.res_m_px

    def _convergence_deg(self, lon_deg: float, lat_deg: float) -> float:
        """Angle of true north clockwise from grid north at a point."""
        assert self.local is not None
        e, n = self.local.to_xy([lon_deg, lon_deg], [lat_deg, min(lat_deg + 1e-4, 90.0)])
        return math.degrees(math.atan2(float(e[1] - e[0]), float(n[1] - n[0])))

    def _predict(self, frame: Frame, yaw_deg: float | None = None, yaw_source: str = "exif",
                 track_deg: float | None = None) -> Prediction:
        """Geotag placement; ``yaw_deg`` (grid yaw) overrides the tag's yaw."""
        assert self.local is not None
        t = frame.tag
        att = t.camera_attitude_deg
        e, n = self.local.to_xy(t.lon_deg, t.lat_deg)
        if yaw_deg is None:
            # yaw tags are from true north; the grid is UTM: add the meridian convergence
            yaw_deg = (att[2] if att is not None else 0.0) + self._convergence_deg(t.lon_deg, t.lat_deg)
        k = frame.camera.K
        h_nadir = nadir_homography(k, att[0], att[1]) if att is not None else np.eye(3)
        agl, agl_src = self.prior.agl(t)
        h_raw = nadir_to_global(k, yaw_deg=yaw_deg, alt_agl_m=agl, east_m=float(e), north_m=float(n),
                                origin_en_m=self.origin_en_m, res_m_px=self.res_m_px)
        shift = np.array([[1.0, 0.0, self._bias_px[0]], [0.0, 1.0, self._bias_px[1]], [0.0, 0.0, 1.0]])
        return Prediction(h_nadir, shift @ h_raw, h_raw, (float(e), float(n)), yaw_deg % 360.0, att is not None,
                          yaw_source, agl, agl_src, track_deg)

    def _hypotheses(self, frame: Frame) -> list[Prediction]:
        """Heading hypotheses: the tag's yaw (and the previous image yaw when it differs), or the track's."""
        t = frame.tag
        assert self.local is not None and t.lon_deg is not None and t.lat_deg is not None
        conv = self._convergence_deg(t.lon_deg, t.lat_deg)
        if t.camera_attitude_deg is None:
            e, n = self.local.to_xy(t.lon_deg, t.lat_deg)
            hs, track = self.prior.headings(t, (float(e), float(n)), conv)
            preds = [self._predict(frame, h.yaw_deg, h.source, track) for h in hs]
            banked = self._banked(frame, (float(e), float(n)), track) if preds else None
            return preds[:1] + [banked] + preds[1:] if banked is not None else preds
        first = self._predict(frame)
        last = self.prior.last_image_yaw_deg
        if not self.frames or last is None or abs(wrap_deg(last - first.yaw_deg)) < 10.0:
            return [first]
        alt = self._predict(frame, last, "previous frame")
        return [alt, first] if self._prefer_image_yaw else [first, alt]

    def _banked(self, frame: Frame, en_m: tuple[float, float], track: float | None) -> Prediction | None:
        """In a turn the GPS track shows, the frame banked as the turn banks it (:func:`banked_heading`)."""
        b = banked_heading(self.prior, frame.tag, en_m, track, frame.camera.K) \
            if self.params.untagged_max_tilt_deg > 0 else None
        return None if b is None else dataclasses.replace(self._predict(frame, b[0], b[1], track), H_tilt=b[2])

    # -- registration -----------------------------------------------------------------
    def _register(self, frame: Frame, hyps: list[Prediction], q: object) -> tuple[Registration, Prediction]:
        errors: list[tuple[RegFailed, str]] = []
        for hyp in hyps:
            try:
                return self.registrar.guided(hyp, q), hyp  # type: ignore[arg-type]
            except cv2.error as exc:  # degenerate point sets: a failed registration
                errors.append((RegFailed(f"OpenCV: {str(exc).strip().splitlines()[-1]}"), hyp.yaw_source))
            except RegFailed as exc:
                errors.append((exc, hyp.yaw_source))
                if exc.measured_yaw_deg is not None and len(hyps) < 4:  # consistent matches, only the yaw tag disagrees
                    hyps.append(self._predict(frame, exc.measured_yaw_deg, "image (yaw tag off)"))
        if self.params.ungated:
            try:
                reg = self.registrar.ungated(hyps[0], q)  # type: ignore[arg-type]
                return reg, dataclasses.replace(hyps[0], yaw_source="image (ungated match)")
            except cv2.error as exc:
                errors.append((RegFailed(f"OpenCV: {str(exc).strip().splitlines()[-1]}"), "ungated"))
            except RegFailed as exc:
                errors.append((exc, "ungated"))
        best = max(errors, key=lambda e: e[0].inliers)[0]
        reason = errors[0][0].reason if len(errors) == 1 else "; ".join(f"{e.reason} (yaw from {s})" for e, s in errors)
        raise RegFailed(reason, best.inliers, best.matches, best.neighbours)

    def _result(self, frame: Frame, pred: Prediction, reg: Registration | None, err: RegFailed | None) -> FrameResult:
        cam = frame.camera
        centre = (cam.cx_px, cam.cy_px)
        if reg is not None:
            hm, status, n_in, n_m, names, method, msg = reg.H, "registered", reg.inliers, reg.n_matches, reg.neighbours, reg.method, None
        else:
            hm, status, method = pred.H_pred, "geotag", ""
            n_in, n_m, names, msg = (err.inliers, err.matches, err.neighbours, err.reason) if err else (0, 0, (), None)
            if err is not None:
                logger.info("mosaic: %s placed from its geotag: %s", frame.name, err.reason)
        c = tuple(float(v) for v in apply_h(hm, [centre])[0])
        c_pred = tuple(float(v) for v in apply_h(pred.H_pred, [centre])[0])
        return FrameResult(frame.name, status, hm, pred.H_nadir, int(n_in), int(n_m), msg, c, c_pred,  # type: ignore[arg-type]
                           names, pred.attitude_known, pred.yaw_source, method, pred.agl_m, pred.agl_source)

    # -- bookkeeping ------------------------------------------------------------------
    def _store(self, frame: Frame, pred: Prediction, res: FrameResult, reg: Registration | None, feats: object,
               nadir_pts: Mat, size: tuple[int, int]) -> None:
        # the nadir image's +x axis points along global angle `rot`, which equals the camera's grid yaw
        scale, rot = local_similarity(res.H_img_to_global, size[0] / 2.0, size[1] / 2.0)
        registered = res.status == "registered"
        if registered:
            self._prefer_image_yaw = res.yaw_source != "exif"
            c_raw = apply_h(pred.H_pred_raw, [[frame.camera.cx_px, frame.camera.cy_px]])[0]
            nadir = np.asarray(res.centre_global_px)
            pp = self.params
            tilt = None if pred.attitude_known or pp.untagged_max_tilt_deg <= 0 else fit_tilt(
                res.H_img_to_global, frame.camera.K, size[0], size[1], max_tilt_deg=pp.untagged_max_tilt_deg)
            if tilt is not None and tilt.shape <= pp.max_shape_dev and tilt.tilt_deg >= pp.untagged_banked_deg:
                # a banked frame's centre lies far off the ground under the camera, its scale is the oblique view's:
                # the GPS offset and the learnt height take the camera's own (nearer nadir the fit is mostly noise)
                nadir, (scale, _) = np.asarray(tilt.nadir_px), local_similarity(tilt.S, size[0] / 2.0, size[1] / 2.0)
            a = self.params.bias_alpha
            self._bias_px = (1 - a) * self._bias_px + a * (nadir - c_raw)
            f_px = math.sqrt(frame.camera.fx_px * frame.camera.fy_px)
            self.prior.observe_agl(frame.tag, scale * self.res_m_px * f_px)
        yaw = (rot + 360.0) % 360.0
        self.prior.observe_frame(frame.tag, pred.en_m, image_yaw_deg=yaw if registered or not self.frames else None,
                                 track_deg=pred.track_deg if registered else None)
        self.frames.append(PlacedFrame(res, frame.tag, frame.camera, pred.en_m, size, feats.pts_px, nadir_pts,  # type: ignore[attr-defined]
                                       feats.desc, yaw, pred.agl_source in _TRUSTED_AGL,  # type: ignore[attr-defined]
                                       list(reg.links) if reg is not None else []))

    # -- adjustment -------------------------------------------------------------------
    def _apply(self, job: AdjustJob) -> None:
        """Replace the transforms of the job's frames by the adjusted ones; move frames placed meanwhile."""
        res = job.result
        assert res is not None
        hs = adjusted_homographies(job)
        delta: dict[int, Mat] = {}
        for i, k in enumerate(job.index):
            f = self.frames[k]
            delta[k] = hs[i] @ np.linalg.inv(job.H_before[i])
            h_img = hs[i] @ np.linalg.inv(f.result.H_nadir)
            f.params = res.params[i].copy()
            linked = int(res.links_per_frame[i])
            att0 = job.frames[i].att0_deg
            upd = {"adjusted": True, "gps_residual_m": float(res.gps_residual_px[i] * self.res_m_px),
                   "pair_rms_px": None if math.isnan(res.pair_rms_px[i]) else float(res.pair_rms_px[i]), "links": linked,
                   "tilt_deg": (att0[0] + math.degrees(res.params[i, 4]), att0[1] + math.degrees(res.params[i, 5]))}
            if linked and f.result.status != "registered":
                upd.update(status="registered", error=None)
            elif not linked and f.result.status == "registered":
                upd.update(status="geotag", error=f"feature links rejected by the global adjustment (> "
                                                  f"{self.params.adjust.max_link_rms_px} px)")
            moved = self._moved(f.result, h_img / h_img[2, 2], **upd)
            # the adjusted camera's nadir point (what GPS measures), not the tilted image's centre
            f.set_result(dataclasses.replace(moved, centre_global_px=(float(res.params[i, 0]), float(res.params[i, 1]))))
        changed = list(job.index)
        in_job = set(job.index)
        for k in range(job.n_at_start, len(self.frames)):  # placed while the job ran: follow their reference
            f = self.frames[k]
            refs = [lk.other for lk in f.links if lk.other in delta]
            ref = refs[0] if refs else max((j for j in in_job if j < k), default=None)
            if ref is None:
                continue
            delta[k] = delta[ref]
            f.set_result(self._moved(f.result, delta[ref] @ f.result.H_img_to_global))
            changed.append(k)
        self._relearn(job)
        self.registrar.noise_px = res.sigmas[0]
        self.version += 1
        if self._maybe_rescale(job):
            changed = list(range(len(self.frames)))
        for cb in self.listeners:
            cb(sorted(set(changed)))

    def _moved(self, r: FrameResult, h_img: Mat, **upd: object) -> FrameResult:
        c = tuple(float(v) for v in apply_h(h_img @ np.linalg.inv(r.H_img_to_global), [r.centre_global_px])[0])
        return dataclasses.replace(r, H_img_to_global=h_img, centre_global_px=c, **upd)  # type: ignore[arg-type]

    def _relearn(self, job: AdjustJob) -> None:
        """Heights and the GPS-vs-mosaic offset from the adjusted frames (their scale is now pinned to GPS)."""
        res = job.result
        assert res is not None
        self.prior.reset_heights()
        recent = list(zip(job.index, res.params))[-self.prior.params.history:]
        offs = []
        for k, p in recent:
            f = self.frames[k]
            f_px = math.sqrt(f.camera.fx_px * f.camera.fy_px)
            self.prior.observe_agl(f.tag, math.exp(p[2]) * self.res_m_px * f_px)
            gx, gy = self.gps_px(f)
            offs.append((p[0] - gx, p[1] - gy))
        if offs:
            self._bias_px = np.median(np.asarray(offs), axis=0)

    def _maybe_rescale(self, job: AdjustJob) -> bool:
        """Re-scale a grid started from an assumed height once the adjustment knows the frames' scale."""
        res = job.result
        if self._grid_trusted or res is None or self.rescales >= 2 or len(self.frames) > 40 or len(job.index) < 3:
            return False
        en = np.array([self.frames[k].en_m for k in job.index])
        if float(np.max(np.ptp(en, axis=0))) < 5.0 * self.params.adjust.gps_sigma_m:
            return False
        s_med = float(np.exp(np.median(res.params[:, 2])))
        if abs(math.log(s_med)) < math.log(1.1):
            return False
        k = 1.0 / s_med
        sk = np.diag([k, k, 1.0])
        for f in self.frames:
            r = f.result
            f.set_result(dataclasses.replace(r, H_img_to_global=sk @ r.H_img_to_global,
                                             centre_global_px=(r.centre_global_px[0] * k, r.centre_global_px[1] * k),
                                             predicted_centre_px=(r.predicted_centre_px[0] * k, r.predicted_centre_px[1] * k)))
            if f.params is not None:
                f.params = f.params + np.array([0.0, 0.0, math.log(k), 0.0, 0.0, 0.0])
                f.params[:2] *= k
        self._bias_px = self._bias_px * k
        self.res_m_px *= s_med
        self.registrar.res_m_px = self.res_m_px
        self.rescales += 1
        if self.window is not None:
            self.window = TravellingWindow(self.params.window_px, feather_px=self.params.feather_px)
        logger.info("mosaic: grid re-scaled by %.3f to %.4f m/px (heights measured against GPS baselines)", k, self.res_m_px)
        return True
