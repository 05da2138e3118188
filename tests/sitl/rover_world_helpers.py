"""Finding a building with a clear straight approach in a generated world (for the rover tests)."""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import cv2
import numpy as np

from sitl.world.geo import Georef


@dataclasses.dataclass(frozen=True)
class Approach:
    """A start point, a target inside a building, and where the straight line meets its wall."""

    start: tuple[float, float]   # (lat, lon)
    target: tuple[float, float]
    edge: tuple[float, float]
    heading_deg: float           # from start towards target


def building_approach(world_dir: pathlib.Path, clear_m: float = 14.0, half_width_m: float = 1.5) -> Approach:
    """The biggest building reachable in a straight line over ``clear_m`` m of free ground
    (nothing at all within ``half_width_m`` of the line) right up to its wall."""
    meta = json.loads((world_dir / "world.json").read_text())
    geo = Georef.from_matrix(int(meta["epsg"]), meta["ortho_px_to_crs"])
    grid = cv2.imread(str(world_dir / "obstacles.png"), cv2.IMREAD_UNCHANGED)
    cell, gsd = float(meta["obstacles_gsd_m"]), float(meta["gsd_m"])
    h, w = grid.shape
    _, _, stats, cent = cv2.connectedComponentsWithStats((grid == 1).astype(np.uint8))

    def code(x_m: float, y_m: float) -> int:
        c, r = int(x_m / cell), int(y_m / cell)
        return int(grid[r, c]) if 0 <= c < w and 0 <= r < h else -1

    def lat_lon(x_m: float, y_m: float) -> tuple[float, float]:
        lon, lat = geo.pixel_to_lonlat(x_m / gsd - 0.5, y_m / gsd - 0.5)
        return float(lat), float(lon)

    for k in np.argsort(-stats[1:, cv2.CC_STAT_AREA]) + 1:
        cx, cy = (float(v) * cell for v in cent[k])  # raster metres: x east, y south
        if code(cx, cy) != 1:
            continue
        for ang in np.arange(0.0, 360.0, 10.0):
            ux, uy = math.cos(math.radians(ang)), math.sin(math.radians(ang))
            edge = 0.0
            while code(cx + ux * edge, cy + uy * edge) == 1:
                edge += 0.05
            corridor = [(cx + ux * t - uy * o, cy + uy * t + ux * o)
                        for t in np.arange(edge, edge + clear_m, 0.2)
                        for o in np.arange(-half_width_m, half_width_m + 0.01, 0.25)]
            if any(code(x, y) not in (0, 1) for x, y in corridor):
                continue
            if any(code(x, y) == 1 for x, y in corridor if (x - cx) * ux + (y - cy) * uy > edge + 0.3):
                continue
            start = lat_lon(cx + ux * (edge + clear_m - 1.0), cy + uy * (edge + clear_m - 1.0))
            heading = math.degrees(math.atan2(-ux, uy)) % 360.0  # towards the building: east -ux, north +uy
            return Approach(start, lat_lon(cx, cy), lat_lon(cx + ux * edge, cy + uy * edge), heading)
    raise AssertionError(f"no building in {world_dir} has a clear straight approach")
