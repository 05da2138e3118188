"""Survey waypoints -> ArduPilot mission items (Mission Planner's survey sequence).

Sequence (``protocol.md`` §1 notes, §2.5): seq 0 home (frame 0, AMSL),
NAV_TAKEOFF, DO_CHANGE_SPEED (ground speed), DO_SET_CAM_TRIGG_DIST(d, 0, 1)
(start distance triggering and take one picture now), one NAV_WAYPOINT per
survey point (frame 3, relative altitude), DO_SET_CAM_TRIGG_DIST(0, 0, 1)
(stop), RTL.

Examples
--------
>>> items = build_mission([(10.0, 48.0), (10.001, 48.0)], home_lonlat=(10.0, 48.0), alt_m=60.0,
...                       speed_m_s=8.0, trigger_distance_m=25.0)
>>> [int(i.command) for i in items]
[16, 22, 178, 206, 16, 16, 206, 20]
>>> items[3].param1, items[3].param3, items[-2].param1
(25.0, 1.0, 0.0)
"""

from __future__ import annotations

from collections.abc import Sequence

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem

__all__ = ["build_mission", "survey_waypoints"]

_SPEED_TYPE_GROUND = 1.0  # MAV_CMD_DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed


def build_mission(
    waypoints_lonlat: Sequence[tuple[float, float]],
    *,
    home_lonlat: tuple[float, float],
    alt_m: float,
    speed_m_s: float,
    trigger_distance_m: float,
    home_alt_msl_m: float = 0.0,
    takeoff_alt_m: float | None = None,
) -> list[MissionItem]:
    """Build the survey mission.

    Parameters
    ----------
    waypoints_lonlat : sequence of (lon, lat)
        Survey points in flight order.
    home_lonlat : (lon, lat)
        Home for seq 0 (ArduPilot replaces it with the real home on upload).
    alt_m : float
        Survey height above home (frame GLOBAL_RELATIVE_ALT).
    speed_m_s : float
        Ground speed set by DO_CHANGE_SPEED.
    trigger_distance_m : float
        Camera trigger distance.
    home_alt_msl_m : float
        Home altitude AMSL written in seq 0.
    takeoff_alt_m : float, optional
        Takeoff height (default ``alt_m``).

    Raises
    ------
    ValueError
        No waypoints, or a non-positive altitude, speed or trigger distance.
    """
    if not waypoints_lonlat:
        raise ValueError("build_mission: no survey waypoints")
    for name, value in (("alt_m", alt_m), ("speed_m_s", speed_m_s), ("trigger_distance_m", trigger_distance_m)):
        if not value > 0:
            raise ValueError(f"build_mission: {name} must be > 0, got {value}")
    rel = int(MavFrame.GLOBAL_RELATIVE_ALT)
    mis = int(MavFrame.MISSION)
    items = [
        MissionItem(0, int(MavCmd.NAV_WAYPOINT), frame=int(MavFrame.GLOBAL), current=1,
                    x=float(home_lonlat[1]), y=float(home_lonlat[0]), z=float(home_alt_msl_m)),
        MissionItem(1, int(MavCmd.NAV_TAKEOFF), frame=rel, z=float(takeoff_alt_m or alt_m)),
        MissionItem(2, int(MavCmd.DO_CHANGE_SPEED), frame=mis, param1=_SPEED_TYPE_GROUND,
                    param2=float(speed_m_s), param3=-1.0),
        MissionItem(3, int(MavCmd.DO_SET_CAM_TRIGG_DIST), frame=mis, param1=float(trigger_distance_m),
                    param2=0.0, param3=1.0),
    ]
    for lon, lat in waypoints_lonlat:
        items.append(MissionItem(len(items), int(MavCmd.NAV_WAYPOINT), frame=rel,
                                 x=float(lat), y=float(lon), z=float(alt_m)))
    items.append(MissionItem(len(items), int(MavCmd.DO_SET_CAM_TRIGG_DIST), frame=mis, param1=0.0,
                             param2=0.0, param3=1.0))
    items.append(MissionItem(len(items), int(MavCmd.NAV_RETURN_TO_LAUNCH), frame=rel))
    return items


def survey_waypoints(items: Sequence[MissionItem]) -> list[tuple[float, float]]:
    """The (lon, lat) of the NAV_WAYPOINTs between the two camera-trigger items."""
    trig = [i for i, it in enumerate(items) if it.command == int(MavCmd.DO_SET_CAM_TRIGG_DIST)]
    if len(trig) < 2:
        return []
    return [(it.y, it.x) for it in items[trig[0] + 1 : trig[-1]] if it.command == int(MavCmd.NAV_WAYPOINT)]
