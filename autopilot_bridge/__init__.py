"""Async MAVLink link to ArduPilot vehicles: discovery, commands, missions, telemetry.

>>> from autopilot_bridge import connect, MissionItem                     # doctest: +SKIP
>>> async with await connect("tcp:127.0.0.1:5760") as link:              # doctest: +SKIP
...     v = await link.wait_vehicle(timeout=15)
...     await v.upload_mission(items)        # verified by download
"""

from autopilot_bridge.errors import (
    BridgeError,
    CommandError,
    CommandTimeout,
    LinkClosed,
    LinkError,
    LinkTimeout,
    MissionTransferError,
    MissionTransferTimeout,
    MissionVerifyError,
    ModeError,
    NotReadyError,
    ParamError,
    ProtocolError,
)
from autopilot_bridge.faults import FaultParams, FaultyTransport
from autopilot_bridge.link import MavLink
from autopilot_bridge.mission_transfer import TransferParams, UploadReport
from autopilot_bridge.pool import LinkPool, LinkPoolConflict
from autopilot_bridge.readiness import Readiness, RetryPolicy
from autopilot_bridge.telemetry import VehicleState
from autopilot_bridge.types import (
    GLOBAL_FRAMES,
    MavCmd,
    MavFrame,
    MavResult,
    MissionItem,
    MissionResult,
    MissionType,
    items_equal,
)
from autopilot_bridge.url import Endpoint, parse_url
from autopilot_bridge.vehicle import Vehicle, connect

__all__ = [
    "GLOBAL_FRAMES",
    "BridgeError",
    "CommandError",
    "CommandTimeout",
    "Endpoint",
    "FaultParams",
    "FaultyTransport",
    "LinkClosed",
    "LinkError",
    "LinkPool",
    "LinkPoolConflict",
    "LinkTimeout",
    "MavCmd",
    "MavFrame",
    "MavLink",
    "MavResult",
    "MissionItem",
    "MissionResult",
    "MissionTransferError",
    "MissionTransferTimeout",
    "MissionType",
    "MissionVerifyError",
    "ModeError",
    "NotReadyError",
    "ParamError",
    "ProtocolError",
    "Readiness",
    "RetryPolicy",
    "TransferParams",
    "UploadReport",
    "Vehicle",
    "VehicleState",
    "connect",
    "items_equal",
    "parse_url",
]
