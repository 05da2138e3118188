"""The GCS daemon: the asyncio composition root of survey -> mosaic -> roads -> rover route.

One :class:`asyncio.TaskGroup` runs:

* the status API (:mod:`gcs.api`, uvicorn in this loop);
* one task per vehicle role ("copter", "rover"): connect through
  :mod:`autopilot_bridge`, publish telemetry and link health, reconnect on loss;
* the survey task: plan the survey (:mod:`gcs.survey`), publish and export it,
  upload it to the copter (verified) and start it; run again on a flight replan;
* the imagery task: watch the images folder (:class:`gcs.imagery.ingest.FolderWatcher`),
  place frames in the mosaic and the road map, count rejections by reason, and
  every ``outputs_every_frames`` frames write ``mosaic.png`` / ``roads.*`` and
  take a snapshot of the road raster for routing;
* the route task: plan the rover route on the latest road snapshot
  (:mod:`gcs.routing`), publish ``route.geojson`` and the ``rover_route``
  mission, upload it to the rover and start it; when the goal is unreachable,
  ask for a new survey from the rover's position.

CPU work (planning, image placement, outputs) goes through
:func:`asyncio.to_thread`. Every step's failure is logged and published in the
store (``pipeline.last_error``, vehicle ``error``) and the daemon carries on.

The domain steps are methods of a :class:`Stages` object; :class:`DefaultStages`
builds them from ``gcs.survey``, ``gcs.imagery``, ``gcs.roads`` and ``gcs.routing``.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import logging
import math
import pathlib
import time
from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from autopilot_bridge.missionfile import MissionFile, save_mission
from autopilot_bridge.types import MavCmd, MavFrame, MissionItem
from gcs.settings import Settings
from gcs.store import StateStore, VehicleStatus

__all__ = [
    "Daemon",
    "DefaultStages",
    "FrameOutcome",
    "RoadSnapshot",
    "RoutePlan",
    "Stages",
    "SurveyJob",
    "route_geojson",
    "route_mission_items",
    "run_daemon",
]

logger = logging.getLogger(__name__)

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

    def __post_init__(self) -> None:
        self.road.setflags(write=False)
        if self.known is not None:
            if self.known.shape != self.road.shape:
                raise ValueError(f"known mask {self.known.shape} differs from road raster {self.road.shape}")
            self.known.setflags(write=False)


@dataclasses.dataclass(frozen=True)
class RoutePlan:
    """A rover route. ``status``: "exact" | "approximate" | "unreachable"."""

    status: str
    waypoints_lonlat: tuple[tuple[float, float], ...] = ()
    length_m: float | None = None
    reason: str | None = None

    @property
    def ok(self) -> bool:
        """Whether there is a path to drive."""
        return self.status != "unreachable" and len(self.waypoints_lonlat) >= 2


@dataclasses.dataclass(frozen=True)
class FrameOutcome:
    """One image through the pipeline: "registered" | "geotag" | "rejected" (with the reason)."""

    name: str
    status: str
    reason: str | None = None


class Stages(Protocol):
    """The domain steps the daemon composes (all synchronous; called via ``asyncio.to_thread``)."""

    def plan_survey(self, start_lonlat: tuple[float, float], goal_lonlat: tuple[float, float], *,
                    home_lonlat: tuple[float, float], home_alt_msl_m: float,
                    mapped_lonlat: Sequence[tuple[float, float]] = ()) -> SurveyJob:
        """Plan the survey between start and goal (leaving out an already mapped area)."""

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


def _write_atomic(path: pathlib.Path, data: bytes) -> pathlib.Path:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
    return path


def _finite_lonlat(status: VehicleStatus | None) -> tuple[float, float] | None:
    if status is None or status.lat_deg is None or status.lon_deg is None:
        return None
    if not (math.isfinite(status.lat_deg) and math.isfinite(status.lon_deg)):
        return None
    if status.lat_deg == 0.0 and status.lon_deg == 0.0:  # no GPS fix yet
        return None
    return (status.lon_deg, status.lat_deg)


# --------------------------------------------------------------------------------------------
# Default stages from the project's modules
# --------------------------------------------------------------------------------------------


class _LockedPipe:
    """A MosaicPipeline whose ``process`` holds a lock, so outputs can be written from another thread."""

    def __init__(self, pipe: Any, lock: Any):
        self._pipe = pipe
        self._lock = lock

    def process(self, *args: Any, **kwargs: Any) -> Any:
        with self._lock:
            return self._pipe.process(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._pipe, name)


class DefaultStages:
    """The real pipeline: ``gcs.survey`` planner, ``gcs.imagery`` mosaic, ``gcs.roads`` map, grid A* routing.

    Parameters
    ----------
    settings : Settings
    """

    def __init__(self, settings: Settings):
        self.settings = settings
        self._network = None
        self._pipe = None
        self._images_dir: pathlib.Path | None = None
        self._feedback = None
        self._watcher = None
        import threading

        self._lock = threading.Lock()  # frame placement (worker thread) vs outputs (another worker thread)
        #: Why road detection is off (None when it works); the daemon publishes it.
        self.road_error: str | None = None

    # -- camera feedback -------------------------------------------------------------------------
    def _feedback_book(self):
        if self._feedback is None:
            import threading

            from gcs.imagery.ingest import FeedbackBook

            class _LockedFeedbackBook(FeedbackBook):
                """Filled from the event loop, read from the image worker thread."""

                def __init__(self) -> None:
                    super().__init__()
                    self._lock = threading.Lock()

                def add(self, ev) -> None:
                    with self._lock:
                        super().add(ev)

                def match(self, name, tag=None):
                    with self._lock:
                        return super().match(name, tag)

            self._feedback = _LockedFeedbackBook()
        return self._feedback

    def add_camera_feedback(self, msg: Any) -> None:
        """Record a CAMERA_FEEDBACK (pymavlink message: lat/lng degE7) for geotagging images."""
        from gcs.imagery.pipeline import CameraFeedback

        self._feedback_book().add(CameraFeedback(
            img_idx=int(msg.img_idx), time_usec=int(msg.time_usec), lat_deg=msg.lat * 1e-7, lon_deg=msg.lng * 1e-7,
            alt_msl_m=float(msg.alt_msl), alt_rel_m=float(msg.alt_rel), roll_deg=float(msg.roll),
            pitch_deg=float(msg.pitch), yaw_deg=float(msg.yaw)))

    # -- survey ----------------------------------------------------------------------------------
    def _road_network(self):
        if self._network is None:
            from gcs.survey.roadnet import load_road_network

            if self.settings.prior_roads is None:
                raise ValueError("no prior road network: set 'prior_roads' to plan the survey")
            self._network = load_road_network(self.settings.prior_roads)
        return self._network

    def _geometry(self):
        from gcs.survey.camera import camera_by_name, survey_geometry

        s = self.settings
        return survey_geometry(camera_by_name(s.camera), alt_m=s.survey_alt_m, overlap=s.overlap,
                               sidelap=s.sidelap, speed_m_s=s.survey_speed_m_s)

    def plan_survey(self, start_lonlat, goal_lonlat, *, home_lonlat, home_alt_msl_m, mapped_lonlat=()):
        """Plan with :func:`gcs.survey.planner.plan_survey` (first flight) or
        :func:`gcs.survey.replan.replan_survey` (from the rover, without the mapped area)."""
        net = self._road_network()
        geometry = self._geometry()
        if mapped_lonlat:
            import shapely

            from gcs.survey.replan import replan_survey

            plan = replan_survey(net, current_lonlat=tuple(start_lonlat), goal_lonlat=tuple(goal_lonlat),
                                 geometry=geometry, mapped_lonlat=shapely.Polygon(list(mapped_lonlat)))
        else:
            from gcs.survey.planner import plan_survey

            plan = plan_survey(net, net.to_xy(*start_lonlat), net.to_xy(*goal_lonlat), geometry)
        if plan.waypoints_xy_m.size == 0:  # every road point near the corridor is mapped already
            return SurveyJob(items=(), survey=None, summary=plan.summary())
        items = plan.mission_items(home_lonlat=tuple(home_lonlat), home_alt_msl_m=home_alt_msl_m)
        return SurveyJob(items=tuple(items), survey=plan.survey_dict(), summary=plan.summary())

    # -- imagery ---------------------------------------------------------------------------------
    def _pipeline(self):
        if self._pipe is None:
            from gcs.imagery.pipeline import MosaicPipeline, PipelineParams
            from gcs.roads.roadmap import RoadMapper

            s = self.settings
            seeds = [s.rover_start_lonlat] if s.rover_start_lonlat else []
            try:
                mapper = RoadMapper(rng=s.seed)
            except Exception as exc:
                logger.exception("road mapper unavailable; mosaicking without road detection")
                self.road_error = f"road mapper unavailable: {type(exc).__name__}: {exc}"
                mapper = None
            prior = []
            if s.prior_roads is not None:
                from gcs.roads.prior import load_prior_lines

                try:
                    prior = load_prior_lines(s.prior_roads)
                except (OSError, ValueError) as exc:
                    logger.warning("prior roads not used by the road detector: %s", exc)
            params = PipelineParams() if s.max_side_px is None else PipelineParams(max_side_px=s.max_side_px)
            self._pipe = MosaicPipeline(params, road_mapper=mapper,
                                        seeds_lonlat=seeds, prior_lines_lonlat=prior)
        return self._pipe

    async def watch_images(self, folder: pathlib.Path, stop: asyncio.Event):
        """Yield a :class:`FrameOutcome` per new file (via :class:`gcs.imagery.ingest.FolderWatcher`)."""
        from gcs.imagery.ingest import FolderWatcher, WatchParams
        from gcs.imagery.pipeline import Rejected

        self._images_dir = folder
        if self._watcher is None:  # kept across restarts of the imagery task: no file is placed twice
            quarantine = self.settings.out_dir / "quarantine"
            self._watcher = FolderWatcher(folder, _LockedPipe(self._pipeline(), self._lock),
                                          feedback=self._feedback_book(),
                                          quarantine_dir=quarantine,
                                          params=WatchParams(poll_s=self.settings.poll_interval_s))
        async for outcome in self._watcher.events(stop):
            if isinstance(outcome, Rejected):
                yield FrameOutcome(pathlib.Path(outcome.file).name, "rejected", f"{outcome.field}: {outcome.reason}")
            else:
                yield FrameOutcome(pathlib.Path(outcome.file).name, outcome.result.status, outcome.result.error)

    def _load(self, name: str):
        import cv2

        path = pathlib.Path(name)
        if not path.is_absolute() and self._images_dir is not None:
            path = self._images_dir / path.name
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot decode {path}")
        return img

    def write_outputs(self, out_dir):
        """:func:`gcs.imagery.outputs.write_mosaic_outputs` plus a road snapshot for routing."""
        from gcs.imagery.outputs import write_mosaic_outputs

        with self._lock:
            return self._write_outputs_locked(out_dir, write_mosaic_outputs)

    def _write_outputs_locked(self, out_dir, write_mosaic_outputs):
        pipe = self._pipeline()
        summary = write_mosaic_outputs(out_dir, pipe, self._load)
        files = {name: out_dir / name for name in ("mosaic.png", "roads.png", "roads.geojson")
                 if (out_dir / name).is_file()}
        roads = summary.get("roads") or {}
        road_km = float(roads.get("centreline_km") or 0.0)
        snapshot = None
        if pipe.road_mapper is not None and "roads" in summary:
            georef = pipe.fit_georef().georef
            g2m = pipe.global_to_mosaic()
            _, (w, h) = pipe.extent_px()
            canvas = (-g2m[0, 2], -g2m[1, 2], w, h)
            road = np.array(pipe.road_mapper.raster(canvas), bool)
            known = np.asarray(pipe.road_mapper.seen(canvas)) > 0
            lon, lat = georef.pixel_to_lonlat(np.array([0, w - 1, w - 1, 0]), np.array([0, 0, h - 1, h - 1]))
            outline = tuple((float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat)))
            snapshot = RoadSnapshot(road, georef, len(pipe.placed), outline, known)
        return files, road_km, snapshot

    # -- routing ---------------------------------------------------------------------------------
    def plan_route(self, snapshot, start_lonlat, goal_lonlat):
        """:func:`gcs.routing.frontier.plan_route` on the snapshot (exact, or approximate to the map's
        frontier nearest the goal, or unreachable), thinned, in lon/lat."""
        from gcs.routing.frontier import RouteParams, plan_route
        from gcs.routing.smooth import thin

        g = snapshot.georef
        gsd = float(g.gsd_m)
        px = []
        for ll in (start_lonlat, goal_lonlat):
            col, row = g.lonlat_to_pixel(ll[0], ll[1])
            px.append((float(col), float(row)))
        params = RouteParams(planner=self.settings.route_planner, snap_px=self.settings.route_snap_m / gsd,
                             goal_snap_px=self.settings.route_snap_m / gsd)
        res = plan_route(snapshot.road, px[0], px[1], known=snapshot.known, params=params, rng=self.settings.seed)
        if not res.ok:
            return RoutePlan("unreachable", reason=str(res.stats.get("reason") or "no road path"))
        drivable = snapshot.road if snapshot.known is None else snapshot.road & snapshot.known
        path = thin(drivable, res.array)
        lon, lat = g.pixel_to_lonlat(path[:, 0], path[:, 1])
        pts = tuple((float(a), float(b)) for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat)))
        status = str(getattr(res.status, "value", res.status))
        reason = None if status == "exact" else str(res.stats.get("target_reason") or "intermediate goal")
        return RoutePlan(status, pts, float(res.length_px) * gsd, reason)


# --------------------------------------------------------------------------------------------
# The daemon
# --------------------------------------------------------------------------------------------


class _Stop(Exception):
    """Raised inside the TaskGroup to end it."""


class Daemon:
    """The composition root. ``await Daemon(settings).run()`` until :meth:`stop`.

    Parameters
    ----------
    settings : Settings
    store : StateStore, optional
        Shared with the API (created if not given).
    stages : Stages, optional
        Domain steps (default :class:`DefaultStages`).
    serve_api : bool
        Run the status API in the TaskGroup (``settings.api_host``/``api_port``).

    Attributes
    ----------
    api_url : str or None
        Set once the API listens.
    """

    def __init__(self, settings: Settings, *, store: StateStore | None = None, stages: Stages | None = None,
                 serve_api: bool = True):
        self.settings = settings
        self.store = store or StateStore()
        self.stages: Stages = stages if stages is not None else DefaultStages(settings)
        self.serve_api = serve_api
        self.api_url: str | None = None
        self._stop = asyncio.Event()
        self._started = asyncio.Event()
        self._vehicles: dict[str, Any] = {}
        self._vehicle_ready = {"copter": asyncio.Event(), "rover": asyncio.Event()}
        self._survey_request: asyncio.Queue[tuple[tuple[float, float], tuple[tuple[float, float], ...]]] = asyncio.Queue()
        self._route_request = asyncio.Event()
        self._snapshot: RoadSnapshot | None = None
        self._uploaded_route: tuple[MissionItem, ...] | None = None
        self._last_route_at = -math.inf
        self._replanned_for_frames = -1
        self._server = None
        self._server_task: asyncio.Task | None = None
        self._last_route_status: str | None = None
        self._unwritten = 0
        self._outputs_due = asyncio.Event()

    # -- life cycle ------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask every task to finish (safe from the daemon's loop; use ``loop.call_soon_threadsafe`` elsewhere)."""
        self._stop.set()

    async def wait_started(self, timeout: float = 10.0) -> None:
        """Wait until the API (if served) listens and the tasks run."""
        await asyncio.wait_for(self._started.wait(), timeout)

    async def run(self) -> None:
        """Run every task until :meth:`stop`; the store is closed at the end."""
        s = self.settings
        s.out_dir.mkdir(parents=True, exist_ok=True)
        self.store.note(f"daemon starting (out_dir {s.out_dir})")
        try:
            async with asyncio.TaskGroup() as tg:
                if self.serve_api:
                    await self._start_api(tg)
                for role, url in (("copter", s.copter_url), ("rover", s.rover_url)):
                    if url:
                        tg.create_task(self._guard(f"{role} link", self._vehicle_task, role, url))
                if s.rover_goal_lonlat is not None and s.copter_url:
                    tg.create_task(self._guard("survey", self._survey_task))
                    self._survey_request.put_nowait((s.rover_start_lonlat, ()))
                if s.images_dir is not None:
                    tg.create_task(self._guard("imagery", self._imagery_task))
                    tg.create_task(self._guard("outputs", self._outputs_task))
                if s.rover_goal_lonlat is not None:
                    tg.create_task(self._guard("route", self._route_task))
                tg.create_task(self._stopper())
                self._started.set()
        except* _Stop:
            pass
        finally:
            with contextlib.suppress(Exception):
                self.store.note("daemon stopped")
            self.store.close()

    async def _start_api(self, tg: asyncio.TaskGroup) -> None:
        from gcs.api import ApiServer, create_app

        self._server = ApiServer(create_app(self.store, services=self), host=self.settings.api_host,
                                 port=self.settings.api_port)
        self._server_task = tg.create_task(self._server.serve())
        await self._server.wait_started()
        self.api_url = self._server.url
        self.store.note(f"status API on {self.api_url}")

    async def _stopper(self) -> None:
        await self._stop.wait()
        if self._server is not None:
            self._server.stop()
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(self._server_task), 3.0)
        raise _Stop()

    async def _guard(self, what: str, fn, *args) -> None:
        """Run a task body; a crash is published and retried, never fatal to the daemon."""
        while not self._stop.is_set():
            try:
                await fn(*args)
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                logger.exception("%s task failed", what)
                self._error(f"{what}: {type(exc).__name__}: {exc}")
                await self._sleep(max(self.settings.retry_delay_s, 0.1))

    def _error(self, message: str) -> None:
        with contextlib.suppress(Exception):
            self.store.update_pipeline(last_error=message)
            self.store.note(message)

    async def _sleep(self, seconds: float) -> bool:
        """Sleep unless stopping; True if stop was requested."""
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._stop.wait(), seconds)
        return self._stop.is_set()

    def set_road_snapshot(self, snapshot: RoadSnapshot) -> None:
        """Route on this road map now (e.g. a map known beforehand); the imagery task does this itself."""
        self._snapshot = snapshot
        self._route_request.set()

    # -- services for the API --------------------------------------------------------------------
    async def request_replan(self, reason: str) -> None:
        """Replan the rover route now (``POST /route/replan``)."""
        self.store.note(f"route replan requested: {reason}")
        self._last_route_at = -math.inf
        self._route_request.set()

    # -- vehicles --------------------------------------------------------------------------------
    async def _vehicle_task(self, role: str, url: str) -> None:
        from autopilot_bridge import BridgeError, connect

        s = self.settings
        while not self._stop.is_set():
            try:
                async with await connect(url, sysid=s.gcs_sysid, compid=s.gcs_compid,
                                         connect_timeout_s=s.connect_timeout_s) as link:
                    vehicle = await self._wait_role(link, role)
                    self._vehicles[role] = vehicle
                    self._vehicle_ready[role].set()
                    self.store.note(f"{role} connected: sysid {vehicle.sysid} on {url}")
                    with contextlib.suppress(BridgeError, TimeoutError):
                        await vehicle.request_telemetry(4.0)
                    feedback = None
                    if role == "copter" and hasattr(self.stages, "add_camera_feedback"):
                        feedback = asyncio.create_task(self._camera_feedback(vehicle))
                    try:
                        await self._publish_telemetry(role, url, vehicle, link)
                    finally:
                        if feedback is not None:
                            feedback.cancel()
                            with contextlib.suppress(asyncio.CancelledError, Exception):
                                await feedback
            except (BridgeError, OSError, TimeoutError) as exc:
                self.store.set_vehicle(VehicleStatus(name=role, kind=role, url=url, connected=False,
                                                     error=f"{type(exc).__name__}: {exc}"))
            finally:
                self._vehicles.pop(role, None)
                self._vehicle_ready[role].clear()
            if await self._sleep(s.retry_delay_s):
                return

    async def _camera_feedback(self, copter) -> None:
        """Hand every CAMERA_FEEDBACK to the imagery stage (images are matched by img_idx)."""
        async for msg in copter.messages("CAMERA_FEEDBACK"):
            try:
                self.stages.add_camera_feedback(msg)
            except Exception as exc:  # noqa: BLE001 - a bad event must not end the stream
                logger.warning("CAMERA_FEEDBACK ignored: %s", exc)
                continue
            p = self.store.snapshot.pipeline
            self.store.update_pipeline(camera_feedback=p.camera_feedback + 1)

    async def _wait_role(self, link, role: str):
        from autopilot_bridge import LinkTimeout

        loop = asyncio.get_running_loop()
        deadline = loop.time() + self.settings.connect_timeout_s
        while True:
            for v in list(getattr(link, "vehicles", {}).values()):
                if v.kind == role:
                    return v
            left = deadline - loop.time()
            if left <= 0:
                raise LinkTimeout(f"no {role} HEARTBEAT on {link.name} in {self.settings.connect_timeout_s:.0f} s")
            with contextlib.suppress(Exception):
                await link.wait_vehicle(timeout=min(left, 0.5))
            await asyncio.sleep(0.05)

    async def _publish_telemetry(self, role: str, url: str, vehicle, link) -> None:
        from autopilot_bridge import LinkClosed

        while not self._stop.is_set():
            if getattr(link, "closed", False):
                raise LinkClosed(f"{url} closed")
            status = VehicleStatus.from_state(role, vehicle.state, url=url)
            self.store.set_vehicle(status)
            if role == "copter":
                self._check_survey_done(status)
            await self._sleep(self.settings.telemetry_interval_s)

    def _check_survey_done(self, copter: VehicleStatus) -> None:
        """"flying" -> "done" once the copter reaches the end of the survey (or lands and disarms)."""
        p = self.store.snapshot.pipeline
        if p.survey_status != "flying":
            return
        seq, total = copter.mission_seq, copter.mission_total
        at_end = seq is not None and total is not None and total > 1 and seq >= total - 1
        if not (at_end or not copter.armed):
            return
        self.store.update_pipeline(survey_status="done")
        self.store.note("survey flight finished")
        if p.route_status in ("approximate", "unreachable") or (p.route_status in ("uploaded", "driving")
                                                                 and self._last_route_status == "approximate"):
            start, snap = self._rover_lonlat(), self._snapshot
            if start is not None and snap is not None:
                self._request_flight_replan(start, snap)

    def _vehicle_status(self, role: str) -> VehicleStatus | None:
        return self.store.snapshot.vehicles.get(role)

    def _rover_lonlat(self) -> tuple[float, float] | None:
        return _finite_lonlat(self._vehicle_status("rover")) or self.settings.rover_start_lonlat

    # -- survey ----------------------------------------------------------------------------------
    async def _survey_task(self) -> None:
        while not self._stop.is_set():
            get = asyncio.ensure_future(self._survey_request.get())
            stop = asyncio.ensure_future(self._stop.wait())
            done, _ = await asyncio.wait({get, stop}, return_when=asyncio.FIRST_COMPLETED)
            stop.cancel()
            if get not in done:
                get.cancel()
                return
            start, mapped = get.result()
            try:
                await self._fly_survey(start, mapped)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                logger.exception("survey failed")
                self.store.update_pipeline(survey_status="failed", last_error=f"survey: {type(exc).__name__}: {exc}")
                self.store.note(f"survey failed: {exc}")

    async def _fly_survey(self, start: tuple[float, float] | None,
                          mapped: tuple[tuple[float, float], ...]) -> None:
        s = self.settings
        self.store.update_pipeline(survey_status="waiting for copter")
        copter = await self._wait_vehicle("copter")
        if copter is None:
            return
        fallback = start or s.rover_start_lonlat
        cs = await self._wait_position("copter", timeout_s=2.0 if fallback else s.connect_timeout_s)
        home = _finite_lonlat(cs) or start or s.rover_start_lonlat
        start = start or self._rover_lonlat() or home
        if home is None or start is None:
            raise ValueError("no start position: the copter has no GPS fix and 'rover_start_lonlat' is not set")
        self.store.update_pipeline(survey_status="planning")
        home_alt = cs.alt_msl_m if cs is not None and cs.alt_msl_m is not None else 0.0
        job = await asyncio.to_thread(self.stages.plan_survey, start, s.rover_goal_lonlat, home_lonlat=home,
                                      home_alt_msl_m=home_alt, mapped_lonlat=mapped)
        if not job.items:
            self.store.update_pipeline(survey_status="complete")
            self.store.note("nothing left to survey between the rover and the goal")
            return
        mf = MissionFile.from_items(job.items, vehicle_type=VEHICLE_TYPE_QUAD, cruise_speed_m_s=s.survey_speed_m_s)
        self.store.set_mission("survey", mf, survey=job.survey, vehicle_type=VEHICLE_TYPE_QUAD)
        await asyncio.to_thread(self._export_mission, "survey", mf, job.survey, VEHICLE_TYPE_QUAD)
        self.store.update_pipeline(survey_status="uploading")
        await copter.upload_mission(list(mf.items))
        self.store.note(f"survey uploaded: {len(mf.items) - 1} items")
        if not s.fly_survey:
            self.store.update_pipeline(survey_status="uploaded")
            return
        await self._start_copter(copter)
        self.store.update_pipeline(survey_status="flying")

    async def _start_copter(self, copter) -> None:
        from autopilot_bridge import CommandError

        if copter.state.armed and copter.state.mode == "AUTO":
            await copter.set_current(1)
            return
        await copter.set_mode("GUIDED")
        if not copter.state.armed:
            await copter.arm()
        await copter.set_mode("AUTO")
        with contextlib.suppress(CommandError, TimeoutError):
            await copter.command_long(300, 0, 0)  # MAV_CMD_MISSION_START

    def _export_mission(self, name: str, mf: MissionFile, survey: dict | None, vehicle_type: int) -> None:
        out = self.settings.out_dir
        save_mission(out / f"{name}.waypoints", mf)
        save_mission(out / f"{name}.plan", mf, survey=survey, vehicle_type=vehicle_type)

    async def _wait_vehicle(self, role: str):
        stop = asyncio.ensure_future(self._stop.wait())
        ready = asyncio.ensure_future(self._vehicle_ready[role].wait())
        await asyncio.wait({stop, ready}, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        ready.cancel()
        return self._vehicles.get(role)

    async def _wait_position(self, role: str, timeout_s: float = 10.0) -> VehicleStatus | None:
        loop = asyncio.get_running_loop()
        end = loop.time() + timeout_s
        while loop.time() < end and not self._stop.is_set():
            st = self._vehicle_status(role)
            if _finite_lonlat(st) is not None:
                return st
            await self._sleep(0.1)
        return self._vehicle_status(role)

    # -- imagery ---------------------------------------------------------------------------------
    async def _imagery_task(self) -> None:
        s = self.settings
        s.images_dir.mkdir(parents=True, exist_ok=True)
        road_error_seen = None
        async for outcome in self.stages.watch_images(s.images_dir, self._stop):
            road_error = getattr(self.stages, "road_error", None)
            if road_error and road_error != road_error_seen:
                road_error_seen = road_error
                self._error(road_error)
            self._count_frame(outcome)
            if outcome.status != "rejected":
                self._unwritten += 1
                if self._unwritten >= s.outputs_every_frames:
                    self._outputs_due.set()

    async def _outputs_task(self) -> None:
        """Write outputs every ``outputs_every_frames`` new frames, at most every
        ``outputs_min_interval_s`` (a full re-render grows with the map), and when
        frames stop arriving."""
        s = self.settings
        loop = asyncio.get_running_loop()
        last = -math.inf
        while not self._stop.is_set():
            due = asyncio.ensure_future(self._outputs_due.wait())
            stop = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait({due, stop}, timeout=s.outputs_min_interval_s, return_when=asyncio.FIRST_COMPLETED)
            due.cancel()
            stop.cancel()
            if self._stop.is_set():
                return
            if self._unwritten == 0:
                self._outputs_due.clear()
                continue
            wait = last + s.outputs_min_interval_s - loop.time()
            if wait > 0 and await self._sleep(wait):
                return
            self._outputs_due.clear()
            n = self._unwritten
            await self._write_outputs()
            self._unwritten -= n
            last = loop.time()

    def _count_frame(self, outcome: FrameOutcome) -> None:
        if outcome.status == "rejected":
            reason = (outcome.reason or "rejected")[:80]  # "field: why", e.g. "jpeg: truncated JPEG ..."
            self.store.count_rejected(reason)
            self.store.note(f"image {outcome.name} rejected: {outcome.reason}")
            return
        p = self.store.snapshot.pipeline
        changes = {"images_ingested": p.images_ingested + 1}
        if outcome.status == "registered":
            changes["frames_registered"] = p.frames_registered + 1
        else:
            changes["frames_geotag"] = p.frames_geotag + 1
        self.store.update_pipeline(**changes)

    async def _write_outputs(self) -> None:
        try:
            files, road_km, snapshot = await asyncio.to_thread(self.stages.write_outputs, self.settings.out_dir)
        except Exception as exc:
            logger.exception("outputs failed")
            self._error(f"outputs: {type(exc).__name__}: {exc}")
            return
        for name, path in files.items():
            self.store.set_artifact(name, path)
        self.store.update_pipeline(road_km=road_km)
        if snapshot is not None:
            self.set_road_snapshot(snapshot)

    # -- route -----------------------------------------------------------------------------------
    async def _route_task(self) -> None:
        s = self.settings
        while not self._stop.is_set():
            ev = asyncio.ensure_future(self._route_request.wait())
            stop = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait({ev, stop}, return_when=asyncio.FIRST_COMPLETED)
            ev.cancel()
            stop.cancel()
            if self._stop.is_set():
                return
            wait = self._last_route_at + s.replan_min_interval_s - time.monotonic()
            if wait > 0 and await self._sleep(wait):
                return
            self._route_request.clear()
            self._last_route_at = time.monotonic()
            await self._plan_and_push_route()

    async def _plan_and_push_route(self) -> None:
        s = self.settings
        snapshot = self._snapshot
        start = self._rover_lonlat()
        if snapshot is None or start is None:
            why = "no road map yet" if snapshot is None else "no rover position yet"
            self.store.update_pipeline(route_status="waiting", route_reason=why)
            return
        self.store.update_pipeline(route_status="planning", route_reason=None)
        plan = await asyncio.to_thread(self.stages.plan_route, snapshot, start, s.rover_goal_lonlat)
        geo = route_geojson(plan, goal_lonlat=s.rover_goal_lonlat)
        path = await asyncio.to_thread(_write_atomic, s.out_dir / "route.geojson", json.dumps(geo).encode())
        self.store.set_artifact("route.geojson", path)
        if not plan.ok:
            self._last_route_status = "unreachable"
            self.store.update_pipeline(route_status="unreachable", route_reason=plan.reason, route_length_m=None)
            self.store.note(f"route unreachable: {plan.reason}")
            if self._survey_finished():  # while the survey flies the map is still growing
                self._request_flight_replan(start, snapshot)
            return
        self._last_route_status = plan.status
        self.store.update_pipeline(route_status=plan.status, route_length_m=plan.length_m, route_reason=plan.reason)
        if plan.status == "approximate" and self._survey_finished():
            self._request_flight_replan(start, snapshot)  # the map ends before the goal: map further
        if (plan.length_m or 0.0) < MIN_ROUTE_M:  # already there (goal or intermediate goal)
            self.store.update_pipeline(route_status="arrived" if plan.status == "exact" else plan.status)
            return
        rs = self._vehicle_status("rover")
        home_alt = rs.alt_msl_m if rs is not None and rs.alt_msl_m is not None else 0.0
        items = route_mission_items(plan.waypoints_lonlat, home_lonlat=start, home_alt_msl_m=home_alt)
        mf = MissionFile.from_items(items, vehicle_type=VEHICLE_TYPE_ROVER)
        self.store.set_mission("rover_route", mf, vehicle_type=VEHICLE_TYPE_ROVER)
        await asyncio.to_thread(self._export_mission, "rover_route", mf, None, VEHICLE_TYPE_ROVER)
        await self._push_route(mf.items, plan)

    async def _push_route(self, items: tuple[MissionItem, ...], plan: RoutePlan) -> None:
        rover = self._vehicles.get("rover")
        if rover is None:
            self.store.note("route planned; rover not connected, not uploaded")
            return
        if self._uploaded_route is not None and _same_route(self._uploaded_route, items):
            return
        await rover.upload_mission(list(items))
        self._uploaded_route = items
        self.store.update_pipeline(route_status="uploaded")
        self.store.note(f"rover route uploaded: {len(items) - 1} items, {plan.length_m or 0:.0f} m ({plan.status})")
        if self.settings.drive_rover:
            await self._start_rover(rover)
            self.store.update_pipeline(route_status="driving")

    async def _start_rover(self, rover) -> None:
        """Drive the new route from item 1.

        ArduPilot does not restart a finished mission on MISSION_SET_CURRENT alone
        (AP_Mission only records the index while the mission is stopped), so an
        AUTO rover goes through HOLD and back to AUTO, which resumes at the new
        current item.
        """
        if not rover.state.armed:
            await rover.arm()
        if rover.state.mode == "AUTO":
            await rover.set_current(1)
            await rover.set_mode("HOLD")
        await rover.set_mode("AUTO")

    def _survey_finished(self) -> bool:
        return self.store.snapshot.pipeline.survey_status in ("done", "failed")

    def _request_flight_replan(self, start: tuple[float, float], snapshot: RoadSnapshot) -> None:
        """Goal unreachable on the map: survey again from the rover, skipping the mapped area (once per map)."""
        if not self.settings.copter_url or self._replanned_for_frames == snapshot.frames:
            return
        if self.store.snapshot.pipeline.survey_status in ("planning", "uploading", "waiting for copter"):
            return  # a survey is being set up already
        self._replanned_for_frames = snapshot.frames
        p = self.store.snapshot.pipeline
        self.store.update_pipeline(replans=p.replans + 1)
        self.store.note(f"replanning the survey from the rover at ({start[0]:.6f}, {start[1]:.6f})")
        self._survey_request.put_nowait((start, snapshot.mapped_lonlat))


def _same_route(a: Sequence[MissionItem], b: Sequence[MissionItem]) -> bool:
    from autopilot_bridge.types import items_equal

    return len(a) == len(b) and all(items_equal(x, y) for x, y in zip(a[1:], b[1:]))


async def run_daemon(settings: Settings, *, store: StateStore | None = None) -> None:
    """Run a :class:`Daemon` until cancelled (e.g. by Ctrl-C in ``asyncio.run``)."""
    daemon = Daemon(settings, store=store)
    task = asyncio.ensure_future(daemon.run())
    try:
        await asyncio.shield(task)
    except asyncio.CancelledError:
        daemon.stop()
        await task
        raise
