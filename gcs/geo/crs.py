"""UTM zone choice and lon/lat <-> projected metres.

Axis order is always ``(lon, lat)`` / ``(easting, northing)``: every
transformer is built with ``always_xy=True``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import numpy.typing as npt
from pyproj import CRS, Transformer

__all__ = ["utm_epsg_for", "LocalFrame", "transformer"]


def utm_epsg_for(lon_deg: float, lat_deg: float) -> int:
    """Return the EPSG code of the WGS 84 UTM zone that holds a point.

    Examples
    --------
    >>> utm_epsg_for(-91.994, 46.8426)
    32615
    >>> utm_epsg_for(149.165, -35.363)
    32755
    """
    if not (-180.0 <= lon_deg <= 180.0 and -90.0 <= lat_deg <= 90.0):
        raise ValueError(f"lon/lat out of range: ({lon_deg}, {lat_deg})")
    zone = int((lon_deg + 180.0) // 6.0) % 60 + 1
    return (32600 if lat_deg >= 0 else 32700) + zone


@functools.lru_cache(maxsize=64)
def transformer(src_epsg: int, dst_epsg: int) -> Transformer:
    """Return a cached ``always_xy`` transformer between two EPSG codes."""
    return Transformer.from_crs(CRS.from_epsg(src_epsg), CRS.from_epsg(dst_epsg), always_xy=True)


@dataclasses.dataclass(frozen=True)
class LocalFrame:
    """A projected metric CRS (UTM by default) with lon/lat conversions.

    Examples
    --------
    >>> f = LocalFrame.around(-91.994, 46.8426)
    >>> e, n = f.to_xy(-91.994, 46.8426)
    >>> lon, lat = f.to_lonlat(e, n)
    >>> round(float(lon), 6), round(float(lat), 6)
    (-91.994, 46.8426)
    """

    epsg: int

    @classmethod
    def around(cls, lon_deg: float, lat_deg: float) -> "LocalFrame":
        """Return the UTM frame of the zone holding ``(lon_deg, lat_deg)``."""
        return cls(utm_epsg_for(lon_deg, lat_deg))

    def to_xy(
        self, lon_deg: npt.ArrayLike, lat_deg: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Project lon/lat (degrees) to easting/northing (metres)."""
        e, n = transformer(4326, self.epsg).transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return np.asarray(e, float), np.asarray(n, float)

    def to_lonlat(
        self, e_m: npt.ArrayLike, n_m: npt.ArrayLike
    ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """Unproject easting/northing (metres) to lon/lat (degrees)."""
        lon, lat = transformer(self.epsg, 4326).transform(np.asarray(e_m, float), np.asarray(n_m, float))
        return np.asarray(lon, float), np.asarray(lat, float)
