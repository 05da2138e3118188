"""Writing QGroundControl ``.plan`` files (plan v1, mission v2): :func:`format_plan`.

Simple items, fence and rally points as QGroundControl writes them, and an optional
``survey`` ComplexItem whose ``TransectStyleComplexItem.Items`` are always filled (see
:mod:`autopilot_bridge.missionfile`).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from autopilot_bridge.missionfile.model import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    VEHICLE_GROUND_ROVER,
    VEHICLE_QUADROTOR,
    MissionFile,
    _as_mission_file,
)
from autopilot_bridge.types import MavCmd, MavFrame, MissionItem

logger = logging.getLogger(__name__)

# QGC AltitudeMode values (QGroundControlQmlGlobal::AltMode).
_ALT_MODE_BY_FRAME = {
    int(MavFrame.GLOBAL_RELATIVE_ALT): 1,
    int(MavFrame.GLOBAL_RELATIVE_ALT_INT): 1,
    int(MavFrame.GLOBAL): 2,
    int(MavFrame.GLOBAL_INT): 2,
    int(MavFrame.GLOBAL_TERRAIN_ALT): 4,
    int(MavFrame.GLOBAL_TERRAIN_ALT_INT): 4,
}


def _json_num(value: float) -> float | int | None:
    """NaN -> null; integral floats as ints, the way QGC writes ``0`` not ``0.0``."""
    if value is None or math.isnan(value):
        return None
    if math.isinf(value):
        raise ValueError("a .plan cannot hold an infinite value")
    if value == int(value) and abs(value) < 2**53:
        return int(value)
    return float(value)


def _simple_item_json(it: MissionItem, jump_id: int) -> dict:
    out: dict[str, Any] = {}
    alt_mode = _ALT_MODE_BY_FRAME.get(int(it.frame))
    if alt_mode is not None:  # QGC writes the altitude keys for every item in a global frame
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = _json_num(it.z)
        out["AltitudeMode"] = alt_mode
    out.update(
        autoContinue=bool(it.autocontinue),
        command=int(it.command),
        doJumpId=jump_id,
        frame=int(it.frame),
        params=[_json_num(v) for v in (it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)],
        type="SimpleItem",
    )
    return out


def _fence_json(fence: Sequence[MissionItem]) -> dict:
    polygons: list[dict] = []
    circles: list[dict] = []
    out: dict[str, Any] = {}
    i = 0
    while i < len(fence):
        it = fence[i]
        cmd = int(it.command)
        if cmd in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
            count = max(1, int(round(it.param1)))
            verts = [v for v in fence[i:i + count] if int(v.command) == cmd]
            polygons.append({"inclusion": cmd == FENCE_POLYGON_INCLUSION,
                             "polygon": [[v.x, v.y] for v in verts], "version": 1})
            i += len(verts)
            continue
        if cmd in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": [it.x, it.y], "radius": _json_num(it.param1)},
                            "inclusion": cmd == FENCE_CIRCLE_INCLUSION, "version": 1})
        elif cmd == FENCE_RETURN_POINT:
            out["breachReturn"] = [it.x, it.y, _json_num(it.z)]
        else:
            logger.warning("fence item %d has command %d, which a .plan geoFence cannot hold", it.seq, cmd)
        i += 1
    out.update(circles=circles, polygons=polygons, version=2)
    return out


def _guess_vehicle_type(items: Sequence[MissionItem]) -> int:
    if any(int(it.command) == MavCmd.NAV_TAKEOFF for it in items):
        return VEHICLE_QUADROTOR
    return VEHICLE_GROUND_ROVER


def format_plan(
    mf_or_items: MissionFile | Iterable[MissionItem],
    *,
    survey: Mapping[str, Any] | None = None,
    vehicle_type: int | None = None,
) -> str:
    """Write a QGroundControl ``.plan`` (plan v1, mission v2, ``firmwareType`` 3).

    Parameters
    ----------
    mf_or_items : MissionFile or iterable of MissionItem
        ``items[0]`` is home (-> ``plannedHomePosition``); fence / rally items go
        to ``geoFence`` / ``rallyPoints``.
    survey : mapping, optional
        Survey parameters; the survey's items become one ``survey`` ComplexItem
        (``TransectStyleComplexItem.Items`` holds them as SimpleItems, so any
        reader that only flattens Items flies exactly the same mission). Keys,
        all optional except ``polygon_lonlat``:

        ``polygon_lonlat`` [(lon, lat), ...] survey area; ``first_seq`` /
        ``last_seq`` the items (inclusive) inside the ComplexItem (default: the
        first ``DO_SET_CAM_TRIGG_DIST`` with a distance > 0 through the next one
        with distance 0, else every item that is not takeoff / RTL / land);
        ``angle_deg`` lane direction (deg from north); ``alt_m`` height above
        ground; ``trigger_distance_m``; ``lane_spacing_m``; ``camera_name``;
        ``focal_length_mm``; ``sensor_width_mm``; ``sensor_height_mm``;
        ``image_width_px``; ``image_height_px``; ``landscape`` (bool);
        ``front_overlap_pct``; ``side_overlap_pct``; ``gsd_cm_px``;
        ``turnaround_m``; ``camera_shots``; ``min_trigger_interval_s``.
    vehicle_type : int, optional
        MAV_TYPE for ``mission.vehicleType``; default the MissionFile's, else 2
        (quad) when the mission has a NAV_TAKEOFF and 10 (ground rover) otherwise.

    Returns
    -------
    str
        JSON text (indent 4, NaN written as ``null``).
    """
    mf = _as_mission_file(mf_or_items)
    home = mf.items[0]
    body = list(mf.items[1:])
    vtype = vehicle_type if vehicle_type is not None else mf.vehicle_type
    if vtype is None:
        vtype = _guess_vehicle_type(body)
    json_items = _plan_items_json(body, survey)
    plan = {
        "fileType": "Plan",
        "geoFence": _fence_json(mf.fence),
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": _json_num(mf.cruise_speed_m_s if mf.cruise_speed_m_s is not None else 15.0),
            "firmwareType": int(mf.firmware_type),
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _json_num(mf.hover_speed_m_s if mf.hover_speed_m_s is not None else 5.0),
            "items": json_items,
            "plannedHomePosition": [home.x, home.y, _json_num(home.z)],
            "vehicleType": int(vtype),
            "version": 2,
        },
        "rallyPoints": {"points": [[it.x, it.y, _json_num(it.z)] for it in mf.rally], "version": 2},
        "version": 1,
    }
    return json.dumps(plan, indent=4, allow_nan=False) + "\n"


def _survey_range(body: Sequence[MissionItem], survey: Mapping[str, Any]) -> tuple[int, int]:
    """Indices into ``body`` (items from seq 1) of the survey's first and last item."""
    if "first_seq" in survey or "last_seq" in survey:
        first = int(survey.get("first_seq", 1)) - 1
        last = int(survey.get("last_seq", len(body))) - 1
    else:
        trig = [i for i, it in enumerate(body) if int(it.command) == MavCmd.DO_SET_CAM_TRIGG_DIST]
        starts = [i for i in trig if body[i].param1 > 0]
        if starts:
            first = starts[0]
            stops = [i for i in trig if i > first and body[i].param1 == 0]
            last = stops[0] if stops else len(body) - 1
        else:
            edge = {int(MavCmd.NAV_TAKEOFF), int(MavCmd.NAV_RETURN_TO_LAUNCH), int(MavCmd.NAV_LAND)}
            inner = [i for i, it in enumerate(body) if int(it.command) not in edge]
            first, last = (inner[0], inner[-1]) if inner else (0, -1)
    if not (0 <= first <= last < len(body)):
        raise ValueError(f"survey item range {first + 1}..{last + 1} is not within items 1..{len(body)}")
    return first, last


def _plan_items_json(body: Sequence[MissionItem], survey: Mapping[str, Any] | None) -> list[dict]:
    if survey is None or not body:
        return [_simple_item_json(it, k + 1) for k, it in enumerate(body)]
    first, last = _survey_range(body, survey)
    out = [_simple_item_json(it, k + 1) for k, it in enumerate(body[:first])]
    inner = [_simple_item_json(it, first + k + 1) for k, it in enumerate(body[first:last + 1])]
    out.append(_survey_complex_json(survey, body[first:last + 1], inner))
    out += [_simple_item_json(it, last + k + 2) for k, it in enumerate(body[last + 1:])]
    return out


def _survey_complex_json(survey: Mapping[str, Any], items: Sequence[MissionItem], inner: list[dict]) -> dict:
    poly = survey.get("polygon_lonlat")
    if poly is None:
        raise ValueError("survey needs 'polygon_lonlat': [(lon, lat), ...]")
    nav = [it for it in items if it.is_global and int(it.command) == MavCmd.NAV_WAYPOINT]
    alt = survey.get("alt_m", nav[0].z if nav else 0.0)
    trig = [it.param1 for it in items if int(it.command) == MavCmd.DO_SET_CAM_TRIGG_DIST and it.param1 > 0]
    frontal = survey.get("trigger_distance_m", trig[0] if trig else 0.0)
    camera = {
        "AdjustedFootprintFrontal": _json_num(float(frontal)),
        "AdjustedFootprintSide": _json_num(float(survey.get("lane_spacing_m", 0.0))),
        "CameraName": str(survey.get("camera_name", "Manual (no camera specs)")),
        "DistanceToSurface": _json_num(float(alt)),
        "DistanceToSurfaceRelative": True,
        "version": 1,
    }
    optional = {
        "FocalLength": "focal_length_mm", "SensorWidth": "sensor_width_mm", "SensorHeight": "sensor_height_mm",
        "ImageWidth": "image_width_px", "ImageHeight": "image_height_px", "FrontalOverlap": "front_overlap_pct",
        "SideOverlap": "side_overlap_pct", "ImageDensity": "gsd_cm_px", "MinTriggerInterval": "min_trigger_interval_s",
    }
    for key, name in optional.items():
        if name in survey:
            camera[key] = _json_num(float(survey[name]))
    if "landscape" in survey:
        camera["Landscape"] = bool(survey["landscape"])
    if "FocalLength" in camera:
        camera.update(FixedOrientation=False, ValueSetIsDistance=False)
    return {
        "TransectStyleComplexItem": {
            "CameraCalc": camera,
            "CameraShots": int(survey.get("camera_shots", 0)),
            "CameraTriggerInTurnAround": True,
            "FollowTerrain": False,
            "HoverAndCapture": False,
            "Items": inner,
            "Refly90Degrees": False,
            "TurnAroundDistance": _json_num(float(survey.get("turnaround_m", 0.0))),
            "VisualTransectPoints": [[it.x, it.y] for it in nav],
            "version": 1,
        },
        "angle": _json_num(float(survey.get("angle_deg", 0.0))),
        "complexItemType": "survey",
        "entryLocation": 0,
        "flyAlternateTransects": False,
        "polygon": [[float(lat), float(lon)] for lon, lat in poly],
        "splitConcavePolygons": False,
        "type": "ComplexItem",
        "version": 5,
    }
