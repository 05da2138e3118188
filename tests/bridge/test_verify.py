"""Read-back comparison against ArduPilot's AP_Mission storage rules.

Expected outcomes come from ``libraries/AP_Mission/AP_Mission.cpp``
(``mavlink_int_to_mission_cmd``): copter/rover keep only param1 of NAV_WAYPOINT as uint16,
altitudes in cm, frames without the _INT variants, and no location for DO commands.
"""

from __future__ import annotations

import dataclasses

from autopilot_bridge.mission_transfer import ardupilot_item_matches
from autopilot_bridge.types import MissionItem

WP = MissionItem(seq=3, command=16, frame=6, param1=2.0, param2=0.5, param3=1.0,
                 x=-35.3631234, y=149.1651234, z=30.257)


def _r(it: MissionItem, **kw) -> MissionItem:
    return dataclasses.replace(it, **kw)


def test_waypoint_as_ardupilot_stores_it_matches():
    back = _r(WP, frame=3, param2=0.0, param3=0.0, z=30.25, x=-35.36312341, y=149.1651233)
    assert ardupilot_item_matches(WP, back)


def test_waypoint_differences_that_matter_are_caught():
    back = _r(WP, frame=3, param2=0.0, param3=0.0, z=30.25)
    assert not ardupilot_item_matches(WP, _r(back, x=WP.x + 1e-6))          # moved 11 cm
    assert not ardupilot_item_matches(WP, _r(back, z=30.0))                 # other altitude
    assert not ardupilot_item_matches(WP, _r(back, param1=7.0))             # other delay
    assert not ardupilot_item_matches(WP, _r(back, command=82))
    assert not ardupilot_item_matches(WP, _r(back, frame=10))               # terrain frame
    assert not ardupilot_item_matches(WP, _r(back, seq=4))


def test_do_item_comes_back_without_location_or_frame():
    cam = MissionItem(seq=5, command=206, frame=2, param1=25.0, param2=0.0, param3=1.0)
    assert ardupilot_item_matches(cam, _r(cam, frame=0))
    assert not ardupilot_item_matches(cam, _r(cam, frame=0, param1=30.0))


def test_integer_storage_truncates_params():
    jump = MissionItem(seq=6, command=177, frame=2, param1=2.0, param2=3.7)
    assert ardupilot_item_matches(jump, _r(jump, param2=3.0))
    assert not ardupilot_item_matches(jump, _r(jump, param2=4.0))


def test_direction_flags_and_nan_params():
    land = MissionItem(seq=7, command=21, frame=3, param4=0.0, x=-35.36, y=149.16, z=0.0)
    assert ardupilot_item_matches(land, _r(land, param4=1.0))       # AP: loiter_ccw ? -1 : 1
    assert not ardupilot_item_matches(_r(land, param4=-2.0), _r(land, param4=1.0))
    wp = _r(WP, param4=float("nan"))                                  # QGC's "keep yaw"
    assert ardupilot_item_matches(wp, _r(WP, frame=3, param2=0.0, param3=0.0, param4=0.0))
