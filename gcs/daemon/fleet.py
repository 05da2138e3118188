"""The survey of a fleet: several copters, each a :class:`~gcs.daemon.survey.SurveyCoordinator`.

:class:`FleetSurvey` is what the routers see as their :class:`~gcs.daemon.route.Replanner` and what
the daemon starts: the first survey is split between the copters (``Stages.plan_fleet_survey``: each
flies its share from its own home, in its own altitude band), each flight replan goes to the copter
that can be there first (:func:`pick_copter`), and the looks at unknown stretches are counted once for
the fleet. With one copter it is that copter's coordinator, unchanged.

The pipeline's ``survey_status`` is the fleet's (:class:`FleetBoard`): "flying" while any copter flies,
a copter's set-up step while one is being set up, else the last status a copter settled on ("done",
"complete" when a replan found nothing left, "failed"); ``/status`` ``tasks`` has each copter's own.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Sequence
from typing import Any

from gcs.daemon.context import Context
from gcs.daemon.survey import SurveyCoordinator
from gcs.daemon.types import RoadSnapshot, SurveyJob, finite_lonlat

__all__ = ["ACTIVE", "FleetBoard", "FleetSurvey", "pick_copter"]

logger = logging.getLogger(__name__)

LonLat = tuple[float, float]

#: Survey statuses of a copter busy with a flight (not free for a replan).
ACTIVE = ("waiting for copter", "planning", "uploading", "flying")
#: Statuses a copter's survey ends in.
SETTLED = ("done", "failed", "complete", "uploaded")


class FleetBoard:
    """A copter's survey status (its task) and the fleet's in the pipeline (see the module docstring)."""

    def __init__(self, store: Any, name: str, mission: str, names: Sequence[str], last: dict[str, str]):
        self.store, self.name, self.mission, self.names, self._last = store, name, mission, tuple(names), last

    def __call__(self, **fields: Any) -> None:
        status = fields.pop("survey_status", None)
        task = {} if status is None else {"status": status}
        if status in SETTLED:
            self._last["status"] = status
        snap = self.store.snapshot
        statuses = [status if n == self.name and status is not None else
                    (snap.tasks[n].status if n in snap.tasks else "idle") for n in self.names]
        pipeline = dict(fields)
        if status is not None:
            pipeline["survey_status"] = fleet_status(statuses, self._last.get("status"))
        self.store.update_task(self.name, "survey", pipeline=pipeline, mission=self.mission, **task)

    def get(self, field: str) -> Any:
        task = self.store.snapshot.tasks.get(self.name)
        return "idle" if task is None else task.status


def fleet_status(statuses: Sequence[str], last_settled: str | None) -> str:
    """The fleet's survey status from each copter's (see the module docstring)."""
    if "flying" in statuses:
        return "flying"
    busy = [s for s in statuses if s in ACTIVE or s.startswith("waiting for")]
    if busy:
        return busy[0]
    if all(s == "idle" for s in statuses):
        return "idle"
    return last_settled or next(s for s in statuses if s != "idle")


def pick_copter(positions: Sequence[LonLat | None], free: Sequence[bool], target: LonLat) -> int | None:
    """The free copter nearest ``target`` (None when every copter is busy): it gets there first. A free
    copter without a position is picked only when no other is free."""
    from gcs.routing.push import distance_m

    ranked = [(math.inf if pos is None else distance_m(pos, target), i)
              for i, (pos, ok) in enumerate(zip(positions, free)) if ok]
    return min(ranked)[1] if ranked else None


class FleetSurvey:
    """The copters of the fleet as one survey (see the module docstring).

    Parameters
    ----------
    ctx : Context
    stages : Stages
        ``plan_survey``; ``plan_fleet_survey`` for a first survey split between several copters.
    coordinators : sequence of SurveyCoordinator
        One per copter, the first copter's first.
    goals : callable
        ``goals() -> [(start, goal), ...]``: every rover's start (its position) and goal, for the split.

    The first survey is planned over every rover's corridor (``plan_fleet_survey``) when there are
    several copters or several rovers; one copter for one rover plans its own, as without a fleet.
    """

    def __init__(self, ctx: Context, stages: Any, coordinators: Sequence[SurveyCoordinator], *,
                 goals: Callable[[], list[tuple[LonLat | None, LonLat]]]):
        self.ctx, self.stages = ctx, stages
        self.coordinators = list(coordinators)
        self.goals = goals
        self._split_wanted = False

    # -- what the daemon and the routers use -------------------------------------------------------
    @property
    def revisits(self) -> dict:
        return self.coordinators[0].revisits

    def request_first_flight(self) -> None:
        """Queue the first survey: the one copter's for one rover, else the fleet's split over every rover's
        corridor (planned once every copter has a home)."""
        if len(self.coordinators) == 1 and len(self.goals()) <= 1:
            self.coordinators[0].request_first_flight()
        else:
            self._split_wanted = True

    def finished(self) -> bool:
        """Every copter's last flight is over (the map stops growing)."""
        return all(c.status() not in ACTIVE and not c.status().startswith("waiting for")
                   for c in self.coordinators)

    def request_flight_replan(self, start: LonLat, snapshot: RoadSnapshot, *, goal_lonlat: LonLat | None = None) -> None:
        """Send the copter that can be there first (a free one, nearest the rover) to map further."""
        free = [c.status() not in ACTIVE and not c.status().startswith("waiting for") for c in self.coordinators]
        positions = [finite_lonlat(c.copter.status()) if hasattr(c.copter, "status") else None
                     for c in self.coordinators]
        i = pick_copter(positions, free, start)
        if i is None:
            return  # every copter flies: the map still grows (each tells on_flight_done when it lands)
        self.coordinators[i].request_flight_replan(start, snapshot, goal_lonlat=goal_lonlat)

    async def run(self) -> None:
        """Every copter's survey task, and the split of the first survey."""
        async with asyncio.TaskGroup() as tg:
            for c in self.coordinators:
                tg.create_task(c.run())
            if self._split_wanted:
                tg.create_task(self._first_split())

    # -- the first survey, split -------------------------------------------------------------------
    async def _first_split(self) -> None:
        """Wait for every copter's home, plan the split, give each coordinator its share."""
        cs = self.coordinators
        for c in cs:
            c.publish(survey_status="waiting for copter")
        vehicles = await asyncio.gather(*(c.copter.wait_vehicle() for c in cs))
        if any(v is None for v in vehicles):
            return
        statuses = await asyncio.gather(*(c.copter.wait_position(timeout_s=self.ctx.settings.connect_timeout_s)
                                          for c in cs))
        homes = [finite_lonlat(st) for st in statuses]
        missing = [c.name for c, h in zip(cs, homes) if h is None]
        if missing:
            raise ValueError(f"no GPS position from {', '.join(missing)}: the survey cannot be split")
        home_alts = [st.alt_msl_m if st is not None and st.alt_msl_m is not None else 0.0 for st in statuses]
        if getattr(self.stages, "ground_msl_m", 0.0) is None and statuses[0].alt_msl_m is not None:
            self.stages.ground_msl_m = float(statuses[0].alt_msl_m)
        for c in cs:
            c.publish(survey_status="planning")
        pairs = [(start or homes[0], goal) for start, goal in self.goals()]
        jobs: list[SurveyJob] = await asyncio.to_thread(
            self.stages.plan_fleet_survey, pairs,
            [(h, a, c.alt_m) for h, a, c in zip(homes, home_alts, cs)])
        total = sum(len(j.items) for j in jobs)
        self.ctx.store.note(f"survey split between {len(cs)} copters: "
                            + ", ".join(f"{c.name} {max(len(j.items) - 1, 0)} items at {c.alt_m:g} m"
                                        for c, j in zip(cs, jobs)) + f" ({total} in all)")
        for c, j, h in zip(cs, jobs, homes):
            c.requests.put_nowait((h, (), (), (), (), None, j))
