"""The oracle's route: the true shortest passable way from a rover's start to its goal, past the picture too.

``world.json``'s ``grid_truth_m`` (``sitl.world.route``) is the shortest way on the world's true roads
*inside its picture*. The world's roads run on past the picture (``prior_roads.geojson``), the
simulated rover can drive them, and a route that leaves the picture for a few metres can be much
shorter: on sweep world 8901 the rover reached its goal after 665 m with 0 % of its track off the
road, against a "true shortest" of 913 m. An oracle longer than a drive that was actually made
flatters every time ratio, so the demo measures against :func:`true_shortest_m`: the same 8-connected
shortest path over the true road surface (1 m cells), on a grid that reaches ``pad_m`` past the
picture, where the cells are the world's roads beyond it at their widths, less the blockages
(:func:`gcs.geo.track_truth.roads_beyond`). An 8-connected grid measures a diagonal road up to 8 %
long (4 % on average over directions), so the oracle is, if anything, a little slow.
"""

from __future__ import annotations

import json
import math
import pathlib

import numpy as np

__all__ = ["oracle_shortest_m", "true_shortest_m"]


def true_shortest_m(world: pathlib.Path, start_lonlat: tuple[float, float], goal_lonlat: tuple[float, float], *,
                    cell_m: float = 1.0, pad_m: float = 80.0) -> float:
    """Shortest passable way (m) between two (lon, lat) over the world's true roads, inside its picture
    and ``pad_m`` past it; ``inf`` where none (raises OSError, ValueError, KeyError on a bad world)."""
    import cv2
    import shapely

    from gcs.geo.georef import GeoReference
    from gcs.geo.track_truth import roads_beyond
    from sitl.world.route import grid_path_length_m

    meta = json.loads((world / "world.json").read_text())
    georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    img = cv2.imread(str(world / "roads_truth.png"), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise OSError(f"cannot read {world / 'roads_truth.png'}")
    gsd = float(meta["gsd_m"])
    k = cell_m / gsd  # picture px per cell
    h, w = int(math.ceil(img.shape[0] / k)), int(math.ceil(img.shape[1] / k))
    inside = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) > 127
    p = int(math.ceil(pad_m / cell_m))
    grid = np.zeros((h + 2 * p, w + 2 * p), bool)
    grid[p:p + h, p:p + w] = inside
    beyond = roads_beyond(world, georef, gsd)
    if beyond is not None:
        shapely.prepare(beyond)
        rows, cols = np.nonzero(np.ones_like(grid))
        out = (rows < p) | (rows >= p + h) | (cols < p) | (cols >= p + w)
        rows, cols = rows[out], cols[out]
        x_px, y_px = (cols - p + 0.5) * k - 0.5, (rows - p + 0.5) * k - 0.5
        grid[rows, cols] = shapely.contains_xy(beyond, x_px, y_px)

    def cell(lonlat: tuple[float, float]) -> tuple[int, int]:
        x, y = (float(v) for v in georef.lonlat_to_pixel(*lonlat))
        return int((x + 0.5) / k) + p, int((y + 0.5) / k) + p

    return grid_path_length_m(grid, cell(start_lonlat), cell(goal_lonlat), cell_m)


def oracle_shortest_m(world: pathlib.Path, start: dict | None, goal: dict | None, route: dict | None) -> float | None:
    """:func:`true_shortest_m` between world.json's ``{lat_deg, lon_deg}`` start and goal; the world's own
    ``grid_truth_m`` (inside the picture only) where that cannot be computed, or is longer."""
    inside = (route or {}).get("grid_truth_m")
    try:
        d = true_shortest_m(world, (start["lon_deg"], start["lat_deg"]), (goal["lon_deg"], goal["lat_deg"]))
    except (OSError, ValueError, KeyError, TypeError):
        return inside
    if not math.isfinite(d):
        return inside
    return round(d, 1) if inside is None else round(min(d, float(inside)), 1)
