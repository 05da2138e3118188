"""Coordinate systems and georeferencing (pure; pyproj with ``always_xy=True``)."""

from gcs.geo.crs import LocalFrame, utm_epsg_for
from gcs.geo.georef import GeoReference

__all__ = ["GeoReference", "LocalFrame", "utm_epsg_for"]
