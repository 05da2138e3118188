"""Flat-earth location maths as ArduPilot's ``Location`` class does it.

ArduPilot converts between latitude/longitude (int32 degE7) and local
north/east metres with ``LOCATION_SCALING_FACTOR`` (metres per 1e-7 degree of
latitude) and a longitude scale of ``cos(lat)`` (``libraries/AP_Common/Location.cpp``).
The simulator keeps its vehicle state in local metres from the EKF origin and
uses these helpers at the edges.
"""

from __future__ import annotations

import math

#: metres per degree of latitude (ArduPilot ``LOCATION_SCALING_FACTOR * 1e7``)
M_PER_DEG = 0.011131884502145034 * 1e7


def lon_scale(lat_deg: float) -> float:
    """Return ArduPilot's longitude scale ``cos(lat)`` (clamped like ``Location::longitude_scale``)."""
    return max(0.01, math.cos(math.radians(lat_deg)))


def offset_deg(lat_deg: float, lon_deg: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Move a location by ``north_m``/``east_m`` and return the new ``(lat_deg, lon_deg)``."""
    lat2 = lat_deg + north_m / M_PER_DEG
    lon2 = lon_deg + east_m / (M_PER_DEG * lon_scale((lat_deg + lat2) * 0.5))
    return lat2, lon2


def ne_m(lat0_deg: float, lon0_deg: float, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Return ``(north_m, east_m)`` of a location relative to ``(lat0_deg, lon0_deg)``."""
    north = (lat_deg - lat0_deg) * M_PER_DEG
    east = (lon_deg - lon0_deg) * M_PER_DEG * lon_scale((lat_deg + lat0_deg) * 0.5)
    return north, east


def distance_m(lat1_deg: float, lon1_deg: float, lat2_deg: float, lon2_deg: float) -> float:
    """Return the horizontal distance between two locations (``Location::get_distance``)."""
    n, e = ne_m(lat1_deg, lon1_deg, lat2_deg, lon2_deg)
    return math.hypot(n, e)


def wrap_180(angle_deg: float) -> float:
    """Wrap an angle to ``[-180, 180)`` degrees."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def wrap_360(angle_deg: float) -> float:
    """Wrap an angle to ``[0, 360)`` degrees."""
    return angle_deg % 360.0


def bearing_deg(north_m: float, east_m: float) -> float:
    """Return the bearing (degrees from north, ``[0, 360)``) of a local vector."""
    return wrap_360(math.degrees(math.atan2(east_m, north_m)))
