"""The GCS daemon (see :mod:`gcs.daemon.core`): one asyncio TaskGroup of vehicle links, survey,
imagery, outputs and route tasks, each task family in its own module."""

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
