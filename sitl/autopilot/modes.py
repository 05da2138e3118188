"""ArduPilot flight-mode tables (``ArduCopter/mode.h``, ``Rover/mode.h``)."""

from __future__ import annotations

COPTER_MODES: dict[int, str] = {
    0: "STABILIZE", 1: "ACRO", 2: "ALT_HOLD", 3: "AUTO", 4: "GUIDED", 5: "LOITER", 6: "RTL",
    7: "CIRCLE", 9: "LAND", 11: "DRIFT", 13: "SPORT", 14: "FLIP", 15: "AUTOTUNE", 16: "POSHOLD",
    17: "BRAKE", 18: "THROW", 19: "AVOID_ADSB", 20: "GUIDED_NOGPS", 21: "SMART_RTL",
    22: "FLOWHOLD", 23: "FOLLOW", 24: "ZIGZAG", 25: "SYSTEMID", 26: "AUTOROTATE", 27: "AUTO_RTL",
    28: "TURTLE",
}

ROVER_MODES: dict[int, str] = {
    0: "MANUAL", 1: "ACRO", 3: "STEERING", 4: "HOLD", 5: "LOITER", 6: "FOLLOW", 7: "SIMPLE",
    9: "CIRCLE", 10: "AUTO", 11: "RTL", 12: "SMART_RTL", 15: "GUIDED", 16: "INITIALISING",
}

# Modes the simulator implements (others are refused with MAV_RESULT_FAILED, as a
# firmware built without them would do).
COPTER_SUPPORTED = frozenset({0, 2, 3, 4, 5, 6, 9, 16, 17, 21})
ROVER_SUPPORTED = frozenset({0, 1, 3, 4, 5, 10, 11, 12, 15})

# Modes that need a position estimate: Copter ``Mode::requires_GPS`` (AUTO, GUIDED, LOITER,
# RTL, CIRCLE, DRIFT, POSHOLD, BRAKE, SMART_RTL, FOLLOW, ZIGZAG) and Rover
# ``Mode::requires_position`` (all but MANUAL, ACRO, STEERING, HOLD).
COPTER_REQUIRES_GPS = frozenset({3, 4, 5, 6, 7, 11, 16, 17, 21, 23, 24})
ROVER_REQUIRES_GPS = frozenset({5, 6, 8, 9, 10, 11, 12, 15})

# Copter modes one may arm in (``Mode::allows_arming``); AUTO only with AUTO_OPTIONS bit 0.
COPTER_ARMABLE = frozenset({0, 1, 2, 4, 5, 13, 16, 17, 11})

COPTER = "copter"
ROVER = "rover"

#: Rover's ``mode_initializing``: the mode of ``init_ardupilot`` until INITIAL_MODE is set.
ROVER_INITIALISING = 16


def mode_table(kind: str) -> dict[int, str]:
    """Return the ``custom_mode -> name`` table for a vehicle kind."""
    return COPTER_MODES if kind == COPTER else ROVER_MODES


def mode_name(kind: str, number: int) -> str:
    """Return the ArduPilot name of a ``custom_mode`` number (``"MODE(<n>)"`` if unknown)."""
    return mode_table(kind).get(number, f"MODE({number})")
