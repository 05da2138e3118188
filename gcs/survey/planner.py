"""The survey planner: road network + start/goal + camera -> ordered waypoints (thesis §4.1).

Pipeline (all pure, metres in the network's UTM frame):

1. :func:`gcs.survey.corridor.build_corridor`: snap, Dijkstra, corridor road points;
2. :func:`gcs.survey.corridor.prune_covered`: drop points another waypoint's
   image covers (radius :attr:`CameraGeometry.cover_radius_m`), unless ``prune=False``;
3. :func:`gcs.survey.wave.plan_wave` (traveling wave of open tours) and/or
   :func:`gcs.survey.wave.plan_lawnmower` over the corridor polygon; ``pattern="auto"``
   keeps the shorter flight (both image every corridor point).

:func:`plan_survey` returns a :class:`SurveyPlan`; :meth:`SurveyPlan.mission_items`,
:meth:`SurveyPlan.geojson` and :meth:`SurveyPlan.summary` give what ``gcs plan`` writes.
"""

from __future__ import annotations

import dataclasses
import logging
from typing import Any

import numpy as np
import numpy.typing as npt

from autopilot_bridge.types import MissionItem
from gcs.survey.camera import CameraGeometry
from gcs.survey.corridor import Corridor, CorridorParams, build_corridor, prune_covered, thin_path
from gcs.survey.mission import build_mission
from gcs.survey.roadnet import RoadNetwork
from gcs.survey.tsp import TspParams
from gcs.survey.wave import (
    LawnmowerPlan,
    WavePlan,
    band_lengths,
    path_length,
    plan_lawnmower,
    plan_wave,
)

__all__ = ["PATTERNS", "SurveyParams", "SurveyPlan", "plan_from_corridor", "plan_survey"]

logger = logging.getLogger(__name__)

PATTERNS = ("wave", "lawnmower", "auto")


@dataclasses.dataclass(frozen=True)
class SurveyParams:
    """Survey-planning knobs (the camera geometry is passed separately).

    Parameters
    ----------
    corridor : CorridorParams
    bands : int or None
        Number of traveling-wave bands (``band_width_m`` wins when set).
    band_width_m : float or None
    prune : bool
        Footprint pruning of covered points.
    pattern : {"wave", "lawnmower", "auto"}
    solver : {"elkai", "numpy"}
    tsp : TspParams
    global_tour : bool
        Also compute the one-tour length for comparison.
    min_band_width_m : float or None
        Bands narrower than this are merged (fewer bands): a band thinner than the
        image footprint only adds zig-zags. None: the across-track footprint; 0: off.
    thin : bool
        With ``prune``, also drop tour waypoints whose removal keeps every corridor
        point within the cover radius of the flight line (:func:`thin_path`).
    """

    corridor: CorridorParams = CorridorParams()
    bands: int | None = 8
    band_width_m: float | None = None
    prune: bool = True
    pattern: str = "wave"
    solver: str = "elkai"
    tsp: TspParams = TspParams()
    global_tour: bool = True
    min_band_width_m: float | None = None
    thin: bool = True

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")


@dataclasses.dataclass(frozen=True, eq=False)
class SurveyPlan:
    """A planned survey.

    Attributes
    ----------
    network : RoadNetwork
    corridor : Corridor
    geometry : CameraGeometry
    candidates_xy_m : (N, 2) array
        Corridor points after pruning (the waypoints the wave visits).
    waypoints_xy_m : (K, 2) array
        Flight waypoints in order (start excluded).
    band_of : (K,) int array
        Band of each waypoint (-1 for lawnmower lane ends).
    pattern : str
        ``"wave"`` or ``"lawnmower"`` (what was chosen).
    length_m : float
        Flight length from the start through the waypoints.
    wave, lawnmower : WavePlan / LawnmowerPlan or None
        The alternatives computed.
    """

    network: RoadNetwork
    corridor: Corridor
    geometry: CameraGeometry
    candidates_xy_m: npt.NDArray[np.float64]
    waypoints_xy_m: npt.NDArray[np.float64]
    band_of: npt.NDArray[np.int64]
    pattern: str
    length_m: float
    wave: WavePlan | None
    lawnmower: LawnmowerPlan | None
    params: SurveyParams
    excluded_points: int = 0
    blocked_edges: int = 0

    @property
    def start_xy_m(self) -> npt.NDArray[np.float64]:
        """Where the flight starts (the snapped start)."""
        return self.corridor.start_xy_m

    @property
    def global_tour_m(self) -> float:
        """One fixed-start open tour over the same waypoints (NaN when not computed)."""
        return self.wave.global_tour_m if self.wave is not None else float("nan")

    def waypoints_lonlat(self) -> list[tuple[float, float]]:
        """Waypoints as (lon, lat)."""
        if self.waypoints_xy_m.size == 0:
            return []
        return [tuple(map(float, p)) for p in self.network.to_lonlat(self.waypoints_xy_m)]

    def start_lonlat(self) -> tuple[float, float]:
        """The snapped start as (lon, lat)."""
        lon, lat = self.network.to_lonlat(self.start_xy_m)
        return float(lon), float(lat)

    def mission_items(self, *, home_lonlat: tuple[float, float] | None = None,
                      home_alt_msl_m: float = 0.0) -> list[MissionItem]:
        """The ArduPilot mission (see :func:`gcs.survey.mission.build_mission`)."""
        g = self.geometry
        return build_mission(self.waypoints_lonlat(), home_lonlat=home_lonlat or self.start_lonlat(),
                             alt_m=g.alt_m, speed_m_s=g.speed_m_s, trigger_distance_m=g.trigger_distance_m,
                             home_alt_msl_m=home_alt_msl_m)

    def polygon_lonlat(self) -> list[tuple[float, float]]:
        """The survey area (convex hull of the corridor points) as a closed-free (lon, lat) ring."""
        import shapely

        pts = np.vstack((self.corridor.points_xy_m, self.start_xy_m[None, :], self.corridor.goal_xy_m[None, :]))
        hull = shapely.MultiPoint(pts).convex_hull.buffer(1.0)
        ring = shapely.get_coordinates(hull.exterior)[:-1]
        return [tuple(map(float, p)) for p in self.network.to_lonlat(ring)]

    def survey_dict(self) -> dict[str, Any]:
        """Survey parameters for ``save_mission(..., survey=...)`` (QGC CameraCalc)."""
        g = self.geometry
        c = g.camera
        return {
            "polygon_lonlat": self.polygon_lonlat(),
            "alt_m": g.alt_m,
            "trigger_distance_m": g.trigger_distance_m,
            "lane_spacing_m": g.lane_spacing_m,
            "camera_name": c.name,
            "focal_length_mm": c.focal_mm,
            "sensor_width_mm": c.sensor_w_mm,
            "sensor_height_mm": c.sensor_h_mm,
            "image_width_px": c.image_w_px,
            "image_height_px": c.image_h_px,
            "landscape": c.landscape,
            "front_overlap_pct": 100.0 * g.overlap,
            "side_overlap_pct": 100.0 * g.sidelap,
            "gsd_cm_px": g.gsd_cm,
            "min_trigger_interval_s": c.min_interval_s,
            "camera_shots": self.expected_shots(),
        }

    def expected_shots(self) -> int:
        """Pictures the camera takes over the survey path (one at the start, then every trigger distance)."""
        return int(self.length_m // self.geometry.trigger_distance_m) + 1

    def summary(self) -> dict[str, Any]:
        """The ``gcs plan --json`` summary (``ms`` is added by the caller)."""
        g = self.geometry
        return {
            "waypoints": int(self.waypoints_xy_m.shape[0]),
            "length_m": round(self.length_m, 1),
            "trigger_distance_m": round(g.trigger_distance_m, 3),
            "lane_spacing_m": round(g.lane_spacing_m, 3),
            "gsd_cm": round(g.gsd_cm, 3),
            "bands": self.wave.n_bands if (self.wave is not None and self.pattern == "wave") else 0,
            "global_tour_m": None if not np.isfinite(self.global_tour_m) else round(self.global_tour_m, 1),
            "pattern": self.pattern,
            "wave_length_m": None if self.wave is None else round(self.wave.length_m, 1),
            "lawnmower_length_m": None if self.lawnmower is None else round(self.lawnmower.length_m, 1),
            "corridor_points": int(self.corridor.points_xy_m.shape[0]),
            "path_length_m": None if not self.corridor.connected else round(self.corridor.path_length_m, 1),
            "connected": self.corridor.connected,
            "footprint_m": [round(g.footprint_across_m, 2), round(g.footprint_along_m, 2)],
            "cover_radius_m": round(g.cover_radius_m, 2),
            "shot_interval_s": round(g.shot_interval_s, 3),
            "expected_shots": self.expected_shots(),
            "camera": g.camera.name,
            "altitude_m": g.alt_m,
            "speed_m_s": g.speed_m_s,
            "warnings": list(g.warnings),
            "epsg": self.network.epsg,
        }

    def geojson(self) -> dict[str, Any]:
        """Corridor points, waypoints (with band and order), bands, path and the shortest road path."""
        net = self.network
        feats: list[dict[str, Any]] = []
        for p in net.to_lonlat(self.corridor.points_xy_m).tolist() if self.corridor.points_xy_m.size else []:
            feats.append(_feature("Point", p, kind="corridor_point"))
        for k, (p, b) in enumerate(zip(self.waypoints_lonlat(), self.band_of.tolist())):
            feats.append(_feature("Point", list(p), kind="waypoint", order=k + 1, band=int(b)))
        path = np.vstack((self.start_xy_m[None, :], self.waypoints_xy_m)) if self.waypoints_xy_m.size else None
        if path is not None and len(path) > 1:
            feats.append(_feature("LineString", net.to_lonlat(path).tolist(), kind="flight_path",
                                  pattern=self.pattern, length_m=round(self.length_m, 1)))
        if self.corridor.path_xy_m.shape[0] > 1:
            feats.append(_feature("LineString", net.to_lonlat(self.corridor.path_xy_m).tolist(), kind="road_path",
                                  length_m=round(self.corridor.path_length_m, 1)))
        feats.extend(self._band_features())
        feats.append(_feature("Point", list(self.start_lonlat()), kind="start"))
        feats.append(_feature("Point", net.to_lonlat(self.corridor.goal_xy_m).tolist(), kind="goal"))
        return {"type": "FeatureCollection", "features": feats}

    def _band_features(self) -> list[dict[str, Any]]:
        import shapely

        if self.wave is None or self.pattern != "wave":
            return []
        out = []
        start = shapely.Point(self.start_xy_m)
        edges = self.wave.edges_m
        for b in range(len(edges) - 1):
            ring = start.buffer(float(edges[b + 1]), quad_segs=16)
            if edges[b] > 0:
                ring = ring.difference(start.buffer(float(edges[b]), quad_segs=16))
            coords = [self.network.to_lonlat(shapely.get_coordinates(r)).tolist()
                      for r in [ring.exterior, *ring.interiors]]
            out.append(_feature("Polygon", coords, kind="band", band=b, inner_m=round(float(edges[b]), 1),
                                outer_m=round(float(edges[b + 1]), 1)))
        return out


def _feature(geom_type: str, coords: Any, **props: Any) -> dict[str, Any]:
    return {"type": "Feature", "geometry": {"type": geom_type, "coordinates": coords}, "properties": props}


def plan_survey(
    network: RoadNetwork,
    start_xy_m: npt.ArrayLike,
    goal_xy_m: npt.ArrayLike,
    geometry: CameraGeometry,
    *,
    params: SurveyParams = SurveyParams(),
) -> SurveyPlan:
    """Plan a survey of the roads between start and goal.

    Raises
    ------
    gcs.survey.roadnet.RoadNetworkError
        From the corridor (no roads, start/goal off the network, not connected).
    """
    corridor = build_corridor(network, start_xy_m, goal_xy_m, params=params.corridor)
    return plan_from_corridor(corridor, geometry, params=params)


def plan_from_corridor(
    corridor: Corridor,
    geometry: CameraGeometry,
    *,
    params: SurveyParams = SurveyParams(),
    excluded_points: int = 0,
    blocked_edges: int = 0,
) -> SurveyPlan:
    """Prune, order and pick the pattern for an already built corridor."""
    pts = corridor.points_xy_m
    start = corridor.start_xy_m
    if params.prune and pts.shape[0]:
        pts = pts[prune_covered(pts, start, cover_radius_m=geometry.cover_radius_m)]
    wave = lawn = None
    if params.pattern in ("wave", "auto"):
        bands, width = _effective_bands(pts, start, geometry, params)
        wave = plan_wave(pts, start, bands=bands, band_width_m=width,
                         solver=params.solver, tsp=params.tsp, global_tour=params.global_tour)
        if params.prune and params.thin:
            wave = _thin_wave(wave, corridor.points_xy_m, geometry.cover_radius_m)
    if params.pattern in ("lawnmower", "auto") and corridor.points_xy_m.shape[0]:
        lawn = plan_lawnmower(_corridor_polygon(corridor, geometry), start, corridor.goal_xy_m,
                              lane_spacing_m=geometry.lane_spacing_m)
    use_lawn = lawn is not None and (wave is None or lawn.length_m < wave.length_m)
    if use_lawn:
        assert lawn is not None
        wps = lawn.path_xy_m[1:]
        band = np.full(wps.shape[0], -1, np.int64)
        pattern, length = "lawnmower", lawn.length_m
    elif wave is not None:
        wps = wave.path_xy_m[1:]
        band, pattern, length = wave.band_of, "wave", wave.length_m
    else:
        wps, band, pattern, length = np.zeros((0, 2)), np.zeros(0, np.int64), params.pattern, 0.0
    wps, band = _from_start(np.asarray(wps, float).reshape(-1, 2), np.asarray(band, np.int64), start)
    logger.info("survey: %s, %d waypoints, %.0f m (wave %s m, lawnmower %s m)", pattern, wps.shape[0], length,
                None if wave is None else round(wave.length_m), None if lawn is None else round(lawn.length_m))
    return SurveyPlan(corridor.network, corridor, geometry, pts, np.asarray(wps, float).reshape(-1, 2), band,
                      pattern, float(length), wave, lawn, params, excluded_points, blocked_edges)


#: A first survey waypoint this close to the start needs no leg of its own.
START_LEG_MIN_M = 2.0


def _from_start(wps: npt.NDArray[np.float64], band: npt.NDArray[np.int64],
                start: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """The waypoints with the start first: the path (and the pruning that counted points near its
    first leg as covered) begins there, while the aircraft comes from its own home, which may be far
    off (a replan from the rover): without it the first leg, and what only it covers, is never flown."""
    if not wps.shape[0] or float(np.hypot(*(wps[0] - start))) < START_LEG_MIN_M:
        return wps, band
    return np.vstack((np.asarray(start, float)[None, :], wps)), np.concatenate((band[:1], band))


def _thin_wave(wave: WavePlan, points: npt.NDArray[np.float64], radius_m: float) -> WavePlan:
    """The wave (and its one-tour comparison) with the waypoints the flight line makes redundant removed."""
    keep = thin_path(wave.path_xy_m, points, cover_radius_m=radius_m)
    path = wave.path_xy_m[keep]
    band = wave.band_of[keep[1:] - 1]
    glob, gpath = wave.global_tour_m, wave.global_path_xy_m
    if gpath is not None:
        gpath = gpath[thin_path(gpath, points, cover_radius_m=radius_m)]
        glob = path_length(gpath)
    return dataclasses.replace(wave, order=wave.order[keep[1:] - 1], band_of=band, path_xy_m=path,
                               length_m=path_length(path), band_lengths_m=band_lengths(path, band),
                               global_tour_m=glob, global_path_xy_m=gpath)


def _effective_bands(pts: npt.NDArray[np.float64], start: npt.NDArray[np.float64], geometry: CameraGeometry,
                     params: SurveyParams) -> tuple[int | None, float | None]:
    """Bands and band width after merging bands thinner than ``min_band_width_m``."""
    min_w = geometry.footprint_across_m if params.min_band_width_m is None else params.min_band_width_m
    if params.band_width_m is not None:
        return params.bands, max(params.band_width_m, min_w)
    far = float(np.hypot(*(pts - start).T).max()) if pts.size else 0.0
    bands = params.bands or 1
    if min_w > 0 and far > 0:
        fit = max(1, int(far // min_w))
        if fit < bands:
            logger.info("survey: %d bands would be %.0f m wide (< %.0f m): using %d", bands, far / bands, min_w, fit)
            bands = fit
    return bands, None


def _corridor_polygon(corridor: Corridor, geometry: CameraGeometry) -> object:
    """The area to mow: the corridor road points grown by half a lane (so every point is inside)."""
    import shapely

    r = 0.5 * geometry.lane_spacing_m
    return shapely.union_all(shapely.buffer(shapely.points(corridor.points_xy_m), r, quad_segs=4))


