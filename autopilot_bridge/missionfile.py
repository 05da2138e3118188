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
"""

from __future__ import annotations

import dataclasses
import json
import json.decoder
import json.scanner
import logging
import math
import os
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem, MissionType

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

#: MAV_CMD_NAV_FENCE_* and MAV_CMD_NAV_RALLY_POINT (common.xml).
FENCE_RETURN_POINT = 5000
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

#: MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_TYPE_QUADROTOR, MAV_TYPE_GROUND_ROVER.
FIRMWARE_ARDUPILOT = 3
VEHICLE_QUADROTOR = 2
VEHICLE_GROUND_ROVER = 10

_WPL_FIELDS = (
    "seq",
    "current",
    "frame",
    "command",
    "param1",
    "param2",
    "param3",
    "param4",
    "x/lat",
    "y/lon",
    "z/alt",
    "autocontinue",
)
_WPL_INT_FIELDS = frozenset({0, 1, 2, 3, 11})

# QGC AltitudeMode values (QGroundControlQmlGlobal::AltMode).
_ALT_MODE_BY_FRAME = {
    int(MavFrame.GLOBAL_RELATIVE_ALT): 1,
    int(MavFrame.GLOBAL_RELATIVE_ALT_INT): 1,
    int(MavFrame.GLOBAL): 2,
    int(MavFrame.GLOBAL_INT): 2,
    int(MavFrame.GLOBAL_TERRAIN_ALT): 4,
    int(MavFrame.GLOBAL_TERRAIN_ALT_INT): 4,
}


class MissionFileError(ValueError):
    """A mission file that cannot be read or written.

    Parameters
    ----------
    path : str or os.PathLike
        The file (``"<string>"`` when parsing text in memory).
    line : int or None
        1-based line number of the problem, if known.
    field : str
        What was wrong: a WPL column name (``"param2"``), a JSON key path
        (``"mission.items[3].params"``), or ``"header"`` / ``"json"`` / ``"file"``.
    message : str
        Human-readable description.
    """

    def __init__(self, path: str | os.PathLike[str], line: int | None, field: str, message: str):
        self.path = str(path)
        self.line = line
        self.field = field
        self.message = message
        super().__init__(str(self))

    def __str__(self) -> str:
        where = self.path if self.line is None else f"{self.path}:{self.line}"
        return f"{where}: field {self.field}: {self.message}"

    def __reduce__(self):  # keep pickling (e.g. across executors) working
        return (type(self), (self.path, self.line, self.field, self.message))


@dataclasses.dataclass(frozen=True)
class MissionFile:
    """A mission as a file holds it.

    Attributes
    ----------
    items : tuple of MissionItem
        Mission items, ``items[0]`` is home (seq 0, frame 0, AMSL altitude); seq
        runs 0..N without gaps.
    fence, rally : tuple of MissionItem
        Fence (mission_type 1) and rally (mission_type 2) items, seq from 0.
        WPL files carry neither.
    vehicle_type : int or None
        MAV_TYPE (2 quad, 10 ground rover), if the file says.
    firmware_type : int
        MAV_AUTOPILOT (3 = ArduPilot, 12 = PX4).
    cruise_speed_m_s, hover_speed_m_s : float or None
        QGC plan speeds, if the file says.
    source : str
        The path the mission was read from (``""`` when built in memory).
    """

    items: tuple[MissionItem, ...]
    fence: tuple[MissionItem, ...] = ()
    rally: tuple[MissionItem, ...] = ()
    vehicle_type: int | None = None
    firmware_type: int = FIRMWARE_ARDUPILOT
    cruise_speed_m_s: float | None = None
    hover_speed_m_s: float | None = None
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "items", tuple(self.items))
        object.__setattr__(self, "fence", tuple(self.fence))
        object.__setattr__(self, "rally", tuple(self.rally))

    @property
    def home(self) -> MissionItem | None:
        """The home item (seq 0), or None for an empty mission."""
        return self.items[0] if self.items else None

    @classmethod
    def from_items(cls, items: Iterable[MissionItem], **kwargs: Any) -> MissionFile:
        """Build from items; a blank home is inserted if ``items[0].seq != 0``.

        Items are renumbered from 0 in order.
        """
        return cls(items=_with_home(list(items)), **kwargs)


def home_item(lat_deg: float = 0.0, lon_deg: float = 0.0, alt_msl_m: float = 0.0) -> MissionItem:
    """The seq-0 home item as Mission Planner writes it (frame 0, current 1)."""
    return MissionItem(
        seq=0,
        command=int(MavCmd.NAV_WAYPOINT),
        frame=int(MavFrame.GLOBAL),
        current=1,
        autocontinue=1,
        x=float(lat_deg),
        y=float(lon_deg),
        z=float(alt_msl_m),
    )


def _with_home(items: list[MissionItem]) -> tuple[MissionItem, ...]:
    if not items or items[0].seq != 0:
        items = [home_item()] + items
    return tuple(it if it.seq == i else it.with_seq(i) for i, it in enumerate(items))


def _as_mission_file(mf_or_items: MissionFile | Iterable[MissionItem]) -> MissionFile:
    if isinstance(mf_or_items, MissionFile):
        if mf_or_items.items and mf_or_items.items[0].seq == 0:
            return mf_or_items
        return dataclasses.replace(mf_or_items, items=_with_home(list(mf_or_items.items)))
    items = list(mf_or_items)
    for i, it in enumerate(items):
        if not isinstance(it, MissionItem):
            raise TypeError(f"item {i} is {type(it).__name__}, expected MissionItem")
    mission = [it for it in items if it.mission_type == MissionType.MISSION]
    fence = [it for it in items if it.mission_type == MissionType.FENCE]
    rally = [it for it in items if it.mission_type == MissionType.RALLY]
    return MissionFile(items=_with_home(mission), fence=tuple(fence), rally=tuple(rally))


# --------------------------------------------------------------------------------------------
# QGC WPL 110
# --------------------------------------------------------------------------------------------


def parse_waypoints(text: str, *, path: str | os.PathLike[str] = "<string>") -> MissionFile:
    """Parse ``QGC WPL 110`` text.

    Parameters
    ----------
    text : str
        The file content.
    path : str, optional
        Named in errors and stored as ``source``.

    Returns
    -------
    MissionFile
        Items renumbered 0..N in file order (as Mission Planner and pymavlink do);
        a blank home is inserted when the first index is not 0.

    Raises
    ------
    MissionFileError
        Missing header, a row without exactly 12 fields, a non-numeric field.
    """
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or "QGC WPL" not in lines[0]:
        first = lines[0].strip()[:40] if lines else ""
        raise MissionFileError(
            path, 1, "header", f"expected a 'QGC WPL 110' header, found {first!r}"
        )
    if lines[0].strip() != "QGC WPL 110":
        logger.warning("%s: header %r is not 'QGC WPL 110'; reading it as 110", path, lines[0].strip())
    items: list[MissionItem] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        items.append(_parse_wpl_row(line, lineno, path))
    if items and items[0].seq != 0:
        logger.info("%s: first index is %d, inserting a blank home", path, items[0].seq)
    expected = 0 if items and items[0].seq == 0 else 1
    for it in items:
        if it.seq != expected:
            logger.warning("%s: item index %d where %d was expected; renumbering", path, it.seq, expected)
            break
        expected += 1
    return MissionFile(items=_with_home(items), source=str(path))


def _parse_wpl_row(line: str, lineno: int, path: str | os.PathLike[str]) -> MissionItem:
    fields = line.split()
    if len(fields) != 12:
        raise MissionFileError(
            path,
            lineno,
            "field count",
            f"expected 12 tab-separated fields ({' '.join(_WPL_FIELDS)}), found {len(fields)}",
        )
    values: list[float | int] = []
    for col, token in enumerate(fields):
        name = _WPL_FIELDS[col]
        try:
            values.append(int(token) if col in _WPL_INT_FIELDS else float(token))
        except ValueError:
            kind = "an integer" if col in _WPL_INT_FIELDS else "a number with '.' decimals"
            raise MissionFileError(
                path, lineno, f"{col + 1} ({name})", f"{token!r} is not {kind}"
            ) from None
        if col not in _WPL_INT_FIELDS and math.isinf(values[-1]):
            raise MissionFileError(path, lineno, f"{col + 1} ({name})", f"{token!r} is not finite")
    seq, current, frame, command = values[0:4]
    if command == 0 and seq == 0:  # Mission Planner's blank home; pymavlink does the same
        command = int(MavCmd.NAV_WAYPOINT)
    return MissionItem(
        seq=int(seq),
        command=int(command),
        frame=int(frame),
        current=int(current),
        autocontinue=int(values[11]),
        param1=float(values[4]),
        param2=float(values[5]),
        param3=float(values[6]),
        param4=float(values[7]),
        x=float(values[8]),
        y=float(values[9]),
        z=float(values[10]),
    )


def _num(value: float, decimals: int) -> str:
    """Format like C#'s ``ToString("0.000…", en-US)``: '.' decimals, NaN as 'NaN', no '-0'."""
    if math.isnan(value):
        return "NaN"
    text = f"{value:.{decimals}f}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


def format_waypoints(mf_or_items: MissionFile | Iterable[MissionItem]) -> str:
    """Write a mission as Mission Planner writes a ``.waypoints`` file.

    Parameters
    ----------
    mf_or_items : MissionFile or iterable of MissionItem
        ``items[0]`` is home; without a seq-0 item a blank home is written.

    Returns
    -------
    str
        The file text (``\\n`` line endings, trailing newline). Fence and rally
        items are not part of the format and are left out (logged).
    """
    mf = _as_mission_file(mf_or_items)
    if mf.fence or mf.rally:
        logger.warning(
            "QGC WPL 110 carries no fence or rally points; %d fence / %d rally items not written",
            len(mf.fence),
            len(mf.rally),
        )
    home = mf.items[0]
    out = [
        "QGC WPL 110",
        "\t".join(
            ["0", "1", "0", "16", "0", "0", "0", "0", _num(home.x, 7), _num(home.y, 7), _num(home.z, 6), "1"]
        ),
    ]
    for seq, it in enumerate(mf.items[1:], start=1):
        row = [str(seq), "0", str(int(it.frame)), str(int(it.command))]
        row += [_num(p, 8) for p in (it.param1, it.param2, it.param3, it.param4, it.x, it.y)]
        row += [_num(it.z, 6), str(int(it.autocontinue))]
        out.append("\t".join(row))
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------------
# QGroundControl .plan
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# Files
# --------------------------------------------------------------------------------------------


def load_mission(path: str | os.PathLike[str]) -> MissionFile:
    """Read a mission file, sniffing the content (not the extension).

    ``{`` as the first non-blank character means a QGC ``.plan``; a first line
    containing ``QGC WPL`` means Mission Planner / MAVProxy text
    (``.waypoints``, ``.txt``, ...).

    Raises
    ------
    MissionFileError
        Unreadable file, unknown content, or any parse error (file, line, field).
    """
    p = pathlib.Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise MissionFileError(p, None, "file", f"cannot read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise MissionFileError(p, line, "encoding", "not UTF-8 text") from None
    head = text.lstrip()
    if head.startswith("{"):
        return parse_plan(text, path=p)
    if "QGC WPL" in (text.splitlines() or [""])[0]:
        return parse_waypoints(text, path=p)
    first = head.splitlines()[0][:40] if head else ""
    raise MissionFileError(
        p, 1, "header", f"not a mission file: expected 'QGC WPL 110' or a QGC .plan JSON object, found {first!r}"
    )


def save_mission(
    path: str | os.PathLike[str],
    mf_or_items: MissionFile | Iterable[MissionItem],
    *,
    survey: Mapping[str, Any] | None = None,
    vehicle_type: int | None = None,
) -> pathlib.Path:
    """Write a mission in the format the extension names.

    ``.waypoints`` / ``.txt`` -> QGC WPL 110 (Mission Planner), ``.plan`` ->
    QGroundControl plan (``survey`` and ``vehicle_type`` as in :func:`format_plan`).
    The file is written to a temporary sibling and renamed, so a reader never
    sees half a file.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    p = pathlib.Path(path)
    ext = p.suffix.lower()
    if ext in (".waypoints", ".txt"):
        text = format_waypoints(mf_or_items)
    elif ext == ".plan":
        text = format_plan(mf_or_items, survey=survey, vehicle_type=vehicle_type)
    else:
        raise MissionFileError(p, None, "extension", f"unknown mission extension {ext!r} (use .waypoints, .txt or .plan)")
    tmp = p.with_name(f".{p.name}.tmp")
    try:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise MissionFileError(p, None, "file", f"cannot write: {exc.strerror or exc}") from None
    return p
