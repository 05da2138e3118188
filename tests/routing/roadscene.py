"""Small road scenes for the on-the-road tests: true centrelines, the map the GCS would hold, and an
independent check of a driven polyline against the true road (shapely geometry, not the rasters)."""

from __future__ import annotations

import dataclasses

import numpy as np
import shapely

from gcs.daemon.types import RoadSnapshot
from gcs.geo.crs import LocalFrame
from gcs.geo.georef import GeoReference
from gcs.roads.passability import PassabilityMap
from gcs.roads.routable import routing_layers
from gcs.routing.network import RoadGraph

GSD_M = 0.2
EPSG = 32755
HOME = (149.16523, -35.363261)


def arc(cx: float, cy: float, r: float, a0_deg: float, a1_deg: float, n: int = 60) -> np.ndarray:
    """Points (px) of a circular arc, image axes (y down)."""
    a = np.radians(np.linspace(a0_deg, a1_deg, n))
    return np.column_stack([cx + r * np.cos(a), cy - r * np.sin(a)])


@dataclasses.dataclass
class Scene:
    """Roads (px centrelines, width m), the rasters the daemon routes on, and the georeference."""

    lines: list[tuple[np.ndarray, float]]
    shape: tuple[int, int]
    detected: np.ndarray | None = None
    known: np.ndarray | None = None
    seen_frames: int = 6
    codes: np.ndarray | None = None  # stretch verdicts (1 passable, -1 blocked, 0 unknown); default: passable
    # where some frame saw it (``known``), unknown elsewhere

    def __post_init__(self) -> None:
        h, w = self.shape
        e, n = LocalFrame(EPSG).to_xy(*HOME)
        self.georef = GeoReference.from_origin(epsg=EPSG, east_m=float(e), north_m=float(n), gsd_m=GSD_M,
                                               width=w, height=h)
        self.pmap = PassabilityMap(self.lines, GSD_M, model=False)
        if self.codes is None:
            seen = np.ones((h, w), bool) if self.known is None else self.known
            c = np.array([s.centre_px for s in self.pmap.stretches]).round().astype(int)
            inside = (c[:, 0] >= 0) & (c[:, 0] < w) & (c[:, 1] >= 0) & (c[:, 1] < h)
            codes = np.zeros(len(self.pmap), np.int8)
            codes[inside] = seen[c[inside, 1], c[inside, 0]]
        else:
            codes = self.codes
        self.pmap.state_codes = lambda: codes  # type: ignore[method-assign]

    def snapshot(self, *, new_tracks=True, network: bool = True) -> RoadSnapshot:
        h, w = self.shape
        detected = np.zeros((h, w), bool) if self.detected is None else self.detected
        known = np.ones((h, w), bool) if self.known is None else self.known
        seen = np.where(known, self.seen_frames, 0).astype(np.uint16)
        kw = {} if new_tracks is True else {"new_tracks": new_tracks}
        road, kn = routing_layers(self.pmap, (0, 0, w, h), detected, known, seen=seen, **kw)
        graph = RoadGraph.build(self.pmap.lines) if network else None
        return RoadSnapshot(road, self.georef, 10, known=kn, network=graph)

    def lonlat(self, xy) -> tuple[float, float]:
        lon, lat = self.georef.pixel_to_lonlat(float(xy[0]), float(xy[1]))
        return float(lon), float(lat)

    def px(self, lonlat) -> np.ndarray:
        c, r = self.georef.lonlat_to_pixel(np.asarray([p[0] for p in lonlat]), np.asarray([p[1] for p in lonlat]))
        return np.column_stack([np.atleast_1d(c), np.atleast_1d(r)])


def excursion_m(scene: Scene, truth_lines: list[tuple[np.ndarray, float]], polyline_px: np.ndarray,
                rover_width_m: float = 1.0, step_m: float = 0.1) -> float:
    """How far (m) the rover's body, driving ``polyline_px`` in straight legs, leaves the true road: the
    largest excess of a sample's distance to the nearest true centreline over that road's half-width
    less half the rover (0 when it stays on)."""
    roads = [(shapely.LineString(p * GSD_M), wd) for p, wd in truth_lines]
    q = np.asarray(polyline_px, float) * GSD_M
    worst = 0.0
    for a, b in zip(q[:-1], q[1:]):
        n = max(2, int(np.ceil(np.hypot(*(b - a)) / step_m)) + 1)
        for t in np.linspace(0.0, 1.0, n):
            p = shapely.Point(a + (b - a) * t)
            excess = min(line.distance(p) - (wd / 2 - rover_width_m / 2) for line, wd in roads)
            worst = max(worst, excess)
    return worst
