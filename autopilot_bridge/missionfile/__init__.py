"""Mission files: Mission Planner's ``QGC WPL 110`` text and QGroundControl's ``.plan`` JSON.

Both formats map onto :class:`MissionFile`, whose ``items`` always start with
the home item at seq 0 (frame 0, AMSL altitude), exactly as ArduPilot stores a
mission. Fence and rally points travel as :class:`~autopilot_bridge.types.MissionItem`
tuples too (``mission_type`` FENCE / RALLY, seq from 0), using the same
commands QGroundControl uploads:

============================  ======  ==============================================
``.plan`` geometry            cmd     item fields
============================  ======  ==============================================
polygon vertex, inclusion     5001    param1 = vertex count, x/y = lat/lon, frame 0
polygon vertex, exclusion     5002    param1 = vertex count, x/y = lat/lon, frame 0
circle, inclusion             5003    param1 = radius (m), x/y = centre, frame 0
circle, exclusion             5004    param1 = radius (m), x/y = centre, frame 0
fence breach return point     5000    x/y = lat/lon, z = alt (m, relative), frame 3
rally point                   5100    x/y = lat/lon, z = alt (m, relative), frame 3
============================  ======  ==============================================

Writing follows Mission Planner (``GCSViews/FlightPlanner.cs``): header
``QGC WPL 110``, the home line ``0\\t1\\t0\\t16\\t0\\t0\\t0\\t0\\t<lat %.7f>\\t<lon %.7f>\\t<alt %.6f>\\t1``,
then one row per item with params, x and y at 8 decimals and the altitude at
6, tab-separated, ``.`` decimals and ``\\n`` line endings. Reading follows
Mission Planner's lenient rules (the header only has to contain ``QGC WPL``;
a file whose first index is not 0 gets a blank home) with pymavlink's field
layout (12 whitespace-separated fields, ``#`` comment lines).

``.plan`` files are QGroundControl's plan v1 / mission v2. A ComplexItem
(survey, CorridorScan, StructureScan) is flattened into its
``TransectStyleComplexItem.Items`` on import, the way Mission Planner imports
plans; on export a ``survey`` dict (see :func:`format_plan`) becomes a
``survey`` ComplexItem whose ``Items`` are always filled.

The code is split by concern, and every public name is re-exported here:
:mod:`~autopilot_bridge.missionfile.model` (:class:`MissionFile`,
:class:`MissionFileError`, the home item and the command numbers above),
:mod:`~autopilot_bridge.missionfile.wpl` (QGC WPL 110),
:mod:`~autopilot_bridge.missionfile.plan_read` and
:mod:`~autopilot_bridge.missionfile.plan_write` (``.plan``), and
:mod:`~autopilot_bridge.missionfile.files` (:func:`load_mission`, :func:`save_mission`).
"""

from __future__ import annotations

import logging

from autopilot_bridge.missionfile.files import load_mission, save_mission
from autopilot_bridge.missionfile.model import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FIRMWARE_ARDUPILOT,  # noqa: F401 - public, re-exported
    RALLY_POINT,
    VEHICLE_GROUND_ROVER,  # noqa: F401 - public, re-exported
    VEHICLE_QUADROTOR,  # noqa: F401 - public, re-exported
    MissionFile,
    MissionFileError,
    home_item,
)
from autopilot_bridge.missionfile.plan_read import parse_plan
from autopilot_bridge.missionfile.plan_write import format_plan
from autopilot_bridge.missionfile.wpl import format_waypoints, parse_waypoints

__all__ = [
    "FENCE_CIRCLE_EXCLUSION",
    "FENCE_CIRCLE_INCLUSION",
    "FENCE_POLYGON_EXCLUSION",
    "FENCE_POLYGON_INCLUSION",
    "FENCE_RETURN_POINT",
    "RALLY_POINT",
    "MissionFile",
    "MissionFileError",
    "format_plan",
    "format_waypoints",
    "home_item",
    "load_mission",
    "parse_plan",
    "parse_waypoints",
    "save_mission",
]

logger = logging.getLogger(__name__)
