"""Value types shared by the bridge, the mission files and the planners.

Everything here is a frozen dataclass or an ``IntEnum`` with no I/O. Global
coordinates are kept in float degrees (``lat_deg``/``lon_deg`` in ``x``/``y``
exactly as MAVLink's MISSION_ITEM_INT carries them after scaling); the codec
converts to ``int32 degE7`` at the wire.
"""

from __future__ import annotations

import dataclasses
import enum
import math

__all__ = [
    "MavFrame",
    "MavCmd",
    "MissionType",
    "MissionItem",
    "GLOBAL_FRAMES",
    "items_equal",
    "MissionResult",
    "MavResult",
]


class MavFrame(enum.IntEnum):
    """MAV_FRAME values used in missions (common.xml)."""

    GLOBAL = 0
    LOCAL_NED = 1
    MISSION = 2
    GLOBAL_RELATIVE_ALT = 3
    LOCAL_ENU = 4
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    LOCAL_OFFSET_NED = 7
    BODY_NED = 8
    BODY_OFFSET_NED = 9
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


#: Frames whose x/y are latitude/longitude (degE7 on the wire).
GLOBAL_FRAMES = frozenset(
    {
        MavFrame.GLOBAL,
        MavFrame.GLOBAL_RELATIVE_ALT,
        MavFrame.GLOBAL_INT,
        MavFrame.GLOBAL_RELATIVE_ALT_INT,
        MavFrame.GLOBAL_TERRAIN_ALT,
        MavFrame.GLOBAL_TERRAIN_ALT_INT,
    }
)


class MavCmd(enum.IntEnum):
    """The MAV_CMD values this project uses (common.xml)."""

    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_SPLINE_WAYPOINT = 82
    NAV_DELAY = 93
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_SET_SERVO = 183
    DO_SET_MODE = 176
    DO_SET_CAM_TRIGG_DIST = 206
    DO_DIGICAM_CONTROL = 203
    DO_SET_MISSION_CURRENT = 224
    COMPONENT_ARM_DISARM = 400
    GET_HOME_POSITION = 410
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_AUTOPILOT_CAPABILITIES = 520
    PREFLIGHT_REBOOT_SHUTDOWN = 246


class MissionType(enum.IntEnum):
    """MAV_MISSION_TYPE."""

    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255


class MissionResult(enum.IntEnum):
    """MAV_MISSION_RESULT (common.xml): the ``type`` of a MISSION_ACK."""

    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


class MavResult(enum.IntEnum):
    """MAV_RESULT (common.xml): the ``result`` of a COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6
    COMMAND_LONG_ONLY = 7
    COMMAND_INT_ONLY = 8
    COMMAND_UNSUPPORTED_MAV_FRAME = 9


@dataclasses.dataclass(frozen=True, slots=True)
class MissionItem:
    """One mission item, as MISSION_ITEM_INT carries it.

    For frames in :data:`GLOBAL_FRAMES`, ``x`` is latitude and ``y`` longitude
    in float degrees; for other frames they are the raw values. ``z`` is the
    altitude in metres in the item's frame.
    """

    seq: int
    command: int
    frame: int = int(MavFrame.GLOBAL_RELATIVE_ALT)
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    mission_type: int = int(MissionType.MISSION)

    @property
    def is_global(self) -> bool:
        """Whether x/y are latitude/longitude."""
        return self.frame in GLOBAL_FRAMES

    def with_seq(self, seq: int) -> "MissionItem":
        """Return a copy renumbered to ``seq``."""
        return dataclasses.replace(self, seq=seq)


def _close(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) and math.isnan(b):
        return True
    return abs(a - b) <= tol


def items_equal(
    a: MissionItem,
    b: MissionItem,
    *,
    latlon_tol_deg: float = 1.5e-7,
    alt_tol_m: float = 0.01,
    param_tol: float = 1e-4,
    compare_home: bool = False,
) -> bool:
    """Compare two items as a read-back check does, with float tolerances.

    Seq 0 on ArduPilot is always the vehicle's home, so unless ``compare_home``
    is set only seq and command of item 0 are compared.
    """
    if a.seq != b.seq or a.command != b.command:
        return False
    if a.seq == 0 and not compare_home:
        return True
    if a.frame != b.frame:
        return False
    params_a = (a.param1, a.param2, a.param3, a.param4)
    params_b = (b.param1, b.param2, b.param3, b.param4)
    if not all(_close(p, q, param_tol * max(1.0, abs(p))) for p, q in zip(params_a, params_b)):
        return False
    xy_tol = latlon_tol_deg if a.is_global else param_tol
    return (
        _close(a.x, b.x, xy_tol)
        and _close(a.y, b.y, xy_tol)
        and _close(a.z, b.z, alt_tol_m)
    )
