"""The sector loop behind :func:`gcs.survey.fleet.split_survey`: cut, assign, plan for real, recalibrate.

The corridor points come ordered from the rover(s) outwards (:func:`along_key`).
:func:`plan_sectors` cuts that order into one contiguous sector per copter by a bisection on the
estimated makespan, assigns the sectors (the one at the rover to the copter over it first), plans each
sector for real with its copter's geometry, rescales the per-point length estimates to the real
tours and repeats; the partition with the smallest real makespan wins. See :mod:`gcs.survey.fleet`.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt
from scipy.optimize import linear_sum_assignment

from gcs.survey.camera import CameraGeometry
from gcs.survey.corridor import Corridor
from gcs.survey.planner import SurveyParams, SurveyPlan, plan_from_corridor

__all__ = ["FleetParams", "along_key", "flight_time_s", "plan_sectors"]

logger = logging.getLogger(__name__)

#: Up to this many copters the sector assignment tries every permutation.
_MAX_PERMUTED = 7


class _Flyer(Protocol):
    """What the sector loop needs of an aircraft (:class:`gcs.survey.fleet.Aircraft`)."""

    @property
    def home_lonlat(self) -> tuple[float, float]: ...
    @property
    def speed_m_s(self) -> float: ...
    @property
    def geometry(self) -> CameraGeometry: ...


@dataclasses.dataclass(frozen=True)
class FleetParams:
    """Knobs of :func:`gcs.survey.fleet.split_survey`.

    Parameters
    ----------
    iterations : int
        Rounds of cut / assign / plan for real / recalibrate (>= 1).
    rover_side_slack : float
        A share's tour starts at its point nearest a rover unless that makes the copter's flight
        more than this fraction longer in time than starting at its point nearest the copter's home.
    rover_first : bool
        True: the share holding the rover's own ground always starts at the rover, as the one-copter
        plan does, whatever the slack. False (the default): that share too follows
        ``rover_side_slack``. Measured (``bench/fleet_survey.py --variants``, five worlds whose home
        lies between the rover's start and goal), True made the makespan ~2.5 % longer and imaged
        the first quarter of the rover's road path no sooner (mostly later): from the rover the wave
        first images the whole band around it, off-path roads included.
    dedupe_m : float
        Several rovers' corridor points closer than this are one point.
    keep_band_width : bool or None
        True: fly every share's traveling wave in bands as wide as the one-copter plan's (its
        farthest corridor point's distance from the rover over ``SurveyParams.bands``), unless
        ``SurveyParams.band_width_m`` is set. False: each share gets ``bands`` bands of its own
        (narrower on a shorter share, which may cost zig-zags between parallel roads). None (the
        default): plan each share both ways and keep the faster (``bench/fleet_survey.py`` on five
        worlds: 2/1 makespan 0.500 against 0.522 kept and 0.511 own, at twice the planning time;
        figures with ``rover_first=False``).
    balance_tol : float
        Stop iterating once the copters' real flight times are within this fraction of each other.
    """

    iterations: int = 4
    rover_side_slack: float = 0.05
    rover_first: bool = False
    dedupe_m: float = 1.0
    keep_band_width: bool | None = None
    balance_tol: float = 0.02

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")


def flight_time_s(plan: SurveyPlan, aircraft: _Flyer) -> float:
    """Time for ``aircraft`` to fly ``plan``: from its home to the first waypoint, then the tour (0 when empty)."""
    if plan.waypoints_xy_m.shape[0] == 0:
        return 0.0
    home = plan.network.to_xy(*aircraft.home_lonlat)
    path = np.vstack((home[None, :], plan.waypoints_xy_m))
    return float(np.hypot(*np.diff(path, axis=0).T).sum()) / aircraft.speed_m_s


def along_key(points: npt.NDArray[np.float64], paths: Sequence[npt.NDArray[np.float64]],
              rovers: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Each point's distance along its nearest rover's shortest road path from that rover.

    Parameters
    ----------
    points : (N, 2) array
    paths : sequence of (k, 2) arrays
        Each rover's road path (fewer than 2 vertices: the straight distance from the rover).
    rovers : (R, 2) array
        One position per path.
    """
    import shapely

    best_d = np.full(points.shape[0], np.inf)
    key = np.zeros(points.shape[0])
    pts = shapely.points(points)
    for path, rover in zip(paths, rovers):
        if path.shape[0] < 2:
            d = np.hypot(*(points - rover).T)
            along = d
        else:
            line = shapely.LineString(path)
            d = np.asarray(shapely.distance(line, pts), float)
            along = np.abs(np.asarray(shapely.line_locate_point(line, pts), float)
                           - float(shapely.line_locate_point(line, shapely.Point(rover))))
        nearer = d < best_d
        best_d[nearer], key[nearer] = d[nearer], along[nearer]
    return key


def plan_sectors(corridor: Corridor, fleet: Sequence[_Flyer], rovers_xy_m: npt.NDArray[np.float64],
                 params: SurveyParams, fleet_params: FleetParams) -> list[SurveyPlan]:
    """One plan per aircraft (in order) over the corridor's points, which come ordered from the rovers out.

    Parameters
    ----------
    corridor : Corridor
        Its ``points_xy_m`` (and ``on_path``) sorted by :func:`along_key`.
    fleet : sequence of Aircraft
    rovers_xy_m : (R, 2) array
    params : SurveyParams
    fleet_params : FleetParams
    """
    return _Splitter(corridor, tuple(fleet), rovers_xy_m, params, fleet_params).run()


def _share_params(params: SurveyParams, points: npt.NDArray[np.float64],
                  rovers: npt.NDArray[np.float64]) -> SurveyParams:
    """The survey params with the one-copter plan's band width (unless they set one)."""
    if params.band_width_m is not None or not params.bands or points.shape[0] == 0:
        return params
    far = float(_nearest_m(points, rovers).max())
    return dataclasses.replace(params, band_width_m=max(far / params.bands, 1.0)) if far > 0 else params


def _nearest_m(points: npt.NDArray[np.float64], others: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Each point's distance to the nearest of ``others``."""
    d = points[:, None, :] - others[None, :, :]
    return np.sqrt((d * d).sum(axis=-1)).min(axis=1)


@dataclasses.dataclass
class _Share:
    plans: list[SurveyPlan]
    times_s: list[float]

    @property
    def makespan_s(self) -> float:
        return max(self.times_s)


class _Splitter:
    """The cut / assign / plan / recalibrate loop of :func:`split_survey` over ordered corridor points."""

    def __init__(self, corridor: Corridor, fleet: Sequence[_Flyer], rovers: npt.NDArray[np.float64],
                 params: SurveyParams, fleet_params: FleetParams) -> None:
        self.corridor, self.fleet, self.rovers = corridor, fleet, rovers
        self.P = corridor.points_xy_m
        self.params, self.fp = params, fleet_params
        kept = _share_params(params, self.P, rovers)
        options = {True: [kept], False: [params], None: [kept, params]}[fleet_params.keep_band_width]
        self.fast = [dataclasses.replace(p, global_tour=False) for p in dict.fromkeys(options)]
        self.homes = np.array([corridor.network.to_xy(*a.home_lonlat) for a in fleet]).reshape(-1, 2)
        self.speeds = np.array([a.speed_m_s for a in fleet])
        self.w_m = np.full(self.P.shape[0], params.corridor.spacing_m)  # estimated flight metres per point
        # the copter over a rover first takes the rover's sector
        self.first = int(np.argmin(_nearest_m(self.homes, rovers) / self.speeds))

    def run(self) -> list[SurveyPlan]:
        """Iterate and return the plans of the partition with the smallest real makespan."""
        best: _Share | None = None
        best_cuts: list[int] = []
        sigma = [self.first] + [c for c in range(len(self.fleet)) if c != self.first]
        for it in range(self.fp.iterations):
            cuts = self._cuts(sigma)
            sigma = self._assign(cuts)
            cuts = self._cuts(sigma)
            share = self._plan(cuts, sigma)
            logger.info("fleet: round %d cuts %s times %s s", it, cuts, [round(t) for t in share.times_s])
            if best is None or share.makespan_s < best.makespan_s - 1e-6:
                best, best_cuts = share, cuts
            busy = [t for t in share.times_s if t > 0]
            if len(busy) == len(self.fleet) and max(busy) - min(busy) <= self.fp.balance_tol * max(busy):
                break
            self._recalibrate(cuts, sigma, share)
        assert best is not None
        if self.params.global_tour:
            best = self._with_global(best)
        logger.info("fleet: %d copters, cuts %s, makespan %.0f s", len(self.fleet), best_cuts, best.makespan_s)
        return best.plans

    # -- estimates ---------------------------------------------------------------------------
    def _transit_m(self, c: int, i: int, j: int) -> float:
        if j <= i:
            return 0.0
        return float(np.hypot(*(self.P[i:j] - self.homes[c]).T).min())

    def _est_s(self, c: int, i: int, j: int) -> float:
        if j <= i:
            return 0.0
        return (self._transit_m(c, i, j) + float(self.w_m[i:j].sum())) / self.speeds[c]

    def _bounds(self, cuts: list[int]) -> list[tuple[int, int]]:
        edges = [0, *cuts, self.P.shape[0]]
        return list(zip(edges[:-1], edges[1:]))

    def _greedy(self, sigma: list[int], T: float) -> list[int] | None:
        """Cuts giving each sector, in order, as many points as its copter flies within ``T`` (None: infeasible)."""
        n, i, cuts = self.P.shape[0], 0, []
        for c in sigma[:-1]:
            d = np.minimum.accumulate(np.hypot(*(self.P[i:] - self.homes[c]).T))
            t = (d + np.cumsum(self.w_m[i:])) / self.speeds[c]
            ok = np.flatnonzero(t <= T)
            i += int(ok[-1]) + 1 if ok.size else 0
            cuts.append(i)
        return cuts if self._est_s(sigma[-1], i, n) <= T else None

    def _cuts(self, sigma: list[int]) -> list[int]:
        """Bisection on the estimated makespan for the sector order ``sigma``."""
        n = self.P.shape[0]
        hi = max(self._est_s(c, 0, n) for c in sigma) + 1.0
        lo, cuts = 0.0, self._greedy(sigma, hi)
        assert cuts is not None
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            got = self._greedy(sigma, mid)
            if got is None:
                lo = mid
            else:
                hi, cuts = mid, got
        return cuts

    def _assign(self, cuts: list[int]) -> list[int]:
        """Sector 0 to the first copter over a rover; the rest to minimise the estimated makespan."""
        bounds = self._bounds(cuts)
        rest = [c for c in range(len(self.fleet)) if c != self.first]
        cost = np.array([[self._est_s(c, i, j) for c in rest] for i, j in bounds[1:]])
        if len(rest) <= _MAX_PERMUTED:
            def worst_then_total(p: tuple[int, ...]) -> tuple[float, float]:
                times = cost[np.arange(len(p)), list(p)]
                return float(times.max(initial=0.0)), float(times.sum())

            perm = min(itertools.permutations(range(len(rest))), key=worst_then_total)
        else:
            perm = tuple(linear_sum_assignment(cost)[1].tolist())
        return [self.first] + [rest[p] for p in perm]

    def _recalibrate(self, cuts: list[int], sigma: list[int], share: _Share) -> None:
        """Scale each sector's per-point lengths so its estimate equals what its real plan flies."""
        for (i, j), c, t in zip(self._bounds(cuts), sigma, [share.times_s[c] for c in sigma]):
            if j <= i:
                continue
            est_tour = float(self.w_m[i:j].sum())
            real_tour = max(t * self.speeds[c] - self._transit_m(c, i, j), 0.0)
            self.w_m[i:j] *= float(np.clip(real_tour / est_tour, 0.2, 5.0))

    # -- real plans --------------------------------------------------------------------------
    def _plan(self, cuts: list[int], sigma: list[int]) -> _Share:
        plans: list[SurveyPlan | None] = [None] * len(self.fleet)
        times = [0.0] * len(self.fleet)
        for k, ((i, j), c) in enumerate(zip(self._bounds(cuts), sigma)):
            plans[c], times[c] = self._share_plan(i, j, c, at_rover=k == 0 and self.fp.rover_first)
        return _Share([p for p in plans if p is not None], times)

    def _share_plan(self, i: int, j: int, c: int, *, at_rover: bool) -> tuple[SurveyPlan, float]:
        """Plan points ``i:j`` for copter ``c``: from the rover's side unless (not ``at_rover``) the home's
        side is clearly faster."""
        a = self.fleet[c]
        pts = self.P[i:j]
        if pts.shape[0] == 0:
            return self._sub_plan(i, j, self.corridor.start_xy_m, a, self.fast[0]), 0.0
        rover_side = pts[int(np.argmin(_nearest_m(pts, self.rovers)))]
        home_side = pts[int(np.argmin(_nearest_m(pts, self.homes[c:c + 1])))]
        plan, t = self._fastest(i, j, rover_side, a)
        if not at_rover and float(np.hypot(*(rover_side - home_side))) > 1.0:
            alt, t_alt = self._fastest(i, j, home_side, a)
            if t > (1.0 + self.fp.rover_side_slack) * t_alt:
                plan, t = alt, t_alt
        return plan, t

    def _fastest(self, i: int, j: int, start: npt.NDArray[np.float64], a: _Flyer) -> tuple[SurveyPlan, float]:
        plans = [self._sub_plan(i, j, start, a, p) for p in self.fast]
        times = [flight_time_s(p, a) for p in plans]
        k = int(np.argmin(times))
        return plans[k], times[k]

    def _sub_plan(self, i: int, j: int, start: npt.NDArray[np.float64], a: _Flyer,
                  params: SurveyParams) -> SurveyPlan:
        pts = self.P[i:j]
        far = pts[int(np.argmax(np.hypot(*(pts - start).T)))] if pts.shape[0] else self.corridor.goal_xy_m
        sub = dataclasses.replace(self.corridor, start_xy_m=np.asarray(start, float), goal_xy_m=far,
                                  points_xy_m=pts, on_path=self.corridor.on_path[i:j])
        return plan_from_corridor(sub, a.geometry, params=params)

    def _with_global(self, share: _Share) -> _Share:
        """The chosen shares planned again with the one-tour comparison the params ask for."""
        plans = []
        for plan, a in zip(share.plans, self.fleet):
            params = dataclasses.replace(plan.params, global_tour=True)
            plans.append(plan_from_corridor(plan.corridor, a.geometry, params=params))
        return _Share(plans, [flight_time_s(p, a) for p, a in zip(plans, self.fleet)])
