"""Values handed between the daemon's tasks, the :class:`Stages` protocol and pure helpers."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import pathlib
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from autopilot_bridge.types import MavCmd, MavFrame, MissionItem
from gcs.store import VehicleStatus

__all__ = [
    "MIN_ROUTE_M",
    "VEHICLE_TYPE_QUAD",
    "VEHICLE_TYPE_ROVER",
    "FrameOutcome",
    "RoadSnapshot",
    "RoutePlan",
    "Stages",
    "SurveyJob",
    "TaskBoard",
    "export_mission",
    "finite_lonlat",
    "wait_reporter",
    "route_geojson",
    "route_mission_items",
    "write_atomic",
]

VEHICLE_TYPE_QUAD = 2
VEHICLE_TYPE_ROVER = 10
#: Routes shorter than this are not pushed: the rover is already at its (intermediate) goal.
MIN_ROUTE_M = 2.0


# --------------------------------------------------------------------------------------------
# Stage results (frozen values handed between tasks)
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SurveyJob:
    """A planned survey: the mission (seq 0 = home) and the ``survey`` dict for ``.plan`` export.

    No ``items`` means there is nothing left to survey (the daemon reports "complete").
    """

    items: tuple[MissionItem, ...]
    survey: dict[str, Any] | None = None
    summary: dict[str, Any] = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True, eq=False)
class RoadSnapshot:
    """An immutable copy of the road map for routing: ``road[row, col]`` and its georeference."""

    road: npt.NDArray[np.bool_]
    georef: Any  # gcs.geo.georef.GeoReference of the raster
    frames: int
    mapped_lonlat: tuple[tuple[float, float], ...] = ()  # the raster's outline (lon, lat)
    known: npt.NDArray[np.bool_] | None = None  # pixels some frame has seen (None: all of the raster)
    stretches: dict[str, int] = dataclasses.field(default_factory=dict)  # prior stretches per state
    stretch_km: dict[str, float] = dataclasses.field(default_factory=dict)
    unknown_lonlat: tuple[tuple[float, float], ...] = ()  # centres of stretches still unknown
    blocked_lonlat: tuple[tuple[float, float], ...] = ()  # centres of blocked stretches
    network: Any = None  # gcs.routing.network.RoadGraph of the prior roads in raster px (None: no prior)

    def __post_init__(self) -> None:
        self.road.setflags(write=False)
        if self.known is not None:
            if self.known.shape != self.road.shape:
                raise ValueError(f"known mask {self.known.shape} differs from road raster {self.road.shape}")
            self.known.setflags(write=False)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled with the rasters packed 8 pixels a byte: every route planned in the worker process
        carries the snapshot, and a 1400x1000 m map's two rasters are 164 MB as bools (20 MB packed)."""
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields["road"] = np.packbits(np.asarray(self.road, bool), axis=None)
        if self.known is not None:
            fields["known"] = np.packbits(np.asarray(self.known, bool), axis=None)
        return (_unpacked_snapshot, (tuple(self.road.shape), fields))


def _unpacked_snapshot(shape: tuple[int, ...], fields: dict[str, Any]) -> RoadSnapshot:
    """A :class:`RoadSnapshot` from its pickled form (see ``RoadSnapshot.__reduce__``)."""
    n = int(np.prod(shape))
    fields["road"] = np.unpackbits(fields["road"], count=n).reshape(shape).view(bool)
    if fields.get("known") is not None:
        fields["known"] = np.unpackbits(fields["known"], count=n).reshape(shape).view(bool)
    return RoadSnapshot(**fields)


@dataclasses.dataclass(frozen=True)
class RoutePlan:
    """A rover route. ``status``: "exact" | "approximate" | "unreachable"."""

    status: str
    waypoints_lonlat: tuple[tuple[float, float], ...] = ()
    length_m: float | None = None
    reason: str | None = None
    #: The planner that found it ("network", "rrt", ...), and the guard's verdict on the items:
    #: None when the route stays on passable road from the rover's position on, else why not.
    planner: str | None = None
    refused: str | None = None
    #: Items the rover may round off the mapped road (the guard's cautions), told when it is pushed.
    cautions: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """Whether there is a path to drive."""
        return self.status != "unreachable" and len(self.waypoints_lonlat) >= 2


@dataclasses.dataclass(frozen=True)
class FrameOutcome:
    """One image through the pipeline: "registered" | "geotag" | "rejected" | "skipped_redundant"
    (with the reason), or "duplicate" (a second file under a placed name: reported, not processed)."""

    name: str
    status: str
    reason: str | None = None
    #: What the journal keeps of a placed frame (see :mod:`gcs.daemon.restore`); None otherwise.
    record: dict[str, Any] | None = dataclasses.field(default=None, compare=False, repr=False)
    #: Placed without road detection: the road map had its ground often enough (load shedding).
    roads_skipped: bool = False


class Stages(Protocol):
    """The domain steps the daemon composes (all synchronous; called via ``asyncio.to_thread``)."""

    def plan_survey(self, start_lonlat: tuple[float, float], goal_lonlat: tuple[float, float], *,
                    home_lonlat: tuple[float, float], home_alt_msl_m: float,
                    mapped_lonlat: Sequence[tuple[float, float]] = (),
                    revisit_lonlat: Sequence[tuple[float, float]] = (),
                    blocked_lonlat: Sequence[tuple[float, float]] = ()) -> SurveyJob:
        """Plan the survey between start and goal (leaving out an already mapped area, except the
        ``revisit_lonlat`` points to look at again; roads near ``blocked_lonlat`` are left out)."""

    def watch_images(self, folder: pathlib.Path, stop: asyncio.Event):  # -> AsyncIterator[FrameOutcome]
        """Yield a :class:`FrameOutcome` per new image in ``folder`` until ``stop``."""

    def write_outputs(self, out_dir: pathlib.Path) -> tuple[dict[str, pathlib.Path], float, RoadSnapshot | None]:
        """Write mosaic/roads outputs; return ``({artifact: path}, road_km, snapshot)``.

        Called from a worker thread while ``watch_images`` may be placing a frame in
        another one: implementations serialise the two (DefaultStages holds a lock).
        """

    def plan_route(self, snapshot: RoadSnapshot, start_lonlat: tuple[float, float],
                   goal_lonlat: tuple[float, float]) -> RoutePlan:
        """Plan the rover route on a road snapshot."""

    # optional: ``add_camera_feedback(msg)`` receives every CAMERA_FEEDBACK of the copter


# --------------------------------------------------------------------------------------------
# Pure helpers
# --------------------------------------------------------------------------------------------


def route_mission_items(waypoints_lonlat: Sequence[tuple[float, float]], *,
                        home_lonlat: tuple[float, float] | None = None, home_alt_msl_m: float = 0.0,
                        speed_m_s: float | None = None) -> tuple[MissionItem, ...]:
    """The rover mission: home (seq 0), optional DO_CHANGE_SPEED, one NAV_WAYPOINT per vertex (frame 3, alt 0).

    The first vertex (the rover's own position) is skipped.
    """
    home = home_lonlat or waypoints_lonlat[0]
    items = [MissionItem(seq=0, command=int(MavCmd.NAV_WAYPOINT), frame=int(MavFrame.GLOBAL), current=1,
                         x=float(home[1]), y=float(home[0]), z=float(home_alt_msl_m))]
    if speed_m_s is not None:
        items.append(MissionItem(seq=1, command=int(MavCmd.DO_CHANGE_SPEED), frame=int(MavFrame.MISSION),
                                 param1=1.0, param2=float(speed_m_s), param3=-1.0))
    for lon, lat in list(waypoints_lonlat)[1:]:
        items.append(MissionItem(seq=len(items), command=int(MavCmd.NAV_WAYPOINT),
                                 frame=int(MavFrame.GLOBAL_RELATIVE_ALT), x=float(lat), y=float(lon), z=0.0))
    return tuple(items)


def route_geojson(plan: RoutePlan, *, goal_lonlat: tuple[float, float] | None = None) -> dict[str, Any]:
    """``route.geojson``: the route LineString (lon, lat) with status / length, and the goal."""
    features: list[dict[str, Any]] = []
    if len(plan.waypoints_lonlat) >= 2:
        features.append({"type": "Feature",
                         "properties": {"kind": "route", "status": plan.status, "length_m": plan.length_m},
                         "geometry": {"type": "LineString", "coordinates": [list(p) for p in plan.waypoints_lonlat]}})
    if goal_lonlat is not None:
        features.append({"type": "Feature", "properties": {"kind": "goal", "status": plan.status,
                                                           "reason": plan.reason},
                         "geometry": {"type": "Point", "coordinates": list(goal_lonlat)}})
    return {"type": "FeatureCollection", "features": features}


def write_atomic(path: pathlib.Path, data: bytes) -> pathlib.Path:
    """Replace ``path`` atomically (:func:`gcs.atomic.atomic_write_bytes`: temp file, fsync, rename)."""
    from gcs.atomic import atomic_write_bytes

    return atomic_write_bytes(path, data)


def export_mission(out_dir: pathlib.Path, name: str, mf: Any, survey: dict | None, vehicle_type: int) -> None:
    """Write mission ``name`` (a :class:`~autopilot_bridge.missionfile.MissionFile`) as
    ``OUT/<name>.waypoints`` and ``OUT/<name>.plan``."""
    from autopilot_bridge.missionfile import save_mission

    save_mission(out_dir / f"{name}.waypoints", mf)
    save_mission(out_dir / f"{name}.plan", mf, survey=survey, vehicle_type=vehicle_type)


def wait_reporter(store: Any, role: str, status_field: str, reason_field: str,
                  publish: Callable[..., Any] | None = None):
    """``on_wait`` callbacks for the bridge's retried commands: ``waiting(what)(reason)`` publishes
    "<role>: waiting for <what>: <reason>" in ``status_field``/``reason_field`` (through ``publish``,
    default the store's pipeline) and the notes."""
    publish = publish or store.update_pipeline

    def waiting(what: str):
        def report(reason: str) -> None:
            text = f"{role}: waiting for {what}: {reason}"
            publish(**{status_field: f"waiting for {what}", reason_field: text})
            store.note(text)
        return report
    return waiting


class TaskBoard:
    """Publishes one vehicle's task (:class:`gcs.store.TaskStatus`) under its pipeline field names.

    ``board(route_status="driving", route_reason=None)`` sets the vehicle's task ``status`` / ``reason``
    / ``length_m`` and, for the fleet's first vehicle of its kind (``primary``), the same pipeline fields
    in the same snapshot (``/status``'s one-rover summary). Other fields go to the pipeline as given.

    Parameters
    ----------
    store : StateStore
    name : str
        The vehicle.
    kind : str
        "route" or "survey".
    prefix : str
        Its pipeline fields' prefix ("route_" or "survey_").
    primary : bool
    mission : str or None
    goal_lonlat : (lon, lat) or None
    """

    def __init__(self, store: Any, name: str, kind: str, prefix: str, *, primary: bool = True,
                 mission: str | None = None, goal_lonlat: tuple[float, float] | None = None):
        self.store, self.name, self.kind, self.prefix, self.primary = store, name, kind, prefix, primary
        self.mission, self.goal_lonlat = mission, goal_lonlat

    def __call__(self, **fields: Any) -> None:
        task: dict[str, Any] = {}
        pipeline: dict[str, Any] = {}
        for key, value in fields.items():
            short = key[len(self.prefix):] if key.startswith(self.prefix) else None
            if short in ("status", "reason", "length_m"):
                task[short] = value
                if self.primary:
                    pipeline[key] = value
            else:
                pipeline[key] = value
        self.store.update_task(self.name, self.kind, pipeline=pipeline, mission=self.mission,
                               goal_lonlat=self.goal_lonlat, **task)

    def get(self, field: str) -> Any:
        """A field of the vehicle's task (``route_status`` -> its ``status``); the primary vehicle's
        is the pipeline's own field (one vehicle of its kind: the pipeline is its task)."""
        snap = self.store.snapshot
        if self.primary:
            return getattr(snap.pipeline, field)
        task = snap.tasks.get(self.name)
        short = field[len(self.prefix):]
        if task is None:
            return "idle" if short == "status" else None
        return getattr(task, short)


def finite_lonlat(status: VehicleStatus | None) -> tuple[float, float] | None:
    if status is None or status.lat_deg is None or status.lon_deg is None:
        return None
    if not (math.isfinite(status.lat_deg) and math.isfinite(status.lon_deg)):
        return None
    if status.lat_deg == 0.0 and status.lon_deg == 0.0:  # no GPS fix yet
        return None
    return (status.lon_deg, status.lat_deg)


