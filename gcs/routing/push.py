"""Edge: routes in raster pixels -> lat/lon missions on a rover, and re-pushing while it drives.

* :func:`path_to_lonlat` maps path pixels through a :class:`gcs.geo.GeoReference`;
* :func:`route_items` builds the mission: seq 0 = home (frame GLOBAL, AMSL), then one
  ``NAV_WAYPOINT`` per vertex in ``GLOBAL_RELATIVE_ALT`` with no hold time (ArduPilot Rover
  only slows down for the last waypoint or one followed by a non-waypoint command);
* :class:`RoutePusher` uploads (the bridge verifies every upload by downloading it back),
  switches to AUTO and arms; :meth:`RoutePusher.update` re-pushes a replanned route while the
  rover drives. The new mission's first waypoint is the rover's own position (the start of the
  replanned path), and ``set_current(2)`` makes it head straight for the next vertex, so the
  rover never stops for the update (ArduPilot keeps driving to the old current waypoint
  while the upload runs: "the current WP finishes first"). If the rover had already finished
  its mission (it reached an intermediate goal), the mission is restarted with a HOLD -> AUTO
  switch;
* :meth:`RoutePusher.goto` is the GUIDED alternative (one SET_POSITION_TARGET_GLOBAL_INT).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem

__all__ = ["PushParams", "RoutePusher", "distance_m", "lonlat_to_px", "path_to_lonlat", "route_items"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True, kw_only=True)
class PushParams:
    """Knobs of :class:`RoutePusher`.

    Attributes
    ----------
    alt_m : float
        Waypoint altitude (relative; irrelevant for a rover).
    arm : bool
        Arm the rover after the first upload if it is disarmed.
    force_arm : bool
        Skip pre-arm checks (ArduPilot's 2989 magic).
    speed_m_s : float or None
        If set, a DO_CHANGE_SPEED item after home.
    """

    alt_m: float = 0.0
    arm: bool = True
    force_arm: bool = False
    speed_m_s: float | None = None


def path_to_lonlat(path_px: npt.ArrayLike, georef: Any) -> list[tuple[float, float]]:
    """Raster pixel ``(x, y)`` vertices -> ``(lon_deg, lat_deg)`` through ``georef``."""
    p = np.asarray(path_px, float).reshape(-1, 2)
    if len(p) == 0:
        return []
    lon, lat = georef.pixel_to_lonlat(p[:, 0], p[:, 1])
    return [(float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat))]


def lonlat_to_px(lon_deg: float, lat_deg: float, georef: Any) -> tuple[float, float]:
    """``(lon, lat)`` -> raster pixel ``(x, y)``."""
    x, y = georef.lonlat_to_pixel(lon_deg, lat_deg)
    return float(x), float(y)


def distance_m(a_lonlat: tuple[float, float], b_lonlat: tuple[float, float]) -> float:
    """Great-circle distance (spherical Earth, R = 6371008.8 m) between two ``(lon, lat)``."""
    lon1, lat1, lon2, lat2 = map(math.radians, (*a_lonlat, *b_lonlat))
    h = math.sin((lat2 - lat1) / 2) ** 2 + math.cos(lat1) * math.cos(lat2) * math.sin((lon2 - lon1) / 2) ** 2
    return 2 * 6371008.8 * math.asin(min(1.0, math.sqrt(h)))


def route_items(
    waypoints_lonlat: Sequence[tuple[float, float]],
    *,
    home_lonlat: tuple[float, float],
    home_alt_msl_m: float = 0.0,
    params: PushParams = PushParams(),
) -> list[MissionItem]:
    """Mission items: home at seq 0, then one NAV_WAYPOINT per ``(lon, lat)`` vertex.

    Examples
    --------
    >>> items = route_items([(149.0, -35.0), (149.001, -35.001)], home_lonlat=(149.0, -35.0))
    >>> [(i.seq, i.command, i.frame) for i in items]
    [(0, 16, 0), (1, 16, 3), (2, 16, 3)]
    """
    if not waypoints_lonlat:
        raise ValueError("waypoints_lonlat is empty")
    items = [MissionItem(seq=0, command=int(MavCmd.NAV_WAYPOINT), frame=int(MavFrame.GLOBAL),
                         x=float(home_lonlat[1]), y=float(home_lonlat[0]), z=float(home_alt_msl_m))]
    if params.speed_m_s is not None:
        items.append(MissionItem(seq=1, command=int(MavCmd.DO_CHANGE_SPEED), frame=int(MavFrame.MISSION),
                                 param1=1.0, param2=float(params.speed_m_s), param3=-1.0))
    for lon, lat in waypoints_lonlat:
        items.append(MissionItem(seq=len(items), command=int(MavCmd.NAV_WAYPOINT),
                                 frame=int(MavFrame.GLOBAL_RELATIVE_ALT), x=float(lat), y=float(lon),
                                 z=float(params.alt_m)))
    return items


class RoutePusher:
    """Pushes routes to one rover (a :class:`autopilot_bridge.Vehicle`) and keeps it driving.

    Parameters
    ----------
    vehicle : autopilot_bridge.Vehicle
    params : PushParams

    Attributes
    ----------
    uploads : list of dict
        One record per upload: ``{"n_items", "current", "verified", "restart"}``.
    """

    def __init__(self, vehicle: Any, *, params: PushParams = PushParams()) -> None:
        self.vehicle = vehicle
        self.params = params
        self.uploads: list[dict[str, Any]] = []
        self.items: list[MissionItem] = []

    def _home(self) -> tuple[tuple[float, float], float]:
        st = self.vehicle.state
        lon, lat = st.lon_deg, st.lat_deg
        alt = st.alt_msl_m if math.isfinite(st.alt_msl_m) else 0.0
        return (lon, lat), alt

    @property
    def first_waypoint_seq(self) -> int:
        """Seq of the first NAV_WAYPOINT (1, or 2 after a DO_CHANGE_SPEED)."""
        return 2 if self.params.speed_m_s is not None else 1

    async def _upload(self, waypoints_lonlat: Sequence[tuple[float, float]]) -> list[MissionItem]:
        home, alt = self._home()
        if not (math.isfinite(home[0]) and math.isfinite(home[1])):
            home = waypoints_lonlat[0]
        items = route_items(waypoints_lonlat, home_lonlat=home, home_alt_msl_m=alt, params=self.params)
        await self.vehicle.upload_mission(items)  # raises MissionTransferError / MissionVerifyError
        self.items = items
        return items

    async def start(self, waypoints_lonlat: Sequence[tuple[float, float]]) -> None:
        """Upload the route, make its first waypoint current, switch to AUTO and arm."""
        items = await self._upload(waypoints_lonlat)
        v = self.vehicle
        first = self.first_waypoint_seq
        # skip the rover's own position when the route starts there
        cur = first + 1 if len(items) > first + 1 else first
        await v.set_current(cur)
        await v.set_mode("AUTO")
        if self.params.arm and not v.state.armed:
            await v.arm(force=self.params.force_arm)
        self.uploads.append({"n_items": len(items), "current": cur, "verified": True, "restart": False})
        logger.info("route started: %d waypoints, current %d", len(items) - first, cur)

    async def update(self, waypoints_lonlat: Sequence[tuple[float, float]]) -> None:
        """Re-push a replanned route that starts at the rover's position, without stopping it."""
        v = self.vehicle
        before = v.state
        finished = before.mode == "AUTO" and before.mission_total >= 0 and \
            before.mission_seq >= before.mission_total and before.groundspeed_m_s < 0.2
        items = await self._upload(waypoints_lonlat)
        first = self.first_waypoint_seq
        cur = first + 1 if len(items) > first + 1 else first
        await v.set_current(cur)
        restart = False
        if finished or v.state.mode != "AUTO":
            await v.set_mode("HOLD")
            await v.set_mode("AUTO")
            restart = True
        self.uploads.append({"n_items": len(items), "current": cur, "verified": True, "restart": restart})
        logger.info("route updated: %d waypoints, current %d%s", len(items) - first, cur,
                    " (restarted)" if restart else "")

    async def goto(self, lonlat: tuple[float, float]) -> None:
        """GUIDED alternative: switch to GUIDED, arm, and send one position target."""
        v = self.vehicle
        if v.state.mode != "GUIDED":
            await v.set_mode("GUIDED")
        if self.params.arm and not v.state.armed:
            await v.arm(force=self.params.force_arm)
        await v.goto(lonlat[1], lonlat[0], self.params.alt_m)

    async def wait_reached(self, goal_lonlat: tuple[float, float], *, radius_m: float = 3.0,
                           timeout_s: float = 60.0, poll_s: float = 0.1) -> float:
        """Wait until the rover is within ``radius_m`` of ``goal_lonlat``; returns the distance."""
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        d = math.inf
        while loop.time() < end:
            st = self.vehicle.state
            if math.isfinite(st.lat_deg):
                d = distance_m((st.lon_deg, st.lat_deg), goal_lonlat)
                if d <= radius_m:
                    return d
            await asyncio.sleep(poll_s)
        raise TimeoutError(f"rover still {d:.1f} m from the goal after {timeout_s:g} s")
