"""Deterministic kinematic stepping of rovers along fixed routes, for the traffic tests and bench.

Each rover moves at its constant speed along its route (a polyline, arc position ``p``), never past
the arc limit the last controller call allowed it (``p`` at the call + ``s_allowed_m``), and not at
all while it is "stopped" (a link loss). The controller is called every ``call_every`` steps with
every rover's live position and the rest of its route from there. Nothing here comes from the
controller but the allowed distances.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from gcs.routing.traffic import RoverPlan, TrafficController, TrafficPlan


@dataclasses.dataclass(frozen=True)
class SimRover:
    """A rover of the simulation: id, route (from its start to its goal), half-width, speed."""

    rover_id: str
    route_m: np.ndarray
    half_width_m: float = 0.5
    speed_m_s: float = 2.0
    stopped: tuple[tuple[float, float], ...] = ()  # (t0, t1) windows in which it does not move

    def is_stopped(self, t: float) -> bool:
        return any(t0 <= t < t1 for t0, t1 in self.stopped)


@dataclasses.dataclass
class SimResult:
    """What the run measured."""

    min_gap_m: float  # the least body gap (centre distance less both half-widths) over all pairs, steps
    arrived: dict[str, float]  # rover -> arrival time (s); missing: not arrived
    wait_s: dict[str, float]  # rover -> time spent held (moving less than its speed allows, not arrived)
    track: dict[str, list[tuple[float, float, float]]]  # rover -> (t, x, y) per step
    plans: list[tuple[float, TrafficPlan]]  # every controller answer with its time
    call_ms: list[float]  # controller time per call


def _arc(route: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(route, axis=0).T))]


def point_at(route: np.ndarray, arc: np.ndarray, p: float) -> np.ndarray:
    """The point of ``route`` at arc length ``p``."""
    return np.array([np.interp(p, arc, route[:, 0]), np.interp(p, arc, route[:, 1])])


def rest_of(route: np.ndarray, arc: np.ndarray, p: float) -> np.ndarray:
    """The route from arc length ``p`` on (its point there first)."""
    k = int(np.searchsorted(arc, p, side="right"))
    return np.vstack([point_at(route, arc, p), route[k:]])


def simulate(rovers: Sequence[SimRover], controller: TrafficController | None,
             half_width_at: Callable[[np.ndarray], np.ndarray] | None = None, *, dt_s: float = 0.25,
             call_every: int = 1, t_max_s: float = 300.0, route_noise_m: float = 0.0, seed: int = 0) -> SimResult:
    """Step the rovers until all arrive or ``t_max_s``; without a controller they just drive.

    With ``route_noise_m`` the route each call is given has its vertices (not the rover's position)
    moved by up to that much (seeded), as routes planned again on a growing map move a little."""
    rng = np.random.default_rng(seed)
    arcs = [_arc(r.route_m) for r in rovers]
    p = [0.0] * len(rovers)
    limit = [math.inf] * len(rovers)
    res = SimResult(math.inf, {}, {r.rover_id: 0.0 for r in rovers}, {r.rover_id: [] for r in rovers}, [], [])
    for n in itertools.count():
        t = n * dt_s
        pos = [point_at(r.route_m, a, pk) for r, a, pk in zip(rovers, arcs, p)]
        for r, xy in zip(rovers, pos):
            res.track[r.rover_id].append((t, float(xy[0]), float(xy[1])))
        for (i, ri), (j, rj) in itertools.combinations(enumerate(rovers), 2):
            gap = float(np.hypot(*(pos[i] - pos[j]))) - ri.half_width_m - rj.half_width_m
            res.min_gap_m = min(res.min_gap_m, gap)
        for r, a, pk in zip(rovers, arcs, p):
            if pk >= a[-1] - 1e-9 and r.rover_id not in res.arrived:
                res.arrived[r.rover_id] = t
        if len(res.arrived) == len(rovers) or t >= t_max_s:
            return res
        if controller is not None and n % call_every == 0:
            rests = [rest_of(r.route_m, a, pk) for r, a, pk in zip(rovers, arcs, p)]
            if route_noise_m > 0:
                rests = [np.vstack([q[:1], q[1:] + rng.uniform(-route_noise_m, route_noise_m, q[1:].shape)])
                         for q in rests]
            plans = [RoverPlan(r.rover_id, (float(xy[0]), float(xy[1])), q, r.half_width_m, r.speed_m_s)
                     for r, q, xy in zip(rovers, rests, pos)]
            t0 = time.perf_counter()
            plan = controller.step(plans, half_width_at)
            res.call_ms.append((time.perf_counter() - t0) * 1e3)
            res.plans.append((t, plan))
            limit = [pk + plan.allowances[r.rover_id].s_allowed_m for r, pk in zip(rovers, p)]
        for k, (r, a) in enumerate(zip(rovers, arcs)):
            if r.rover_id in res.arrived:
                continue
            want = 0.0 if r.is_stopped(t) else r.speed_m_s * dt_s
            free = min(p[k] + want, a[-1])
            new = max(p[k], min(free, limit[k]))
            if free - new > 1e-9:  # held back by the controller
                res.wait_s[r.rover_id] += (free - new) / r.speed_m_s
            p[k] = new
    raise AssertionError("unreachable")
