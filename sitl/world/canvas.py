"""The canvas the synthetic world is painted on, and the per-seed palette.

:class:`Canvas` holds the full-resolution RGB raster, the passable-road truth mask, the
shadow mask and a 1 m occupancy grid, and draws polygons and polylines given in raster
metres with ``cv2`` fixed-point coordinates (``SHIFT``). Part of :mod:`sitl.world.paint`.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

SHIFT = 4
ONE = 1 << SHIFT
OCC_GSD_M = 1.0
FloatArr = npt.NDArray[np.float64]
Color = tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class Palette:
    """Per-seed colours and lighting."""

    grass: FloatArr
    dry: FloatArr
    soil: FloatArr
    forest: FloatArr
    asphalt_lo: float
    asphalt_hi: float
    dirt: FloatArr
    paint_center: Color
    concrete: Color
    roofs: tuple[Color, ...]
    sun_az_rad: float
    shadow_len: float
    shadow_strength: float


def make_palette(rng: np.random.Generator) -> Palette:
    """Draw the world's colours and sun from ``rng``."""

    def jit(c, s):
        return np.clip(np.asarray(c, float) + rng.normal(0, s, 3), 0, 255)

    roofs_all = [(150, 70, 50), (175, 95, 65), (95, 95, 100), (120, 120, 118), (70, 72, 78),
                 (160, 160, 155), (110, 80, 60), (80, 95, 120), (60, 90, 70), (190, 185, 175),
                 (135, 50, 45)]
    pick = rng.choice(len(roofs_all), size=int(rng.integers(5, 9)), replace=False)
    roofs = tuple(tuple(int(v) for v in jit(roofs_all[i], 8)) for i in pick)
    # always at least one asphalt-like grey roof
    roofs = roofs + (tuple(int(v) for v in jit((88, 90, 92), 6)),)
    yellow = rng.random() < 0.5
    return Palette(
        grass=jit((82, 118, 52), 10), dry=jit((152, 148, 88), 10), soil=jit((138, 112, 84), 10),
        forest=jit((50, 72, 38), 6), asphalt_lo=float(rng.uniform(52, 70)),
        asphalt_hi=float(rng.uniform(105, 135)), dirt=jit((150, 126, 96), 12),
        paint_center=(225, 190, 60) if yellow else (228, 228, 222), concrete=(176, 172, 164),
        roofs=roofs, sun_az_rad=float(rng.uniform(0, 2 * math.pi)),
        shadow_len=float(1.0 / math.tan(math.radians(rng.uniform(38, 62)))),
        shadow_strength=float(rng.uniform(0.38, 0.55)),
    )


@dataclasses.dataclass(eq=False)
class Canvas:
    """Full-resolution RGB raster, passable-road mask, shadow mask, a 1 m occupancy grid and the
    rover obstacle layer."""

    img: npt.NDArray[np.uint8]
    truth: npt.NDArray[np.uint8]
    shadow: npt.NDArray[np.uint8]
    occ: npt.NDArray[np.uint8]
    gsd_m: float
    sun_az_rad: float = 0.0
    shadow_len: float = 1.0
    top: list = dataclasses.field(default_factory=list)  # deferred draws above the shadows
    obst: npt.NDArray[np.uint8] | None = None  # what a rover cannot cross (sitl.world.obstacles)

    def px(self, pts_m: npt.ArrayLike) -> npt.NDArray[np.int32]:
        """Metres -> fixed-point pixel coordinates for cv2 (``shift=SHIFT``)."""
        p = np.asarray(pts_m, float).reshape(-1, 2)
        return np.round((p / self.gsd_m - 0.5) * ONE).astype(np.int32).reshape(-1, 1, 2)

    def thick(self, width_m: float) -> int:
        """Line thickness in pixels."""
        return max(1, int(round(width_m / self.gsd_m)))

    def occ_px(self, pts_m: npt.ArrayLike) -> npt.NDArray[np.int32]:
        """Metres -> fixed-point occupancy-grid coordinates."""
        p = np.asarray(pts_m, float).reshape(-1, 2)
        return np.round((p / OCC_GSD_M - 0.5) * ONE).astype(np.int32).reshape(-1, 1, 2)

    def poly(self, pts_m: FloatArr, color: Color | int, img: np.ndarray | None = None) -> None:
        """Fill a polygon given in metres."""
        cv2.fillPoly(self.img if img is None else img, [self.px(pts_m)], color, cv2.LINE_AA
                     if img is None else cv2.LINE_8, SHIFT)

    def line(self, pts_m: FloatArr, color: Color | int, width_m: float, img=None, aa=True) -> None:
        """Draw a polyline given in metres."""
        cv2.polylines(self.img if img is None else img, [self.px(pts_m)], False, color,
                      self.thick(width_m), cv2.LINE_AA if aa else cv2.LINE_8, SHIFT)


def _rect(c: FloatArr, heading: float, length: float, width: float) -> FloatArr:
    co, si = math.cos(heading), math.sin(heading)
    box = np.array([[-length / 2, -width / 2], [length / 2, -width / 2],
                    [length / 2, width / 2], [-length / 2, width / 2]])
    return c + box @ np.array([[co, si], [-si, co]])
