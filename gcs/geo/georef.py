"""Pixel <-> world mapping of a mosaic or road raster, and its ``georef.json``.

A :class:`GeoReference` is a 3x3 homography from raster pixel coordinates
``(col, row, 1)`` (pixel centres at integer coordinates) to projected
coordinates ``(easting_m, northing_m, 1)`` in ``EPSG:epsg``. An affine
georeference is the special case whose last row is ``[0, 0, 1]``.

``georef.json``::

    {"epsg": 32615, "crs": "EPSG:32615",
     "px_to_crs": [[a, b, c], [d, e, f], [g, h, i]],
     "width": W, "height": H, "residual_rms_m": 1.2, "n_points": 18,
     "model": "affine" | "similarity" | "homography"}
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.geo.crs import LocalFrame

__all__ = ["GeoReference"]


def _apply(h: npt.NDArray[np.float64], x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[Any, Any]:
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return (h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w, (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w


@dataclasses.dataclass(frozen=True)
class GeoReference:
    """Raster pixel -> projected CRS homography.

    Examples
    --------
    >>> g = GeoReference.from_origin(epsg=32615, east_m=500000.0, north_m=5180000.0, gsd_m=0.5,
    ...                              width=100, height=80)
    >>> [float(v) for v in g.pixel_to_crs(10, 20)]
    [500005.0, 5179990.0]
    >>> [round(float(v), 6) for v in g.crs_to_pixel(500005.0, 5179990.0)]
    [10.0, 20.0]
    """

    epsg: int
    px_to_crs: tuple[tuple[float, float, float], ...]
    width: int = 0
    height: int = 0
    residual_rms_m: float = float("nan")
    n_points: int = 0
    model: str = "affine"

    def __post_init__(self) -> None:
        h = np.asarray(self.px_to_crs, float)
        if h.shape != (3, 3) or not np.all(np.isfinite(h)):
            raise ValueError(f"px_to_crs must be a finite 3x3 matrix, got {h!r}")
        if abs(np.linalg.det(h)) < 1e-18:
            raise ValueError("px_to_crs is singular")

    # -- construction -----------------------------------------------------------------
    @classmethod
    def from_matrix(cls, epsg: int, matrix: npt.ArrayLike, **kw: Any) -> "GeoReference":
        """Build from any 3x3 array-like."""
        h = np.asarray(matrix, float)
        h = h / h[2, 2]
        return cls(epsg=epsg, px_to_crs=tuple(tuple(float(v) for v in row) for row in h), **kw)

    @classmethod
    def from_origin(
        cls, *, epsg: int, east_m: float, north_m: float, gsd_m: float, width: int = 0, height: int = 0
    ) -> "GeoReference":
        """North-up raster whose pixel (0, 0) centre is at ``(east_m, north_m)``."""
        h = [[gsd_m, 0.0, east_m], [0.0, -gsd_m, north_m], [0.0, 0.0, 1.0]]
        return cls.from_matrix(epsg, h, width=width, height=height, model="affine")

    # -- properties -------------------------------------------------------------------
    @property
    def matrix(self) -> npt.NDArray[np.float64]:
        """The pixel -> CRS matrix as an array."""
        return np.asarray(self.px_to_crs, float)

    @property
    def inverse(self) -> npt.NDArray[np.float64]:
        """The CRS -> pixel matrix."""
        return np.linalg.inv(self.matrix)

    @property
    def frame(self) -> LocalFrame:
        """The projected CRS as a :class:`LocalFrame`."""
        return LocalFrame(self.epsg)

    @property
    def gsd_m(self) -> float:
        """Mean ground size of one pixel at the raster centre, in metres."""
        cx, cy = self.width / 2.0, self.height / 2.0
        e0, n0 = self.pixel_to_crs(cx, cy)
        e1, n1 = self.pixel_to_crs(cx + 1.0, cy)
        e2, n2 = self.pixel_to_crs(cx, cy + 1.0)
        return 0.5 * (math.hypot(e1 - e0, n1 - n0) + math.hypot(e2 - e0, n2 - n0))

    @property
    def is_affine(self) -> bool:
        """Whether the last row is ``[0, 0, 1]``."""
        h = self.matrix
        return abs(h[2, 0]) < 1e-15 and abs(h[2, 1]) < 1e-15

    def affine_gdal(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform (pixel *corner* origin) of an affine georeference."""
        if not self.is_affine:
            raise ValueError("georeference is not affine; no GDAL geotransform")
        h = self.matrix
        # pixel centre (0,0) -> corner (-0.5,-0.5)
        x0 = h[0, 2] - 0.5 * h[0, 0] - 0.5 * h[0, 1]
        y0 = h[1, 2] - 0.5 * h[1, 0] - 0.5 * h[1, 1]
        return (float(x0), float(h[0, 0]), float(h[0, 1]), float(y0), float(h[1, 0]), float(h[1, 1]))

    # -- mapping ----------------------------------------------------------------------
    def pixel_to_crs(self, col: npt.ArrayLike, row: npt.ArrayLike) -> tuple[Any, Any]:
        """Map pixel coordinates to easting/northing (metres)."""
        return _apply(self.matrix, col, row)

    def crs_to_pixel(self, e_m: npt.ArrayLike, n_m: npt.ArrayLike) -> tuple[Any, Any]:
        """Map easting/northing (metres) to pixel coordinates."""
        return _apply(self.inverse, e_m, n_m)

    def pixel_to_lonlat(self, col: npt.ArrayLike, row: npt.ArrayLike) -> tuple[Any, Any]:
        """Map pixel coordinates to lon/lat (degrees)."""
        e, n = self.pixel_to_crs(col, row)
        return self.frame.to_lonlat(e, n)

    def lonlat_to_pixel(self, lon_deg: npt.ArrayLike, lat_deg: npt.ArrayLike) -> tuple[Any, Any]:
        """Map lon/lat (degrees) to pixel coordinates."""
        e, n = self.frame.to_xy(lon_deg, lat_deg)
        return self.crs_to_pixel(e, n)

    # -- serialisation ----------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``georef.json`` content."""
        return {
            "epsg": self.epsg,
            "crs": f"EPSG:{self.epsg}",
            "px_to_crs": [list(r) for r in self.px_to_crs],
            "width": self.width,
            "height": self.height,
            "residual_rms_m": None if math.isnan(self.residual_rms_m) else self.residual_rms_m,
            "n_points": self.n_points,
            "model": self.model,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "GeoReference":
        """Parse ``georef.json`` content; raises ``ValueError`` naming the bad field."""
        try:
            epsg = int(d["epsg"])
            h = d["px_to_crs"]
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"georef: missing or bad field: {exc}") from exc
        rms = d.get("residual_rms_m")
        return cls.from_matrix(
            epsg,
            h,
            width=int(d.get("width", 0)),
            height=int(d.get("height", 0)),
            residual_rms_m=float("nan") if rms is None else float(rms),
            n_points=int(d.get("n_points", 0)),
            model=str(d.get("model", "homography")),
        )

    def dumps(self) -> str:
        """Serialise to JSON text."""
        return json.dumps(self.to_dict(), indent=2)

    @classmethod
    def loads(cls, text: str) -> "GeoReference":
        """Parse JSON text."""
        return cls.from_dict(json.loads(text))
