"""A rover making way for another: the request the traffic sets, and where the rover waits aside.

The traffic (:class:`gcs.daemon.traffic.FleetTraffic`) asks a rover that stands at the end of
its route (at its goal, or at a frontier) on another rover's way to make way for it; the rover's
router then routes it to :meth:`WayAside.target` (:func:`gcs.routing.make_way.make_way_target` on
its road snapshot) instead of its goal, until the traffic releases it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["MAKE_WAY_GAP_M", "WayAside"]

LonLat = tuple[float, float]

#: A rover making way waits this far (plus the rovers' width) from the other's route, centre to
#: route: the traffic's 3 m gap, its 0.5 m zone margin and 1 m stop distance, and 1.5 m to spare.
MAKE_WAY_GAP_M = 6.0


class WayAside:
    """One rover's make-way request and the place it waits aside.

    Parameters
    ----------
    clear_m : float
        How far from the other rover's remaining route the rover waits.
    """

    def __init__(self, clear_m: float):
        self.clear_m = float(clear_m)
        self.avoid: tuple[LonLat, ...] | None = None
        self.other_at: LonLat | None = None
        self._target: LonLat | None = None
        self._tried = False

    @property
    def active(self) -> bool:
        """Whether the rover is to make way now."""
        return self.avoid is not None

    def request(self, avoid_lonlat: Sequence[LonLat], other_lonlat: LonLat | None) -> None:
        """Make way for a rover at ``other_lonlat`` whose remaining route is ``avoid_lonlat``."""
        self.avoid = tuple((float(a), float(b)) for a, b in avoid_lonlat)
        self.other_at = None if other_lonlat is None else (float(other_lonlat[0]), float(other_lonlat[1]))
        self._target, self._tried = None, False

    def release(self) -> None:
        """The other rover has gone by: back to the goal."""
        self.avoid, self.other_at, self._target, self._tried = None, None, None, False

    def target(self, snapshot: Any, start_lonlat: LonLat) -> LonLat | None:
        """Where to wait (lon, lat), worked out once per request on ``snapshot`` (a
        :class:`gcs.daemon.types.RoadSnapshot` with its prior network); None when the map has no
        such place the rover can reach (blocking: a worker thread)."""
        if self.avoid is None:
            return None
        if self._tried:
            return self._target
        self._tried = True
        g = getattr(snapshot, "georef", None)
        if g is None or getattr(snapshot, "network", None) is None:
            return None
        from gcs.routing.make_way import make_way_target

        def px(ll: Sequence[LonLat]) -> np.ndarray:
            a = np.asarray(ll, float).reshape(-1, 2)
            col, row = g.lonlat_to_pixel(a[:, 0], a[:, 1])
            return np.column_stack([np.atleast_1d(col), np.atleast_1d(row)]).astype(float)

        ok = np.asarray(snapshot.road, bool)
        if snapshot.known is not None:  # None: all of the raster is mapped
            ok = ok & np.asarray(snapshot.known, bool)
        start = px([start_lonlat])[0]
        other = None if self.other_at is None else tuple(px([self.other_at])[0])
        found = make_way_target(snapshot.network, ok, (float(start[0]), float(start[1])), px(self.avoid),
                                self.clear_m / float(g.gsd_m), other_at=other)
        if found is None:
            return None
        lon, lat = g.pixel_to_lonlat(np.array([found[0]]), np.array([found[1]]))
        self._target = (float(np.atleast_1d(lon)[0]), float(np.atleast_1d(lat)[0]))
        return self._target
