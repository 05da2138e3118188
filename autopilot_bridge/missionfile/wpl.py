"""Mission Planner's ``QGC WPL 110`` text: :func:`parse_waypoints` and :func:`format_waypoints`.

Writing follows Mission Planner (``GCSViews/FlightPlanner.cs``), reading follows its lenient
rules with pymavlink's field layout (details in :mod:`autopilot_bridge.missionfile`).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterable

from autopilot_bridge.missionfile.model import (
    MissionFile,
    MissionFileError,
    _as_mission_file,
    _with_home,
)
from autopilot_bridge.types import MavCmd, MissionItem

logger = logging.getLogger(__name__)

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
