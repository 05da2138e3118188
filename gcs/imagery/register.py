"""Register a new frame against the placed ones: guided by the prediction, or ungated when it is wrong.

**Guided** (:meth:`Registrar.guided`), for a prediction from the metadata:

1. *Neighbours*: placed frames whose footprints overlap the predicted one,
   ranked by overlap (frames placed from GPS only are used when nothing better
   overlaps).
2. *Coarse*: the strongest features against the best neighbours, ratio test,
   only matches landing within ``gate_m`` of the prediction, MAGSAC.
3. *Guided*: every feature looks only within ``guided_radius_px`` of where
   the coarse model puts it, in each neighbour; MAGSAC again, then a least
   squares similarity (a homography for a frame without attitude, whose tilt
   is still in it).
4. *Sanity* against the prediction (shift, scale, rotation, shape).

**Ungated** (:meth:`Registrar.ungated`), when no prediction survives: the
frame's strongest features against *all* features of its GPS-nearest placed
frames (ORB is rotation invariant and spans scales over its pyramid), ratio
test, MAGSAC homography; then the guided step from that model. Its sanity
check only asks for a plausible scale against the neighbour, a sane shape,
and a position within reach of the GPS.

Failures raise :class:`RegFailed` with the reason and the counts; the caller
places the frame from GPS.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt

from gcs.imagery.features import Features, match_guided, match_ratio
from gcs.imagery.framestore import Link, PlacedFrame
from gcs.imagery.geometry import distinct_points, fit_model, fit_tilt, local_similarity, shape_dev, wrap_deg
from gcs.imagery.nadir import apply_h
from gcs.imagery.params import MosaicParams
from gcs.imagery.predict import Prediction
from gcs.imagery.window import footprint_bbox

__all__ = ["RegFailed", "Registrar", "Registration"]

Mat = npt.NDArray[np.float64]
Box = tuple[float, float, float, float]


class RegFailed(Exception):
    """Registration failed.

    Attributes
    ----------
    reason : str
    inliers, matches : int
    neighbours : tuple of str
    measured_yaw_deg : float or None
        The image's yaw when only the rotation disagreed with the prediction.
    """

    def __init__(self, reason: str, inliers: int = 0, matches: int = 0, neighbours: tuple[str, ...] = (),
                 measured_yaw_deg: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.inliers = int(inliers)
        self.matches = int(matches)
        self.neighbours = tuple(neighbours)
        self.measured_yaw_deg = measured_yaw_deg


@dataclasses.dataclass(frozen=True)
class Registration:
    """A successful registration: nadir image -> global px, counts and the feature links to each neighbour."""

    H: Mat
    inliers: int
    n_matches: int
    neighbours: tuple[str, ...]
    links: tuple[Link, ...]
    method: str


@dataclasses.dataclass(frozen=True)
class _Query:
    """The new frame as the registrar sees it."""

    feats: Features
    nadir_pts: Mat
    size: tuple[int, int]
    en_m: tuple[float, float]
    K: Mat | None = None  # its camera matrix (the tilt of a frame without attitude is fitted with it)


class Registrar:
    """Guided and ungated registration against a list of placed frames.

    Parameters
    ----------
    params : MosaicParams
    frames : list of PlacedFrame
        The mosaic's frames (read, never modified).
    """

    def __init__(self, params: MosaicParams, frames: list[PlacedFrame]) -> None:
        self.params = params
        self.frames = frames
        self.res_m_px = 1.0
        #: Feature position noise (frame px) the global adjustment measured; widens the final fit's threshold
        #: where the flat-ground model is only approximate (parallax of trees and buildings).
        self.noise_px = 0.0

    @property
    def guided_radius_px(self) -> float:
        """Search radius of the guided step: the configured one, or 5 sigma of the measured noise."""
        return min(max(self.params.guided_radius_px, 5.0 * self.noise_px), 3.0 * self.params.guided_radius_px)

    @property
    def fine_thresh_px(self) -> float:
        """Inlier threshold of the final fit: the configured one, or 3 sigma of the measured noise."""
        return min(max(self.params.fine_thresh_px, 3.0 * self.noise_px), 3.0 * self.params.fine_thresh_px)

    @staticmethod
    def query(feats: Features, nadir_pts: Mat, size: tuple[int, int], en_m: tuple[float, float],
              K: Mat | None = None) -> _Query:
        """Bundle a new frame's features for :meth:`guided` / :meth:`ungated`."""
        return _Query(feats, nadir_pts, size, en_m, None if K is None else np.asarray(K, float))

    def _views(self, H: Mat, pred: Prediction, q: _Query) -> list[tuple[Mat, float, float, Mat]]:
        """How a registered homography may be judged, in turn: ``(H_sim, shape, shape_limit, centre_px)``.

        First ``H`` itself, its shape off a similarity (``max_shape_dev``; ``untagged_shape_dev``
        for a frame without attitude, whose tilt it still holds) and the image centre. Then, for a
        frame without attitude, the split of ``H`` into a camera tilt of at most
        ``untagged_max_tilt_deg`` (a banked turn) and a similarity
        (:func:`gcs.imagery.geometry.fit_tilt`) when the similarity fits within ``max_shape_dev``:
        that similarity (its scale is the height's, not the oblique centre's) and the ground under
        the camera, where its GPS is, rather than the oblique image centre (58 m off it at 30 deg of
        bank from 100 m). The frame passes when either passes: frames judged as before still are."""
        p = self.params
        w, h = q.size
        raw = (H, shape_dev(H, w, h), p.max_shape_dev if pred.attitude_known else p.untagged_shape_dev,
               apply_h(H, [[w / 2.0, h / 2.0]])[0])
        if pred.attitude_known or q.K is None or p.untagged_max_tilt_deg <= 0:
            return [raw]
        tilt = fit_tilt(H, q.K, w, h, max_tilt_deg=p.untagged_max_tilt_deg)
        if tilt.shape > p.max_shape_dev or tilt.tilt_deg > p.untagged_max_tilt_deg:
            return [raw]
        return [raw, (tilt.S, tilt.shape, p.max_shape_dev, np.array(tilt.nadir_px))]

    # -- neighbours -------------------------------------------------------------------
    def by_overlap(self, bbox: Box) -> list[int]:
        """Placed frames overlapping ``bbox`` (best first), registered ones preferred."""
        if not self.frames:
            return []
        b = np.array([f.bbox for f in self.frames])
        ix = np.clip(np.minimum(b[:, 2], bbox[2]) - np.maximum(b[:, 0], bbox[0]), 0, None)
        iy = np.clip(np.minimum(b[:, 3], bbox[3]) - np.maximum(b[:, 1], bbox[1]), 0, None)
        area = ix * iy
        # a frame with almost no features (water, blur) is no reference for anything
        order = [int(i) for i in np.argsort(-area, kind="stable")
                 if area[i] > 0 and len(self.frames[i].pos) >= self.params.min_inliers]
        # frames placed only from their geotag (off by the GPS error) are used when nothing better overlaps
        trusted = [i for i in order if i == 0 or self.frames[i].result.status == "registered"]
        return (trusted or order)[: self.params.max_neighbours]

    def by_gps(self, en_m: tuple[float, float], radius_m: float) -> list[int]:
        """Placed frames whose GPS position is within ``radius_m`` (nearest first), registered ones preferred."""
        if not self.frames:
            return []
        en = np.array([f.en_m for f in self.frames])
        d = np.hypot(en[:, 0] - en_m[0], en[:, 1] - en_m[1])
        order = [int(i) for i in np.argsort(d, kind="stable")
                 if d[i] <= radius_m and len(self.frames[i].pos) >= self.params.min_inliers]
        trusted = [i for i in order if i == 0 or self.frames[i].result.status == "registered"]
        rest = [i for i in order if i not in trusted]
        return (trusted + rest)[: self.params.ungated_neighbours]

    # -- matching steps ---------------------------------------------------------------
    def _coarse(self, nb: PlacedFrame, q_pred: Mat, desc: npt.NDArray[np.uint8], bbox: Box, gate_px: float,
                n_query: int | None) -> tuple[npt.NDArray[np.intp], Mat]:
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

    def _guided(self, nbrs: list[int], q_pos: Mat, desc: npt.NDArray[np.uint8]
                ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.intp], Mat]:
        """Per-neighbour radius-limited matches: (query idx, neighbour id, neighbour feature idx, global pos)."""
        src, nbk, tix = [np.zeros(0, np.intp)], [np.zeros(0, np.intp)], [np.zeros(0, np.intp)]
        dst = [np.zeros((0, 2))]
        r = self.guided_radius_px
        for k in nbrs:
            nb = self.frames[k]
            bx0, by0, bx1, by1 = nb.bbox
            q_in = np.flatnonzero((q_pos[:, 0] > bx0 - r) & (q_pos[:, 0] < bx1 + r)
                                  & (q_pos[:, 1] > by0 - r) & (q_pos[:, 1] < by1 + r))
            qi, ti = match_guided(q_pos[q_in], desc[q_in], nb.pos, nb.desc, radius_px=r, tree=nb.tree)
            src.append(q_in[qi])
            nbk.append(np.full(len(qi), k, np.intp))
            tix.append(ti)
            dst.append(nb.pos[ti])
        return np.concatenate(src), np.concatenate(nbk), np.concatenate(tix), np.concatenate(dst)

    def _refine(self, q: _Query, h_coarse: Mat, model: str, names_of: list[int]) -> tuple[Mat, npt.NDArray[np.bool_], tuple, list[int]]:
        """Guided matches around ``h_coarse`` in every overlapping neighbour, then the final fit."""
        bbox = footprint_bbox(h_coarse, *q.size)
        nbrs = self.by_overlap(bbox) or names_of
        qg, nbk, tix, dg = self._guided(nbrs, apply_h(h_coarse, q.nadir_pts), q.feats.desc)
        h_f, inl = fit_model(q.nadir_pts[qg], dg, self.fine_thresh_px, model)
        return h_f, inl, (qg, nbk, tix), nbrs

    @staticmethod
    def _links(qg: npt.NDArray[np.intp], nbk: npt.NDArray[np.intp], tix: npt.NDArray[np.intp],
               inl: npt.NDArray[np.bool_]) -> tuple[Link, ...]:
        out = []
        for k in np.unique(nbk[inl]):
            m = inl & (nbk == k)
            out.append(Link(int(k), qg[m].copy(), tix[m].copy()))
        return tuple(out)

    def _names(self, idx: list[int]) -> tuple[str, ...]:
        return tuple(self.frames[i].name for i in idx)

    # -- guided -----------------------------------------------------------------------
    def guided(self, pred: Prediction, q: _Query) -> Registration:
        """Register around the prediction (see the module docstring); raises :class:`RegFailed`."""
        p = self.params
        h_tilt = pred.H_tilt
        h_exp = pred.H_pred if h_tilt is None else pred.H_pred @ h_tilt  # where the frame's pixels should land
        bbox = footprint_bbox(h_exp, *q.size)
        gate_px = p.gate_m / self.res_m_px * (1.0 if pred.attitude_known else 2.0)
        nbrs = self.by_overlap((bbox[0] - gate_px, bbox[1] - gate_px, bbox[2] + gate_px, bbox[3] + gate_px))
        names = self._names(nbrs)
        if not nbrs:
            raise RegFailed("no placed frame overlaps the predicted footprint", 0, 0, names)
        if len(q.feats) < p.min_inliers:
            raise RegFailed(f"only {len(q.feats)} features detected (blank, blurred or water?)", 0, 0, names)
        q_pred = apply_h(h_exp, q.nadir_pts)
        src = q.nadir_pts if h_tilt is None else apply_h(h_tilt, q.nadir_pts)  # the coarse similarity's side
        h_c, inl, qi, dst = None, np.zeros(0, bool), np.zeros(0, np.intp), np.zeros((0, 2))
        need = max(8, p.min_inliers // 2)
        # the strongest features against the best-overlapping neighbour; then all of them; then the next neighbour;
        # a frame without attitude first within the tagged gate (a wide gate spoils the ratio test), then wider
        gates = (gate_px,) if pred.attitude_known else (0.5 * gate_px, gate_px)
        for g, k, n_query in [(g, k, n) for g in gates for k in nbrs[:2] for n in (p.coarse_features, None)]:
            qi, dst = self._coarse(self.frames[k], q_pred, q.feats.desc, bbox, g, n_query)
            h_c, inl = fit_model(src[qi], dst, p.coarse_thresh_px, p.model)
            if h_c is not None and distinct_points(dst[inl]) >= need:
                break
        if h_c is None or distinct_points(dst[inl]) < need:
            raise RegFailed(f"coarse match: {int(inl.sum())} inliers of {len(qi)} ratio-test matches",
                            int(inl.sum()), len(qi), names)
        if h_tilt is not None:
            h_c = h_c @ h_tilt
        # without attitude the frame's tilt is still in it: let a homography take it up
        model = p.model if pred.attitude_known else "homography"
        h_f, inl_f, (qg, nbk, tix), nbrs = self._refine(q, h_c, model, nbrs)
        names = self._names(nbrs)
        n_in = int(inl_f.sum())
        if h_f is None or n_in < p.min_inliers:
            raise RegFailed(f"guided match: {n_in} inliers of {len(qg)} (need {p.min_inliers})", n_in, len(qg), names)
        self._sanity(h_f, pred, q, n_in, len(qg), names)
        return Registration(h_f, n_in, len(qg), names, self._links(qg, nbk, tix, inl_f), "guided")

    def _sanity(self, H: Mat, pred: Prediction, q: _Query, n_in: int, n_m: int, names: tuple[str, ...]) -> None:
        first: tuple[list[str], float, bool] | None = None
        for view in self._views(H, pred, q):
            problems, r_reg, rot_only = self._problems(view, pred, q)
            if not problems:
                return
            first = first or (problems, r_reg, rot_only)
        assert first is not None
        problems, r_reg, rot_only = first
        raise RegFailed("homography rejected: " + "; ".join(problems), n_in, n_m, names,
                        (r_reg + 360.0) % 360.0 if rot_only and len(problems) == 1 else None)

    def _problems(self, view: tuple[Mat, float, float, Mat], pred: Prediction,
                  q: _Query) -> tuple[list[str], float, bool]:
        """What is wrong with one view of a guided registration against the prediction (shift, scale,
        rotation, shape), its rotation, and whether the rotation alone is."""
        p = self.params
        w, h = q.size
        cx, cy = w / 2.0, h / 2.0
        h_sim, dev, dev_limit, c_reg = view
        c_pred = apply_h(pred.H_pred, [[cx, cy]])[0]
        shift_m = float(np.linalg.norm(c_reg - c_pred)) * self.res_m_px
        s_reg, r_reg = local_similarity(h_sim, cx, cy)
        s_pred, r_pred = local_similarity(pred.H_pred, cx, cy)
        dr = wrap_deg(r_reg - r_pred)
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
        if dev > dev_limit:
            problems.append(f"shape {dev:.3f} off a similarity (skew/perspective)")
        return problems, r_reg, rot_only

    # -- loop closure -----------------------------------------------------------------
    def extra_links(self, H: Mat, q: _Query, linked: set[int]) -> list[Link]:
        """Links to overlapping frames the guided step did not link (across flight lines, after drift).

        The frame's features in the overlap are ratio-test matched against the
        neighbour's, kept within ``link_gate_m`` of where the current placement
        puts them, and fitted by a MAGSAC homography; each neighbour with
        enough inliers gives a link for the global adjustment, which then pulls
        the drifted strips together.
        """
        p = self.params
        w, h = q.size
        h_raw = np.asarray(H, float)
        bbox = footprint_bbox(h_raw, w, h)
        area = max(1.0, (bbox[2] - bbox[0]) * (bbox[3] - bbox[1]))
        gate = p.link_gate_m / self.res_m_px
        q_glob = apply_h(h_raw, q.nadir_pts)
        out: list[Link] = []
        b = np.array([f.bbox for f in self.frames]) if self.frames else np.zeros((0, 4))
        ix = np.clip(np.minimum(b[:, 2], bbox[2]) - np.maximum(b[:, 0], bbox[0]), 0, None)
        iy = np.clip(np.minimum(b[:, 3], bbox[3]) - np.maximum(b[:, 1], bbox[1]), 0, None)
        frac = ix * iy / area
        for k in [int(i) for i in np.argsort(-frac, kind="stable")]:
            if len(out) >= p.max_extra_links or frac[k] < p.min_link_overlap:
                break
            nb = self.frames[k]
            if k in linked or len(nb.pos) < p.min_inliers:
                continue
            bx0, by0, bx1, by1 = nb.bbox
            qi_all = np.flatnonzero((q_glob[:, 0] > bx0) & (q_glob[:, 0] < bx1) & (q_glob[:, 1] > by0) & (q_glob[:, 1] < by1))
            ti_all = np.flatnonzero((nb.pos[:, 0] > bbox[0]) & (nb.pos[:, 0] < bbox[2])
                                    & (nb.pos[:, 1] > bbox[1]) & (nb.pos[:, 1] < bbox[3]))
            qi, ti = match_ratio(q.feats.desc[qi_all], nb.desc[ti_all], ratio=p.coarse_ratio)
            qi, ti = qi_all[qi], ti_all[ti]
            near = np.linalg.norm(q_glob[qi] - nb.pos[ti], axis=1) < gate
            qi, ti = qi[near], ti[near]
            hm, inl = fit_model(q.nadir_pts[qi], nb.pos[ti], p.coarse_thresh_px, "homography")
            if hm is None or int(inl.sum()) < p.min_inliers or distinct_points(nb.pos[ti[inl]]) < p.min_inliers // 2:
                continue
            out.append(Link(k, qi[inl].copy(), ti[inl].copy()))
        return out

    # -- ungated ----------------------------------------------------------------------
    def ungated(self, pred: Prediction, q: _Query) -> Registration:
        """Rotation- and scale-tolerant match on the GPS-nearest frames; raises :class:`RegFailed`."""
        p = self.params
        if len(q.feats) < p.min_inliers:
            raise RegFailed(f"only {len(q.feats)} features detected (blank, blurred or water?)")
        w, h = q.size
        fp_m = math.sqrt(abs(np.linalg.det(pred.H_pred_raw[:2, :2])) * w * h) * self.res_m_px
        nbrs = self.by_gps(q.en_m, 1.5 * fp_m + p.max_shift_m)
        names = self._names(nbrs)
        if not nbrs:
            raise RegFailed(f"no placed frame within {1.5 * fp_m + p.max_shift_m:.0f} m by GPS")
        qs = np.arange(min(len(q.feats), p.ungated_features))
        last = RegFailed("ungated match: no neighbour tried", 0, 0, names)
        for k in nbrs:
            nb = self.frames[k]
            qi, ti = match_ratio(q.feats.desc[qs], nb.desc, ratio=p.ungated_ratio)
            h_c, inl = fit_model(q.nadir_pts[qs[qi]], nb.pos[ti], p.ungated_thresh_px, "homography")
            n_in = int(inl.sum())
            if h_c is None or n_in < p.ungated_min_inliers or distinct_points(nb.pos[ti[inl]]) < p.ungated_min_inliers // 2:
                last = RegFailed(f"ungated match: {n_in} inliers of {len(qi)} ratio-test matches with {nb.name}",
                                 n_in, len(qi), names)
                continue
            try:
                self._sanity_ungated(h_c, pred, q, nb, n_in, len(qi), names)
            except RegFailed as exc:
                last = exc
                continue
            model = p.model if pred.attitude_known else "homography"
            h_f, inl_f, (qg, nbk, tix), nb_used = self._refine(q, h_c, model, [k])
            n_f = int(inl_f.sum())
            if h_f is None or n_f < p.min_inliers:
                last = RegFailed(f"ungated match, guided step: {n_f} inliers of {len(qg)}", n_f, len(qg), names)
                continue
            names_f = self._names(nb_used)
            self._sanity_ungated(h_f, pred, q, nb, n_f, len(qg), names_f)
            return Registration(h_f, n_f, len(qg), names_f, self._links(qg, nbk, tix, inl_f), "ungated")
        raise last

    def _sanity_ungated(self, H: Mat, pred: Prediction, q: _Query, nb: PlacedFrame, n_in: int, n_m: int,
                        names: tuple[str, ...]) -> None:
        first: list[str] | None = None
        for view in self._views(H, pred, q):
            problems = self._problems_ungated(H, view, pred, q, nb)
            if not problems:
                return
            first = first or problems
        raise RegFailed(f"ungated match with {nb.name} rejected: " + "; ".join(first or []), n_in, n_m, names)

    def _problems_ungated(self, H: Mat, view: tuple[Mat, float, float, Mat], pred: Prediction, q: _Query,
                          nb: PlacedFrame) -> list[str]:
        p = self.params
        w, h = q.size
        cx, cy = w / 2.0, h / 2.0
        a = H[:2, :2] - np.outer(H[:2, 2], H[2, :2])  # Jacobian at the origin, sign of the orientation
        h_sim, dev, dev_limit, c_reg = view
        s_reg, _ = local_similarity(h_sim, cx, cy)
        nw, nh = nb.size_px
        s_nb, _ = local_similarity(nb.result.H_img_to_global, nw / 2.0, nh / 2.0)
        problems = []
        if np.linalg.det(a) <= 0 or not np.all(np.isfinite(H)):
            problems.append("mirrored or degenerate")
        # footprint size against the neighbour's (frames of another pixel size compare by ground size)
        ratio = (s_reg * math.sqrt(w * h)) / (s_nb * math.sqrt(nw * nh)) if s_nb > 0 else float("inf")
        if not (1.0 / p.ungated_max_scale_ratio <= ratio <= p.ungated_max_scale_ratio):
            problems.append(f"scale {ratio:.2f}x the neighbour's")
        if dev > dev_limit:
            problems.append(f"shape {dev:.3f} off a similarity (skew/perspective)")
        c_pred = apply_h(pred.H_pred, [[cx, cy]])[0]
        shift_m = float(np.linalg.norm(c_reg - c_pred)) * self.res_m_px
        fp_m = math.sqrt(w * h) * s_reg * self.res_m_px
        if shift_m > p.max_shift_m + 0.75 * fp_m:
            problems.append(f"shift {shift_m:.1f} m from the geotag > {p.max_shift_m + 0.75 * fp_m:.0f} m")
        return problems
