"""The world as the simulated rover meets it: obstacles it cannot drive through.

``python -m sitl rover --world DIR`` loads ``DIR/obstacles.png`` (:mod:`sitl.world.obstacles`)
and maps the vehicle's local north/east frame onto it with an affine fitted through the
exact transform (local -> lat/lon -> UTM -> raster; UTM is affine to well under a
centimetre over a world). :meth:`ObstacleMap.hit` is pure array lookup.
"""

from __future__ import annotations

import json
import logging
import math
import pathlib

import cv2
import numpy as np
import numpy.typing as npt

from sitl.autopilot.geo import offset_deg

__all__ = ["FOOTPRINT_RADIUS_M", "ObstacleMap", "WorldObstacleError"]

logger = logging.getLogger(__name__)

FOOTPRINT_RADIUS_M = 0.5  # the rover's footprint (ArduPilot SITL's rover is ~0.5 m long)
_PRIORITY = ("building", "water", "debris", "fallen_trees", "trees")
_RING = [(math.cos(a), math.sin(a)) for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]


class WorldObstacleError(ValueError):
    """The world folder has no usable obstacle layer (the message names the file)."""


class ObstacleMap:
    """Obstacle classes on a raster, queried in the vehicle's local frame.

    Parameters
    ----------
    grid : (H, W) uint8
        Class codes (0 = free).
    local_to_cell : (2, 3) float
        Affine from local ``(north_m, east_m, 1)`` to fractional cell ``(col, row)``.
    classes : dict
        Code -> name (``"building"``, ``"trees"`` ...).
    """

    def __init__(self, grid: npt.NDArray[np.uint8], local_to_cell: npt.NDArray[np.float64],
                 classes: dict[int, str]) -> None:
        self.grid = grid
        self.a = np.asarray(local_to_cell, float)
        self.classes = classes
        self._a = tuple(float(v) for v in self.a.ravel())  # the affine as Python floats (no array per query)
        # cells within the footprint's reach of an obstacle: elsewhere a footprint meets none (one lookup)
        reach = int(math.ceil(FOOTPRINT_RADIUS_M * float(np.abs(self.a[:, :2]).sum(1).max()))) + 2
        disk = np.ones((2 * reach + 1, 2 * reach + 1), np.uint8)
        self._near = cv2.dilate((np.asarray(grid) != 0).astype(np.uint8), disk) if np.size(grid) else np.zeros((0, 0), np.uint8)

    @classmethod
    def load(cls, world_dir: str | pathlib.Path, origin_lat: float, origin_lon: float) -> ObstacleMap:
        """Read a world folder for a vehicle whose local frame is centred on ``origin``.

        Raises
        ------
        WorldObstacleError
            When ``world.json`` or ``obstacles.png`` is missing or inconsistent (worlds made
            before the obstacle layer existed have none: make the world again).
        """
        from sitl.world.geo import Georef

        d = pathlib.Path(world_dir)
        try:
            meta = json.loads((d / "world.json").read_text())
            geo = Georef.from_matrix(int(meta["epsg"]), meta["ortho_px_to_crs"])
            gsd, cell = float(meta["gsd_m"]), float(meta["obstacles_gsd_m"])
            classes = {int(k): str(v) for k, v in meta["obstacle_classes"].items()}
        except FileNotFoundError:
            raise WorldObstacleError(f"{d / 'world.json'}: not found (make a world with `python -m sitl world`)") from None
        except (KeyError, ValueError, TypeError) as exc:
            raise WorldObstacleError(f"{d / 'world.json'}: no obstacle layer ({exc}); "
                                     "regenerate the world with this version of `python -m sitl world`") from None
        path = d / meta.get("files", {}).get("obstacles", "obstacles.png")
        grid = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if grid is None or grid.ndim != 2:
            raise WorldObstacleError(f"{path}: missing or not a single-band class raster")
        # fit local (n, e) -> cell (col, row) through exact conversions on a grid of points
        half = 0.5 * max(grid.shape) * cell
        ns, es = np.meshgrid(np.linspace(-half, half, 5), np.linspace(-half, half, 5))
        ne = np.stack([ns.ravel(), es.ravel()], 1)
        lat, lon = zip(*(offset_deg(origin_lat, origin_lon, n, e) for n, e in ne))
        col, row = geo.lonlat_to_pixel(np.array(lon), np.array(lat))
        x_m, y_m = (np.asarray(col) + 0.5) * gsd, (np.asarray(row) + 0.5) * gsd
        src = np.column_stack([ne, np.ones(len(ne))])
        sol, *_ = np.linalg.lstsq(src, np.column_stack([x_m / cell, y_m / cell]), rcond=None)
        logger.info("obstacles: %s %s cells of %.2f m", path, grid.shape[::-1], cell)
        return cls(grid, sol.T, classes)

    def cell_of(self, north_m: float, east_m: float) -> tuple[int, int]:
        """Cell ``(col, row)`` holding a local point."""
        a = self._a
        return (int(math.floor(a[0] * north_m + a[1] * east_m + a[2])),
                int(math.floor(a[3] * north_m + a[4] * east_m + a[5])))

    def kind_at(self, north_m: float, east_m: float) -> str | None:
        """Obstacle class name at a local point, or None (free, or off the world)."""
        col, row = self.cell_of(north_m, east_m)
        h, w = self.grid.shape
        if not (0 <= col < w and 0 <= row < h):
            return None
        code = int(self.grid[row, col])
        return self.classes.get(code, "obstacle") if code else None

    def hit(self, north_m: float, east_m: float, radius_m: float = FOOTPRINT_RADIUS_M) -> str | None:
        """The obstacle under a round footprint (centre, half radius and rim), or None.

        When the footprint touches several classes (a tree beside a wall) the most solid one is
        named: building, water, debris, fallen trees, then trees.
        """
        if radius_m <= FOOTPRINT_RADIUS_M:
            col, row = self.cell_of(north_m, east_m)
            h, w = self._near.shape
            if 0 <= col < w and 0 <= row < h and not self._near[row, col]:
                return None  # no obstacle within the footprint's reach of this cell
        found = set()
        for k in (0.0, 0.5, 1.0):
            ring = [(0.0, 0.0)] if k == 0.0 else _RING
            for cn, ce in ring:
                kind = self.kind_at(north_m + cn * radius_m * k, east_m + ce * radius_m * k)
                if kind is not None:
                    found.add(kind)
        if not found:
            return None
        return min(found, key=lambda k: (_PRIORITY.index(k) if k in _PRIORITY else len(_PRIORITY), k))
