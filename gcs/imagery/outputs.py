"""Write a pipeline's products: ``mosaic.png``, ``mosaic.tif``, ``frames.json``, ``georef.json``.

``frames.json`` is ``{"frames": [...], "rejected": [{"file", "status", "field", "reason"}],
"skipped": [{"file", "status", "coverage"}], "images": [{"file", "status", "reason"}],
"summary": {...}}``. ``images`` accounts for every image the pipeline has seen, one entry per
file name in capture order (:func:`image_entries`): ``status`` registered | geotag (placed, in
``frames``), skipped_redundant (in ``skipped``) or rejected (in ``rejected``), and ``reason``
(``"field: why"`` of a rejection, the coverage of a skip, a placed frame's ``error``). Each frame
entry carries
``file``, ``status`` (registered | geotag), ``H_image_to_mosaic`` (the file's
pixels -> ``mosaic.png`` pixels), the estimated and EXIF centre lat/lon,
``inliers`` and ``error``, and from the registration and the global adjustment
``match_method`` (guided | ungated), ``yaw_source``, ``agl_m``/``agl_source``,
``adjusted``, ``links`` (frames it is linked to by features), ``link_rms_px``
(its feature residual), ``adjusted_gps_residual_m`` (its GPS fix against the
adjusted image track at the fix's time: the nadir point, or the track the GPS lag
before it) and ``tilt_deg``; the summary's ``adjustment.gps_lag_s`` is that lag. Before
writing, every frame is adjusted over every link (:meth:`MosaicPipeline.adjust`).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import pathlib
import re
from collections.abc import Callable
from contextlib import AbstractContextManager
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from gcs.atomic import atomic_write_bytes, atomic_write_text
from gcs.geo.georef import GeoReference
from gcs.imagery.framestore import FrameResult
from gcs.imagery.pipeline import MosaicPipeline

__all__ = ["image_entries", "write_geotiff", "write_mosaic_outputs"]

logger = logging.getLogger(__name__)


def write_geotiff(path: pathlib.Path, image_bgr: npt.NDArray[np.uint8], georef: GeoReference) -> None:
    """Write an RGB GeoTIFF (alpha = painted pixels) with the georeference's affine transform."""
    import rasterio
    from rasterio.io import MemoryFile
    from rasterio.transform import Affine

    if not georef.is_affine:
        raise ValueError("write_geotiff: the georeference is a homography; GeoTIFF needs an affine model")
    gt = georef.affine_gdal()
    transform = Affine(gt[1], gt[2], gt[0], gt[4], gt[5], gt[3])
    rgb = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2RGB)
    alpha = np.where(image_bgr.any(axis=2), 255, 0).astype(np.uint8)
    h, w = rgb.shape[:2]
    # encoded in memory, then written atomically: GDAL only warns when the disk is full
    with MemoryFile() as mem:
        with mem.open(driver="GTiff", width=w, height=h, count=4, dtype="uint8", crs=f"EPSG:{georef.epsg}",
                      transform=transform, compress="deflate", zlevel=1, predictor=2, tiled=True,
                      photometric="RGB") as ds:  # zlevel 1 + horizontal predictor: 3x faster, 40 % smaller
            for b in range(3):
                ds.write(rgb[:, :, b], b + 1)
            ds.write(alpha, 4)
            ds.colorinterp = [rasterio.enums.ColorInterp.red, rasterio.enums.ColorInterp.green,
                              rasterio.enums.ColorInterp.blue, rasterio.enums.ColorInterp.alpha]
        atomic_write_bytes(path, mem.read())


def write_mosaic_outputs(
    out_dir: pathlib.Path,
    pipe: MosaicPipeline,
    load: Callable[[str], npt.NDArray[np.uint8]],
    *,
    scale: float = 1.0,
    roads_kwargs: dict[str, Any] | None = None,
    lock: AbstractContextManager[Any] | None = None,
) -> dict[str, Any]:
    """Render the full map and write every output; return the summary dict.

    Parameters
    ----------
    out_dir : path
        Created if missing.
    pipe : MosaicPipeline
        After all frames went through :meth:`MosaicPipeline.process`.
    load : callable
        ``load(file) -> BGR image`` for the re-render.
    scale : float
        Mosaic pixels per global-grid pixel.
    roads_kwargs : dict, optional
        Extra keyword arguments of the road mapper's ``write_outputs``.
    lock : context manager, optional
        The caller's lock over ``pipe`` (frames placed from another thread): held while the pipeline is
        read, let go for the re-render of the mosaic and its files (seconds to minutes on a big map,
        during which frames go on being placed; the files show the map as it was when it was taken).

    Raises
    ------
    ValueError
        No frame was placed.
    """
    guard = lock if lock is not None else contextlib.nullcontext()
    out_dir.mkdir(parents=True, exist_ok=True)
    with guard:
        if not pipe.placed:
            raise ValueError("no frame could be placed (see the rejected list)")
        pipe.adjust()  # every frame over every link, then render from the adjusted transforms
        fit = pipe.fit_georef(scale=scale)
        plan = pipe.render_plan(scale=scale)
        records = [{**rec, **_adjust_fields(p.result), "roads_skipped": p.roads_skipped}
                   for rec, p in zip(pipe.frame_records(fit.georef, scale=scale), pipe.placed)]
        doc = {"frames": records,
               "rejected": [{"file": r.file, "status": "rejected", "field": r.field, "reason": r.reason}
                            for r in pipe.rejected],
               "skipped": [{"file": k.file, "status": k.result.status, "coverage": k.coverage} for k in pipe.skipped],
               "images": image_entries(pipe)}
        g2m = pipe.global_to_mosaic(scale=scale)
    mosaic = plan.render(load)
    ok, png = cv2.imencode(".png", mosaic, [cv2.IMWRITE_PNG_COMPRESSION, 1])  # level 1: a third of the time of 3
    if not ok:
        raise ValueError("mosaic.png: OpenCV could not encode the mosaic")
    atomic_write_bytes(out_dir / "mosaic.png", png.tobytes())
    write_geotiff(out_dir / "mosaic.tif", mosaic, fit.georef)
    atomic_write_text(out_dir / "georef.json", fit.georef.dumps())
    with guard:
        summary = _summary(pipe, fit.georef, records, mosaic.shape)
    doc["summary"] = summary
    atomic_write_text(out_dir / "frames.json", json.dumps(doc, indent=1))
    if pipe.road_mapper is not None:
        canvas = (-g2m[0, 2], -g2m[1, 2], mosaic.shape[1], mosaic.shape[0])
        try:
            summary["roads"] = _roads_outputs(pipe.road_mapper, out_dir, canvas, fit.georef, mosaic, scale, g2m,
                                              roads_kwargs or {}, guard)
        except Exception as exc:
            logger.exception("imagery: road outputs failed")
            summary["roads_error"] = f"{type(exc).__name__}: {exc}"
    return summary


def _capture_order(name: str) -> tuple[bool, int, str]:
    """The folder's capture order (:func:`gcs.imagery.ingest.image_files`): trailing number, then name."""
    m = re.search(r"(\d+)\D*$", pathlib.Path(name).stem)
    return m is None, int(m.group(1)) if m else 0, name


def image_entries(pipe: MosaicPipeline) -> list[dict[str, Any]]:
    """One ``{"file", "status", "reason"}`` per image ``pipe`` has seen, in capture order.

    A file met more than once (rejected, then placed or skipped once complete) counts by its
    last word: placed over skipped over rejected; of two rejections, the later one.

    Examples
    --------
    >>> from gcs.imagery.pipeline import Rejected, Skipped
    >>> pipe = MosaicPipeline()
    >>> pipe.rejected.append(Rejected("IMG_2.jpg", "jpeg", "corrupt"))
    >>> pipe.skipped.append(Skipped("IMG_10.jpg", 0.97))
    >>> [(e["file"], e["status"]) for e in image_entries(pipe)]
    [('IMG_2.jpg', 'rejected'), ('IMG_10.jpg', 'skipped_redundant')]
    """
    seen: dict[str, dict[str, Any]] = {}
    for r in pipe.rejected:
        seen[r.file] = {"file": r.file, "status": "rejected", "reason": f"{r.field}: {r.reason}" if r.field else r.reason}
    for k in pipe.skipped:
        seen[k.file] = {"file": k.file, "status": k.result.status, "reason": k.result.error}
    for p in pipe.placed:
        seen[p.file] = {"file": p.file, "status": p.result.status, "reason": p.result.error}
    return [seen[name] for name in sorted(seen, key=_capture_order)]


def _roads_outputs(mapper: Any, out_dir: pathlib.Path, canvas: tuple[float, float, int, int],
                   georef: GeoReference, mosaic: npt.NDArray[np.uint8], scale: float,
                   g2m: npt.NDArray[np.float64], kw: dict[str, Any], guard: AbstractContextManager[Any]) -> Any:
    """The road files: the map copied under ``guard`` (:meth:`RoadMapper.frozen`, when it has it),
    drawn and written outside it."""
    if scale != 1.0:
        # road evidence lives in global px: write it on the global grid (the canvas from x0, y0) and let
        # the georef follow: road raster px + (x0, y0) = global px -> scaled mosaic px -> CRS. (Without
        # the shift, every road output of a live, scaled write sat (x0, y0) global px off: 100-400 m.)
        x0, y0 = -g2m[0, 2] / scale, -g2m[1, 2] / scale
        shift = np.array([[1.0, 0.0, x0], [0.0, 1.0, y0], [0.0, 0.0, 1.0]])
        georef = GeoReference.from_matrix(georef.epsg, georef.matrix @ g2m @ shift,
                                          residual_rms_m=georef.residual_rms_m, n_points=georef.n_points,
                                          model=georef.model)
        w, h = round(mosaic.shape[1] / scale), round(mosaic.shape[0] / scale)
        mosaic = cv2.resize(mosaic, (w, h), interpolation=cv2.INTER_LINEAR)
        canvas = (x0, y0, w, h)
    if not hasattr(mapper, "frozen"):
        with guard:
            return mapper.write_outputs(out_dir, canvas, georef, mosaic, **kw)
    with guard:
        frozen = mapper.frozen(canvas)
    return frozen.write_outputs(out_dir, canvas, georef, mosaic, **kw)


def _adjust_fields(r: FrameResult) -> dict[str, Any]:
    """The ``frames.json`` fields of the registration method, the prior and the global adjustment."""
    return {
        "match_method": r.method or None, "yaw_source": r.yaw_source,
        "agl_m": r.agl_m, "agl_source": r.agl_source,
        "adjusted": r.adjusted, "links": r.links, "link_rms_px": r.pair_rms_px,
        "adjusted_gps_residual_m": r.gps_residual_m,
        "tilt_deg": list(r.tilt_deg) if r.tilt_deg is not None else None,
    }


def _adjust_summary(pipe: MosaicPipeline) -> dict[str, Any] | None:
    adj = pipe.mosaicker.adjuster
    last = adj.last
    if last is None:
        return None
    g = [p.result.gps_residual_m for p in pipe.placed if p.result.gps_residual_m is not None]
    return {
        "runs": adj.runs, "cpu_s": round(adj.cpu_s, 3), "frames": len(last.params), "links": int(last.kept.sum()),
        "links_dropped": int((~last.kept).sum()), "sigma_match_px": last.sigmas[0], "sigma_gps_m": last.sigmas[1],
        "gps_residual_rms_m": float(np.sqrt(np.mean(np.square(g)))) if g else None,
        "gps_residual_max_m": max(g) if g else None,
        "gps_lag_s": last.gps_lag_s,
    }


def _summary(pipe: MosaicPipeline, georef: GeoReference, records: list[dict[str, Any]], shape: tuple[int, ...]) -> dict[str, Any]:
    n_reg = sum(r["status"] == "registered" for r in records)
    res = [r["gps_residual_m"] for r in records]
    return {
        "frames_in": len(pipe.placed) + len(pipe.rejected) + len(pipe.skipped),
        "images": len(image_entries(pipe)),
        "placed": len(pipe.placed),
        "registered": n_reg,
        "registered_fraction": n_reg / len(records) if records else 0.0,
        "geotag_placed": len(pipe.placed) - n_reg,
        "rejected": len(pipe.rejected),
        "skipped_redundant": pipe.skipped_redundant,
        "roads_skipped_redundant": pipe.roads_skipped,
        "adjustment": _adjust_summary(pipe),
        "mosaic_size_px": [int(shape[1]), int(shape[0])],
        "epsg": georef.epsg,
        "gsd_m": georef.gsd_m,
        "georef_model": georef.model,
        "georef_residual_rms_m": None if math.isnan(georef.residual_rms_m) else georef.residual_rms_m,
        "gps_residual_max_m": max(res) if res else None,
        "window_shifts": pipe.mosaicker.window.shifts if pipe.mosaicker.window else 0,
    }
