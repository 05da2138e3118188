"""A rover that stopped against something: telling it from a rover that waits, and the way out (pure).

A real rover in AUTO that drove into a tree, a wall or a kerb the map did not show stays where it
is with its throttle up: ArduPilot's ``Rover::crash_check`` only acts with FS_CRASH_CHECK set
(off by default), and then it just holds. A rover that *waits* looks the same from the ground
station for a moment, so a stop counts as stuck only when all of these hold for
:attr:`StuckParams.window_s`:

* it is armed, in AUTO, and the daemon has it driving a route (not holding for the traffic,
  not arrived);
* its next item is farther than :attr:`StuckParams.min_target_m` (WP_RADIUS and some): it is
  not standing on the last item of a route that ends at the map's edge;
* it moved less than :attr:`StuckParams.still_m` and turned less than
  :attr:`StuckParams.turn_deg` (a skid-steered rover pivoting on an item is not stuck).

The way out (:func:`back_out_points`) is the way it came: the last few metres of its own track,
driven backwards (``MAV_CMD_DO_SET_REVERSE``), which it has just driven and so are free; where
it has no track yet, straight behind it. The place it touched (:func:`contact_point`, just ahead of
it) is then closed on the map (:func:`close_discs`), so the next route goes round it.
"""

from __future__ import annotations

import collections
import dataclasses
import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

__all__ = ["StuckParams", "StuckWatch", "TrackMemory", "back_out_points", "close_discs", "contact_point"]

LonLat = tuple[float, float]
EARTH_R_M = 6371008.8


@dataclasses.dataclass(frozen=True)
class StuckParams:
    """When a stop counts as stuck, and how the rover gets out."""

    window_s: float = 5.0      # standing this long (wall seconds) with its throttle up
    still_m: float = 0.3       # moved less than this in the window
    turn_deg: float = 5.0      # and turned less than this
    min_target_m: float = 3.5  # its next item farther than this (WP_RADIUS 3 m and some)
    back_m: float = 4.0        # backed this far along its own track
    ahead_m: float = 1.2       # the place it touched: this far ahead of its centre
    closed_r_m: float = 1.5    # closed on the map round that place


def _offset(p: LonLat, north_m: float, east_m: float) -> LonLat:
    lat = p[1] + math.degrees(north_m / EARTH_R_M)
    lon = p[0] + math.degrees(east_m / (EARTH_R_M * math.cos(math.radians(p[1]))))
    return lon, lat


def _dist(a: LonLat, b: LonLat) -> float:
    dn = math.radians(b[1] - a[1]) * EARTH_R_M
    de = math.radians(b[0] - a[0]) * EARTH_R_M * math.cos(math.radians((a[1] + b[1]) / 2))
    return math.hypot(dn, de)


def contact_point(here: LonLat, heading_deg: float, ahead_m: float) -> LonLat:
    """The point ``ahead_m`` in front of the rover (where its front touched)."""
    h = math.radians(heading_deg)
    return _offset(here, ahead_m * math.cos(h), ahead_m * math.sin(h))


class StuckWatch:
    """Fed the rover's state every few tenths of a second; says when it is stuck (see the module)."""

    def __init__(self, params: StuckParams = StuckParams()):
        self.params = params
        self._since: float | None = None
        self._at: LonLat | None = None
        self._heading: float | None = None

    def reset(self) -> None:
        """Forget the stop being timed (the rover moved, or was given something else to do)."""
        self._since = self._at = self._heading = None

    def sample(self, t: float, here: LonLat, heading_deg: float, driving: bool, target_m: float) -> bool:
        """One sample at wall time ``t``: True once the rover has stood for the window while driving
        a route to an item more than ``min_target_m`` (``target_m``) away."""
        p = self.params
        if not driving or not math.isfinite(target_m) or target_m <= p.min_target_m or not all(map(math.isfinite, here)):
            self.reset()
            return False
        if self._at is None or _dist(self._at, here) > p.still_m or (
                math.isfinite(heading_deg) and self._heading is not None
                and abs((heading_deg - self._heading + 180.0) % 360.0 - 180.0) > p.turn_deg):
            self._since, self._at, self._heading = t, here, heading_deg if math.isfinite(heading_deg) else None
            return False
        return t - self._since >= p.window_s


class TrackMemory:
    """The rover's recent track, one point every ``step_m``, the last ``keep_m`` of it."""

    def __init__(self, step_m: float = 0.5, keep_m: float = 30.0):
        self.step_m = step_m
        self._pts: collections.deque[LonLat] = collections.deque(maxlen=max(2, int(keep_m / step_m) + 1))

    def add(self, here: LonLat) -> None:
        if not all(map(math.isfinite, here)):
            return
        if not self._pts or _dist(self._pts[-1], here) >= self.step_m:
            self._pts.append(here)

    def clear(self) -> None:
        self._pts.clear()

    @property
    def points(self) -> list[LonLat]:
        return list(self._pts)


def back_out_points(track: Sequence[LonLat], here: LonLat, heading_deg: float, back_m: float,
                    step_m: float = 1.0) -> list[LonLat]:
    """Where to back to: the rover's own track walked back ``back_m`` from ``here`` (newest point
    first), as items about ``step_m`` apart, the last one ``back_m`` along it; where the track is
    shorter, it goes on straight behind the rover (``heading_deg``)."""
    out: list[LonLat] = []
    walked, prev, next_at = 0.0, here, step_m
    for p in reversed(list(track)):
        d = _dist(prev, p)
        if d < 1e-6:
            continue
        while walked + d >= next_at and next_at <= back_m + 1e-9:
            f = (next_at - walked) / d
            out.append((prev[0] + f * (p[0] - prev[0]), prev[1] + f * (p[1] - prev[1])))
            next_at += step_m
        walked += d
        prev = p
        if next_at > back_m + 1e-9:
            break
    if next_at <= back_m + 1e-9:  # the track ran out: straight behind, from the last point
        h = math.radians(heading_deg) if math.isfinite(heading_deg) else 0.0
        while next_at <= back_m + 1e-9:
            d = next_at - walked
            out.append(_offset(prev, -d * math.cos(h), -d * math.sin(h)))
            next_at += step_m
    # thin to the items a rover needs: where the track bends, and the end
    return _thin([here, *out])[1:]


def _thin(pts: list[LonLat], tol_m: float = 0.15) -> list[LonLat]:
    """Drop points that lie on the straight line between their neighbours (within ``tol_m``)."""
    if len(pts) <= 2:
        return pts
    keep = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, b, c = keep[-1], pts[i], pts[i + 1]
        ab, ac = _dist(a, b), _dist(a, c)
        bc = _dist(b, c)
        s = (ab + ac + bc) / 2
        area = math.sqrt(max(0.0, s * (s - ab) * (s - ac) * (s - bc)))
        if ac > 1e-6 and 2 * area / ac > tol_m:
            keep.append(b)
    keep.append(pts[-1])
    return keep


def close_discs(road: npt.NDArray[np.bool_], georef, discs: Sequence[tuple[LonLat, float]]) -> npt.NDArray[np.bool_]:
    """A copy of the road raster with each ``(centre (lon, lat), radius m)`` disc set to not-road."""
    if not discs:
        return road
    out = np.array(road, copy=True)
    gsd = float(georef.gsd_m)
    h, w = out.shape
    yy, xx = np.ogrid[:h, :w]
    for (lon, lat), r_m in discs:
        x, y = (float(v) for v in georef.lonlat_to_pixel(lon, lat))
        r = r_m / gsd
        x0, x1 = max(0, int(x - r - 1)), min(w, int(x + r + 2))
        y0, y1 = max(0, int(y - r - 1)), min(h, int(y + r + 2))
        if x0 >= x1 or y0 >= y1:
            continue
        sub = (xx[:, x0:x1] - x) ** 2 + (yy[y0:y1, :] - y) ** 2 <= r * r
        out[y0:y1, x0:x1] &= ~sub
    return out
