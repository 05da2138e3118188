"""The GCS state store: versioned immutable snapshots, the only daemon <-> API channel.

The daemon (writer) replaces the current :class:`GcsState` with a new frozen
snapshot through :meth:`StateStore.update` (or one of its helpers); readers
take :attr:`StateStore.snapshot` or iterate :meth:`StateStore.subscribe`,
which yields the current snapshot and then every newer one (latest wins: a
slow reader skips intermediate versions, it never sees a half-applied update).

Updates may come from any thread (e.g. work run through ``asyncio.to_thread``);
subscribers are woken on their own event loops.

Example
-------
>>> store = StateStore()
>>> store.set_vehicle(VehicleStatus(name="copter", kind="copter", mode="AUTO")).version
1
>>> store.update_pipeline(images_ingested=3).pipeline.images_ingested
3
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import math
import pathlib
import threading
import time
import types
from collections.abc import AsyncIterator, Callable, Mapping
from typing import Any

from autopilot_bridge.missionfile import MissionFile

__all__ = [
    "ARTIFACTS",
    "MISSIONS",
    "GcsState",
    "PipelineStatus",
    "StateStore",
    "StoreClosed",
    "TaskStatus",
    "VehicleStatus",
]

logger = logging.getLogger(__name__)

#: Artifact names the API serves (``GET /<name>``), with their media types.
ARTIFACTS: Mapping[str, str] = types.MappingProxyType(
    {
        "mosaic.png": "image/png",
        "roads.png": "image/png",
        "roads.geojson": "application/geo+json",
        "route.geojson": "application/geo+json",
    }
)

#: Mission names the daemon publishes (``GET /mission/<name>.waypoints|.plan``).
MISSIONS: tuple[str, ...] = ("survey", "rover_route")

_MAX_NOTES = 50


def _frozen_map(m: Mapping | None) -> Mapping:
    return types.MappingProxyType(dict(m or {}))


def _known(value: Any) -> Any:
    """NaN / inf (the bridge's "not reported yet") -> None."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


class StoreClosed(RuntimeError):
    """The store was closed; no more updates are accepted."""


@dataclasses.dataclass(frozen=True)
class VehicleStatus:
    """What the GCS knows about one vehicle.

    Attributes
    ----------
    name : str
        Role in the GCS ("copter", "rover").
    kind : str
        "copter" | "rover" | "plane" | "other".
    connected : bool
        A HEARTBEAT arrived recently.
    last_heartbeat_age_s, link_loss_pct : float or None
        Link health (loss estimated from MAVLink sequence gaps).
    mission_seq, mission_total : int or None
        MISSION_CURRENT progress: the current item and the number of items after home (seq 0
        is home and counted in neither; the last item has ``mission_seq == mission_total``).
    """

    name: str
    kind: str = "other"
    sysid: int | None = None
    url: str | None = None
    connected: bool = False
    mode: str | None = None
    armed: bool = False
    lat_deg: float | None = None
    lon_deg: float | None = None
    alt_msl_m: float | None = None
    alt_rel_m: float | None = None
    yaw_deg: float | None = None
    groundspeed_m_s: float | None = None
    gps_fix_type: int | None = None
    satellites: int | None = None
    battery_pct: float | None = None
    mission_seq: int | None = None
    mission_total: int | None = None
    last_heartbeat_age_s: float | None = None
    link_loss_pct: float | None = None
    error: str | None = None

    #: Fields copied from a bridge ``VehicleState`` by :meth:`from_state`.
    STATE_FIELDS = (
        "mode", "armed", "lat_deg", "lon_deg", "alt_msl_m", "alt_rel_m", "yaw_deg", "groundspeed_m_s",
        "gps_fix_type", "satellites", "battery_pct", "mission_seq", "mission_total",
        "last_heartbeat_age_s", "link_loss_pct",
    )

    @classmethod
    def from_state(cls, name: str, state: Any, *, kind: str | None = None, sysid: int | None = None,
                   url: str | None = None, stale_after_s: float = 5.0) -> VehicleStatus:
        """Build from an ``autopilot_bridge`` ``VehicleState`` (any object with those attributes).

        ``connected`` is true when the last heartbeat is younger than ``stale_after_s``;
        ``kind`` / ``sysid`` default to the state's own. NaN / inf / -1 ("not
        reported yet" in the bridge) become None.
        """
        kind = kind if kind is not None else str(getattr(state, "kind", "other") or "other")
        sysid = sysid if sysid is not None else getattr(state, "sysid", None)
        values = {f: _known(getattr(state, f, None)) for f in cls.STATE_FIELDS}
        values["armed"] = bool(values["armed"])
        for f in ("mission_seq", "mission_total"):  # the bridge reports -1 until MISSION_CURRENT
            if values[f] is not None and values[f] < 0:
                values[f] = None
        if values["mode"] == "UNKNOWN":
            values["mode"] = None
        age = values["last_heartbeat_age_s"]
        connected = age is not None and age < stale_after_s
        return cls(name=name, kind=kind, sysid=sysid, url=url, connected=connected, **values)

    @property
    def mission_progress_pct(self) -> float | None:
        """Progress through the mission items after home, 0-100, if known.

        MISSION_CURRENT's ``total`` excludes home (seq 0), so its ``seq`` runs 1..``total`` and
        equals ``total`` on the last item: the fraction is ``seq / total`` ("item 36 of 36").
        """
        if self.mission_seq is None or not self.mission_total or self.mission_total < 1:
            return None
        done = min(max(self.mission_seq, 0), self.mission_total)
        return 100.0 * done / self.mission_total


@dataclasses.dataclass(frozen=True)
class PipelineStatus:
    """Progress of the survey -> mosaic -> roads -> route pipeline.

    Attributes
    ----------
    camera_feedback : int
        CAMERA_FEEDBACK events received from the copter (geotags for the images).
    images_rejected : mapping of str to int
        Count of rejected images per reason (e.g. "no GPS EXIF": 2).
    frames_registered, frames_geotag : int
        Frames placed in the mosaic by image registration / by geotag only.
    road_km : float
        Length of detected passable road.
    route_status : str
        "idle" | "planning" | "ok" | "uploaded" | "unreachable" | "failed" | ...
    stretches : mapping of str to int
        Prior road stretches per passability state ("passable", "blocked", "unknown", "unseen").
    stretch_km : mapping of str to float
        Kilometres of prior road per state.
    map_frames, route_frames : int
        Frames in the latest road map; frames in the map the current route was planned on (the
        route is up to date when they are equal).
    images_pending : int
        Images written by the camera (CAMERA_FEEDBACK or files in the folder) not yet processed.
    skipped_redundant : int
        Images not placed because placed frames already covered their footprint (the imagery
        stage shed load while behind); not counted in ``images_ingested``.
    roads_skipped_redundant : int
        Images placed in the mosaic without road detection, the road map having their ground
        often enough already and no stretch under them wanting views (shed while behind); counted
        in ``images_ingested``.
    image_latency_p50_s, image_latency_p95_s : float or None
        From a file's arrival in an images folder to its frame in the road map (or its rejection),
        over every image so far: median and 95th percentile.
    """

    survey_status: str = "idle"
    images_ingested: int = 0
    camera_feedback: int = 0
    images_rejected: Mapping[str, int] = dataclasses.field(default_factory=dict)
    frames_registered: int = 0
    frames_geotag: int = 0
    road_km: float = 0.0
    route_status: str = "idle"
    route_length_m: float | None = None
    route_reason: str | None = None
    replans: int = 0
    last_error: str | None = None
    stretches: Mapping[str, int] = dataclasses.field(default_factory=dict)
    stretch_km: Mapping[str, float] = dataclasses.field(default_factory=dict)
    images_pending: int = 0
    skipped_redundant: int = 0
    roads_skipped_redundant: int = 0
    map_frames: int = 0
    route_frames: int = 0
    image_latency_p50_s: float | None = None
    image_latency_p95_s: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "images_rejected", _frozen_map(self.images_rejected))
        object.__setattr__(self, "stretches", _frozen_map(self.stretches))
        object.__setattr__(self, "stretch_km", _frozen_map(self.stretch_km))

    @property
    def images_rejected_total(self) -> int:
        """Sum over all rejection reasons."""
        return sum(self.images_rejected.values())


@dataclasses.dataclass(frozen=True)
class TaskStatus:
    """What one vehicle of the fleet is doing for the mission: a copter's survey, a rover's route.

    ``pipeline``'s ``survey_status`` / ``route_*`` fields are the fleet's summary (the first rover's
    route, the copters' surveys together); these are per vehicle.

    Attributes
    ----------
    name : str
        The vehicle ("copter", "copter2", "rover", ...), as in ``vehicles``.
    kind : str
        "survey" (a copter) or "route" (a rover).
    status : str
        ``survey_status`` or ``route_status`` values.
    reason : str or None
        Why (a route's reason, a failed survey's cause).
    length_m : float or None
        The route's length.
    mission : str or None
        The name of its mission (``missions``, exports).
    goal_lonlat : (lon, lat) or None
        A rover's goal.
    """

    name: str
    kind: str
    status: str = "idle"
    reason: str | None = None
    length_m: float | None = None
    mission: str | None = None
    goal_lonlat: tuple[float, float] | None = None


@dataclasses.dataclass(frozen=True)
class GcsState:
    """One immutable snapshot of everything the GCS publishes.

    Attributes
    ----------
    version : int
        Increases by one with every update (0 = initial, empty state).
    updated_at : float
        Store clock (Unix seconds by default) of the update.
    vehicles : mapping of str to VehicleStatus
    pipeline : PipelineStatus
    missions : mapping of str to MissionFile
        Current missions by name ("survey", "rover_route").
    mission_options : mapping of str to mapping
        Per mission, extra keyword arguments for its ``.plan`` export
        (``survey`` dict, ``vehicle_type``), see
        :func:`autopilot_bridge.missionfile.format_plan`.
    artifacts : mapping of str to pathlib.Path or bytes
        Output files by name ("mosaic.png", ...): a path on disk (written
        atomically by the daemon) or the bytes themselves.
    notes : tuple of str
        The most recent human-readable events (newest last, at most 50).
    tasks : mapping of str to TaskStatus
        Per vehicle of the fleet, its survey or route (by vehicle name).
    """

    version: int = 0
    updated_at: float = 0.0
    vehicles: Mapping[str, VehicleStatus] = dataclasses.field(default_factory=dict)
    pipeline: PipelineStatus = dataclasses.field(default_factory=PipelineStatus)
    missions: Mapping[str, MissionFile] = dataclasses.field(default_factory=dict)
    mission_options: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=dict)
    artifacts: Mapping[str, pathlib.Path | bytes] = dataclasses.field(default_factory=dict)
    notes: tuple[str, ...] = ()
    tasks: Mapping[str, TaskStatus] = dataclasses.field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicles", _frozen_map(self.vehicles))
        object.__setattr__(self, "tasks", _frozen_map(self.tasks))
        object.__setattr__(self, "missions", _frozen_map(self.missions))
        object.__setattr__(
            self, "mission_options", _frozen_map({k: _frozen_map(v) for k, v in self.mission_options.items()})
        )
        object.__setattr__(self, "artifacts", _frozen_map(self.artifacts))
        object.__setattr__(self, "notes", tuple(self.notes)[-_MAX_NOTES:])


class _Subscriber:
    __slots__ = ("event", "loop")

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.event = asyncio.Event()


class StateStore:
    """Holds the current :class:`GcsState`; thread-safe writers, async readers.

    Parameters
    ----------
    initial : GcsState, optional
        Starting snapshot (version kept as given).
    clock : callable, optional
        Returns the ``updated_at`` time; default :func:`time.time`.
    """

    def __init__(self, initial: GcsState | None = None, *, clock: Callable[[], float] = time.time):
        self._state = initial if initial is not None else GcsState()
        self._clock = clock
        self._lock = threading.Lock()
        self._subs: set[_Subscriber] = set()
        self._closed = False

    @property
    def snapshot(self) -> GcsState:
        """The current snapshot (never mutated; cheap to take)."""
        return self._state

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
        return self._closed

    def update(self, change: Callable[[GcsState], GcsState] | None = None, /, **fields: Any) -> GcsState:
        """Publish a new snapshot.

        Parameters
        ----------
        change : callable, optional
            ``old -> new`` snapshot (e.g. ``lambda s: dataclasses.replace(s, ...)``),
            applied under the store's lock so concurrent writers never lose updates.
        **fields
            Top-level :class:`GcsState` fields to replace (after ``change``).

        Returns
        -------
        GcsState
            The published snapshot, with ``version`` = old + 1.
        """
        with self._lock:
            if self._closed:
                raise StoreClosed("state store is closed")
            old = self._state
            new = change(old) if change is not None else old
            if not isinstance(new, GcsState):
                raise TypeError(f"update function returned {type(new).__name__}, expected GcsState")
            new = dataclasses.replace(new, version=old.version + 1, updated_at=self._clock(), **fields)
            self._state = new
            subs = list(self._subs)
        self._wake(subs)
        return new

    # ---- helpers for the daemon ---------------------------------------------------------------

    def set_vehicle(self, status: VehicleStatus) -> GcsState:
        """Replace one vehicle's status (by ``status.name``)."""
        return self.update(lambda s: dataclasses.replace(s, vehicles={**s.vehicles, status.name: status}))

    def update_pipeline(self, **changes: Any) -> GcsState:
        """Replace fields of the pipeline status."""
        return self.update(lambda s: dataclasses.replace(s, pipeline=dataclasses.replace(s.pipeline, **changes)))

    def update_task(self, name: str, kind: str, *, pipeline: Mapping[str, Any] | None = None,
                    **changes: Any) -> GcsState:
        """Replace fields of vehicle ``name``'s :class:`TaskStatus` (created on first use), and in the
        same snapshot the ``pipeline`` fields given (the fleet's summary)."""

        def change(s: GcsState) -> GcsState:
            old = s.tasks.get(name) or TaskStatus(name=name, kind=kind)
            new = dataclasses.replace(s, tasks={**s.tasks, name: dataclasses.replace(old, **changes)})
            if pipeline:
                new = dataclasses.replace(new, pipeline=dataclasses.replace(new.pipeline, **pipeline))
            return new

        return self.update(change)

    def count_rejected(self, reason: str, n: int = 1) -> GcsState:
        """Add ``n`` rejected images for ``reason``."""

        def change(s: GcsState) -> GcsState:
            rejected = dict(s.pipeline.images_rejected)
            rejected[reason] = rejected.get(reason, 0) + n
            return dataclasses.replace(s, pipeline=dataclasses.replace(s.pipeline, images_rejected=rejected))

        return self.update(change)

    def set_mission(self, name: str, mission: MissionFile | None, *,
                    survey: Mapping[str, Any] | None = None, vehicle_type: int | None = None) -> GcsState:
        """Publish (or with None withdraw) a mission by name.

        ``survey`` / ``vehicle_type`` are kept for the mission's ``.plan`` export.
        """
        options = {k: v for k, v in (("survey", survey), ("vehicle_type", vehicle_type)) if v is not None}

        def change(s: GcsState) -> GcsState:
            missions = dict(s.missions)
            opts = dict(s.mission_options)
            if mission is None:
                missions.pop(name, None)
                opts.pop(name, None)
            else:
                missions[name] = mission
                opts[name] = options
            return dataclasses.replace(s, missions=missions, mission_options=opts)

        return self.update(change)

    def set_artifact(self, name: str, value: pathlib.Path | str | bytes | None) -> GcsState:
        """Publish (or with None withdraw) an output file by name (a path or the bytes)."""
        if isinstance(value, str):
            value = pathlib.Path(value)

        def change(s: GcsState) -> GcsState:
            artifacts = dict(s.artifacts)
            if value is None:
                artifacts.pop(name, None)
            else:
                artifacts[name] = value
            return dataclasses.replace(s, artifacts=artifacts)

        return self.update(change)

    def note(self, message: str) -> GcsState:
        """Append a human-readable event (kept: the last 50)."""
        logger.info("%s", message)
        return self.update(lambda s: dataclasses.replace(s, notes=s.notes + (message,)))

    # ---- readers --------------------------------------------------------------------------------

    async def subscribe(self, *, since_version: int = -1) -> AsyncIterator[GcsState]:
        """Yield the current snapshot (if newer than ``since_version``), then every newer one.

        Latest wins: versions published while the consumer is busy are skipped.
        The iterator ends when the store is closed (after yielding the last state).
        """
        sub = _Subscriber(asyncio.get_running_loop())
        with self._lock:
            self._subs.add(sub)
        last = since_version
        try:
            while True:
                state = self._state
                if state.version > last:
                    last = state.version
                    yield state
                    continue
                if self._closed:
                    return
                await sub.event.wait()
                sub.event.clear()
        finally:
            with self._lock:
                self._subs.discard(sub)

    async def wait_for(self, predicate: Callable[[GcsState], bool], *, timeout: float | None = None) -> GcsState:
        """Wait until a snapshot satisfies ``predicate`` and return it.

        Raises
        ------
        TimeoutError
            Not satisfied within ``timeout`` seconds.
        StoreClosed
            The store closed first.
        """

        async def _wait() -> GcsState:
            async for state in self.subscribe():
                if predicate(state):
                    return state
            raise StoreClosed("state store closed before the condition was met")

        return await asyncio.wait_for(_wait(), timeout)

    def close(self) -> None:
        """Stop accepting updates and end every subscription."""
        with self._lock:
            self._closed = True
            subs = list(self._subs)
        self._wake(subs)

    @staticmethod
    def _wake(subs: list[_Subscriber]) -> None:
        for sub in subs:
            try:
                sub.loop.call_soon_threadsafe(sub.event.set)
            except RuntimeError:  # that loop has closed; its subscriber is gone
                pass
