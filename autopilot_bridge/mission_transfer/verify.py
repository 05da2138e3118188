"""Read-back comparison under ArduPilot's storage rules: :func:`ardupilot_item_matches`.

``AP_Mission`` keeps only some params and a location for some commands; an upload is
verified by comparing what was sent with what reads back, allowing for exactly that.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from autopilot_bridge.types import MissionItem, MissionType, items_equal

#: Commands whose x/y/z ArduPilot keeps (``AP_Mission::stored_in_location``); every other
#: command reads back with x = y = z = 0 (DIGICAM 202/203 keep theirs as integers).
AP_LOCATION_COMMANDS = frozenset({16, 17, 18, 19, 21, 22, 30, 31, 82, 92, 179, 189, 191, 201,
                                  84, 85, 94, 5000, 5001, 5002, 5003, 5004, 5100})
_AP_PLAIN_FRAME = {5: 0, 6: 3, 11: 10}


def _param_as_stored(sent: float, got: float) -> bool:
    """Could ``got`` be what ArduPilot stored for ``sent``?

    ``AP_Mission`` keeps only the params a command uses, many as 8/16-bit integers
    (NAV_WAYPOINT keeps param1 only, as uint16); dropped params read back as 0, and some
    come back as a direction flag of +-1 (NAV_LAND param4, LOITER_TIME param3).
    """
    if math.isnan(sent) or math.isnan(got):
        return math.isnan(got) or got == 0.0        # NaN ("unchanged") may come back as 0
    if math.isclose(sent, got, rel_tol=1e-4, abs_tol=1e-4) or got == 0.0:
        return True
    if abs(got) == 1.0 and (got < 0) == (sent < 0):
        return True                                 # direction-only flags (LAND p4, LOITER p3)
    return got == float(int(sent))


def ardupilot_item_matches(sent: MissionItem, got: MissionItem) -> bool:
    """Does the read-back ``got`` show that ``sent`` was stored, given AP_Mission's storage?

    Stricter checks (seq, command, position within 1.5e-7 deg, altitude within the 1 cm that
    AP_Mission keeps, frame up to the _INT variants) for what ArduPilot stores exactly;
    params as :func:`_param_as_stored`; x/y/z and frame are not compared for commands that
    ArduPilot does not store a location for.
    """
    if sent.seq != got.seq or sent.command != got.command:
        return False
    if sent.seq == 0 and sent.mission_type == MissionType.MISSION:
        return True                                 # home: the vehicle's own position
    params = zip((sent.param1, sent.param2, sent.param3, sent.param4),
                 (got.param1, got.param2, got.param3, got.param4))
    if not all(_param_as_stored(a, b) for a, b in params):
        return False
    if sent.command not in AP_LOCATION_COMMANDS:
        return True
    if _AP_PLAIN_FRAME.get(sent.frame, sent.frame) != _AP_PLAIN_FRAME.get(got.frame, got.frame):
        return False
    return (abs(sent.x - got.x) <= 1.5e-7 and abs(sent.y - got.y) <= 1.5e-7
            and abs(sent.z - got.z) <= 0.0105)


def _first_mismatch(sent: Sequence[MissionItem], got: Sequence[MissionItem],
                    compare_home: bool, ardupilot: bool = True) -> int | None:
    for a, b in zip(sent, got):
        if items_equal(a, b, compare_home=compare_home):
            continue
        if not (ardupilot and ardupilot_item_matches(a, b)):
            return a.seq
    if len(sent) != len(got):
        return min(len(sent), len(got))
    return None
