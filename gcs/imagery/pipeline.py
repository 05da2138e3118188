"""The per-frame path shared by ``gcs mosaic`` and the live daemon.

:class:`MosaicPipeline` takes a file's bytes (and optionally the matching
CAMERA_FEEDBACK event), parses the geotag, decodes and (optionally) downscales
the image, places it with :class:`gcs.imagery.mosaic.Mosaicker` and, when a
road mapper is attached, feeds it the nadir-corrected frame. Bad input never
raises out of :meth:`MosaicPipeline.process`: it is recorded in
:attr:`MosaicPipeline.rejected` with the file and the reason, and the
pipeline goes on. No files are read or written here (see
:mod:`gcs.imagery.outputs` and :mod:`gcs.imagery.ingest`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from gcs.geo.georef import GeoReference
from gcs.imagery.camera import Camera, CameraProfile, intrinsics_for
from gcs.imagery.exif import GeoTag, GeotagError, GeotagLimits, parse_geotag
from gcs.imagery.georef_fit import GeorefFit, GeorefFitParams, fit_georeference
from gcs.imagery.mosaic import BadFrame, Frame, FrameResult, Mosaicker, MosaicParams
from gcs.imagery.nadir import apply_h
from gcs.imagery.window import render_frames

__all__ = ["CameraFeedback", "MosaicPipeline", "PipelineParams", "Placed", "Rejected", "RenderPlan", "Skipped", "merge_feedback"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class PipelineParams:
    """Pipeline knobs: mosaic, georeference fit, camera override, input downscale."""

    mosaic: MosaicParams = dataclasses.field(default_factory=MosaicParams)
    georef: GeorefFitParams = dataclasses.field(default_factory=GeorefFitParams)
    camera: Camera | CameraProfile | None = None
    max_side_px: int | None = 1024
    limits: GeotagLimits = dataclasses.field(default_factory=GeotagLimits)
    redundant_coverage: float = 0.95
    #: Behind (``may_skip``), a frame is placed in the mosaic but not road-detected when this share
    #: of its footprint has been road-detected ``roads_redundant_views`` times already and no prior
    #: stretch under it still wants views (its passability unknown, seen by few frames).
    roads_redundant_share: float = 0.9
    roads_redundant_views: int = 2


@dataclasses.dataclass(frozen=True)
class CameraFeedback:
    """A CAMERA_FEEDBACK event (degrees, metres, ``time_usec`` since the UNIX epoch)."""

    img_idx: int
    time_usec: int
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    alt_rel_m: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclasses.dataclass(frozen=True)
class Rejected:
    """A file that was kept aside: which, which field, why."""

    file: str
    field: str
    reason: str


@dataclasses.dataclass(frozen=True)
class _SkipStatus:
    status: str
    error: str | None


@dataclasses.dataclass(frozen=True)
class Skipped:
    """A file not placed because its footprint was already covered (shed under load); counted, never silent.

    ``result.status`` is ``"skipped_redundant"`` and ``result.error`` the reason,
    so consumers that read ``outcome.result.status`` see it for what it is.
    """

    file: str
    coverage: float

    @property
    def result(self) -> _SkipStatus:
        """Status view (``status``, ``error``) like a placed frame's result."""
        return _SkipStatus("skipped_redundant", f"footprint {self.coverage:.0%} covered by placed frames")


@dataclasses.dataclass(frozen=True)
class Placed:
    """A placed file: its geotag, the scale applied to its pixels and the mosaic result."""

    file: str
    tag: GeoTag
    scale: float
    size_px: tuple[int, int]
    result: FrameResult
    #: Placed in the mosaic, road detection left out: the map had its ground often enough already
    #: (the pipeline was behind; see ``PipelineParams.roads_redundant_share``).
    roads_skipped: bool = False


def merge_feedback(tag: GeoTag, fb: CameraFeedback | None) -> GeoTag:
    """Fill what the file lacks (position, altitudes, attitude) from a CAMERA_FEEDBACK event.

    Examples
    --------
    >>> t = GeoTag(lat_deg=None, lon_deg=None)
    >>> fb = CameraFeedback(3, 0, 46.8, -92.0, 260.0, 60.0, 1.0, 2.0, 90.0)
    >>> m = merge_feedback(t, fb)
    >>> m.lat_deg, m.alt_rel_m, m.camera_attitude_deg
    (46.8, 60.0, (1.0, 2.0, 90.0))
    """
    if fb is None:
        return tag
    upd: dict[str, Any] = {}
    if not tag.has_position:
        upd.update(lat_deg=fb.lat_deg, lon_deg=fb.lon_deg)
    if tag.alt_msl_m is None:
        upd["alt_msl_m"] = fb.alt_msl_m
    if tag.alt_rel_m is None:
        upd["alt_rel_m"] = fb.alt_rel_m
    if tag.camera_attitude_deg is None:
        upd["flight_rpy_deg"] = (fb.roll_deg, fb.pitch_deg, fb.yaw_deg)
    if tag.img_idx is None:
        upd["img_idx"] = fb.img_idx
    return tag.with_updates(**upd) if upd else tag


def _decode(data: bytes, name: str) -> npt.NDArray[np.uint8]:
    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.ndim != 3 or min(img.shape[:2]) < 16:
        raise GeotagError("jpeg", "image data could not be decoded (corrupt JPEG)", name)
    return img


@dataclasses.dataclass(frozen=True)
class RenderPlan:
    """The mosaic's frames and transforms at one moment (:meth:`MosaicPipeline.render_plan`)."""

    bbox: Any
    frames: tuple[tuple[str, npt.NDArray[np.float64], float, tuple[int, int]], ...]  # file, H raw->global, scale, size
    scale: float
    feather_px: Any

    def render(self, load: Callable[[str], npt.NDArray[np.uint8]]) -> npt.NDArray[np.uint8]:
        """Re-render the map (``load(file) -> BGR image`` at the file's own resolution)."""

        def frames() -> Iterable[tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]]:
            for file, H, scale, size in self.frames:
                img = load(file)
                s = scale if (img.shape[1], img.shape[0]) != size else 1.0
                yield img, H @ np.diag([s, s, 1.0])

        return render_frames(frames(), self.bbox, scale=self.scale, feather_px=self.feather_px)


class MosaicPipeline:
    """Geotag -> decode -> place -> (roads) for each incoming file.

    Parameters
    ----------
    params : PipelineParams
    road_mapper : object, optional
        A :class:`gcs.roads.roadmap.RoadMapper` (anything with ``add_frame``).
    seeds_lonlat : sequence of (lon, lat), optional
        Known road points (the rover's start) passed to the road mapper as seeds.
    """

    def __init__(
        self,
        params: PipelineParams = PipelineParams(),
        *,
        road_mapper: Any | None = None,
        seeds_lonlat: Sequence[tuple[float, float]] = (),
        prior_lines_lonlat: Sequence[tuple[npt.ArrayLike, float]] = (),
    ) -> None:
        self.params = params
        self.prior_lines_lonlat = [(np.asarray(c, float).reshape(-1, 2), float(w)) for c, w in prior_lines_lonlat]
        self._prior_set = False
        self.mosaicker = Mosaicker(params.mosaic)
        self.road_mapper = road_mapper
        self.seeds_lonlat = list(seeds_lonlat)
        self.placed: list[Placed] = []
        self.rejected: list[Rejected] = []
        self.skipped: list[Skipped] = []
        self.road_errors: list[str] = []
        self._synced_version = 0
        self.mosaicker.listeners.append(self._after_adjust)

    @property
    def roads_skipped(self) -> int:
        """Frames placed without road detection (the map had their ground already; load shedding)."""
        return sum(p.roads_skipped for p in self.placed)

    @property
    def skipped_redundant(self) -> int:
        """Frames skipped because already-placed frames covered them (load shedding)."""
        return len(self.skipped)

    # -- per frame --------------------------------------------------------------------
    def process(self, name: str, data: bytes, *, feedback: CameraFeedback | None = None,
                may_skip: bool = False) -> Placed | Rejected | Skipped:
        """Place one file; never raises for bad input (returns and records a :class:`Rejected`).

        With ``may_skip`` (the caller is behind), a file whose footprint is at
        least ``redundant_coverage`` covered by placed frames is not decoded nor
        placed: it is returned and recorded as :class:`Skipped`.
        """
        try:
            tag = parse_geotag(data, source=name, require_position=False, limits=self.params.limits)
            tag = merge_feedback(tag, feedback)
            if not tag.has_position:
                raise GeotagError("GPSLatitude/GPSLongitude",
                                  "no GPS position in EXIF and no CAMERA_FEEDBACK event for this image", name)
            if may_skip and (skip := self._redundant(name, tag)) is not None:
                return skip
            img = _decode(data, name)
            img, scale = self._downscale(img)
            cam = intrinsics_for(tag, img.shape[1], img.shape[0], camera=self.params.camera)
        except GeotagError as exc:
            return self._reject(Rejected(name, exc.field, exc.message))
        except ValueError as exc:  # intrinsics from absurd EXIF focal values
            return self._reject(Rejected(name, "camera", str(exc)))
        try:
            res = self.mosaicker.add(Frame(name, img, tag, cam))
        except BadFrame as exc:
            return self._reject(Rejected(name, "image", str(exc)))
        except Exception as exc:  # a defect; the mosaic keeps the frame when it can (see Mosaicker.add)
            logger.exception("imagery: internal error on %s", name)
            return self._reject(Rejected(name, "internal", f"{type(exc).__name__}: {exc}"))
        skip_roads = self.road_mapper is not None and may_skip and self._roads_redundant(img, res)
        placed = Placed(name, tag, scale, (img.shape[1], img.shape[0]), res, roads_skipped=skip_roads)
        self.placed.append(placed)
        self._sync()
        if self.road_mapper is not None and not skip_roads:
            self._roads(img, res)
        return placed

    def restore(self, name: str, data: bytes, tag: GeoTag, result: FrameResult, *,
                road_H: npt.NDArray[np.float64] | None = None, links: list | tuple = (),
                params: npt.NDArray[np.float64] | None = None) -> Placed:
        """Put back a frame an earlier run placed (resume): decode, no registration.

        ``tag`` is the geotag as that run merged it, ``result`` its last placement, ``road_H`` the
        ``H_img_to_global`` the road mapper was given then (default ``result``'s). Frames must come
        back in their original order. Raises :class:`GeotagError` when the file no longer decodes.
        """
        img, scale = self._downscale(_decode(data, name))
        cam = intrinsics_for(tag, img.shape[1], img.shape[0], camera=self.params.camera)
        res = self.mosaicker.restore(Frame(name, img, tag, cam), result, links=links, params=params)
        placed = Placed(name, tag, scale, (img.shape[1], img.shape[0]), res)
        self.placed.append(placed)
        self._synced_version = self.mosaicker.version
        if self.road_mapper is not None:
            self._roads(img, res if road_H is None else dataclasses.replace(res, H_img_to_global=road_H))
        return placed

    def _redundant(self, name: str, tag: GeoTag) -> Skipped | None:
        w, h = tag.width_px or 1024, tag.height_px or 768
        cam = intrinsics_for(tag, w, h, camera=self.params.camera)
        cover = self.mosaicker.coverage(tag.lat_deg, tag.lon_deg, (w, h), cam.fx_px)  # type: ignore[arg-type]
        if cover < self.params.redundant_coverage:
            return None
        # covered for the mosaic, but another look may still settle a road stretch (a revisit)
        wants = getattr(self.road_mapper, "wants_views", None)
        if wants is not None and wants(*self.mosaicker.footprint_px(tag.lat_deg, tag.lon_deg, (w, h), cam.fx_px)):
            return None
        skip = Skipped(name, cover)
        self.skipped.append(skip)
        logger.info("imagery: skipped %s: %s", name, skip.result.error)
        return skip

    def _roads_redundant(self, img: npt.NDArray[np.uint8], res: FrameResult) -> bool:
        """Whether the road map has this frame's ground often enough, and no stretch under it
        wants another view (see ``PipelineParams.roads_redundant_share``)."""
        share = getattr(self.road_mapper, "seen_share", None)
        if share is None or not self._prior_set:
            return False
        h, w = img.shape[:2]
        hmat = res.H_raw_to_global
        if share(hmat, w, h, self.params.roads_redundant_views) < self.params.roads_redundant_share:
            return False
        wants = getattr(self.road_mapper, "wants_views", None)
        if wants is None:
            return True
        c = hmat @ np.array([[0, w, w, 0, w / 2], [0, 0, h, h, h / 2], [1, 1, 1, 1, 1]], float)
        x, y = c[0] / c[2], c[1] / c[2]
        half = 0.5 * min(math.hypot(x[1] - x[0], y[1] - y[0]), math.hypot(x[3] - x[0], y[3] - y[0]))
        return not wants(float(x[4]), float(y[4]), half)

    def _after_adjust(self, changed: list[int]) -> None:
        """An adjustment moved frames: take their new results (and re-project the road prior after a re-scale)."""
        if self.mosaicker.rescales and self._prior_set and len(changed) == self.mosaicker.n_frames:
            self._prior_set = False
        self._sync()

    def _sync(self) -> None:
        m = self.mosaicker
        if m.version == self._synced_version:
            return
        for i, (p, f) in enumerate(zip(self.placed, m.frames)):
            if p.result is not f.result:
                self.placed[i] = dataclasses.replace(p, result=f.result)
        if len(self.placed) == m.n_frames:
            self._synced_version = m.version

    def adjust(self) -> None:
        """Run the global adjustment over every frame now and take its transforms (before outputs)."""
        self.mosaicker.adjust_now()
        self._sync()

    def _reject(self, rej: Rejected) -> Rejected:
        self.rejected.append(rej)
        logger.warning("imagery: rejected %s: %s: %s", rej.file, rej.field, rej.reason)
        return rej

    def _downscale(self, img: npt.NDArray[np.uint8]) -> tuple[npt.NDArray[np.uint8], float]:
        m = self.params.max_side_px
        h, w = img.shape[:2]
        if not m or max(h, w) <= m:
            return img, 1.0
        s = m / max(h, w)
        return cv2.resize(img, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA), s

    def _lonlat_to_global(self, lonlat: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        m = self.mosaicker
        assert m.local is not None
        e, n = m.local.to_xy(lonlat[:, 0], lonlat[:, 1])
        e0, n0 = m.origin_en_m
        return np.column_stack([(e - e0) / m.res_m_px, (n0 - n) / m.res_m_px])

    def _roads(self, img: npt.NDArray[np.uint8], res: FrameResult) -> None:
        if self.prior_lines_lonlat and not self._prior_set and hasattr(self.road_mapper, "set_prior_px"):
            lines = [(self._lonlat_to_global(c), wm) for c, wm in self.prior_lines_lonlat]
            self.road_mapper.set_prior_px(lines, self.mosaicker.res_m_px)  # type: ignore[union-attr]
        self._prior_set = True
        # The file's own pixels with their homography to the map (tilt included), not a nadir warp
        # of them: warping into the frame's size fills its cropped corners with black and blurs
        # the texture, and the road evidence along the border then read as obstructions
        # (a sunlit gravel road came out blocked in a demo world).
        h_raw = res.H_raw_to_global
        seeds = []
        if self.seeds_lonlat:
            gxy = self._lonlat_to_global(np.asarray(self.seeds_lonlat, float))
            seeds = [(float(x), float(y)) for x, y in apply_h(np.linalg.inv(h_raw), gxy)]
        try:
            self.road_mapper.add_frame(img, h_raw, seeds_px=seeds)  # type: ignore[union-attr]
        except Exception as exc:  # a road-detection bug must not stop the mosaic
            logger.exception("imagery: road mapper failed on %s", res.name)
            self.road_errors.append(f"{res.name}: {type(exc).__name__}: {exc}")

    # -- whole map --------------------------------------------------------------------
    def extent_px(self, *, scale: float = 1.0) -> tuple[tuple[int, int, int, int], tuple[int, int]]:
        """Global-px extent of the map and the mosaic raster size at ``scale``."""
        x0, y0, x1, y1 = self.mosaicker.extent_px()
        return (x0, y0, x1, y1), (max(1, round((x1 - x0) * scale)), max(1, round((y1 - y0) * scale)))

    def global_to_mosaic(self, *, scale: float = 1.0) -> npt.NDArray[np.float64]:
        """Global px -> mosaic raster px (the full re-render's pixel grid)."""
        (x0, y0, _, _), _ = self.extent_px(scale=scale)
        return np.array([[scale, 0.0, -x0 * scale], [0.0, scale, -y0 * scale], [0.0, 0.0, 1.0]])

    def fit_georef(self, *, scale: float = 1.0) -> GeorefFit:
        """Fit the mosaic raster's georeference from the placed frames' centres and geotags.

        Each frame's geotag is taken at its exposure: the GPS track shifted by the
        time offset the adjustment found (:attr:`Mosaicker.gps_lag_s`, 0 without one).
        Frames placed from their geotag after a failed registration carry no
        independent information and are left out (the first frame is kept).

        Raises
        ------
        ValueError
            Too few frames for the model.
        """
        g2m = self.global_to_mosaic(scale=scale)
        _, (w, h) = self.extent_px(scale=scale)
        idx = [i for i, p in enumerate(self.placed) if p.result.status == "registered" or i == 0]
        if len(idx) < 3 and len(self.placed) >= 3:
            idx = list(range(len(self.placed)))
        use = [self.placed[i] for i in idx]
        local = self.mosaicker.local
        assert local is not None
        px = apply_h(g2m, [p.result.centre_global_px for p in use])
        en = self.mosaicker.exposure_en_m()[idx]  # the GPS at the exposures (the lag the adjustment found)
        params = self.params.georef
        if len(use) < {"similarity": 2, "affine": 3, "homography": 4}[params.model]:
            params = dataclasses.replace(params, model="similarity")
        if len(use) < 2:
            return self._nominal_georef(g2m, w, h)
        return fit_georeference(px, en, epsg=local.epsg, width=w, height=h, params=params)

    def _nominal_georef(self, g2m: npt.NDArray[np.float64], w: int, h: int) -> GeorefFit:
        m = self.mosaicker
        e0, n0 = m.origin_en_m
        g2en = np.array([[m.res_m_px, 0.0, e0], [0.0, -m.res_m_px, n0], [0.0, 0.0, 1.0]])
        g = GeoReference.from_matrix(m.epsg, g2en @ np.linalg.inv(g2m), width=w, height=h, n_points=len(self.placed),
                                     model="similarity")
        return GeorefFit(g, np.zeros(len(self.placed)), np.ones(len(self.placed), bool))

    def render(self, load: Callable[[str], npt.NDArray[np.uint8]], *, scale: float = 1.0) -> npt.NDArray[np.uint8]:
        """Re-render the whole map from every placed frame's transform.

        Parameters
        ----------
        load : callable
            ``load(file) -> BGR image`` at the file's own resolution.
        scale : float
            Mosaic raster pixels per global pixel.
        """
        return self.render_plan(scale=scale).render(load)

    def render_plan(self, *, scale: float = 1.0) -> RenderPlan:
        """What :meth:`render` draws, as the map is now: a copy, to render while frames go on being placed."""
        bbox, _ = self.extent_px(scale=scale)
        frames = tuple((p.file, p.result.H_raw_to_global.copy(), p.scale, p.size_px) for p in self.placed)
        return RenderPlan(bbox, frames, scale, self.params.mosaic.feather_px)

    def frame_records(self, georef: GeoReference, *, scale: float = 1.0) -> list[dict[str, Any]]:
        """The ``frames.json`` entries: H (file px -> mosaic px), status, centres, inliers, error."""
        g2m = self.global_to_mosaic(scale=scale)
        out = []
        for p in self.placed:
            r = p.result
            h_file = g2m @ r.H_raw_to_global @ np.diag([p.scale, p.scale, 1.0])
            cx, cy = apply_h(g2m, [r.centre_global_px])[0]
            lon, lat = georef.pixel_to_lonlat(cx, cy)
            e, n = georef.pixel_to_crs(cx, cy)
            ee, en = georef.frame.to_xy(p.tag.lon_deg, p.tag.lat_deg)
            out.append({
                "file": p.file, "status": r.status,
                "H_image_to_mosaic": (h_file / h_file[2, 2]).tolist(),
                "H_nadir_to_global": r.H_img_to_global.tolist(),
                "centre_px": [float(cx), float(cy)],
                "est_lat_deg": float(lat), "est_lon_deg": float(lon),
                "exif_lat_deg": p.tag.lat_deg, "exif_lon_deg": p.tag.lon_deg,
                "gps_residual_m": float(math.hypot(float(e) - float(ee), float(n) - float(en))),
                "inliers": r.inliers, "matches": r.n_matches, "neighbours": list(r.neighbours),
                "attitude_from_exif": r.attitude_known, "error": r.error,
            })
        return out
