"""One survey split among several copters (issue 22): shares, altitude bands and replan assignment.

Public API::

    ALT_BAND_M, MIN_SEPARATION_M
    fleet_altitudes(n, base_alt_m, step_m=10.0) -> tuple[float, ...]
    Aircraft(name, home_lonlat, alt_m, speed_m_s, geometry)          # frozen; geometry from its own altitude
    make_fleet(homes_lonlat, camera, *, base_alt_m, overlap, sidelap, speed_m_s, step_m) -> tuple[Aircraft, ...]
    split_survey(network, start_xy_m, goal_xy_m, aircraft, params, *, rovers_xy_m, fleet) -> list[SurveyPlan]
    flight_time_s(plan, aircraft) -> float                            # transit from home + tour, at its speed
    AircraftState(position_xy_m, remaining_mission_s, available)
    assign_replan(states, target_xy_m, speed_m_s) -> int | None

How :func:`split_survey` divides the corridor (the one-copter plan's road points, or the union of
several rovers' corridors) so that the whole survey finishes soonest (the *makespan*: the largest
``(transit from home + tour length) / speed`` of the copters):

1. The corridor points are ordered by how far along its rover's shortest road path they lie, from
   the rover (the same start->goal structure the traveling-wave bands follow).
2. That order is cut into one contiguous *sector* per copter. The sector at the rover goes to the
   copter that can be over the rover first; the others are assigned to minimise the estimated
   makespan (all permutations for up to 7 copters, else
   ``scipy.optimize.linear_sum_assignment`` on the estimated times). The cut positions come from a
   bisection on the makespan: each sector takes, in order, as many points as its copter can fly
   within it (estimated time = distance from home to the sector + a per-point length).
3. Each sector is planned for real (:func:`gcs.survey.planner.plan_from_corridor`, with that copter's
   camera geometry: pruning, its own traveling-wave tours, thinning). Its tour starts at the sector's
   point nearest a rover, unless starting at its point nearest the copter's home is more than
   ``FleetParams.rover_side_slack`` faster. The real lengths recalibrate the per-point lengths and
   steps 2-3 repeat (``FleetParams.iterations``); the partition with the smallest real makespan wins.

Every corridor point is in exactly one share, and within its copter's cover radius of that copter's
flight line (the planner's guarantee per share), so the shares image what the one-copter plan images.
With one aircraft :func:`split_survey` returns exactly :func:`gcs.survey.planner.plan_survey`'s plan.

Aircraft are kept apart vertically: every copter flies its own altitude band (:func:`fleet_altitudes`),
so no two share a band anywhere, and :func:`split_survey` refuses a fleet where two do.

Examples
--------
>>> fleet_altitudes(3, 60.0)
(60.0, 70.0, 80.0)
>>> states = [((0.0, 0.0), 120.0, True), ((400.0, 0.0), 0.0, True), ((10.0, 0.0), 0.0, False)]
>>> assign_replan(states, (50.0, 0.0), 8.0)      # the busy one needs 126 s, the idle one 44 s
1
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcs.survey.camera import Camera, CameraGeometry, survey_geometry
from gcs.survey.corridor import Corridor, build_corridor
from gcs.survey.planner import SurveyParams, SurveyPlan, plan_from_corridor
from gcs.survey.roadnet import RoadNetwork
from gcs.survey.sectors import FleetParams, along_key, flight_time_s, plan_sectors

__all__ = [
    "ALT_BAND_M",
    "MIN_SEPARATION_M",
    "Aircraft",
    "AircraftState",
    "FleetParams",
    "assign_replan",
    "fleet_altitudes",
    "flight_time_s",
    "make_fleet",
    "split_survey",
]

logger = logging.getLogger(__name__)

#: One altitude band (m). A copter's height error in AUTO is taken as within ±3 m (barometer drift,
#: the EKF's vertical error, overshoot where legs start and end), so copters a band apart keep at
#: least 4 m between them even where their flight lines cross; two copters whose altitudes differ by
#: less than this are in the same band.
ALT_BAND_M = 10.0
#: Two copters in the same altitude band must stay this far apart horizontally (issue 22); the
#: fleet avoids the case altogether by giving every copter its own band.
MIN_SEPARATION_M = 30.0


def fleet_altitudes(n: int, base_alt_m: float, step_m: float = ALT_BAND_M) -> tuple[float, ...]:
    """Distinct flight altitudes, one altitude band per copter: ``base, base + step, ...``.

    Parameters
    ----------
    n : int
        Number of copters (>= 1).
    base_alt_m : float
        The lowest copter's height above ground (> 0).
    step_m : float
        Spacing between bands; at least :data:`ALT_BAND_M` (see there why 10 m is one band).

    Raises
    ------
    ValueError
        For ``n < 1``, a non-positive base or a step below one band.

    Examples
    --------
    >>> fleet_altitudes(2, 50.0, step_m=15.0)
    (50.0, 65.0)
    """
    if int(n) != n or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n}")
    if not base_alt_m > 0:
        raise ValueError(f"base_alt_m must be > 0, got {base_alt_m}")
    if not step_m >= ALT_BAND_M:
        raise ValueError(f"step_m must be >= {ALT_BAND_M} m (one altitude band), got {step_m}")
    return tuple(float(base_alt_m + k * step_m) for k in range(int(n)))


@dataclasses.dataclass(frozen=True)
class Aircraft:
    """One survey copter.

    Parameters
    ----------
    name : str
    home_lonlat : (lon, lat)
        Where it takes off (its share is flown from here).
    alt_m : float
        Its survey height above ground (its own altitude band).
    speed_m_s : float
        Cruise ground speed.
    geometry : CameraGeometry
        Its camera at ``alt_m`` (trigger distance, cover radius), e.g. from :func:`make_fleet`.

    Raises
    ------
    ValueError
        When ``geometry`` is not for ``alt_m`` and ``speed_m_s``, or the speed is not positive.
    """

    name: str
    home_lonlat: tuple[float, float]
    alt_m: float
    speed_m_s: float
    geometry: CameraGeometry

    def __post_init__(self) -> None:
        if not self.speed_m_s > 0:
            raise ValueError(f"{self.name}: speed_m_s must be > 0, got {self.speed_m_s}")
        if abs(self.geometry.alt_m - self.alt_m) > 1e-9 or abs(self.geometry.speed_m_s - self.speed_m_s) > 1e-9:
            raise ValueError(f"{self.name}: geometry is for {self.geometry.alt_m} m at {self.geometry.speed_m_s} "
                             f"m/s, the aircraft flies {self.alt_m} m at {self.speed_m_s} m/s")


def make_fleet(homes_lonlat: Sequence[tuple[float, float]], camera: Camera, *, base_alt_m: float,
               overlap: float = 0.5, sidelap: float = 0.3, speed_m_s: float = 8.0,
               step_m: float = ALT_BAND_M) -> tuple[Aircraft, ...]:
    """Copters ``copter1..n`` at the given homes, each in its own band, each camera geometry from its altitude.

    Examples
    --------
    >>> from gcs.survey.camera import SITL_CAMERA
    >>> fleet = make_fleet([(10.0, 48.0), (10.001, 48.0)], SITL_CAMERA, base_alt_m=60.0)
    >>> [(a.name, a.alt_m) for a in fleet]
    [('copter1', 60.0), ('copter2', 70.0)]
    >>> fleet[1].geometry.trigger_distance_m > fleet[0].geometry.trigger_distance_m
    True
    """
    alts = fleet_altitudes(len(homes_lonlat), base_alt_m, step_m)
    return tuple(Aircraft(f"copter{k + 1}", (float(h[0]), float(h[1])), alt, speed_m_s,
                          survey_geometry(camera, alt_m=alt, overlap=overlap, sidelap=sidelap, speed_m_s=speed_m_s))
                 for k, (h, alt) in enumerate(zip(homes_lonlat, alts)))

class AircraftState(NamedTuple):
    """What :func:`assign_replan` needs to know of a copter.

    Attributes
    ----------
    position_xy_m : (x, y)
        Where it is (metres, the network's frame; project (lon, lat) with ``network.to_xy``).
        For a busy copter, where it will be when its mission is done, if known.
    remaining_mission_s : float
        Time it still needs for its current mission; 0 when idle or done (nothing to abandon).
    available : bool
        Whether it can take a flight at all (False: landed for a battery, lost link, ...).
    """

    position_xy_m: tuple[float, float]
    remaining_mission_s: float
    available: bool


def assign_replan(aircraft_state: Sequence[AircraftState | tuple[tuple[float, float], float, bool]],
                  target_xy_m: npt.ArrayLike, speed_m_s: float | Sequence[float]) -> int | None:
    """The copter that can start a replan's flight first: least ``remaining_mission_s + transit / speed``.

    Parameters
    ----------
    aircraft_state : sequence of AircraftState or (position_xy_m, remaining_mission_s, available)
    target_xy_m : (2,) array_like
        Where the replan's flight starts (the rover, or the first stretch to look at).
    speed_m_s : float or sequence of float
        Cruise speed, one for all or one per copter.

    Returns
    -------
    int or None
        Index of the chosen copter (the lowest on ties); None when no copter is available.

    Raises
    ------
    ValueError
        A non-positive speed, a negative remaining time, or a speed list of the wrong length.
    """
    n = len(aircraft_state)
    speeds = np.broadcast_to(np.asarray(speed_m_s, float), (n,)) if np.ndim(speed_m_s) == 0 else \
        np.asarray(speed_m_s, float)
    if speeds.shape != (n,):
        raise ValueError(f"speed_m_s: {speeds.size} speeds for {n} aircraft")
    if n and not np.all(speeds > 0):
        raise ValueError(f"speed_m_s must be > 0, got {speeds.tolist()}")
    target = np.asarray(target_xy_m, float)
    best, best_t = None, np.inf
    for k, (pos, remaining_s, available) in enumerate(aircraft_state):
        if remaining_s < 0:
            raise ValueError(f"aircraft_state[{k}]: remaining_mission_s must be >= 0, got {remaining_s}")
        if not available:
            continue
        t = float(remaining_s) + float(np.hypot(*(np.asarray(pos, float) - target))) / speeds[k]
        if t < best_t:
            best, best_t = k, t
    return best

# ----------------------------------------------------------------------------- split


def split_survey(
    network: RoadNetwork,
    start_xy_m: npt.ArrayLike,
    goal_xy_m: npt.ArrayLike,
    aircraft: Sequence[Aircraft],
    params: SurveyParams = SurveyParams(),
    *,
    rovers_xy_m: npt.ArrayLike | None = None,
    fleet: FleetParams = FleetParams(),
) -> list[SurveyPlan]:
    """Divide the survey between start(s) and goal(s) among the copters so that it finishes soonest.

    Parameters
    ----------
    network : RoadNetwork
    start_xy_m, goal_xy_m : (2,) or (R, 2) array_like
        The rover's start and goal, or R rovers' (one goal may serve all). The corridor is the union
        of the R corridors (:func:`gcs.survey.corridor.build_corridor` per pair, points deduplicated).
    aircraft : sequence of Aircraft
        In distinct altitude bands (:func:`make_fleet`).
    params : SurveyParams
        As for :func:`gcs.survey.planner.plan_survey`, for every share.
    rovers_xy_m : (R, 2) array_like, optional
        Where the rovers are now, one per start (default: the starts): their ground goes first.
    fleet : FleetParams

    Returns
    -------
    list of SurveyPlan
        One per aircraft, in order; a plan without waypoints when there is nothing for that copter.
        With one aircraft, the plan :func:`gcs.survey.planner.plan_survey` makes.

    Raises
    ------
    ValueError
        No aircraft, two in the same altitude band, or mismatched starts, goals and rovers.
    gcs.survey.roadnet.RoadNetworkError
        From the corridors.
    """
    fleet_t = tuple(aircraft)
    _check_fleet(fleet_t)
    starts, goals, rovers = _ends(start_xy_m, goal_xy_m, rovers_xy_m)
    corridors = [build_corridor(network, s, g, params=params.corridor) for s, g in zip(starts, goals)]
    corridor = corridors[0] if len(corridors) == 1 else _merge(corridors, fleet.dedupe_m)
    if len(fleet_t) == 1:
        return [plan_from_corridor(corridor, fleet_t[0].geometry, params=params)]
    key = along_key(corridor.points_xy_m, [c.path_xy_m for c in corridors], rovers)
    order = np.argsort(key, kind="stable")
    ordered = dataclasses.replace(corridor, points_xy_m=corridor.points_xy_m[order],
                                  on_path=corridor.on_path[order])
    return plan_sectors(ordered, fleet_t, rovers, params, fleet)


def _check_fleet(fleet: tuple[Aircraft, ...]) -> None:
    if not fleet:
        raise ValueError("aircraft: at least one is needed")
    for a, b in itertools.combinations(fleet, 2):
        if abs(a.alt_m - b.alt_m) < ALT_BAND_M - 1e-9:
            raise ValueError(f"aircraft {a.name} ({a.alt_m} m) and {b.name} ({b.alt_m} m) share an altitude "
                             f"band: fly them at least {ALT_BAND_M} m apart (fleet_altitudes)")


def _ends(start: npt.ArrayLike, goal: npt.ArrayLike, rovers: npt.ArrayLike | None
          ) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    s = np.asarray(start, float).reshape(-1, 2)
    g = np.asarray(goal, float).reshape(-1, 2)
    if g.shape[0] == 1 and s.shape[0] > 1:
        g = np.repeat(g, s.shape[0], axis=0)
    if g.shape != s.shape:
        raise ValueError(f"goal_xy_m: {g.shape[0]} goals for {s.shape[0]} starts")
    r = s if rovers is None else np.asarray(rovers, float).reshape(-1, 2)
    if r.shape != s.shape:
        raise ValueError(f"rovers_xy_m: {r.shape[0]} rovers for {s.shape[0]} starts")
    return s, g, r


def _merge(corridors: Sequence[Corridor], dedupe_m: float) -> Corridor:
    """The first corridor with every corridor's points (closer than ``dedupe_m`` to an earlier one: dropped)."""
    pts = np.vstack([c.points_xy_m for c in corridors])
    on_path = np.concatenate([c.on_path for c in corridors])
    pairs = cKDTree(pts).query_pairs(dedupe_m, output_type="ndarray")
    keep = np.ones(pts.shape[0], bool)
    keep[np.unique(pairs.max(axis=1)) if pairs.size else []] = False
    return dataclasses.replace(corridors[0], points_xy_m=pts[keep], on_path=on_path[keep])
