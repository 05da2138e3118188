"""What the router (:class:`gcs.daemon.route.RoverRouter`) uses of the rest of the daemon: the rover's
agent, the survey coordinator that maps further, and the fleet's traffic control."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from gcs.daemon.types import RoadSnapshot

__all__ = ["Replanner", "Rover", "Traffic"]


class Rover(Protocol):
    """The rover as the router uses it (:class:`gcs.daemon.vehicles.VehicleAgent`)."""

    @property
    def vehicle(self) -> Any:
        """The connected vehicle, or None."""

    def status(self) -> Any:  # gcs.store.VehicleStatus or None
        ...

    async def upload_mission(self, vehicle: Any, items: Sequence[Any], *, vehicle_type: int,
                             survey: dict | None = None) -> None: ...


class Replanner(Protocol):
    """Who maps further when the map does not reach the goal (the survey coordinator)."""

    def finished(self) -> bool:
        """Whether the last survey flight is over."""

    def request_flight_replan(self, start: tuple[float, float], snapshot: RoadSnapshot, *,
                              goal_lonlat: tuple[float, float] | None = None) -> None: ...


class Traffic(Protocol):
    """Who says how far a fleet's rover may drive now (:class:`gcs.daemon.traffic.FleetTraffic`)."""

    def allow(self, name: str, position: tuple[float, float],
              route_lonlat: Sequence[tuple[float, float]]) -> tuple[list[tuple[float, float]], str | None]: ...
