"""File outputs of the road map (the I/O edge of :class:`gcs.roads.roadmap.RoadMapper`).

The road map calls in here (``RoadMapper.write_outputs``), so this module never imports it:
:class:`MappedRoads` says what it reads of the map.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
from collections.abc import Sequence
from typing import Any, Protocol

import cv2
import numpy as np
import numpy.typing as npt

from gcs.atomic import atomic_write_bytes, atomic_write_image, atomic_write_text
from gcs.geo.georef import GeoReference
from gcs.roads import vectorize
from gcs.roads.canvas import canvas_box
from gcs.roads.detect import RoadResult
from gcs.roads.passability import PassabilityMap
from gcs.roads.routable import RoutableInputs, routable_layers

logger = logging.getLogger(__name__)

__all__ = ["FrozenRoads", "MappedRoads", "overlay", "write_geotiff", "write_road_outputs"]


class _Frame(Protocol):
    @property
    def result(self) -> RoadResult: ...


class MappedRoads(Protocol):
    """What the outputs read of the road map (:class:`gcs.roads.roadmap.RoadMapper`)."""

    @property
    def frames(self) -> Sequence[_Frame]:
        """The frames added, in order (``.result.ok``: the detection succeeded)."""
        ...

    @property
    def passability(self) -> PassabilityMap | None:
        """The prior stretches' passability, if a prior network was set."""
        ...

    def raster(self, canvas: Any) -> npt.NDArray[np.bool_]:
        """The fused road raster over ``canvas``."""
        ...

    def seen(self, canvas: Any) -> npt.NDArray[np.uint16]:
        """How many frames observed each canvas pixel."""
        ...

    def routable(self, canvas: Any) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        """``(road, known)`` the rover is routed on over ``canvas``."""
        ...

#: Centrelines and polygons are traced on a raster at most this many pixels on its longer side.
VECTOR_MAX_PX = 2000
#: Shortest centreline piece kept (m).
MIN_LINE_M = 6.0


def _gdal_transform(georef: GeoReference, w: int, h: int) -> tuple[float, ...]:
    if georef.is_affine:
        return georef.affine_gdal()
    # least-squares affine over a grid of the raster (homography georeference)
    xs, ys = np.meshgrid(np.linspace(0, max(w - 1, 1), 9), np.linspace(0, max(h - 1, 1), 9))
    e, n = georef.pixel_to_crs(xs.ravel(), ys.ravel())
    a = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], -1)
    ce, *_ = np.linalg.lstsq(a, e, rcond=None)
    cn, *_ = np.linalg.lstsq(a, n, rcond=None)
    logger.warning("roads.tif: homography georeference approximated by an affine transform")
    x0 = ce[2] - 0.5 * ce[0] - 0.5 * ce[1]
    y0 = cn[2] - 0.5 * cn[0] - 0.5 * cn[1]
    return (float(x0), float(ce[0]), float(ce[1]), float(y0), float(cn[0]), float(cn[1]))


def write_geotiff(path: pathlib.Path, raster: npt.NDArray[np.uint8], georef: GeoReference) -> None:
    """Single-band uint8 GeoTIFF (0 = no road, 255 = road) in ``EPSG:georef.epsg``."""
    from rasterio.io import MemoryFile
    from rasterio.transform import Affine

    h, w = raster.shape
    transform = Affine.from_gdal(*_gdal_transform(georef, w, h))
    # encoded in memory, then written atomically: GDAL only warns when the disk is full
    with MemoryFile() as mem:
        with mem.open(driver="GTiff", width=w, height=h, count=1, dtype="uint8", crs=f"EPSG:{georef.epsg}",
                      transform=transform, compress="deflate", nodata=None) as dst:
            dst.write(raster, 1)
        atomic_write_bytes(path, mem.read())


#: Overlay colours (BGR): drivable road, blocked stretch, unknown stretch.
ROAD_BGR, BLOCKED_BGR, UNKNOWN_BGR = (40, 220, 40), (40, 40, 235), (0, 190, 255)


def _state_masks(mapper: MappedRoads, canvas: Any) -> dict[str, npt.NDArray[np.bool_]] | None:
    pm = mapper.passability
    if pm is None or pm.model is None:
        return None
    from gcs.roads.routable import state_masks

    return state_masks(pm, canvas_box(canvas))


def overlay(mosaic_bgr: npt.ArrayLike | None, road: npt.NDArray[np.bool_], seen: npt.NDArray[np.bool_],
            states: dict[str, npt.NDArray[np.bool_]] | None = None) -> npt.NDArray[np.uint8]:
    """Drivable roads in green over the mosaic; with ``states`` (see
    :func:`gcs.roads.routable.state_masks`) blocked prior stretches in red and unknown ones in amber."""
    h, w = road.shape
    if mosaic_bgr is None:
        base = np.full((h, w, 3), 96, np.uint8)
    else:
        m = np.asarray(mosaic_bgr)
        base = m[..., :3].astype(np.uint8) if m.ndim == 3 else np.repeat(m[..., None], 3, 2).astype(np.uint8)
        if base.shape[:2] != (h, w):
            raise ValueError(f"mosaic shape {base.shape[:2]} does not match canvas {(h, w)}")
    out = base.copy()
    layers = [(road, ROAD_BGR)]
    if states is not None:
        layers += [(states["unknown_seen"] & ~road & ~states["blocked_core"], UNKNOWN_BGR),
                   (states["blocked_core"], BLOCKED_BGR)]
    for mask, bgr in layers:
        colour = np.array(bgr, np.float32)
        out[mask] = (0.45 * base[mask].astype(np.float32) + 0.55 * colour).astype(np.uint8)
    return out


def _global_to_lonlat(canvas: Any, georef: GeoReference):
    x0, y0, _, _ = canvas_box(canvas)
    return lambda x, y: georef.pixel_to_lonlat(np.asarray(x) - x0, np.asarray(y) - y0)


def write_road_outputs(
    mapper: MappedRoads,
    out_dir: str | pathlib.Path,
    canvas: Any,
    georef: GeoReference,
    mosaic_bgr: npt.ArrayLike | None,
    *,
    prior_geojson: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """See :meth:`gcs.roads.roadmap.RoadMapper.write_outputs`."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    road = mapper.raster(canvas)  # the detector's fused map (roads.png/.tif/centrelines)
    seen = mapper.seen(canvas) > 0
    drivable, _ = mapper.routable(canvas)  # what the rover is routed on (overlay)
    h, w = road.shape
    road_u8 = road.astype(np.uint8) * 255
    files = {}
    files["roads.png"] = out / "roads.png"
    atomic_write_image(files["roads.png"], road_u8)
    files["roads.tif"] = out / "roads.tif"
    write_geotiff(files["roads.tif"], road_u8, georef)
    files["roads_overlay.png"] = out / "roads_overlay.png"
    atomic_write_image(files["roads_overlay.png"], overlay(mosaic_bgr, drivable, seen, _state_masks(mapper, canvas)))

    # vectors on a bounded raster, mapped back to full-resolution pixels
    f = min(1.0, VECTOR_MAX_PX / max(h, w, 1))
    small = road if f == 1.0 else cv2.resize(road.astype(np.uint8), (max(1, round(w * f)), max(1, round(h * f))),
                                             interpolation=cv2.INTER_NEAREST).astype(bool)
    gsd = georef.gsd_m if georef.width else float(np.hypot(*georef.matrix[:2, 0]))
    # centreline pieces shorter than MIN_LINE_M are skeleton spurs off wide roads
    min_len_px = max(3.0, MIN_LINE_M / max(gsd, 1e-6) * f)
    lines = [ln / f for ln in vectorize.trace_polylines(vectorize.skeletonize(small), min_len_px=min_len_px)]
    polys = [[r / f for r in rings] for rings in vectorize.mask_polygons(small, min_area_px=max(20.0, 4.0 / max(gsd, 1e-6) ** 2 * f * f))]
    stats: dict[str, Any] = {
        "frames": len(mapper.frames),
        "frames_ok": sum(1 for fr in mapper.frames if fr.result.ok),
        "road_px": int(road.sum()),
        "road_area_m2": round(float(road.sum()) * gsd * gsd, 1),
        "seen_area_m2": round(float(seen.sum()) * gsd * gsd, 1),
        "centreline_km": round(sum(vectorize.polyline_length_m(ln, georef) for ln in lines) / 1000.0, 4),
        "n_centrelines": len(lines),
        "n_polygons": len(polys),
    }
    if prior_geojson is not None:
        prior = vectorize.prior_lines_px(prior_geojson, georef)
        stats.update(vectorize.prior_coverage(prior, road, seen, georef).to_dict())
    if mapper.passability is not None and mapper.passability.model is not None:
        stats["stretches"] = mapper.passability.counts()
        stats["stretch_km"] = mapper.passability.km()
    fc = vectorize.roads_geojson(lines, polys, georef, properties=stats)
    if mapper.passability is not None and mapper.passability.model is not None:
        fc["features"] += mapper.passability.geojson_features(_global_to_lonlat(canvas, georef))
    files["roads.geojson"] = out / "roads.geojson"
    atomic_write_text(files["roads.geojson"], json.dumps(fc))
    stats["files"] = {k: str(v) for k, v in files.items()}
    return stats


@dataclasses.dataclass(frozen=True)
class FrozenRoads:
    """The road map over one canvas at one moment (:meth:`gcs.roads.roadmap.RoadMapper.frozen`): what
    :func:`gcs.roads.outputs.write_road_outputs` reads of it (:class:`gcs.roads.outputs.MappedRoads`),
    copied, so that the files are drawn while frames go on changing the map."""

    frames: tuple
    passability: PassabilityMap | None  # a copy
    box: tuple[int, int, int, int]  # the canvas in global px
    inputs: RoutableInputs

    def _check(self, canvas: object) -> None:
        if canvas_box(canvas) != self.box:
            raise ValueError(f"frozen road map over {self.box}, asked for {canvas_box(canvas)}")

    def raster(self, canvas: object) -> npt.NDArray[np.bool_]:
        self._check(canvas)
        return self.inputs.detected

    def seen(self, canvas: object) -> npt.NDArray[np.uint16]:
        self._check(canvas)
        return self.inputs.seen

    def routable(self, canvas: object) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
        self._check(canvas)
        return routable_layers(self.inputs)

    def write_outputs(self, out_dir: Any, canvas: object, georef: GeoReference, mosaic_bgr: Any = None,
                      **kw: Any) -> dict[str, Any]:
        """As :meth:`gcs.roads.roadmap.RoadMapper.write_outputs`, from this copy."""
        return write_road_outputs(self, out_dir, canvas, georef, mosaic_bgr, **kw)
