"""Async MAVLink link to ArduPilot vehicles: discovery, commands, missions, telemetry."""

from autopilot_bridge.types import (
    GLOBAL_FRAMES,
    MavCmd,
    MavFrame,
    MissionItem,
    MissionType,
    items_equal,
)

__all__ = ["GLOBAL_FRAMES", "MavCmd", "MavFrame", "MissionItem", "MissionType", "items_equal"]
