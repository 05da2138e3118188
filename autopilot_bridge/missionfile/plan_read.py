"""Reading QGroundControl ``.plan`` files (plan v1 / mission v2): :func:`parse_plan`.

A locating JSON decoder gives every object and array its line, so that errors name the
file, the line and the key path. ComplexItems are flattened into their
``TransectStyleComplexItem.Items``; ``geoFence`` and ``rallyPoints`` become fence / rally
items (see :mod:`autopilot_bridge.missionfile`).
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import logging
import math
import os
from collections.abc import Mapping
from typing import Any

from autopilot_bridge.missionfile.model import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FIRMWARE_ARDUPILOT,
    RALLY_POINT,
    MissionFile,
    MissionFileError,
    home_item,
)
from autopilot_bridge.types import MavFrame, MissionItem, MissionType

logger = logging.getLogger(__name__)


class _LDict(dict):
    """A JSON object that remembers the line it started on."""

    line: int = 0


class _LList(list):
    """A JSON array that remembers the line it started on."""

    line: int = 0


class _LocatingDecoder(json.JSONDecoder):
    """``json`` decoder whose objects and arrays carry their 1-based start line."""

    def __init__(self) -> None:
        super().__init__()

        def parse_object(s_and_end, strict, scan_once, object_hook, object_pairs_hook, memo=None):
            s, end = s_and_end
            obj, new_end = json.decoder.JSONObject(
                s_and_end, strict, scan_once, object_hook, object_pairs_hook, memo
            )
            out = _LDict(obj)
            out.line = s.count("\n", 0, end) + 1
            return out, new_end

        def parse_array(s_and_end, scan_once):
            s, end = s_and_end
            arr, new_end = json.decoder.JSONArray(s_and_end, scan_once)
            out = _LList(arr)
            out.line = s.count("\n", 0, end) + 1
            return out, new_end

        self.parse_object = parse_object
        self.parse_array = parse_array
        self.scan_once = json.scanner.py_make_scanner(self)


class _PlanReader:
    """Walks a decoded plan, raising errors that name the key path and line."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = path

    def fail(self, node: Any, field: str, message: str) -> MissionFileError:
        return MissionFileError(self.path, getattr(node, "line", None), field, message)

    def get(self, obj: Mapping, key: str, where: str, kind: type | tuple, *, required: bool = True,
            default: Any = None) -> Any:
        field = f"{where}.{key}" if where else key
        if key not in obj:
            if required:
                raise self.fail(obj, field, f"missing key '{key}'")
            return default
        value = obj[key]
        if not _is_kind(value, kind):
            raise self.fail(obj, field, f"expected {_kind_name(kind)}, found {_describe(value)}")
        return value

    def number(self, node: Any, value: Any, field: str, *, allow_null: bool = False) -> float:
        if value is None and allow_null:
            return math.nan
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(node, field, f"expected a number, found {_describe(value)}")
        return float(value)

    def latlon(self, node: Any, field: str, *, min_len: int = 2) -> tuple[float, ...]:
        if not isinstance(node, list) or len(node) < min_len:
            raise self.fail(node, field, f"expected [lat, lon{', alt' if min_len > 2 else ''}], found {_describe(node)}")
        return tuple(self.number(node, v, f"{field}[{i}]") for i, v in enumerate(node))


def _is_kind(value: Any, kind: type | tuple) -> bool:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    if isinstance(value, bool) and bool not in kinds:
        return False
    return isinstance(value, kinds)


def _kind_name(kind: type | tuple) -> str:
    names = {dict: "an object", list: "an array", str: "a string", int: "a number", float: "a number",
             bool: "true/false"}
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join(sorted({names.get(k, k.__name__) for k in kinds}))


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, (dict, list)):
        return f"{'an object' if isinstance(value, dict) else 'an array'} of {len(value)}"
    return repr(value)[:40]


def parse_plan(text: str, *, path: str | os.PathLike[str] = "<string>") -> MissionFile:
    """Parse a QGroundControl ``.plan`` (plan v1, mission v2).

    Parameters
    ----------
    text : str
        The JSON text.
    path : str, optional
        Named in errors and stored as ``source``.

    Returns
    -------
    MissionFile
        Home from ``plannedHomePosition`` at seq 0; SimpleItems and the
        flattened ``Items`` of each ComplexItem from seq 1; ``geoFence`` and
        ``rallyPoints`` as fence / rally items.

    Raises
    ------
    MissionFileError
        Invalid or truncated JSON (with its line), a missing key, a value of the
        wrong type (naming the key path, e.g. ``mission.items[2].params``).
    """
    try:
        root = _LocatingDecoder().decode(text.lstrip("\ufeff"))
    except json.JSONDecodeError as exc:
        raise MissionFileError(path, exc.lineno, "json", f"invalid JSON: {exc.msg} (column {exc.colno})") from None
    rd = _PlanReader(path)
    if not isinstance(root, dict):
        raise rd.fail(root, "(top level)", f"expected a JSON object, found {_describe(root)}")
    file_type = rd.get(root, "fileType", "", str)
    if file_type != "Plan":
        raise rd.fail(root, "fileType", f"expected 'Plan', found {file_type!r}")
    version = rd.get(root, "version", "", (int, float), required=False, default=1)
    if version != 1:
        logger.warning("%s: plan version %s (expected 1); reading it anyway", path, version)
    mission = rd.get(root, "mission", "", dict)
    items = _read_mission_items(rd, mission)
    fence = _read_fence(rd, rd.get(root, "geoFence", "", dict, required=False, default={}))
    rally = _read_rally(rd, rd.get(root, "rallyPoints", "", dict, required=False, default={}))
    cruise = rd.get(mission, "cruiseSpeed", "mission", (int, float), required=False)
    hover = rd.get(mission, "hoverSpeed", "mission", (int, float), required=False)
    vehicle = rd.get(mission, "vehicleType", "mission", int, required=False)
    firmware = rd.get(mission, "firmwareType", "mission", int, required=False, default=FIRMWARE_ARDUPILOT)
    return MissionFile(
        items=items,
        fence=fence,
        rally=rally,
        vehicle_type=vehicle,
        firmware_type=firmware,
        cruise_speed_m_s=None if cruise is None else float(cruise),
        hover_speed_m_s=None if hover is None else float(hover),
        source=str(path),
    )


def _read_mission_items(rd: _PlanReader, mission: Mapping) -> tuple[MissionItem, ...]:
    version = rd.get(mission, "version", "mission", (int, float), required=False, default=2)
    if version != 2:
        logger.warning("%s: mission version %s (expected 2); reading it anyway", rd.path, version)
    home_node = rd.get(mission, "plannedHomePosition", "mission", list)
    lat, lon, alt = rd.latlon(home_node, "mission.plannedHomePosition", min_len=3)[:3]
    out = [home_item(lat, lon, alt)]
    raw_items = rd.get(mission, "items", "mission", list)
    for i, node in enumerate(raw_items):
        where = f"mission.items[{i}]"
        if not isinstance(node, dict):
            raise rd.fail(raw_items, where, f"expected an object, found {_describe(node)}")
        kind = rd.get(node, "type", where, str)
        if kind == "SimpleItem":
            out.append(_read_simple_item(rd, node, where, len(out)))
        elif kind == "ComplexItem":
            for sub_where, sub in _complex_sub_items(rd, node, where):
                out.append(_read_simple_item(rd, sub, sub_where, len(out)))
        else:
            raise rd.fail(node, f"{where}.type", f"expected 'SimpleItem' or 'ComplexItem', found {kind!r}")
    return tuple(out)


def _complex_sub_items(rd: _PlanReader, node: Mapping, where: str) -> list[tuple[str, Mapping]]:
    ctype = rd.get(node, "complexItemType", where, str)
    if "TransectStyleComplexItem" in node:
        tsci = rd.get(node, "TransectStyleComplexItem", where, dict)
        items = rd.get(tsci, "Items", f"{where}.TransectStyleComplexItem", list)
        sub_where = f"{where}.TransectStyleComplexItem.Items"
    elif "Items" in node:
        items = rd.get(node, "Items", where, list)
        sub_where = f"{where}.Items"
    else:
        raise rd.fail(
            node,
            f"{where}.TransectStyleComplexItem.Items",
            f"{ctype} ComplexItem has no generated Items to fly (missing key 'TransectStyleComplexItem')",
        )
    out = []
    for j, sub in enumerate(items):
        sw = f"{sub_where}[{j}]"
        if not isinstance(sub, dict):
            raise rd.fail(items, sw, f"expected an object, found {_describe(sub)}")
        sub_type = rd.get(sub, "type", sw, str, required=False, default="SimpleItem")
        if sub_type != "SimpleItem":
            raise rd.fail(sub, f"{sw}.type", f"expected 'SimpleItem', found {sub_type!r}")
        out.append((sw, sub))
    return out


def _read_simple_item(rd: _PlanReader, node: Mapping, where: str, seq: int) -> MissionItem:
    command = rd.get(node, "command", where, int)
    frame = rd.get(node, "frame", where, int, required=False, default=int(MavFrame.GLOBAL_RELATIVE_ALT))
    params_node = rd.get(node, "params", where, list)
    auto = rd.get(node, "autoContinue", where, (bool, int), required=False, default=True)
    params = [rd.number(params_node, v, f"{where}.params[{k}]", allow_null=True) for k, v in enumerate(params_node)]
    if len(params) == 7:
        p1, p2, p3, p4, x, y, z = params
    elif len(params) == 4 and "coordinate" in node:  # QGC's older item form
        p1, p2, p3, p4 = params
        coord = rd.get(node, "coordinate", where, list)
        x, y, z = rd.latlon(coord, f"{where}.coordinate", min_len=3)[:3]
    else:
        raise rd.fail(params_node, f"{where}.params", f"expected 7 values, found {len(params)}")
    return MissionItem(
        seq=seq, command=command, frame=frame, current=0, autocontinue=int(bool(auto)),
        param1=p1, param2=p2, param3=p3, param4=p4, x=x, y=y, z=z,
    )


def _fence_item(seq: int, command: int, lat: float, lon: float, *, param1: float = 0.0,
                alt: float = 0.0, frame: int = int(MavFrame.GLOBAL), mtype=MissionType.FENCE) -> MissionItem:
    return MissionItem(seq=seq, command=command, frame=frame, param1=param1, x=lat, y=lon, z=alt,
                       mission_type=int(mtype))


def _read_fence(rd: _PlanReader, fence: Mapping) -> tuple[MissionItem, ...]:
    out: list[MissionItem] = []
    for i, poly in enumerate(rd.get(fence, "polygons", "geoFence", list, required=False, default=[])):
        where = f"geoFence.polygons[{i}]"
        if not isinstance(poly, dict):
            raise rd.fail(fence, where, f"expected an object, found {_describe(poly)}")
        verts = rd.get(poly, "polygon", where, list)
        inclusion = rd.get(poly, "inclusion", where, (bool, int), required=False, default=True)
        cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
        if len(verts) < 3:
            raise rd.fail(verts, f"{where}.polygon", f"a fence polygon needs 3 vertices, found {len(verts)}")
        for j, v in enumerate(verts):
            lat, lon = rd.latlon(v, f"{where}.polygon[{j}]")[:2]
            out.append(_fence_item(len(out), cmd, lat, lon, param1=float(len(verts))))
    for i, circ in enumerate(rd.get(fence, "circles", "geoFence", list, required=False, default=[])):
        where = f"geoFence.circles[{i}]"
        if not isinstance(circ, dict):
            raise rd.fail(fence, where, f"expected an object, found {_describe(circ)}")
        inner = rd.get(circ, "circle", where, dict)
        lat, lon = rd.latlon(rd.get(inner, "center", f"{where}.circle", list), f"{where}.circle.center")[:2]
        radius = rd.number(inner, rd.get(inner, "radius", f"{where}.circle", (int, float)), f"{where}.circle.radius")
        inclusion = rd.get(circ, "inclusion", where, (bool, int), required=False, default=True)
        cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
        out.append(_fence_item(len(out), cmd, lat, lon, param1=radius))
    ret = rd.get(fence, "breachReturn", "geoFence", list, required=False)
    if ret:
        lat, lon, alt = (rd.latlon(ret, "geoFence.breachReturn", min_len=3))[:3]
        out.append(_fence_item(len(out), FENCE_RETURN_POINT, lat, lon, alt=alt,
                               frame=int(MavFrame.GLOBAL_RELATIVE_ALT)))
    return tuple(out)


def _read_rally(rd: _PlanReader, rally: Mapping) -> tuple[MissionItem, ...]:
    out: list[MissionItem] = []
    for i, pt in enumerate(rd.get(rally, "points", "rallyPoints", list, required=False, default=[])):
        lat, lon, alt = rd.latlon(pt, f"rallyPoints.points[{i}]", min_len=3)[:3]
        out.append(_fence_item(i, RALLY_POINT, lat, lon, alt=alt, frame=int(MavFrame.GLOBAL_RELATIVE_ALT),
                               mtype=MissionType.RALLY))
    return tuple(out)
