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
import logging
import math
from typing import Any

from autopilot_bridge.types import MissionItem
from gcs.daemon.imagery import ImageryTasks
from gcs.daemon.resume import ResumeTasks
from gcs.daemon.route import RouteTasks
from gcs.daemon.stages import DefaultStages
from gcs.daemon.survey import SurveyTasks
from gcs.daemon.types import RoadSnapshot, Stages
from gcs.daemon.vehicles import VehicleTasks
from gcs.settings import Settings
from gcs.store import StateStore

__all__ = ["Daemon", "run_daemon"]

logger = logging.getLogger(__name__)


class _Stop(Exception):
    """Raised inside the TaskGroup to end it."""


class Daemon(ResumeTasks, VehicleTasks, SurveyTasks, ImageryTasks, RouteTasks):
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
        self._last_feedback_at = -math.inf
        self._revisits: dict[tuple[float, float], int] = {}  # unknown stretch centre -> flights sent to it
        self._replan_log: list[dict] = []  # every flight replan, as written to OUT/replans.json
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
        self._open_journal()  # JournalError (e.g. a read-only out_dir) before anything starts
        resumed = await self._resume()
        self.store.note(f"daemon starting (out_dir {s.out_dir})")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._guard("journal", self._journal_task))
                if self.serve_api:
                    await self._start_api(tg)
                for role, url in (("copter", s.copter_url), ("rover", s.rover_url)):
                    if url:
                        tg.create_task(self._guard(f"{role} link", self._vehicle_task, role, url))
                if s.rover_goal_lonlat is not None and s.copter_url:
                    tg.create_task(self._guard("survey", self._survey_task))
                    if not (resumed and self._survey_resumes()):  # else: re-verified on the copter
                        self._survey_request.put_nowait((s.rover_start_lonlat, ()))
                if s.images_dir is not None:
                    tg.create_task(self._guard("imagery", self._imagery_task))
                    tg.create_task(self._guard("outputs", self._outputs_task))
                    tg.create_task(self._guard("pending", self._pending_task))
                if s.rover_goal_lonlat is not None:
                    tg.create_task(self._guard("route", self._route_task))
                tg.create_task(self._stopper())
                self._started.set()
        except* _Stop:
            pass
        finally:
            with contextlib.suppress(Exception):
                self.store.note("daemon stopped")
            self._close_journal()
            self.store.close()

    async def _start_api(self, tg: asyncio.TaskGroup) -> None:
        from gcs.api import ApiServer, create_app
        from gcs.api.auth import daemon_token

        token, problem = await asyncio.to_thread(daemon_token, self.settings.out_dir)
        if problem:
            self.store.note(problem)
        app = create_app(self.store, services=self, api_token=token, cors_origins=self.settings.api_cors_origins)
        self._server = ApiServer(app, host=self.settings.api_host, port=self.settings.api_port)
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
        self.store.update_pipeline(map_frames=snapshot.frames)
        self._route_request.set()

    # -- services for the API --------------------------------------------------------------------
    async def set_stretch_state(self, stretch_id: int, state: str | None) -> None:
        """``POST /stretches/{id}``: the operator's verdict on a road stretch, then a fresh road
        snapshot and route (raises ``LookupError`` / ``ValueError`` from the stages)."""
        fn = getattr(self.stages, "set_stretch_state", None)
        if fn is None:
            raise LookupError("this daemon's stages keep no road stretches")
        await asyncio.to_thread(fn, stretch_id, state)
        self.store.note(f"operator marked road stretch {stretch_id} {state or 'back to the evidence'}")
        await self._take_snapshot()
        self._last_route_at = -math.inf
        self._route_request.set()

    async def request_replan(self, reason: str) -> None:
        """Replan the rover route now (``POST /route/replan``)."""
        self.store.note(f"route replan requested: {reason}")
        self._last_route_at = -math.inf
        self._route_request.set()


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
