"""Tiny UTM / raster-georeference helpers for ``sitl`` (a peer: it never imports ``gcs``).

Axis order is always ``(lon, lat)`` / ``(easting, northing)``; every pyproj transformer is
built with ``always_xy=True``. A :class:`Georef` is the 3x3 matrix from raster pixel
``(col, row, 1)`` (pixel centres at integer coordinates) to ``(easting_m, northing_m, 1)``,
the same meaning as ``GeoReference.px_to_crs`` and ``world.json["ortho_px_to_crs"]``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Any

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Transformer
from pyproj.aoi import AreaOfInterest
from pyproj.database import query_utm_crs_info

__all__ = ["Georef", "transformer", "true_north_basis", "utm_epsg"]


def utm_epsg(lon_deg: float, lat_deg: float) -> int:
    """Return the EPSG code of the WGS 84 UTM zone holding a point (from the pyproj database).

    Examples
    --------
    >>> utm_epsg(149.165230, -35.363261)
    32755
    >>> utm_epsg(-91.994, 46.8426)
    32615
    """
    if not (-180.0 <= lon_deg <= 180.0 and -80.0 <= lat_deg <= 84.0):
        raise ValueError(f"origin outside the UTM range: lon={lon_deg}, lat={lat_deg}")
    infos = query_utm_crs_info(
        datum_name="WGS 84",
        area_of_interest=AreaOfInterest(lon_deg, lat_deg, lon_deg, lat_deg),
    )
    codes = sorted(int(i.code) for i in infos if i.auth_name == "EPSG" and i.code.startswith("32"))
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    want = (32600 if lat_deg >= 0 else 32700) + zone
    if want in codes or not codes:
        return want
    return codes[0]


@functools.lru_cache(maxsize=32)
def transformer(src_epsg: int, dst_epsg: int) -> Transformer:
    """Return a cached ``always_xy`` transformer between two EPSG codes."""
    return Transformer.from_crs(CRS.from_epsg(src_epsg), CRS.from_epsg(dst_epsg), always_xy=True)


def _apply(h: npt.NDArray[np.float64], x: Any, y: Any) -> tuple[Any, Any]:
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    w = h[2, 0] * x + h[2, 1] * y + h[2, 2]
    return (h[0, 0] * x + h[0, 1] * y + h[0, 2]) / w, (h[1, 0] * x + h[1, 1] * y + h[1, 2]) / w


@dataclasses.dataclass(frozen=True)
class Georef:
    """Raster pixel -> projected CRS mapping (``px_to_crs`` 3x3) plus the EPSG code.

    Examples
    --------
    >>> g = Georef.north_up(32755, west_m=500000.0, north_m=6000000.0, gsd_m=0.5)
    >>> [float(v) for v in g.pixel_to_crs(0, 0)]
    [500000.25, 5999999.75]
    >>> [round(float(v), 6) for v in g.crs_to_pixel(500000.25, 5999999.75)]
    [0.0, 0.0]
    """

    epsg: int
    px_to_crs: tuple[tuple[float, float, float], ...]

    @classmethod
    def north_up(cls, epsg: int, *, west_m: float, north_m: float, gsd_m: float) -> Georef:
        """North-up raster whose top-left pixel *corner* is at ``(west_m, north_m)``."""
        m = ((gsd_m, 0.0, west_m + gsd_m / 2), (0.0, -gsd_m, north_m - gsd_m / 2), (0.0, 0.0, 1.0))
        return cls(epsg, m)

    @classmethod
    def from_matrix(cls, epsg: int, m: npt.ArrayLike) -> Georef:
        """Build from any 3x3 array-like."""
        a = np.asarray(m, float)
        if a.shape != (3, 3) or not np.all(np.isfinite(a)) or abs(np.linalg.det(a)) < 1e-18:
            raise ValueError(f"px_to_crs must be a finite non-singular 3x3 matrix, got {m!r}")
        return cls(int(epsg), tuple(tuple(float(v) for v in r) for r in a / a[2, 2]))

    @property
    def matrix(self) -> npt.NDArray[np.float64]:
        """The pixel -> CRS matrix."""
        return np.asarray(self.px_to_crs, float)

    @property
    def inverse(self) -> npt.NDArray[np.float64]:
        """The CRS -> pixel matrix."""
        return np.linalg.inv(self.matrix)

    @property
    def gsd_m(self) -> float:
        """Pixel size in metres (of an affine, square-pixel raster)."""
        m = self.matrix
        return float(math.hypot(m[0, 0], m[1, 0]))

    def pixel_to_crs(self, col: Any, row: Any) -> tuple[Any, Any]:
        """Map pixel coordinates to easting/northing (metres)."""
        return _apply(self.matrix, col, row)

    def crs_to_pixel(self, e_m: Any, n_m: Any) -> tuple[Any, Any]:
        """Map easting/northing (metres) to pixel coordinates."""
        return _apply(self.inverse, e_m, n_m)

    def pixel_to_lonlat(self, col: Any, row: Any) -> tuple[Any, Any]:
        """Map pixel coordinates to lon/lat (degrees)."""
        e, n = self.pixel_to_crs(col, row)
        lon, lat = transformer(self.epsg, 4326).transform(e, n)
        return np.asarray(lon, float), np.asarray(lat, float)

    def lonlat_to_pixel(self, lon_deg: Any, lat_deg: Any) -> tuple[Any, Any]:
        """Map lon/lat (degrees) to pixel coordinates."""
        e, n = transformer(4326, self.epsg).transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return self.crs_to_pixel(e, n)

    def affine_gdal(self) -> tuple[float, float, float, float, float, float]:
        """GDAL geotransform (pixel *corner* origin) of this affine georeference."""
        h = self.matrix
        x0 = h[0, 2] - 0.5 * h[0, 0] - 0.5 * h[0, 1]
        y0 = h[1, 2] - 0.5 * h[1, 0] - 0.5 * h[1, 1]
        return (float(x0), float(h[0, 0]), float(h[0, 1]), float(y0), float(h[1, 0]), float(h[1, 1]))


def true_north_basis(epsg: int, lon_deg: float, lat_deg: float) -> npt.NDArray[np.float64]:
    """Return the 2x2 matrix taking projected offsets ``(dE, dN)`` to true ``(d_east, d_north)`` m.

    It undoes the grid convergence and the point scale factor of the projection at the point,
    so a camera yaw measured from true north can be applied to a UTM raster exactly (to first
    order over a camera footprint).
    """
    tr = transformer(4326, epsg)
    d = 1e-4
    lons = np.array([lon_deg, lon_deg + d, lon_deg])
    lats = np.array([lat_deg, lat_deg, lat_deg + d])
    e, n = tr.transform(lons, lats)
    # metres on the ellipsoid per degree (local radii of curvature)
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    s = math.sin(math.radians(lat_deg))
    n_rad = a / math.sqrt(1 - e2 * s * s)
    m_rad = n_rad * (1 - e2) / (1 - e2 * s * s)
    m_per_deg_lon = math.radians(1.0) * n_rad * math.cos(math.radians(lat_deg))
    m_per_deg_lat = math.radians(1.0) * m_rad
    # columns: grid offsets of a true east step and a true north step of one metre
    j = np.array(
        [
            [(e[1] - e[0]) / (d * m_per_deg_lon), (e[2] - e[0]) / (d * m_per_deg_lat)],
            [(n[1] - n[0]) / (d * m_per_deg_lon), (n[2] - n[0]) / (d * m_per_deg_lat)],
        ]
    )
    return np.linalg.inv(j)
