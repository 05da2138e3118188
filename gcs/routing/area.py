"""The area of operations: rover routes stay inside it, as inside a fence (pure).

An operator bounds a response to an area (a polygon of lon, lat): outside it the aircraft do not map
and the rover is not sent, even where the prior road network runs on. ``gcs demo`` bounds it to its
world's picture, the only ground its camera can see: beyond, the prior roads can never be mapped, and
a rover routed there stood at the end of its map for good (sweep world 8203, 6 m past the picture's
edge, "nothing left to survey").
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["area_mask", "keep_inside"]


def area_mask(shape: tuple[int, int], georef, polygon_lonlat: Sequence[tuple[float, float]]) -> npt.NDArray[np.bool_]:
    """Pixels of a raster (``shape``, ``georef``: lon/lat <-> px) inside the polygon."""
    import cv2

    pts = np.asarray(polygon_lonlat, float).reshape(-1, 2)
    col, row = georef.lonlat_to_pixel(pts[:, 0], pts[:, 1])
    ring = np.round(np.column_stack([np.atleast_1d(col), np.atleast_1d(row)]) * 16).astype(np.int32)
    out = np.zeros(shape, np.uint8)
    cv2.fillPoly(out, [ring.reshape(-1, 1, 2)], 1, lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)


def keep_inside(road: npt.NDArray[np.bool_], georef, polygon_lonlat: Sequence[tuple[float, float]] | None
                ) -> npt.NDArray[np.bool_]:
    """The road raster with everything outside the polygon set to not-road (``road`` itself when None)."""
    if polygon_lonlat is None:
        return road
    return np.asarray(road, bool) & area_mask(road.shape, georef, polygon_lonlat)
