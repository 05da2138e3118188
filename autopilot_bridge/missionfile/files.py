"""Mission files on disk: :func:`load_mission` (sniffs the format) and :func:`save_mission`.

The format is chosen by content when reading and by extension when writing; writes are
atomic (:mod:`autopilot_bridge.atomic`).
"""

from __future__ import annotations

import os
import pathlib
from collections.abc import Iterable, Mapping
from typing import Any

from autopilot_bridge.atomic import atomic_write_text  # the one atomic writer of every output
from autopilot_bridge.missionfile.model import MissionFile, MissionFileError
from autopilot_bridge.missionfile.plan_read import parse_plan
from autopilot_bridge.missionfile.plan_write import format_plan
from autopilot_bridge.missionfile.wpl import format_waypoints, parse_waypoints
from autopilot_bridge.types import MissionItem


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
    The file is written to a temporary sibling, fsynced and renamed
    (:mod:`autopilot_bridge.atomic`), so a reader never sees half a file; a failed write
    keeps the old file.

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
    try:
        atomic_write_text(p, text)
    except OSError as exc:
        raise MissionFileError(p, None, "file", exc.strerror or str(exc)) from None
    return p
