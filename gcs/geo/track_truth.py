"""A vehicle's track judged against a true road raster: how much of it was off the road, and how far.

The raster is a world's ``roads_truth.png`` (``sitl world``): the full surface of every road
still passable, drawn at its width, junctions included, blockages cut out. A world's roads run
on past the edge of its picture (its network is laid out larger than the ortho): there the truth
is that network (``prior_roads.geojson`` at its widths, less the blockages). A track point's
*excursion* is its distance (m) to the nearest road pixel (0 anywhere on the surface, so driving
at the edge of a wide road or across a junction is no excursion). The track is the polyline
through the recorded positions, sampled every ``step_m`` along its length, so the off-road
share is a share of the distance driven, not of the (time-spaced) recorded positions.

Used by ``gcs demo`` (its pass/fail check) and ``bench/demo_worlds.py`` (the sweep's table);
the functions are pure except :func:`load_truth`.

>>> import numpy as np
>>> road = np.zeros((20, 60), bool); road[8:12, :] = True          # a 4 px wide road, 1 m/px
>>> dist = distance_to_road_m(road, 1.0)
>>> a = road_adherence(np.array([[0.0, 10.0], [30.0, 10.0], [30.0, 19.0], [59.0, 19.0]]), dist, 1.0)
>>> a.samples, round(a.off_road_share, 3), a.max_excursion_m
(69, 0.493, 8.0)
>>> a.left_road()
True
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["MAX_EXCURSION_M", "MAX_OFF_ROAD_SHARE", "ROAD_TOL_M", "SAMPLE_STEP_M", "RoadAdherence",
           "TruthRaster", "distance_to_road_m", "load_truth", "resample_polyline", "road_adherence", "roads_beyond",
           "track_on_truth"]

#: A sample farther than this from the true road surface is off the road.
ROAD_TOL_M = 3.0
#: The track is sampled every metre of its length.
SAMPLE_STEP_M = 1.0
#: A run left the road if more than this share of its samples is off the road ...
MAX_OFF_ROAD_SHARE = 0.01
#: ... or any sample is farther than this from the road surface.
MAX_EXCURSION_M = 3.0


@dataclasses.dataclass(frozen=True)
class RoadAdherence:
    """The figures of one track against the true roads.

    Attributes
    ----------
    driven_m : float
        Length of the track polyline.
    samples : int
        Samples taken along it (every ``step_m``, both ends included); 0 for an empty track.
    off_road_share : float or None
        Share of the samples farther than ``tol_m`` from the road surface (None: no track).
    max_excursion_m : float or None
        The largest distance of a sample from the road surface.
    max_excursion_px : (col, row) or None
        Where that sample is, in raster pixels.
    tol_m : float
        The tolerance the share was counted with.
    """

    driven_m: float
    samples: int
    off_road_share: float | None
    max_excursion_m: float | None
    max_excursion_px: tuple[float, float] | None
    tol_m: float

    def left_road(self, max_share: float = MAX_OFF_ROAD_SHARE, max_excursion_m: float = MAX_EXCURSION_M) -> bool:
        """More than ``max_share`` of the track off the road, or an excursion past ``max_excursion_m``."""
        if self.off_road_share is None or self.max_excursion_m is None:
            return False
        return self.off_road_share > max_share or self.max_excursion_m > max_excursion_m


def distance_to_road_m(truth: npt.NDArray[np.bool_], gsd_m: float) -> npt.NDArray[np.float32]:
    """Per pixel, the exact Euclidean distance (m) to the nearest road pixel (0 on the road)."""
    import cv2

    off = np.ascontiguousarray(~np.asarray(truth, bool), dtype=np.uint8)
    if not off.any():
        return np.zeros(off.shape, np.float32)
    if off.all():
        return np.full(off.shape, np.inf, np.float32)
    return cv2.distanceTransform(off, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(gsd_m)


def resample_polyline(xy: npt.ArrayLike, step: float) -> npt.NDArray[np.float64]:
    """Points every ``step`` along the polyline through ``xy`` (N, 2), from its first point; the last
    point is included. Repeated points (a vehicle standing still) add nothing.

    >>> resample_polyline([[0, 0], [0, 0], [2.5, 0]], 1.0).tolist()
    [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.5, 0.0]]
    """
    p = np.asarray(xy, float).reshape(-1, 2)
    if len(p) == 0:
        return p
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
    keep = np.concatenate([[True], np.diff(s) > 0])
    p, s = p[keep], s[keep]
    if len(p) == 1:
        return p
    at = np.arange(0.0, s[-1], step)
    if s[-1] - at[-1] > 1e-9:
        at = np.append(at, s[-1])
    return np.column_stack([np.interp(at, s, p[:, 0]), np.interp(at, s, p[:, 1])])


def _lookup_m(dist_m: npt.NDArray[np.floating], pts: npt.NDArray[np.float64], gsd_m: float,
              beyond: Any = None) -> npt.NDArray[np.float64]:
    """Distance at each (col, row) point: its nearest pixel's; for points outside the raster, the
    distance to ``beyond`` (the roads past the picture, a shapely geometry in pixels) when given,
    else the way back into the raster plus the distance there."""
    h, w = dist_m.shape
    cl = np.column_stack([np.clip(pts[:, 0], 0, w - 1), np.clip(pts[:, 1], 0, h - 1)])
    c = np.round(cl[:, 0]).astype(int)
    r = np.round(cl[:, 1]).astype(int)
    out = dist_m[r, c].astype(float) + np.hypot(*(pts - cl).T) * gsd_m
    outside = (pts[:, 0] < -0.5) | (pts[:, 0] > w - 0.5) | (pts[:, 1] < -0.5) | (pts[:, 1] > h - 0.5)
    if beyond is not None and outside.any():
        import shapely

        out[outside] = shapely.distance(beyond, shapely.points(pts[outside])) * gsd_m
    return out


def road_adherence(track_px: npt.ArrayLike, dist_m: npt.NDArray[np.floating], gsd_m: float, *,
                   tol_m: float = ROAD_TOL_M, step_m: float = SAMPLE_STEP_M, beyond: Any = None) -> RoadAdherence:
    """Judge a track against a distance-to-road raster.

    Parameters
    ----------
    track_px : (N, 2) array_like
        The track in raster pixel coordinates (col, row), in driving order.
    dist_m : (H, W) array
        :func:`distance_to_road_m` of the true road raster.
    gsd_m : float
        Raster pixel size (m); the raster is taken as square-pixelled (a north-up ortho).
    tol_m : float
        A sample farther than this from the road surface counts as off the road.
    step_m : float
        Sampling step along the track.
    beyond : shapely geometry, optional
        The road surface past the raster's edge (pixels): a world's roads run on past its picture.
    """
    xy = np.asarray(track_px, float).reshape(-1, 2)
    xy = xy[np.isfinite(xy).all(axis=1)]
    if len(xy) == 0:
        return RoadAdherence(0.0, 0, None, None, None, tol_m)
    driven = float(np.hypot(*np.diff(xy, axis=0).T).sum() * gsd_m)
    pts = resample_polyline(xy, step_m / gsd_m)
    d = _lookup_m(dist_m, pts, gsd_m, beyond)
    k = int(np.argmax(d))
    return RoadAdherence(driven_m=driven, samples=len(pts), off_road_share=float(np.mean(d > tol_m)),
                         max_excursion_m=float(d[k]), max_excursion_px=(float(pts[k, 0]), float(pts[k, 1])),
                         tol_m=tol_m)


@dataclasses.dataclass(frozen=True)
class TruthRaster:
    """A world's true roads as a distance raster, with its georeference."""

    dist_m: npt.NDArray[np.float32]
    georef: Any  # gcs.geo.georef.GeoReference
    gsd_m: float
    #: The world's roads past the edge of its picture (shapely, pixels), or None.
    beyond: Any = None

    def to_px(self, track_lonlat: npt.ArrayLike) -> npt.NDArray[np.float64]:
        """(lon, lat) rows -> (col, row) rows."""
        ll = np.asarray(track_lonlat, float).reshape(-1, 2)
        if len(ll) == 0:
            return ll
        col, row = self.georef.lonlat_to_pixel(ll[:, 0], ll[:, 1])
        return np.column_stack([col, row])

    def to_lonlat(self, col: float, row: float) -> tuple[float, float]:
        lon, lat = self.georef.pixel_to_lonlat(col, row)
        return float(lon), float(lat)


def load_truth(world: pathlib.Path) -> TruthRaster:
    """Read ``world.json`` and ``roads_truth.png`` of a world folder (raises OSError, ValueError, KeyError)."""
    import cv2

    from gcs.geo.georef import GeoReference

    meta = json.loads((world / "world.json").read_text())
    georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    img = cv2.imread(str(world / "roads_truth.png"), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise OSError(f"cannot read {world / 'roads_truth.png'}")
    gsd = float(meta["gsd_m"])
    return TruthRaster(distance_to_road_m(img > 0, gsd), georef, gsd, roads_beyond(world, georef, gsd))


def roads_beyond(world: pathlib.Path, georef: Any, gsd_m: float) -> Any:
    """The road surface the world's network has past its picture: ``prior_roads.geojson`` (the world's
    own centrelines, which run on past the ortho) at their widths, less the blockages; None without it."""
    import shapely

    try:
        roads = json.loads((world / "prior_roads.geojson").read_text())
    except (OSError, ValueError):
        return None
    try:
        blocks = json.loads((world / "blockages.geojson").read_text())["features"]
    except (OSError, ValueError, KeyError):
        blocks = []

    def px(coords: Any) -> npt.NDArray[np.float64]:
        c = np.asarray(coords, float)[:, :2]
        col, row = georef.lonlat_to_pixel(c[:, 0], c[:, 1])
        return np.column_stack([col, row])

    parts = [shapely.LineString(px(f["geometry"]["coordinates"])).buffer(
        float(f.get("properties", {}).get("width_m", 6.0)) / 2 / gsd_m, cap_style="flat")
        for f in roads.get("features", []) if (f.get("geometry") or {}).get("type") == "LineString"]
    if not parts:
        return None
    surface = shapely.unary_union(parts)
    for f in blocks:
        if (f.get("geometry") or {}).get("type") == "Polygon":
            surface = surface.difference(shapely.Polygon(px(f["geometry"]["coordinates"][0])))
    return surface


def track_on_truth(truth: TruthRaster, track_lonlat: npt.ArrayLike, *, tol_m: float = ROAD_TOL_M,
                   step_m: float = SAMPLE_STEP_M) -> RoadAdherence:
    """:func:`road_adherence` of a lon/lat track on a world's :class:`TruthRaster`."""
    return road_adherence(truth.to_px(track_lonlat), truth.dist_m, truth.gsd_m, tol_m=tol_m, step_m=step_m,
                          beyond=truth.beyond)
