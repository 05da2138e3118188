"""The in-memory side of a mission file: :class:`MissionFile` and :class:`MissionFileError`.

Also the seq-0 home item (:func:`home_item`) and the MAV_CMD numbers of fence and rally
points shared by both formats (see :mod:`autopilot_bridge.missionfile`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable
from typing import Any

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem, MissionType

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
