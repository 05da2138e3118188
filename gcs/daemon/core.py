"""The GCS daemon: the asyncio composition root of survey -> mosaic -> roads -> rover route.

:class:`Daemon` builds the parts, wires them to each other and runs their tasks in one
:class:`asyncio.TaskGroup`:

* the status API (:mod:`gcs.api`, uvicorn in this loop);
* a :class:`~gcs.daemon.vehicles.VehicleAgent` per vehicle ("copter", "rover"): its link through
  :mod:`autopilot_bridge`, telemetry and link health, reconnection, its mission's upload and
  verification, and its resume state;
* the :class:`~gcs.daemon.survey.SurveyCoordinator`: plan the survey (:mod:`gcs.survey`), publish
  and export it, upload it through the copter's agent and start it; again on a flight replan;
* the :class:`~gcs.daemon.imagery.ImageryPipeline`: watch the images folder
  (:class:`gcs.imagery.ingest.FolderWatcher`), place frames in the mosaic and the road map, count
  rejections by reason, and every ``outputs_every_frames`` frames write ``mosaic.png`` /
  ``roads.*`` and take a snapshot of the road raster for routing;
* the :class:`~gcs.daemon.route.RoverRouter`: plan the rover route on the latest road snapshot
  (:mod:`gcs.routing`), publish ``route.geojson`` and the ``rover_route`` mission, push it through
  the rover's agent and start it; when the goal is unreachable, ask the survey for a new flight
  from the rover's position;
* the :class:`~gcs.daemon.resume.RunJournal`: ``OUT/state.sqlite``, written as things happen and
  read back (and handed out to the parts) on a restart.

The parts share a :class:`~gcs.daemon.context.Context` (settings, store, stop) and know each other
only through the callables and small protocols this module hands them.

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

from gcs.daemon.context import Context
from gcs.daemon.fleet import FleetBoard, FleetSurvey
from gcs.daemon.imagery import ImageryPipeline
from gcs.daemon.resume import SURVEY_UNDER_WAY, RunJournal, publish_mission
from gcs.daemon.route import RoverRouter
from gcs.daemon.stages import DefaultStages
from gcs.daemon.stuck import StuckMonitor
from gcs.daemon.survey import SurveyCoordinator
from gcs.daemon.traffic import FleetTraffic
from gcs.daemon.types import RoadSnapshot, Stages
from gcs.daemon.vehicles import AgentHooks, VehicleAgent
from gcs.fleet import CopterSpec, RoverSpec
from gcs.settings import Settings
from gcs.store import StateStore

__all__ = ["Daemon", "run_daemon"]

logger = logging.getLogger(__name__)

#: The pipeline fields each vehicle kind's upload waits are told in.
WAIT_FIELDS = {"copter": ("survey_status", "last_error"), "rover": ("route_status", "route_reason")}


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
    agents : dict of str to VehicleAgent
        One per vehicle, by name ("copter", "rover"; those without a url are not connected).
    survey : SurveyCoordinator
    imagery : ImageryPipeline
    router : RoverRouter
    run_journal : RunJournal
    """

    def __init__(self, settings: Settings, *, store: StateStore | None = None, stages: Stages | None = None,
                 serve_api: bool = True):
        self.settings = settings
        self.ctx = Context(settings, store)
        self.store = self.ctx.store
        self.stages: Stages = stages if stages is not None else DefaultStages(settings)
        self.serve_api = serve_api
        self.api_url: str | None = None
        self._started = asyncio.Event()
        self._server = None
        self._server_task: asyncio.Task | None = None
        ctx = self.ctx

        self.run_journal = RunJournal(ctx, extra_phase=lambda: {"last_route_status": self.router.last_status})
        # the fleet; without a copter (rover) a "copter" ("rover") that is not connected (only watched)
        copters = settings.copter_specs or (CopterSpec(link="", name="copter"),)
        rovers: tuple[RoverSpec | None, ...] = settings.rover_specs or (None,)
        self.agents: dict[str, VehicleAgent] = {}
        for c in copters:
            self.agents[c.name] = VehicleAgent(ctx, c.name, c.link or None, kind="copter", sysid=c.sysid,
                                               mission=c.mission, mission_log=self.run_journal,
                                               wait_fields=WAIT_FIELDS["copter"])
        for r in rovers:
            name, url = (r.name, r.link) if r is not None else ("rover", settings.rover_url)
            self.agents[name] = VehicleAgent(ctx, name, url, kind="rover", sysid=r.sysid if r else None,
                                             mission=r.mission if r else "rover_route", mission_log=self.run_journal,
                                             wait_fields=WAIT_FIELDS["rover"])
        self.run_journal.on_state.extend(a.check_mission_count for a in self.agents.values())

        self.imagery = ImageryPipeline(ctx, self.stages, journal=self.run_journal, on_snapshot=self._snapshot)
        #: One survey coordinator per copter (the first copter's first), sharing the looks they count.
        fleet_last: dict[str, str] = {}
        self.copter_surveys = [
            SurveyCoordinator(ctx, self.stages, self.agents[c.name], rover_lonlat=lambda: self.router.rover_lonlat(),
                              on_flight_done=self._flight_done, name=c.name, mission=c.mission, alt_m=c.alt_m,
                              publish=(FleetBoard(ctx.store, c.name, c.mission, [x.name for x in copters], fleet_last)
                                       if len(copters) > 1 else None))
            for c in copters]
        for c in self.copter_surveys[1:]:
            c.revisits, c.replan_log = self.copter_surveys[0].revisits, self.copter_surveys[0].replan_log
        self.survey = (self.copter_surveys[0] if len(copters) == 1 and len(settings.rover_specs) <= 1 else
                       FleetSurvey(ctx, self.stages, self.copter_surveys, goals=self._rover_goals))
        #: One router per rover (the first rover's first; without a goal it does not run).
        self.routers = [
            RoverRouter(ctx, self.stages, self.agents[r.name if r else "rover"], replanner=self.survey,
                        images_pending=self.imagery.images_pending, mission=r.mission if r else "rover_route",
                        name=r.name if r else "rover", goal_lonlat=r.goal_lonlat if r else None,
                        start_lonlat=r.start_lonlat if r else None, primary=i == 0,
                        files_suffix="" if i == 0 or r is None else f"_{r.name}")
            for i, r in enumerate(rovers)]
        self.router = self.routers[0]
        #: Several rovers: each pushed only as far as the others' ways allow (None with one rover).
        self.traffic: FleetTraffic | None = None
        if len(self.routers) > 1:
            by_name = {r.name: r for r in self.routers}
            self.traffic = FleetTraffic(ctx, [(r.name, r.rover_lonlat) for r in self.routers],
                                        snapshot=lambda: self.router.snapshot,
                                        replan=lambda name: by_name[name].replan_now(),
                                        hold=lambda name, why: by_name[name].hold_now(why),
                                        make_way=lambda name, avoid, other: by_name[name].make_way(avoid, other))
            for r in self.routers:
                r.traffic = self.traffic

        feedback = hasattr(self.stages, "add_camera_feedback")
        for i, (spec, coord) in enumerate(zip(copters, self.copter_surveys)):
            self.agents[spec.name].hooks = AgentHooks(
                status=coord.copter_status,
                camera_feedback=self.imagery.feedback_for("" if i == 0 else f"{spec.name}/") if feedback else None)
        for router in self.routers:
            self.agents[router.name].hooks = AgentHooks(mission_restored=router.mission_restored,
                                                        mission_adopted=router.mission_adopted,
                                                        rebooted=router.rebooted)

    def _snapshot(self, snapshot: RoadSnapshot) -> None:
        """A new road map: every rover routes on it."""
        for router in self.routers:
            router.set_snapshot(snapshot)

    def _flight_done(self) -> None:
        """A copter's flight ended: each rover maps further if its route does not reach its goal."""
        for router in self.routers:
            router.survey_flight_done()

    def _rover_goals(self) -> list[tuple[tuple[float, float] | None, tuple[float, float]]]:
        """Every routed rover's start (where it is) and goal, for the fleet's survey."""
        return [(r.rover_lonlat(), r.goal_lonlat) for r in self.routers if r.goal_lonlat is not None]

    @property
    def fault_counts(self) -> dict:
        """Counters for the bench: missions restored on a vehicle, missions verified, reboots, frames restored."""
        return self.ctx.fault_counts

    # -- life cycle ------------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask every task to finish (safe from the daemon's loop; use ``loop.call_soon_threadsafe`` elsewhere)."""
        self.ctx.stop.set()

    async def wait_started(self, timeout: float = 10.0) -> None:
        """Wait until the API (if served) listens and the tasks run."""
        await asyncio.wait_for(self._started.wait(), timeout)

    async def run(self) -> None:
        """Run every task until :meth:`stop`; the store is closed at the end."""
        s = self.settings
        s.out_dir.mkdir(parents=True, exist_ok=True)
        self.run_journal.open()  # JournalError (e.g. a read-only out_dir) before anything starts
        survey_resumes = await self._resume()
        self.store.note(f"daemon starting (out_dir {s.out_dir})")
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._guard("journal", self.run_journal.run))
                if self.serve_api:
                    await self._start_api(tg)
                for name, agent in self.agents.items():
                    if agent.url:
                        tg.create_task(self._guard(f"{name} link", agent.run))
                if s.rover_goal_lonlat is not None and s.copter_url:
                    if not survey_resumes:  # else: re-verified on the copter
                        self.survey.request_first_flight()
                    tg.create_task(self._guard("survey", self.survey.run))
                for source in self.imagery.folders:
                    tg.create_task(self._guard(f"imagery {source or 'images'}", self.imagery.run_watch, source))
                if self.imagery.folders:
                    tg.create_task(self._guard("outputs", self.imagery.run_outputs))
                    tg.create_task(self._guard("pending", self.imagery.run_pending))
                if self.traffic is not None:
                    tg.create_task(self._guard("traffic", self.traffic.run))
                for router in self.routers:
                    if router.goal_lonlat is not None:
                        label = "route" if router.name == "rover" else f"{router.name} route"
                        tg.create_task(self._guard(label, router.run))
                        tg.create_task(self._guard(f"{label} stuck watch", StuckMonitor(self.ctx, router).run))
                tg.create_task(self._stopper())
                self._started.set()
        except* _Stop:
            pass
        finally:
            with contextlib.suppress(Exception):
                self.store.note("daemon stopped")
            self.run_journal.close()
            self.store.close()
            if hasattr(self.stages, "close"):
                self.stages.close()

    async def _resume(self) -> bool:
        """Read the journal back and hand each part its share; True if a resumed survey is under way
        (no new plan and upload: it is re-verified on the copter)."""
        res = await self.run_journal.read()
        for name, agent in self.agents.items():
            agent.restore(res.missions.get(agent.mission), res.pending.get(agent.mission),
                          res.phase.get(f"{name}_mission_seq"))
        if not res.any:
            return False
        restored, lost = await self.imagery.restore_frames(res.frames)
        self.run_journal.restore_counts(res.frames, res.phase, set(restored))
        for row in res.missions.values():
            publish_mission(self.ctx, row)
        for router in self.routers:
            route = res.missions.get(router.mission)
            router.restore(route.items if route is not None and route.uploaded else None,
                           res.phase.get("last_route_status") if router is self.router else None)
        await self.imagery.restored(len(restored))
        self.ctx.fault_counts["frames_restored"] = len(restored)
        j = self.run_journal.journal
        self.store.note(f"resumed from {j.path}: {len(restored)} frames re-placed without registration, "
                        f"{len(res.frames) - len(restored) - len(lost)} rejected/skipped kept, survey "
                        f"{res.phase.get('survey_status', 'idle')}, route {res.phase.get('route_status', 'idle')}, "
                        f"missions {', '.join(sorted(res.missions)) or 'none'}")
        for what in lost:
            self.ctx.error(f"resume: frame not restored: {what}")
        return res.phase.get("survey_status") in SURVEY_UNDER_WAY and self.agents["copter"].mission in res.missions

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
        await self.ctx.stop.wait()
        if self._server is not None:
            self._server.stop()
            with contextlib.suppress(TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(self._server_task), 3.0)
        raise _Stop()

    async def _guard(self, what: str, fn, *args) -> None:
        """Run a task body; a crash is published and retried, never fatal to the daemon."""
        while not self.ctx.stopping:
            try:
                await fn(*args)
                return
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                logger.exception("%s task failed", what)
                self.ctx.error(f"{what}: {type(exc).__name__}: {exc}")
                await self.ctx.sleep(max(self.settings.retry_delay_s, 0.1))

    def set_road_snapshot(self, snapshot: RoadSnapshot) -> None:
        """Route every rover on this road map now (e.g. a map known beforehand); the imagery does this itself."""
        self._snapshot(snapshot)

    # -- services for the API --------------------------------------------------------------------
    async def set_stretch_state(self, stretch_id: int, state: str | None) -> None:
        """``POST /stretches/{id}``: the operator's verdict on a road stretch, then a fresh road
        snapshot and route (raises ``LookupError`` / ``ValueError`` from the stages)."""
        fn = getattr(self.stages, "set_stretch_state", None)
        if fn is None:
            raise LookupError("this daemon's stages keep no road stretches")
        await asyncio.to_thread(fn, stretch_id, state)
        self.store.note(f"operator marked road stretch {stretch_id} {state or 'back to the evidence'}")
        await self.imagery.take_snapshot()
        for router in self.routers:
            router.replan_now()

    async def request_replan(self, reason: str) -> None:
        """Replan the rover route now (``POST /route/replan``)."""
        self.store.note(f"route replan requested: {reason}")
        for router in self.routers:
            router.replan_now()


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
