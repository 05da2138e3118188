"""A MISSION_COUNT answered ``MAV_MISSION_NO_SPACE`` while the vehicle still starts: a wait.

ArduPilot (``MissionItemProtocol::handle_mission_count``) answers NO_SPACE when the count is
more than ``max_items()`` and then says "Only N items are supported". For the waypoint
mission ``max_items()`` is ``AP_Mission::num_commands_max()``, computed by
``AP_Mission::init()``, which ``init_ardupilot`` calls part-way through the start-up, while
the GCS link already answers: an upload in the first seconds after a boot gets NO_SPACE
with "Only 0 items are supported" (seen on ArduPilot 4.7 SITL, issue 26).

:func:`no_space_verdict` tells that from a mission that really does not fit: the vehicle
named a capacity above 0 that the count exceeds. Without a capacity (a vehicle that says
nothing) NO_SPACE is waited out while the HEARTBEAT says the start-up runs, and in any case
only for ``window_s``: a vehicle that keeps refusing past it fails the upload.
"""

from __future__ import annotations

import dataclasses
import re

__all__ = ["NoSpace", "capacity_of", "no_space_verdict"]

_CAPACITY = re.compile(r"Only (\d+) items are supported")


def capacity_of(text: str) -> int | None:
    """The capacity in ArduPilot's "Only N items are supported", else None.

    >>> capacity_of("Only 0 items are supported"), capacity_of("Flight plan received")
    (0, None)
    """
    m = _CAPACITY.search(text)
    return int(m.group(1)) if m else None


@dataclasses.dataclass(frozen=True, slots=True)
class NoSpace:
    """One NO_SPACE answer to a MISSION_COUNT, and what is known around it.

    Attributes
    ----------
    count : int
        Items the upload announced.
    capacity : int or None
        N of the vehicle's "Only N items are supported" (None: it said nothing).
    booting : bool
        The HEARTBEAT says the start-up runs (copter MAV_STATE_BOOT, rover INITIALISING).
    waited_s : float
        Wall seconds since the first NO_SPACE of this upload.
    window_s : float
        How long a start-up may refuse before the upload fails.
    """

    count: int
    capacity: int | None
    booting: bool
    waited_s: float
    window_s: float


def no_space_verdict(ns: NoSpace) -> str | None:
    """Why to wait and send the MISSION_COUNT again, or None: the upload fails.

    >>> no_space_verdict(NoSpace(9, 0, True, 0.0, 60.0))
    'the vehicle is starting: its mission storage is not initialised yet (Only 0 items are supported)'
    >>> no_space_verdict(NoSpace(900, 718, False, 0.0, 60.0)) is None   # really too big
    True
    >>> no_space_verdict(NoSpace(9, None, False, 61.0, 60.0)) is None   # refused past the window
    True
    """
    if ns.capacity is not None and ns.capacity > 0 and ns.count > ns.capacity:
        return None
    if ns.waited_s >= ns.window_s:
        return None
    if ns.capacity == 0:
        return ("the vehicle is starting: its mission storage is not initialised yet "
                "(Only 0 items are supported)")
    if ns.booting:
        return "the vehicle is starting (its HEARTBEAT says so)"
    return f"no reason given; retrying for up to {ns.window_s:.0f} s in case the vehicle is starting"
