"""Navigation state shared by the vehicle model, its mission executor and its flight control."""

from __future__ import annotations

import enum

__all__ = ["MissionState", "Stage"]


class MissionState(enum.IntEnum):
    """AP_Mission state (values are MAVLink MISSION_STATE)."""

    NO_MISSION = 1
    STOPPED = 2
    RUNNING = 3
    PAUSED = 4
    COMPLETE = 5


class Stage(enum.Enum):
    """What the navigation controller is doing right now."""

    IDLE = "idle"          # hold position (or on the ground)
    TAKEOFF = "takeoff"
    GOTO = "goto"          # fly/drive to target
    LOITER = "loiter"      # at target, waiting
    RTL_CLIMB = "rtl_climb"
    RTL_RETURN = "rtl_return"
    RTL_LOITER = "rtl_loiter"
    LAND = "land"
