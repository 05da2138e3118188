"""The synthetic disaster world: a georeferenced orthophoto with road ground truth.

``generate_world(out_dir, ...)`` writes (INTERFACES.md §4):

- ``ortho.tif``: GeoTIFF, RGB uint8, north-up, WGS 84 / UTM (zone of the origin); ``ortho.png``
  the same raster as PNG, ``preview.jpg`` a small picture to look at;
- ``roads_truth.png``: uint8 0/255, the roads still passable after the disaster, same size;
- ``prior_roads.geojson``: the pre-disaster centrelines (RFC 7946 lon/lat LineStrings with
  ``id``, ``width_m``, ``kind`` main|local|narrow|dirt, ``surface`` asphalt|dirt);
- ``blockages.geojson``: Polygons (lon/lat) with ``kind`` debris|flood|trees and ``road_id``;
- ``obstacles.png``: uint8 classes of what a rover cannot cross (:mod:`sitl.world.obstacles`);
- ``world.json``: origin (the world's *centre*), EPSG, GSD, sizes, ``ortho_px_to_crs`` (pixel
  centre (col,row) -> (E,N), as ``GeoReference.px_to_crs``), ``ground_alt_m`` (the flat ground,
  AMSL), ``home``, and a suggested ``rover_start``/``rover_goal`` whose route must detour
  around a blockage (``rover_route`` holds the graph and grid-checked route lengths), and the
  fleet: ``rovers`` (a start, goal and route per rover, the first being ``rover_start``/
  ``rover_goal``/``rover_route``) and ``copters`` (a ``home`` per copter, the first being ``home``).

The default origin is ArduPilot SITL's default home (CMAC, -35.363261, 149.165230, 584 m AMSL),
so a real ``arducopter`` started without ``--home`` flies over the default world.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import math
import pathlib
import time
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from sitl.world.fleet import COPTER_STREAM, ROVER_STREAM, FleetError, choose_homes, choose_more_rovers, fleet_rng
from sitl.world.geo import Georef, transformer, utm_epsg
from sitl.world.obstacles import CLASSES, OBST_GSD_M, clear_trees_on_roads, write_layer
from sitl.world.paint import OCC_GSD_M, paint_world
from sitl.world.roads import Blockage, NetworkParams, RoadNetwork, choose_blockages, make_network
from sitl.world.route import RoverRoute, choose_rover_route

__all__ = ["DEFAULT_GROUND_ALT_M", "DEFAULT_ORIGIN", "World", "WorldError", "generate_world", "load_world"]

logger = logging.getLogger(__name__)

DEFAULT_ORIGIN = (-35.363261, 149.165230)  # (lat, lon): ArduPilot SITL CMAC home
DEFAULT_GROUND_ALT_M = 584.0
MAX_PIXELS = 400_000_000


class WorldError(ValueError):
    """A world folder or world parameter is invalid (the message names the file/field)."""


# --------------------------------------------------------------------------- generation
def _check_args(seed: int, size_m: tuple[float, float], gsd_m: float, origin, blockages: int) -> None:
    if not (isinstance(size_m, (tuple, list)) and len(size_m) == 2 and all(v > 0 for v in size_m)):
        raise WorldError(f"size_m must be two positive numbers (W, H) in metres, got {size_m!r}")
    if min(size_m) < 60.0:
        raise WorldError(f"size_m must be at least 60 m each way, got {size_m!r}")
    if not (0.02 <= gsd_m <= 2.0):
        raise WorldError(f"gsd_m must be in [0.02, 2.0] m/px, got {gsd_m!r}")
    if (size_m[0] / gsd_m) * (size_m[1] / gsd_m) > MAX_PIXELS:
        raise WorldError(f"world of {size_m} m at {gsd_m} m/px exceeds {MAX_PIXELS} pixels")
    lat, lon = origin
    if not (-80.0 <= lat <= 84.0 and -180.0 <= lon <= 180.0):
        raise WorldError(f"origin must be (lat, lon) inside the UTM range, got {origin!r}")
    if blockages < 0:
        raise WorldError(f"blockages must be >= 0, got {blockages}")


def _georef(origin: tuple[float, float], size_px: tuple[int, int], gsd_m: float) -> Georef:
    lat, lon = origin
    epsg = utm_epsg(lon, lat)
    e, n = transformer(4326, epsg).transform(lon, lat)
    west = round(e - size_px[0] * gsd_m / 2, 2)
    north = round(n + size_px[1] * gsd_m / 2, 2)
    return Georef.north_up(epsg, west_m=west, north_m=north, gsd_m=gsd_m)


def _m_to_lonlat(geo: Georef, pts_m: npt.ArrayLike) -> npt.NDArray[np.float64]:
    p = np.asarray(pts_m, float).reshape(-1, 2)
    gsd = geo.gsd_m
    lon, lat = geo.pixel_to_lonlat(p[:, 0] / gsd - 0.5, p[:, 1] / gsd - 0.5)
    return np.stack([lon, lat], axis=1)


def _roads_geojson(net: RoadNetwork, geo: Georef) -> dict[str, Any]:
    feats = []
    for r in net.roads:
        ll = _m_to_lonlat(geo, r.pts_m)
        feats.append({
            "type": "Feature",
            "properties": {"id": r.id, "width_m": r.width_m, "kind": r.kind, "surface": r.surface,
                           "u": r.u, "v": r.v},
            "geometry": {"type": "LineString", "coordinates": [[round(a, 8), round(b, 8)] for a, b in ll]},
        })
    return {"type": "FeatureCollection", "features": feats}


def _blockages_geojson(blocks: list[Blockage], geo: Georef) -> dict[str, Any]:
    feats = []
    for b in blocks:
        ring = _m_to_lonlat(geo, np.vstack([b.polygon_m, b.polygon_m[:1]]))
        if _ring_area(ring) < 0:  # RFC 7946: exterior rings counter-clockwise
            ring = ring[::-1]
        c = _m_to_lonlat(geo, b.centre_m)[0]
        feats.append({
            "type": "Feature",
            "properties": {"id": b.id, "kind": b.kind, "road_id": b.road_id,
                           "center_lon_deg": round(float(c[0]), 8), "center_lat_deg": round(float(c[1]), 8)},
            "geometry": {"type": "Polygon", "coordinates": [[[round(x, 8), round(y, 8)] for x, y in ring]]},
        })
    return {"type": "FeatureCollection", "features": feats}


def _ring_area(ring: npt.NDArray[np.float64]) -> float:
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def _lo_masks(net: RoadNetwork, blocks: list[Blockage], truth: npt.NDArray[np.uint8],
              gsd_m: float) -> tuple[np.ndarray, np.ndarray]:
    ow = int(math.ceil(net.size_m[0] / OCC_GSD_M))
    oh = int(math.ceil(net.size_m[1] / OCC_GSD_M))
    truth_lo = cv2.resize(truth, (ow, oh), interpolation=cv2.INTER_AREA) > 127
    prior = np.zeros((oh, ow), np.uint8)
    for r in net.roads:
        p = np.round((r.pts_m / OCC_GSD_M - 0.5) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(prior, [p], False, 255, max(1, int(round(r.width_m / OCC_GSD_M))), cv2.LINE_8, 4)
    return truth_lo, prior > 0


def _write_geotiff(path: pathlib.Path, img: np.ndarray, geo: Georef) -> None:
    import rasterio
    from rasterio.transform import Affine

    h, w = img.shape[:2]
    gt = geo.affine_gdal()
    profile = {"driver": "GTiff", "width": w, "height": h, "count": 3, "dtype": "uint8",
               "crs": f"EPSG:{geo.epsg}", "transform": Affine(gt[1], gt[2], gt[0], gt[4], gt[5], gt[3]),
               "tiled": True, "blockxsize": 512, "blockysize": 512, "interleave": "pixel",
               "photometric": "RGB"}
    with rasterio.open(path, "w", **profile) as dst:
        step = 2048
        for y in range(0, h, step):
            hh = min(step, h - y)
            block = np.ascontiguousarray(img[y:y + hh].transpose(2, 0, 1))
            dst.write(block, window=rasterio.windows.Window(0, y, w, hh))


def _write_pngs(out: pathlib.Path, img: np.ndarray) -> None:
    h, w = img.shape[:2]
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    ok = cv2.imwrite(str(out / "ortho.png"), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1,
                                                    cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY])
    scale = min(1.0, 2000.0 / max(w, h))
    small = cv2.resize(bgr, (max(1, int(w * scale)), max(1, int(h * scale))), interpolation=cv2.INTER_AREA)
    del bgr
    ok = ok and cv2.imwrite(str(out / "preview.jpg"), small, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if not ok:
        raise OSError(f"could not write ortho.png / preview.jpg in {out}")


def _write_rasters(out: pathlib.Path, img: np.ndarray, truth: np.ndarray, geo: Georef) -> None:
    """Write ortho.tif, ortho.png (+ preview.jpg) and roads_truth.png; the two big ones overlap
    (GDAL and libpng release the GIL, so the writes share the disk wait)."""
    import concurrent.futures

    with concurrent.futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="world-write") as pool:
        jobs = [pool.submit(_write_geotiff, out / "ortho.tif", img, geo), pool.submit(_write_pngs, out, img)]
        if not cv2.imwrite(str(out / "roads_truth.png"), truth, [cv2.IMWRITE_PNG_COMPRESSION, 3]):
            raise OSError(f"could not write {out / 'roads_truth.png'}")
        for job in jobs:
            job.result()


def _lat_lon(geo: Georef, p_m: tuple[float, float]) -> dict[str, float]:
    ll = _m_to_lonlat(geo, p_m)[0]
    return {"lat_deg": round(float(ll[1]), 8), "lon_deg": round(float(ll[0]), 8)}


def _rover_json(route: RoverRoute, geo: Georef, blocks: list[Blockage]) -> dict[str, Any]:
    return {
        "start": _lat_lon(geo, route.start_m),
        "goal": _lat_lon(geo, route.goal_m),
        "route": {
            "detour": route.detour,
            "graph_prior_m": round(route.graph_prior_m, 1), "graph_truth_m": round(route.graph_truth_m, 1),
            "grid_prior_m": round(route.grid_prior_m, 1), "grid_truth_m": round(route.grid_truth_m, 1),
            "blocked_road_ids": [b.road_id for b in blocks],
        },
    }


def _route_json(route: RoverRoute, geo: Georef, blocks: list[Blockage]) -> dict[str, Any]:
    r = _rover_json(route, geo, blocks)
    return {"rover_start": r["start"], "rover_goal": r["goal"], "rover_route": r["route"]}


@dataclasses.dataclass(frozen=True)
class _Site:
    """What the fleet is placed on: the network, its blockages and the 1 m road masks."""

    net: RoadNetwork
    blocks: list[Blockage]
    truth_lo: npt.NDArray[np.bool_]
    prior_lo: npt.NDArray[np.bool_]
    obst: npt.NDArray[np.uint8] | None


def _fleet_json(seed: int, rovers: int, copters: int, site: _Site, route: RoverRoute,
                home: dict[str, float], geo: Georef) -> dict[str, Any]:
    """``rovers`` and ``copters`` of world.json: the first of each is the world's own rover route
    and home; the others come from the fleet's random streams (:mod:`sitl.world.fleet`)."""
    net, blocks, truth_lo, prior_lo = site.net, site.blocks, site.truth_lo, site.prior_lo
    more = choose_more_rovers(net, blocks, truth_lo, prior_lo, OCC_GSD_M, route, rovers - 1,
                              fleet_rng(seed, ROVER_STREAM))
    centre = (net.size_m[0] / 2, net.size_m[1] / 2)
    homes = choose_homes(centre, copters - 1, truth_lo, site.obst, OCC_GSD_M, fleet_rng(seed, COPTER_STREAM))
    return {
        "rovers": [_rover_json(r, geo, blocks) for r in [route, *more]],
        "copters": [{"home": dict(home)}] + [{"home": {**_lat_lon(geo, h), "alt_m": home["alt_m"]}}
                                             for h in homes],
    }


def generate_world(
    out_dir: str | pathlib.Path,
    *,
    seed: int = 0,
    size_m: tuple[float, float] = (1200.0, 900.0),
    gsd_m: float = 0.1,
    origin: tuple[float, float] = DEFAULT_ORIGIN,
    blockages: int = 3,
    ground_alt_m: float = DEFAULT_GROUND_ALT_M,
    network: NetworkParams = NetworkParams(),
    rovers: int = 1,
    copters: int = 1,
) -> dict[str, Any]:
    """Generate a world folder and return its ``world.json`` content.

    Parameters
    ----------
    out_dir : path
        Folder to write (created if needed; existing world files are overwritten).
    seed : int
        Everything (layout, colours, noise) is deterministic for a seed.
    size_m : (float, float)
        Width (east) and height (north) in metres.
    gsd_m : float
        Ortho pixel size in metres.
    origin : (lat_deg, lon_deg)
        Geographic position of the world's centre.
    blockages : int
        How many roads to block (fewer if the network cannot lose more without splitting).
    ground_alt_m : float
        Altitude AMSL of the (flat) ground.
    network : NetworkParams
        Road network knobs.
    rovers, copters : int
        Fleet size: ``world.json`` lists a start/goal per rover (each forced around a
        blockage) and a home per copter (40 m apart on open road); the first rover and
        copter are ``rover_start``/``rover_goal`` and ``home``, the others are drawn from
        their own random streams, so the world itself does not depend on the fleet.

    Returns
    -------
    dict
        The ``world.json`` content (INTERFACES.md §4).

    Raises
    ------
    WorldError
        On a bad parameter (the message names it), or when the fleet does not fit.
    """
    _check_args(seed, size_m, gsd_m, origin, blockages)
    if rovers < 1 or copters < 1:
        raise WorldError(f"rovers and copters must be >= 1, got {rovers} and {copters}")
    t0 = time.perf_counter()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "world.json").unlink(missing_ok=True)  # written last: its presence marks a complete world
    size_px = (int(round(size_m[0] / gsd_m)), int(round(size_m[1] / gsd_m)))
    size_m = (size_px[0] * gsd_m, size_px[1] * gsd_m)
    geo = _georef(origin, size_px, gsd_m)
    rng = np.random.default_rng(seed)
    net = make_network(rng, size_m, network)
    blocks = choose_blockages(rng, net, blockages)
    cv, counts = paint_world(net, blocks, size_px, gsd_m, rng, seed)
    del cv.shadow
    truth_lo, prior_lo = _lo_masks(net, blocks, cv.truth, gsd_m)
    route = choose_rover_route(net, blocks, truth_lo, prior_lo, OCC_GSD_M, rng)
    t_paint = time.perf_counter() - t0
    _write_rasters(out, cv.img, cv.truth, geo)
    if cv.obst is not None:
        clear_trees_on_roads(cv.obst, cv.truth)
        write_layer(out / "obstacles.png", cv.obst)
    home = {"lat_deg": float(origin[0]), "lon_deg": float(origin[1]), "alt_m": float(ground_alt_m)}
    t_fleet = time.perf_counter()
    try:
        site = _Site(net, blocks, truth_lo, prior_lo, cv.obst)
        fleet = _fleet_json(seed, rovers, copters, site, route, home, geo)
    except FleetError as exc:
        raise WorldError(f"world {size_m[0]:g}x{size_m[1]:g} m: {exc}") from None
    t_fleet = time.perf_counter() - t_fleet
    (out / "prior_roads.geojson").write_text(json.dumps(_roads_geojson(net, geo)))
    (out / "blockages.geojson").write_text(json.dumps(_blockages_geojson(blocks, geo)))
    meta = {
        "version": 1, "seed": int(seed),
        "origin_lat_deg": float(origin[0]), "origin_lon_deg": float(origin[1]), "origin_is": "centre",
        "epsg": geo.epsg, "crs": f"EPSG:{geo.epsg}", "gsd_m": gsd_m,
        "size_m": [size_m[0], size_m[1]], "size_px": list(size_px),
        "ortho_px_to_crs": [list(r) for r in geo.px_to_crs], "ground_alt_m": float(ground_alt_m),
        "home": home,
        **_route_json(route, geo, blocks),
        **fleet,
        "blockages": len(blocks), "counts": counts,
        "obstacles_gsd_m": OBST_GSD_M, "obstacle_classes": {str(k): v for k, v in CLASSES.items()},
        "files": {"ortho": "ortho.tif", "ortho_png": "ortho.png", "roads_truth": "roads_truth.png",
                  "prior_roads": "prior_roads.geojson", "blockages": "blockages.geojson",
                  "obstacles": "obstacles.png"},
    }
    (out / "world.json").write_text(json.dumps(meta, indent=2))
    logger.info("world: %s %dx%d px in %.1f s (paint %.1f s, fleet %.1f s)", out, *size_px,
                time.perf_counter() - t0, t_paint, t_fleet)
    return meta


# --------------------------------------------------------------------------- loading
@dataclasses.dataclass(eq=False)
class World:
    """A loaded world folder.

    Attributes
    ----------
    ortho : (H, W, 3) uint8
        RGB orthophoto.
    roads_truth : (H, W) bool
        Passable roads.
    georef : Georef
        Ortho pixel -> UTM (``.px_to_crs``, ``.epsg``).
    meta : dict
        ``world.json``.
    path : pathlib.Path
        The folder.
    """

    ortho: npt.NDArray[np.uint8]
    roads_truth: npt.NDArray[np.bool_]
    georef: Georef
    meta: dict[str, Any]
    path: pathlib.Path
    _pyramid: list = dataclasses.field(default_factory=list, repr=False)

    @property
    def gsd_m(self) -> float:
        """Ortho pixel size in metres."""
        return float(self.meta["gsd_m"])

    @property
    def ground_alt_m(self) -> float:
        """Ground altitude AMSL in metres."""
        return float(self.meta["ground_alt_m"])

    @property
    def epsg(self) -> int:
        """EPSG code of the ortho CRS."""
        return self.georef.epsg

    def level(self, k: int) -> npt.NDArray[np.uint8]:
        """Pyramid level ``k`` (``cv2.pyrDown`` ``k`` times; level-k pixel x = level-0 pixel x / 2^k)."""
        if not self._pyramid:
            self._pyramid.append(self.ortho)
        while len(self._pyramid) <= k:
            self._pyramid.append(cv2.pyrDown(self._pyramid[-1]))
        return self._pyramid[k]

    def lonlat_to_px(self, lon_deg: Any, lat_deg: Any) -> tuple[Any, Any]:
        """Lon/lat -> ortho pixel (col, row)."""
        return self.georef.lonlat_to_pixel(lon_deg, lat_deg)

    def px_to_lonlat(self, col: Any, row: Any) -> tuple[Any, Any]:
        """Ortho pixel (col, row) -> lon/lat."""
        return self.georef.pixel_to_lonlat(col, row)


def _read_meta(d: pathlib.Path) -> dict[str, Any]:
    p = d / "world.json"
    try:
        meta = json.loads(p.read_text())
    except FileNotFoundError:
        raise WorldError(f"{p}: not found (is {d} a world folder? make one with `python -m sitl world`)") from None
    except json.JSONDecodeError as exc:
        raise WorldError(f"{p}: line {exc.lineno}: invalid JSON: {exc.msg}") from None
    for key in ("epsg", "gsd_m", "size_px", "ortho_px_to_crs", "ground_alt_m"):
        if key not in meta:
            raise WorldError(f"{p}: missing field {key!r}")
    return meta


@functools.lru_cache(maxsize=2)
def _load_cached(path: str, mtime_ns: int, with_truth: bool) -> World:
    return _load(pathlib.Path(path), with_truth)


def _load(d: pathlib.Path, with_truth: bool) -> World:
    import rasterio

    meta = _read_meta(d)
    try:
        geo = Georef.from_matrix(int(meta["epsg"]), meta["ortho_px_to_crs"])
    except (ValueError, TypeError) as exc:
        raise WorldError(f"{d / 'world.json'}: field 'ortho_px_to_crs': {exc}") from None
    tif = d / "ortho.tif"
    try:
        with rasterio.open(tif) as src:
            if src.count < 3:
                raise WorldError(f"{tif}: expected 3 bands (RGB), found {src.count}")
            gt = src.transform
            exp = geo.affine_gdal()
            got = (gt.c, gt.a, gt.b, gt.f, gt.d, gt.e)
            if max(abs(a - b) for a, b in zip(exp, got)) > 1e-6 or src.crs.to_epsg() != geo.epsg:
                raise WorldError(f"{tif}: georeference {got} EPSG:{src.crs.to_epsg()} does not match "
                                 f"world.json {exp} EPSG:{geo.epsg}")
            ortho = np.ascontiguousarray(src.read([1, 2, 3]).transpose(1, 2, 0))
    except rasterio.errors.RasterioIOError as exc:
        raise WorldError(f"{tif}: cannot read: {exc}") from None
    if list(ortho.shape[1::-1]) != list(meta["size_px"]):
        raise WorldError(f"{tif}: size {ortho.shape[1::-1]} differs from world.json size_px {meta['size_px']}")
    truth = np.zeros(ortho.shape[:2], bool)
    if with_truth:
        tp = d / "roads_truth.png"
        t = cv2.imread(str(tp), cv2.IMREAD_GRAYSCALE)
        if t is None or t.shape != ortho.shape[:2]:
            raise WorldError(f"{tp}: missing, unreadable or not the ortho's size")
        truth = t > 127
    return World(ortho, truth, geo, meta, d)


def load_world(world_dir: str | pathlib.Path, *, truth: bool = True, cache: bool = False) -> World:
    """Load a world folder written by :func:`generate_world`.

    Parameters
    ----------
    world_dir : path
        The folder.
    truth : bool
        Also read ``roads_truth.png`` (else ``roads_truth`` is all False).
    cache : bool
        Reuse a world loaded before from the same unchanged folder (the arrays are shared:
        do not modify them).

    Raises
    ------
    WorldError
        When a file is missing, unreadable, or inconsistent with ``world.json``.
    """
    d = pathlib.Path(world_dir)
    if cache:
        try:
            mtime = (d / "world.json").stat().st_mtime_ns
        except FileNotFoundError:
            raise WorldError(f"{d / 'world.json'}: not found") from None
        return _load_cached(str(d.resolve()), mtime, truth)
    return _load(d, truth)
