"""The survey coordinator: plan, export, upload and fly the camera survey; flight replans and revisits.

:class:`SurveyCoordinator` flies the surveys its queue asks for (the first one from the rover's
start, then the flight replans the router asks for with :meth:`~SurveyCoordinator.request_flight_replan`)
with one copter (a :class:`Copter`: a :class:`gcs.daemon.vehicles.VehicleAgent`), follows each flight
from the copter's telemetry (:meth:`~SurveyCoordinator.copter_status`) and tells ``on_flight_done``
when it has ended. It keeps the count of looks at each unknown road stretch (``revisits``) and
``OUT/replans.json``.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from autopilot_bridge.missionfile import MissionFile
from gcs.daemon.context import Context
from gcs.daemon.types import (
    VEHICLE_TYPE_QUAD,
    RoadSnapshot,
    Stages,
    SurveyJob,
    TaskBoard,
    export_mission,
    finite_lonlat,
    wait_reporter,
)
from gcs.store import VehicleStatus

__all__ = ["DEFAULT_LOOK_RADIUS_M", "TAKEOFF_SEEN_M", "Copter", "SurveyCoordinator", "look_radius_m"]

LonLat = tuple[float, float]

logger = logging.getLogger(__name__)

#: Height above home (m) that shows the copter took off.
TAKEOFF_SEEN_M = 1.5

#: Distance (m) from the flight line within which a stretch counts as looked at, when the plan
#: does not say its camera's cover radius.
DEFAULT_LOOK_RADIUS_M = 15.0


def _why_nothing_left(job: SurveyJob, avoided: Sequence[Any]) -> str:
    """Why a replan found nothing to fly, from its plan summary (for the operator's note)."""
    summ = job.summary or {}
    if summ.get("connected") is False:
        return (f" (no road of the prior network joins the rover to the goal round the {len(avoided)} stretches "
                f"blocked or still unknown after every look)")
    if summ.get("path_length_m") is not None:
        return f" (the prior network's shortest way round, {summ['path_length_m']:.0f} m, is mapped already)"
    return ""


def _deciding_note(deciding: tuple[Any, tuple] | None) -> str:
    """What an operator could decide when the survey has nothing left to fly (for the note)."""
    if deciding is None:
        return ""
    found, ids = deciding
    if not found.lonlat:
        return "; no way round the blocked stretches is left, even over those still unknown"
    n, shown = len(found.lonlat), 5
    where = ", ".join((f"stretch {i}" if i is not None else "a stretch") + f" at ({lat:.6f}, {lon:.6f})"
                      for i, (lon, lat) in list(zip(ids, found.lonlat))[:shown])
    where += f" and {n - shown} more (replans.json)" if n > shown else ""
    ask = next((f" (POST /stretches/{i}?state=passable)" for i in ids if i is not None), "")
    return (f"; the way round the blocked stretches ({found.length_m:.0f} m on the prior network) runs over "
            f"{n} stretch{'es' if n > 1 else ''} still unknown after every look: {where}. An operator who can "
            f"see from the picture that {'they are' if n > 1 else 'it is'} passable can say so{ask} and the "
            f"rover goes on")


def look_radius_m(job) -> float:
    """How close a planned replan flies to each stretch it looks at again: it keeps the road points
    within ``revisit_radius_m`` of the stretch and flies within its cover radius of each kept point."""
    from gcs.survey.replan import ReplanParams

    cover = float((job.summary or {}).get("cover_radius_m") or DEFAULT_LOOK_RADIUS_M)
    return cover + ReplanParams().revisit_radius_m


def _distance_to_path_m(points_lonlat: np.ndarray, path_lonlat: np.ndarray) -> np.ndarray:
    """Distance (m) of each (lon, lat) point to the polyline ``path_lonlat``, in the local UTM
    frame of :mod:`gcs.geo.crs`."""
    import shapely

    from gcs.geo.crs import LocalFrame

    frame = LocalFrame.around(*path_lonlat[0])
    path = np.column_stack(frame.to_xy(path_lonlat[:, 0], path_lonlat[:, 1]))
    pts = np.column_stack(frame.to_xy(points_lonlat[:, 0], points_lonlat[:, 1]))
    line = shapely.LineString(path) if len(path) > 1 else shapely.Point(path[0])
    return np.asarray(shapely.distance(line, shapely.points(pts)), float)


class Copter(Protocol):
    """The survey copter as the coordinator uses it (:class:`gcs.daemon.vehicles.VehicleAgent`)."""

    @property
    def vehicle(self) -> Any:
        """The connected vehicle, or None."""

    async def wait_vehicle(self) -> Any: ...

    async def wait_position(self, timeout_s: float = 10.0) -> VehicleStatus | None: ...

    async def upload_mission(self, vehicle: Any, items: Sequence[Any], *, vehicle_type: int,
                             survey: dict | None = None) -> None: ...


class SurveyCoordinator:
    """Plans, uploads and starts the survey flights of one copter.

    Parameters
    ----------
    ctx : Context
    stages : Stages
        ``plan_survey`` (and ``ground_msl_m``, set from the copter on the ground at home).
    copter : Copter
    rover_lonlat : callable
        ``rover_lonlat()``: where the rover is (or starts), None if unknown.
    on_flight_done : callable, optional
        Called once a survey flight has ended (the router decides whether to map further).
    name : str
        The copter's name ("copter", "copter2", ...: its task in ``/status``).
    mission : str
        Its mission's name ("survey", "survey_copter2", ...: store, exports).
    alt_m : float, optional
        Its survey height (default the settings' ``survey_alt_m``).
    publish : callable, optional
        ``publish(survey_status=...)`` with ``.get(field)``: where its survey status goes (default a
        :class:`~gcs.daemon.types.TaskBoard` that is also the pipeline's ``survey_status``).
    revisits, replan_log : dict, list, optional
        Shared by the copters of a fleet (a stretch's looks count whoever flew them).

    Attributes
    ----------
    requests : asyncio.Queue
        Surveys to fly: ``(start, mapped[, revisit, blocked, again])`` (see :meth:`fly`).
    revisits : dict
        Unknown stretch centre (lon, lat rounded to 1e-5 deg) -> flights sent to look at it.
    """

    def __init__(self, ctx: Context, stages: Stages, copter: Copter, *,
                 rover_lonlat: Callable[[], LonLat | None], on_flight_done: Callable[[], None] | None = None,
                 name: str = "copter", mission: str = "survey", alt_m: float | None = None,
                 publish: Any = None, revisits: dict | None = None, replan_log: list | None = None):
        self.ctx = ctx
        self.stages = stages
        self.copter = copter
        self.rover_lonlat = rover_lonlat
        self.on_flight_done = on_flight_done
        self.name, self.mission = name, mission
        self.alt_m = ctx.settings.survey_alt_m if alt_m is None else alt_m
        self.publish = publish or TaskBoard(ctx.store, name, "survey", "survey_", mission=mission)
        self.requests: asyncio.Queue[tuple] = asyncio.Queue()
        self.revisits: dict[tuple[float, float], int] = {} if revisits is None else revisits
        # every flight replan, as written to OUT/replans.json
        self.replan_log: list[dict] = [] if replan_log is None else replan_log
        self._replanned_for: Any = None
        self._blocked_now: tuple[LonLat, ...] = ()  # the map's blocked stretches at the last replan request
        #: False from a survey start until the copter is seen in the air (True after a resume: unknown).
        self._airborne = True
        self._started_at = 0.0
        self._restart: asyncio.Task | None = None

    def request_first_flight(self) -> None:
        """Queue the first survey, from the rover's start."""
        self.requests.put_nowait((self.ctx.settings.rover_start_lonlat, ()))

    def finished(self) -> bool:
        """Whether the last survey flight is over (flown, or failed)."""
        return self.publish.get("survey_status") in ("done", "failed")

    def status(self) -> str:
        """Its survey's status ("idle", "planning", "flying", "done", "complete", ...)."""
        return self.publish.get("survey_status")

    def copter_status(self, copter: VehicleStatus) -> None:
        """The copter's telemetry: "flying" -> "done" once it reaches the end of the survey (or lands
        and disarms); a copter that disarmed on the ground before taking off is started again."""
        store = self.ctx.store
        if self.publish.get("survey_status") != "flying":
            return
        seq, total = copter.mission_seq, copter.mission_total
        if (copter.alt_rel_m or 0.0) > TAKEOFF_SEEN_M or (seq or 0) > 1:
            self._airborne = True
        at_end = seq is not None and total is not None and total > 1 and seq >= total - 1
        if not (at_end or not copter.armed):
            return
        if not (at_end or self._airborne):
            self._restart_copter()
            return
        self.publish(survey_status="done")
        store.note(f"{self._flight} finished")
        if self.on_flight_done is not None:
            self.on_flight_done()

    async def run(self) -> None:
        """The survey task: fly each requested survey in turn, until the daemon stops."""
        while not self.ctx.stopping:
            get = asyncio.ensure_future(self.requests.get())
            stop = asyncio.ensure_future(self.ctx.stop.wait())
            done, _ = await asyncio.wait({get, stop}, return_when=asyncio.FIRST_COMPLETED)
            stop.cancel()
            if get not in done:
                get.cancel()
                return
            start, mapped, *more = get.result()
            try:
                await self.fly(start, mapped, *more)
            except asyncio.CancelledError:
                raise
            except Exception as exc:
                logger.exception("survey failed")
                self.publish(survey_status="failed", last_error=f"{self._survey}: {type(exc).__name__}: {exc}")
                self.ctx.store.note(f"{self._survey} failed: {exc}")

    @property
    def _survey(self) -> str:
        """"survey" for the one copter, "copter2 survey" in a fleet (the notes)."""
        return "survey" if self.name == "copter" else f"{self.name} survey"

    @property
    def _flight(self) -> str:
        return "survey flight" if self.name == "copter" else f"{self.name} survey flight"

    async def fly(self, start: LonLat | None, mapped: tuple[LonLat, ...], revisit: tuple[LonLat, ...] = (),
                  blocked: tuple[LonLat, ...] = (), again: tuple[LonLat, ...] = (),
                  goal: LonLat | None = None, job: SurveyJob | None = None) -> None:
        """Plan the survey from ``start`` to ``goal`` (default the first rover's; leaving out the
        ``mapped`` outline, looking again at ``revisit``, going round ``blocked``; see :meth:`plan` for
        ``again``), export, upload and start it. ``job``: a share of a fleet's survey, planned already."""
        s, store = self.ctx.settings, self.ctx.store
        self.publish(survey_status="waiting for copter")
        copter = await self.copter.wait_vehicle()
        if copter is None:
            return
        fallback = start or s.rover_start_lonlat
        cs = await self.copter.wait_position(timeout_s=2.0 if fallback else s.connect_timeout_s)
        home = finite_lonlat(cs) or start or s.rover_start_lonlat
        start = start or self.rover_lonlat() or home
        if home is None or start is None:
            raise ValueError("no start position: the copter has no GPS fix and 'rover_start_lonlat' is not set")
        self.publish(survey_status="planning")
        home_alt = cs.alt_msl_m if cs is not None and cs.alt_msl_m is not None else 0.0
        if cs is not None and cs.alt_msl_m is not None and getattr(self.stages, "ground_msl_m", 0.0) is None:
            self.stages.ground_msl_m = float(cs.alt_msl_m)  # the copter on the ground at home
        told = None
        if job is None:
            job, revisit, blocked, told = await asyncio.to_thread(self.plan, start, home, home_alt, mapped,
                                                                  revisit, blocked, again, goal)
        if told:
            store.note(told)
        deciding = None
        if not job.items and blocked and (job.summary or {}).get("connected") is False:
            deciding = await asyncio.to_thread(self.deciding, start, goal or s.rover_goal_lonlat, blocked)
        if revisit or blocked:
            await asyncio.to_thread(self.log_replan, start, revisit, blocked, job, deciding)
        if not job.items:
            self.publish(survey_status="complete")
            store.note(("nothing left to survey between the rover and the goal" if self.name == "copter" else
                        f"{self.name}: nothing left to survey") + _why_nothing_left(job, blocked)
                       + _deciding_note(deciding))
            return
        if revisit:
            from gcs.survey.mission import survey_waypoints

            looked = self.count_looks(revisit, survey_waypoints(job.items), look_radius_m(job))
            store.note(f"the {self._survey} flies over {looked} of the {len(revisit)} unknown stretches to look at")
        mf = MissionFile.from_items(job.items, vehicle_type=VEHICLE_TYPE_QUAD, cruise_speed_m_s=s.survey_speed_m_s)
        store.set_mission(self.mission, mf, survey=job.survey, vehicle_type=VEHICLE_TYPE_QUAD)
        await asyncio.to_thread(export_mission, s.out_dir, self.mission, mf, job.survey, VEHICLE_TYPE_QUAD)
        self.publish(survey_status="uploading")
        await self.copter.upload_mission(copter, mf.items, vehicle_type=VEHICLE_TYPE_QUAD, survey=job.survey)
        store.note(f"{self._survey} uploaded: {len(mf.items) - 1} items")
        if not s.fly_survey:
            self.publish(survey_status="uploaded")
            return
        self._airborne = False  # until the copter is seen climbing (see copter_status)
        self._started_at = asyncio.get_running_loop().time()
        await self._start_copter(copter)
        self.publish(survey_status="flying")

    def _fail(self, why: str) -> None:
        self.publish(survey_status="failed", last_error=f"{self._survey}: {why}")
        self.ctx.store.note(f"{self._survey} failed: {why}")

    def _restart_copter(self) -> None:
        """The copter disarmed before taking off: ArduPilot's DISARM_DELAY ran out before AUTO and
        MISSION_START got through (a lossy link). Start it again, for up to ``arm_timeout_s``."""
        copter = self.copter.vehicle
        if copter is None or (self._restart is not None and not self._restart.done()):
            return
        if asyncio.get_running_loop().time() - self._started_at > self.ctx.settings.arm_timeout_s:
            self._fail(f"the copter disarmed before taking off, again for {self.ctx.settings.arm_timeout_s:.0f} s")
            return
        self.ctx.error(f"{self.name} disarmed on the ground before taking off: starting the survey flight again")

        async def restart() -> None:
            from autopilot_bridge import NotReadyError

            try:
                await self._start_copter(copter)
            except NotReadyError as exc:  # refused for arm_timeout_s: the survey is over
                self._fail(f"{self.name} start: {exc}")
                return
            except Exception as exc:  # noqa: BLE001 - published; the next telemetry decides again
                self.ctx.error(f"{self.name} start: {type(exc).__name__}: {exc}")
            # a wait reported on the way ("waiting for pre-arm") is over: back to "flying", where
            # copter_status follows the flight to its end (or starts it again, within arm_timeout_s)
            self.publish(survey_status="flying")

        self._restart = asyncio.create_task(restart())

    async def _start_copter(self, copter) -> None:
        """GUIDED, arm, AUTO and MAV_CMD_MISSION_START: the survey's TAKEOFF item lifts off.

        A freshly booted ArduPilot refuses to arm until its EKF is ready (tens of seconds,
        again after a reboot); ``arm_when_ready`` retries with backoff for ``arm_timeout_s``
        and every new reason is published ("copter: waiting for pre-arm: Arm: Gyros
        inconsistent"). It arms in GUIDED: ArduPilot's start-up ends in STABILIZE, where it
        would arm long before it has a position and then refuse GUIDED and AUTO ("requires
        position"). After the timeout the start fails with the vehicle's own text.
        """
        from autopilot_bridge import CommandError

        if copter.state.armed and copter.state.mode == "AUTO":
            await copter.set_current(1)
            return
        timeout = self.ctx.settings.arm_timeout_s

        waiting = wait_reporter(self.ctx.store, self.name, "survey_status", "last_error", self.publish)

        # disarmed: at once, once the start-up is over (a mode set during it is replaced by
        # INITIAL_MODE); armed in GUIDED: the bridge sets it again if the vehicle left it
        await copter.set_mode("GUIDED", timeout=timeout, on_wait=waiting("GUIDED"))
        if not copter.state.armed:
            await copter.arm_when_ready(timeout_s=timeout, on_wait=waiting("pre-arm"), mode="GUIDED")
        await copter.set_mode("AUTO", timeout=timeout, on_wait=waiting("AUTO"))
        if (self.ctx.store.snapshot.pipeline.last_error or "").startswith(f"{self.name}: waiting for"):
            self.ctx.store.update_pipeline(last_error=None)
        with contextlib.suppress(CommandError, TimeoutError):
            await copter.command_long(300, 0, 0)  # MAV_CMD_MISSION_START

    def plan(self, start, home, home_alt, mapped, revisit, blocked,
             again, goal=None) -> tuple[SurveyJob, tuple, tuple, str | None]:
        """Plan the survey (a worker thread); return it with the stretches it looks at and goes round,
        and a note for the operator (or None).

        ``again``: stretches in ``blocked`` still unknown after their looks that may be looked at once
        more should going round them cut the rover off from the goal (a stretch seen once, at a
        frame's edge, may well be passable)."""
        s = self.ctx.settings
        goal = goal or s.rover_goal_lonlat
        extra = {k: v for k, v in (("revisit_lonlat", revisit), ("blocked_lonlat", blocked)) if v}
        if self.alt_m != s.survey_alt_m:  # a fleet's copter in its own altitude band
            extra["alt_m"] = self.alt_m
        job = self.stages.plan_survey(start, goal, home_lonlat=home, home_alt_msl_m=home_alt,
                                      mapped_lonlat=mapped, **extra)
        if not again or (job.summary or {}).get("connected") is not False:
            return job, revisit, blocked, None
        keep = set(again)
        revisit2, blocked2 = tuple(revisit) + tuple(again), tuple(ll for ll in blocked if ll not in keep)
        job2 = self.stages.plan_survey(start, goal, home_lonlat=home, home_alt_msl_m=home_alt,
                                       mapped_lonlat=mapped, revisit_lonlat=revisit2,
                                       **({"blocked_lonlat": blocked2} if blocked2 else {}),
                                       **({"alt_m": extra["alt_m"]} if "alt_m" in extra else {}))
        if not job2.items:
            return job, revisit, blocked, None
        return job2, revisit2, blocked2, (f"going round them leaves the rover no road to the goal: looking again "
                                          f"at {len(again)} of them (up to {s.revisit_max_cut_off} looks each)")

    def deciding(self, start, goal, avoided) -> tuple[Any, tuple] | None:
        """Nothing left to fly and the rover cut off: the stretches in ``avoided`` that are not blocked
        (still unknown after every look) and that the shortest way round the blocked ones runs over
        (:meth:`gcs.daemon.stages.DefaultStages.deciding_stretches`: a ``Deciding`` and its stretch
        ids), for the operator to judge; None when the stages cannot tell."""
        fn = getattr(self.stages, "deciding_stretches", None)
        if fn is None or goal is None:
            return None
        known = set(self._blocked_now)
        try:
            return fn(start, goal, [ll for ll in avoided if ll in known], [ll for ll in avoided if ll not in known])
        except Exception:  # noqa: BLE001 - advice for the operator: its failure must not stop the survey task
            logger.exception("the deciding stretches could not be found")
            return None

    def log_replan(self, start, revisit, avoided, job: SurveyJob, deciding=None) -> None:
        """Append this flight replan to ``OUT/replans.json`` (what it was asked to look at and go
        round, what it planned and, when nothing was left to fly, the stretches an operator's verdict
        would open the way on), for the operator and for after-action review."""
        import json

        from gcs.atomic import atomic_write_text

        rnd = lambda pts: [[round(float(a), 7), round(float(b), 7)] for a, b in pts]
        entry = {"t": round(time.time(), 1), "start_lonlat": rnd([start])[0], "look_at_lonlat": rnd(revisit),
                 "go_round_lonlat": rnd(avoided), "items": len(job.items), "plan": job.summary or {}}
        if deciding is not None:
            found, ids = deciding
            entry["deciding"] = {"lonlat": rnd(found.lonlat), "stretch_ids": list(ids), "length_m": found.length_m}
        self.replan_log.append(entry)
        try:
            atomic_write_text(self.ctx.settings.out_dir / "replans.json",
                              json.dumps({"replans": self.replan_log}, default=str))
        except OSError as exc:
            logger.warning("replans.json not written: %s", exc)

    def request_flight_replan(self, start: tuple[float, float], snapshot: RoadSnapshot, *,
                              goal_lonlat: tuple[float, float] | None = None) -> None:
        """Goal unreachable on the map: survey again from the rover towards its goal (default the first
        rover's), skipping the mapped area (once per map and goal)."""
        s, store = self.ctx.settings, self.ctx.store
        key = (snapshot.frames, goal_lonlat)
        if not s.copter_url or self._replanned_for == key:
            return
        if self.publish.get("survey_status") in ("planning", "uploading", "waiting for copter"):
            return  # a survey is being set up already
        self._replanned_for = key
        self._blocked_now = tuple(snapshot.blocked_lonlat)
        p = store.snapshot.pipeline
        limit = s.flight_replans_max
        if limit is not None and p.replans >= limit:
            store.note(f"goal not reached on the map; no flight replan: flight_replans_max ({limit}) used up")
            return
        store.update_pipeline(replans=p.replans + 1)
        settled_doubt = self.doubt_looked_at(snapshot)  # before this replan's revisits are counted
        revisit = self.revisit_targets(snapshot)
        store.note(f"replanning the survey from the rover at ({start[0]:.6f}, {start[1]:.6f})"
                   + (f", looking again at {len(revisit)} unknown road stretches" if revisit else "")
                   + (f", going round {len(settled_doubt)} still unknown after {s.revisit_max} "
                      "looks" if settled_doubt else ""))
        # blocked stretches, and unknown ones looked at again revisit_max times, go out of the prior
        # network: the new corridor runs round them, over the next candidate route
        avoid = tuple(snapshot.blocked_lonlat) + settled_doubt
        # ... and looked at again, up to revisit_max_cut_off times, should that cut the rover off
        again = tuple(ll for ll in settled_doubt
                      if self.revisits.get((round(ll[0], 5), round(ll[1], 5)), 0) < s.revisit_max_cut_off)
        request = (start, snapshot.mapped_lonlat, revisit, avoid, again)
        self.requests.put_nowait(request + ((goal_lonlat,) if goal_lonlat is not None else ()))

    def doubt_looked_at(self, snapshot: RoadSnapshot) -> tuple[tuple[float, float], ...]:
        """Stretches still unknown after ``revisit_max`` looks: a canopy lane or a faint track that
        frames did see, or one that no frame showed although flights passed over it (no imagery
        there: beyond the camera's world, a blank or blown-out patch). A route over them can never be
        driven and no further flight is planned over them (they are no longer revisit targets, and
        their ground lies in the mapped area), so they go out of the network: the next survey maps
        another way instead of finding nothing left to fly."""
        return tuple(ll for ll in snapshot.unknown_lonlat
                     if self.revisits.get((round(ll[0], 5), round(ll[1], 5)), 0) >= self.ctx.settings.revisit_max)

    def revisit_targets(self, snapshot: RoadSnapshot) -> tuple[tuple[float, float], ...]:
        """Unknown stretches to photograph again: each until a flight has passed over it
        ``revisit_max`` times (it may stay unknown); see :meth:`count_looks`."""
        return tuple(ll for ll in snapshot.unknown_lonlat
                     if self.revisits.get((round(ll[0], 5), round(ll[1], 5)), 0) < self.ctx.settings.revisit_max)

    def count_looks(self, targets, waypoints_lonlat, radius_m: float) -> int:
        """Count a look for each target the planned flight line (``waypoints_lonlat``, in flight order)
        passes within ``radius_m`` of (an image surely covers it); return how many.

        Only these are looked at: a stretch outside this flight's corridor keeps its looks for a
        later one, so the daemon never gives up on a stretch no flight went to see."""
        pts = np.asarray(list(waypoints_lonlat), float).reshape(-1, 2)
        tg = np.asarray(list(targets), float).reshape(-1, 2)
        if not len(pts) or not len(tg):
            return 0
        d = _distance_to_path_m(tg, pts)
        looked = 0
        for ll, dist in zip(targets, d):
            if dist <= radius_m:
                key = (round(ll[0], 5), round(ll[1], 5))
                self.revisits[key] = self.revisits.get(key, 0) + 1
                looked += 1
        return looked
