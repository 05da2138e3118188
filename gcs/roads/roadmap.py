"""The global road map: per-frame road masks fused in the mosaic's global pixel frame.

Each frame's detection is warped into global mosaic pixels with the frame's
``H_img_to_global`` and added as log-odds evidence (``l_road`` where the frame
sees connected road, ``l_free`` elsewhere in its footprint), clamped to
``[l_min, l_max]``. Overlapping frames therefore vote instead of the last one
overwriting the others, and the map is updated incrementally, frame by frame.
The evidence lives in square tiles created on demand, so the global frame may
grow in any direction (negative coordinates included).

Seeds for a frame: the caller's (e.g. the rover start projected into the frame)
plus confident road pixels already in the map, projected back into the frame
(the thesis's "tracking road points between sequential images").

``canvas`` (the mosaic raster's placement in global pixels) may be given as
``(raster, (x0, y0))`` (what ``Mosaicker.canvas`` returns), a tuple
``(x0, y0, width, height)``, a dict with those keys, or any object with
``x0``/``y0``/``width``/``height`` attributes, or ``offset`` (x0, y0) plus
``shape`` (h, w[, c]) or ``size`` (w, h).
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from gcs.geo.georef import GeoReference
from gcs.roads.canvas import canvas_box
from gcs.roads.classifier import RoadModel
from gcs.roads.detect import DetectParams, RoadDetector, RoadResult, RoadStatus, as_bgr
from gcs.roads.passability import ModelEnsemble, PassabilityMap, PassabilityParams
from gcs.roads.outputs import FrozenRoads
from gcs.roads.routable import RoutableInputs, routable_layers

logger = logging.getLogger(__name__)

__all__ = ["FrameRoads", "FrozenRoads", "RoadMapParams", "RoadMapper", "RoutableInputs", "canvas_box", "routable_layers"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class RoadMapParams:
    """Fusion knobs.

    Attributes
    ----------
    detect : DetectParams
        Per-frame detector.
    l_road, l_free : float
        Log-odds added where a frame sees road / no road (inside its footprint).
    l_min, l_max : float
        Clamp of the accumulated log-odds.
    road_logodds : float
        A global pixel is passable road when its log-odds exceed this.
    border_px : int
        Frame border (input pixels) that gives no evidence (lens and warp edges).
    tile_px : int
        Side of the storage tiles.
    map_seed_logodds : float
        Map pixels above this log-odds are projected into new frames as seeds.
    max_map_seeds : int
        At most this many map seeds per frame (evenly subsampled).
    unseeded_min_area_frac : float
        ``"default"`` mode, frame without any seed: keep components covering at least
        this share of the frame (``inf``: skip such frames).
    graded_evidence : bool
        ``"default"`` mode: a connected road pixel adds ``l_road * clip(2 p - 1, -0.5, 1)``
        (its classifier confidence) instead of the full ``l_road``, so doubtful pixels
        (debris on a road) are outvoted by the frames that see no road there.
    """

    detect: DetectParams = dataclasses.field(default_factory=DetectParams)
    l_road: float = 0.85
    l_free: float = -0.85
    l_min: float = -4.0
    l_max: float = 4.0
    road_logodds: float = 0.0
    border_px: int = 4
    tile_px: int = 512
    map_seed_logodds: float = 0.5
    max_map_seeds: int = 64
    unseeded_min_area_frac: float = 0.02
    graded_evidence: bool = True


@dataclasses.dataclass(frozen=True)
class FrameRoads:
    """One frame's contribution to the map.

    Attributes
    ----------
    index : int
        Running frame number (0-based).
    status : RoadStatus
    result : RoadResult
        The detection in frame pixels (``mask`` (H, W) bool).
    bbox_global : tuple of int
        ``(x0, y0, x1, y1)`` footprint bounds in global pixels (x1/y1 exclusive).
    seeds_given, seeds_from_map : int
        Seeds from the caller inside the frame, and projected from the map.
    road_px : int
        Road pixels of the frame mask.
    """

    index: int
    status: RoadStatus
    result: RoadResult
    bbox_global: tuple[int, int, int, int]
    seeds_given: int
    seeds_from_map: int
    road_px: int


class RoadMapper:
    """Incremental, evidence-fused road map in global mosaic pixels.

    Parameters
    ----------
    params : RoadMapParams
    rng : numpy.random.Generator or int
        Seed of the detector's k-means.
    model : RoadModel, optional
        Classifier for the ``"default"`` detector.

    Examples
    --------
    >>> img = np.full((60, 80, 3), 200, np.uint8); img[25:35, :] = 60
    >>> rm = RoadMapper(RoadMapParams(detect=DetectParams(mode="kmeans")))
    >>> fr = rm.add_frame(img, np.eye(3), seeds_px=[(40, 30)])
    >>> fr.status.value, bool(rm.raster((0, 0, 80, 60))[30, 40]), bool(rm.raster((0, 0, 80, 60))[5, 40])
    ('ok', True, False)
    """

    def __init__(
        self, params: RoadMapParams | None = None, *, rng: np.random.Generator | int = 0, model: RoadModel | None = None,
        passability: PassabilityParams | None = None, passability_model: RoadModel | ModelEnsemble | None | bool = None,
    ) -> None:
        self.params = params or RoadMapParams()
        self._pass_params = passability
        self._pass_model = passability_model
        #: Passability of the prior stretches (set with the prior network, see :meth:`set_prior_px`).
        self.passability: PassabilityMap | None = None
        self._detector = RoadDetector(self.params.detect, rng=rng, model=model)
        self._logodds: dict[tuple[int, int], npt.NDArray[np.float32]] = {}
        self._seen: dict[tuple[int, int], npt.NDArray[np.uint16]] = {}
        self._frames: list[FrameRoads] = []
        self._prior_px: list[tuple[npt.NDArray[np.float64], float]] = []
        self._prior_box = np.zeros((0, 4))  # each prior line's global bounding box, widened by its width
        self._prior_gsd_m = 1.0

    @property
    def frames(self) -> tuple[FrameRoads, ...]:
        """Every frame added so far."""
        return tuple(self._frames)

    @property
    def detector(self) -> RoadDetector:
        """The per-frame detector."""
        return self._detector

    def wants_views(self, cx_px: float, cy_px: float, half_px: float) -> bool:
        """Whether a frame over this square (global px) could still settle a prior stretch: one
        whose passability is unknown and that few frames have seen (the imagery stage does not
        shed such a frame as redundant)."""
        return self.passability is not None and self.passability.wants_views(cx_px, cy_px, half_px)

    def seen_share(self, H_img_to_global: npt.ArrayLike, w: int, h: int, min_views: int, *, n: int = 8) -> float:
        """Share of a ``w`` x ``h`` frame's footprint (``H_img_to_global``) that at least ``min_views``
        frames with road detection have seen: an ``n`` x ``n`` grid of points over the frame, each
        looked up in the map's view counts."""
        if not self._seen or w <= 0 or h <= 0:
            return 0.0
        u, v = np.meshgrid((np.arange(n) + 0.5) * w / n, (np.arange(n) + 0.5) * h / n)
        q = np.asarray(H_img_to_global, float) @ np.vstack([u.ravel(), v.ravel(), np.ones(u.size)])
        if np.any(q[2] <= 0):
            return 0.0
        gx, gy = np.floor(q[0] / q[2]).astype(np.int64), np.floor(q[1] / q[2]).astype(np.int64)
        t = self.params.tile_px
        views = np.zeros(gx.size, np.int64)
        for k, (x, y) in enumerate(zip(gx.tolist(), gy.tolist())):
            tile = self._seen.get((x // t, y // t))
            if tile is not None:
                views[k] = tile[y - (y // t) * t, x - (x // t) * t]
        return float(np.mean(views >= min_views))

    def set_prior_px(self, lines_px: Sequence[tuple[npt.ArrayLike, float]], gsd_m: float) -> None:
        """Prior road centrelines in global pixels with their widths (m); used as prior masks per frame."""
        self._prior_px = [(np.asarray(xy, float).reshape(-1, 2), float(wm)) for xy, wm in lines_px]
        self._prior_gsd_m = float(gsd_m)
        pad = [wm / self._prior_gsd_m + 2.0 for _, wm in self._prior_px]
        self._prior_box = np.array([[*(xy.min(0) - d), *(xy.max(0) + d)] if len(xy) else [np.inf, np.inf, -np.inf, -np.inf]
                                    for (xy, _), d in zip(self._prior_px, pad)], float).reshape(-1, 4)
        self.passability = PassabilityMap(self._prior_px, self._prior_gsd_m, self._pass_params,
                                          model=self._pass_model) if self._prior_px else None

    # -- storage --------------------------------------------------------------------------
    def bounds(self) -> tuple[int, int, int, int] | None:
        """``(x0, y0, x1, y1)`` of all observed global pixels (tile-aligned), or ``None``."""
        if not self._seen:
            return None
        t = self.params.tile_px
        keys = np.array(list(self._seen))
        return (int(keys[:, 0].min() * t), int(keys[:, 1].min() * t),
                int((keys[:, 0].max() + 1) * t), int((keys[:, 1].max() + 1) * t))

    def _add_region(self, x0: int, y0: int, ev: npt.NDArray[np.float32], valid: npt.NDArray[np.bool_]) -> None:
        t = self.params.tile_px
        h, w = ev.shape
        for ty in range(y0 // t, (y0 + h - 1) // t + 1):
            for tx in range(x0 // t, (x0 + w - 1) // t + 1):
                gx0, gy0 = max(x0, tx * t), max(y0, ty * t)
                gx1, gy1 = min(x0 + w, (tx + 1) * t), min(y0 + h, (ty + 1) * t)
                sub_v = valid[gy0 - y0 : gy1 - y0, gx0 - x0 : gx1 - x0]
                if not sub_v.any():
                    continue
                lo = self._logodds.setdefault((tx, ty), np.zeros((t, t), np.float32))
                se = self._seen.setdefault((tx, ty), np.zeros((t, t), np.uint16))
                sl = (slice(gy0 - ty * t, gy1 - ty * t), slice(gx0 - tx * t, gx1 - tx * t))
                sub_e = ev[gy0 - y0 : gy1 - y0, gx0 - x0 : gx1 - x0]
                tile = lo[sl]
                tile[sub_v] = np.clip(tile[sub_v] + sub_e[sub_v], self.params.l_min, self.params.l_max)
                se[sl][sub_v] += 1

    def _window(self, x0: int, y0: int, w: int, h: int, store: dict, dtype: Any) -> npt.NDArray[Any]:
        t = self.params.tile_px
        out = np.zeros((h, w), dtype)
        if w <= 0 or h <= 0:
            return out
        for ty in range(y0 // t, (y0 + h - 1) // t + 1):
            for tx in range(x0 // t, (x0 + w - 1) // t + 1):
                tile = store.get((tx, ty))
                if tile is None:
                    continue
                gx0, gy0 = max(x0, tx * t), max(y0, ty * t)
                gx1, gy1 = min(x0 + w, (tx + 1) * t), min(y0 + h, (ty + 1) * t)
                out[gy0 - y0 : gy1 - y0, gx0 - x0 : gx1 - x0] = tile[gy0 - ty * t : gy1 - ty * t, gx0 - tx * t : gx1 - tx * t]
        return out

    def logodds(self, canvas: Any) -> npt.NDArray[np.float32]:
        """Fused road log-odds over the canvas (0 where never observed)."""
        x0, y0, w, h = canvas_box(canvas)
        return self._window(x0, y0, w, h, self._logodds, np.float32)

    def seen(self, canvas: Any) -> npt.NDArray[np.uint16]:
        """How many frames observed each canvas pixel."""
        x0, y0, w, h = canvas_box(canvas)
        return self._window(x0, y0, w, h, self._seen, np.uint16)

    def raster(self, canvas: Any) -> npt.NDArray[np.bool_]:
        """The detector's fused road raster aligned with the mosaic raster described by ``canvas``."""
        return self.logodds(canvas) > self.params.road_logodds

    def routable(self, canvas: Any) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """``(road, known)`` for the rover over ``canvas``: the prior stretches by their passability
        (:func:`gcs.roads.routable.routing_layers`) plus detected roads off the prior network; without
        a prior network (or stretch model) the detector's raster and the seen pixels."""
        return routable_layers(self.routable_inputs(canvas))

    def routable_inputs(self, canvas: Any) -> RoutableInputs:
        """What :meth:`routable` draws from, copied: the map as it is now. Cheap (array copies);
        :func:`routable_layers` then does the drawing, which may run while frames are added."""
        from gcs.roads.routable import StretchStates

        seen = self.seen(canvas)
        pm = self.passability
        states = StretchStates.of(pm) if pm is not None and pm.model is not None else None
        return RoutableInputs(self.raster(canvas), seen, canvas_box(canvas), states)

    def frozen(self, canvas: Any) -> FrozenRoads:
        """The map over ``canvas`` as it is now, copied, for :func:`gcs.roads.outputs.write_road_outputs`
        to draw while frames go on being added (the caller holds its lock only for this)."""
        inputs = self.routable_inputs(canvas)
        pm = self.passability
        return FrozenRoads(tuple(self._frames), None if pm is None else pm.copy(), canvas_box(canvas), inputs)

    # -- frames ---------------------------------------------------------------------------
    def _map_seeds(self, h_g2i: npt.NDArray[np.float64], bbox: tuple[int, int, int, int], w: int, h: int) -> list[tuple[float, float]]:
        x0, y0, x1, y1 = bbox
        lo = self._window(x0, y0, x1 - x0, y1 - y0, self._logodds, np.float32)
        ys, xs = np.nonzero(lo > self.params.map_seed_logodds)
        if xs.size == 0:
            return []
        pts = np.stack([xs + x0, ys + y0, np.ones_like(xs)], 0).astype(float)
        q = h_g2i @ pts
        u, v = q[0] / q[2], q[1] / q[2]
        b = self.params.border_px + 2
        ok = (u >= b) & (u < w - b) & (v >= b) & (v < h - b)
        u, v = u[ok], v[ok]
        if u.size > self.params.max_map_seeds:
            idx = np.linspace(0, u.size - 1, self.params.max_map_seeds).astype(int)
            u, v = u[idx], v[idx]
        return list(zip(u.tolist(), v.tolist()))

    def _prior_mask(self, h_g2i: npt.NDArray[np.float64], w: int, h: int,
                    bbox: tuple[int, int, int, int] | None = None) -> npt.NDArray[np.bool_] | None:
        """The prior roads drawn in the frame at their widths. ``bbox``: the frame's footprint in global
        px (its corners in front of the camera); only the lines whose widened box meets it are drawn,
        the others cannot reach into the frame."""
        if not self._prior_px:
            return None
        m = np.zeros((h, w), np.uint8)
        scale = abs(np.linalg.det(h_g2i[:2, :2])) ** 0.5
        lim = 4.0 * max(w, h)
        lines: Sequence[tuple[npt.NDArray[np.float64], float]] = self._prior_px
        if bbox is not None:
            b = self._prior_box
            near = (b[:, 0] <= bbox[2]) & (b[:, 2] >= bbox[0]) & (b[:, 1] <= bbox[3]) & (b[:, 3] >= bbox[1])
            lines = [self._prior_px[i] for i in np.flatnonzero(near)]
        for xy, width_m in lines:
            q = h_g2i @ np.vstack([xy.T, np.ones(len(xy))])
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = np.stack([q[0] / q[2], q[1] / q[2]], -1)
            ok = np.all(np.isfinite(uv), axis=1) & (q[2] > 0) & np.all(np.abs(uv) < lim, axis=1)
            if ok.sum() < 2:  # behind the camera or far outside the frame
                continue
            pts = np.round(uv[ok]).astype(np.int32)
            th = int(np.clip(round(width_m / self._prior_gsd_m * scale), 1, 255))
            cv2.polylines(m, [pts.reshape(-1, 1, 2)], False, 1, thickness=th)
        return m.astype(bool) if m.any() else None

    def _detect(self, img: npt.NDArray[np.uint8], seeds: list[tuple[float, float]], prior: npt.NDArray[np.bool_] | None) -> RoadResult:
        res = self._detector.detect(img, seeds, prior_mask=prior)
        p = self.params
        if res.status is RoadStatus.NO_SEED and p.detect.mode == "default" and np.isfinite(p.unseeded_min_area_frac):
            unseeded = dataclasses.replace(p.detect, prior_keep_overlap=float("inf"))
            # no seed anywhere: keep the large confident components instead
            det = RoadDetector(unseeded, model=self._detector._model)
            h, w = img.shape[:2]
            full = det.detect(img, [(x, y) for x in range(4, w, max(4, w // 24)) for y in range(4, h, max(4, h // 18))])
            if full.ok:
                n, lab, stats, _ = cv2.connectedComponentsWithStats(full.mask.astype(np.uint8), connectivity=8)
                big = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= p.unseeded_min_area_frac * h * w)
                mask = np.isin(lab, big[big > 0])
                if mask.any():
                    return dataclasses.replace(full, mask=mask, status=RoadStatus.OK, message="unseeded: large components")
        return res

    def add_frame(
        self, image_bgr: npt.ArrayLike, H_img_to_global: npt.ArrayLike, *, seeds_px: Sequence[tuple[float, float]] = ()
    ) -> FrameRoads:
        """Detect the roads of one frame and fuse them into the map.

        Parameters
        ----------
        image_bgr : array (H, W, 3) uint8
            The (nadir-corrected) frame the mosaic registered.
        H_img_to_global : array (3, 3)
            Frame pixels -> global mosaic pixels.
        seeds_px : sequence of (x, y)
            Known road pixels in *frame* coordinates (e.g. the rover start).

        Returns
        -------
        FrameRoads
        """
        img = as_bgr(image_bgr)
        hmat = np.asarray(H_img_to_global, float)
        if hmat.shape != (3, 3) or not np.all(np.isfinite(hmat)) or abs(np.linalg.det(hmat)) < 1e-12:
            raise ValueError(f"H_img_to_global must be a finite invertible 3x3 matrix, got {hmat!r}")
        h, w = img.shape[:2]
        h_g2i = np.linalg.inv(hmat)
        corners = np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], float).T
        c = hmat @ corners
        cx, cy = c[0] / c[2], c[1] / c[2]
        bbox = (int(np.floor(cx.min())), int(np.floor(cy.min())), int(np.ceil(cx.max())) + 1, int(np.ceil(cy.max())) + 1)
        given = [(float(x), float(y)) for x, y in seeds_px if 0 <= x < w and 0 <= y < h]
        from_map = self._map_seeds(h_g2i, bbox, w, h) if h * w else []
        in_front = bool(np.all(c[2] > 0))  # the footprint is the corners' box (else draw every line)
        prior = self._prior_mask(h_g2i, w, h, bbox if in_front else None) if h * w else None
        res = self._detect(img, given + from_map, prior)
        if res.status in (RoadStatus.OK, RoadStatus.NO_ROAD_AT_SEED) and h * w:
            self._fuse(res.mask, res.prob, hmat, bbox)
        if self.passability is not None and res.prob is not None and h * w:
            try:
                self.passability.add_frame(img, res.prob, h_g2i)
            except Exception:  # a passability defect must not lose the frame's road evidence
                logger.exception("passability failed on frame %d", len(self._frames))
        fr = FrameRoads(len(self._frames), res.status, res, bbox, len(given), len(from_map), int(res.mask.sum()))
        self._frames.append(fr)
        logger.debug("frame %d: %s, %d road px, seeds %d+%d", fr.index, fr.status.value, fr.road_px, len(given), len(from_map))
        return fr

    def _fuse(
        self, mask: npt.NDArray[np.bool_], prob: npt.NDArray[np.float32] | None, hmat: npt.NDArray[np.float64],
        bbox: tuple[int, int, int, int],
    ) -> None:
        p = self.params
        h, w = mask.shape
        x0, y0, x1, y1 = bbox
        shift = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1]], float) @ hmat
        if prob is not None and p.graded_evidence:
            # connected road pixels vote by confidence: l_road * clip(2p - 1, -0.5, 1)
            road_ev = np.float32(p.l_road) * np.clip(2.0 * prob - 1.0, -0.5, 1.0)
            ev = np.where(mask, road_ev, np.float32(p.l_free)).astype(np.float32)
        else:
            ev = np.where(mask, np.float32(p.l_road), np.float32(p.l_free)).astype(np.float32)
        valid = np.zeros((h, w), np.uint8)
        b = min(p.border_px, (min(h, w) - 1) // 2)
        valid[b : h - b, b : w - b] = 1
        size = (x1 - x0, y1 - y0)
        ev_g = cv2.warpPerspective(ev, shift, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
        va_g = cv2.warpPerspective(valid, shift, size, flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT).astype(bool)
        self._add_region(x0, y0, ev_g, va_g)

    # -- outputs --------------------------------------------------------------------------
    def write_outputs(
        self,
        out_dir: str | pathlib.Path,
        canvas: Any,
        georef: GeoReference,
        mosaic_bgr: npt.ArrayLike | None = None,
        *,
        prior_geojson: dict[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Write ``roads.png``, ``roads.tif``, ``roads.geojson``, ``roads_overlay.png``; return stats.

        Parameters
        ----------
        out_dir : path
        canvas : see module docstring
            The mosaic raster's placement in global pixels.
        georef : GeoReference
            Of the mosaic raster (``roads.*`` share it pixel for pixel).
        mosaic_bgr : array (H, W, 3), optional
            The mosaic, for the overlay (grey background without it).
        prior_geojson : dict, optional
            Prior road network (lon/lat LineStrings, ``width_m``) for the coverage stats.

        Returns
        -------
        dict
            ``frames``, ``frames_ok``, ``road_px``, ``road_area_m2``, ``centreline_km``,
            ``n_centrelines``, ``n_polygons`` and, with a prior, ``prior_km``, ``seen_km``,
            ``passable_km``, ``blocked_km``; plus ``files``.
        """
        from gcs.roads import outputs

        return outputs.write_road_outputs(self, out_dir, canvas, georef, mosaic_bgr, prior_geojson=prior_geojson)

