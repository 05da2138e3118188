"""The GCS daemon (see :mod:`gcs.daemon.core`): one asyncio TaskGroup running the tasks of its parts,
a vehicle agent per vehicle, the survey coordinator, the imagery pipeline, the rover router and the
run journal, each part in its own module and wired in :class:`~gcs.daemon.core.Daemon`."""

from gcs.daemon.core import Daemon, run_daemon
from gcs.daemon.stages import DefaultStages
from gcs.daemon.types import (
    FrameOutcome,
    RoadSnapshot,
    RoutePlan,
    Stages,
    SurveyJob,
    route_geojson,
    route_mission_items,
)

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
