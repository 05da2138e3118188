"""ArduPilot flight-mode tables (``ArduCopter/mode.h``, ``Rover/mode.h``; protocol.md §2.3)."""

from __future__ import annotations

__all__ = ["COPTER_MODES", "ROVER_MODES", "mode_name", "mode_number", "modes_for"]

#: ArduCopter ``Mode::Number``. Copter has no HOLD: use LOITER or BRAKE.
COPTER_MODES: dict[str, int] = {
    "STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6,
    "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14, "AUTOTUNE": 15,
    "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "AVOID_ADSB": 19, "GUIDED_NOGPS": 20,
    "SMART_RTL": 21, "FLOWHOLD": 22, "FOLLOW": 23, "ZIGZAG": 24, "SYSTEMID": 25,
    "AUTOROTATE": 26, "AUTO_RTL": 27, "TURTLE": 28,
}

#: ArduRover ``Mode::Number``.
ROVER_MODES: dict[str, int] = {
    "MANUAL": 0, "ACRO": 1, "STEERING": 3, "HOLD": 4, "LOITER": 5, "FOLLOW": 6, "SIMPLE": 7,
    "DOCK": 8, "CIRCLE": 9, "AUTO": 10, "RTL": 11, "SMART_RTL": 12, "GUIDED": 15,
    "INITIALISING": 16,
}


def modes_for(kind: str) -> dict[str, int]:
    """Mode table for a vehicle kind (``"copter"`` / ``"rover"``); empty for others."""
    return {"copter": COPTER_MODES, "rover": ROVER_MODES}.get(kind, {})


def mode_number(kind: str, name: str) -> int:
    """Return the custom_mode number of ``name`` for ``kind``.

    Raises
    ------
    ValueError
        Unknown name for that kind (the message lists the valid ones).

    Examples
    --------
    >>> mode_number("rover", "guided"), mode_number("copter", "GUIDED")
    (15, 4)
    """
    table = modes_for(kind)
    key = name.strip().upper()
    if key not in table:
        raise ValueError(f"unknown {kind} mode {name!r}; known: {', '.join(table) or 'none'}")
    return table[key]


def mode_name(kind: str, number: int) -> str:
    """Return the mode name for a HEARTBEAT custom_mode, or ``"MODE<n>"``.

    >>> mode_name("copter", 3), mode_name("rover", 3), mode_name("rover", 99)
    ('AUTO', 'STEERING', 'MODE99')
    """
    for k, v in modes_for(kind).items():
        if v == number:
            return k
    return f"MODE{number}"
