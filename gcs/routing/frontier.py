"""Routing on incomplete road maps (thesis §4.2.2) and replanning as the map changes.

Order of work in :func:`plan_route`:

1. the drivable set: road pixels of the mapped area where the vehicle fits (unknown pixels
   count as road for the clearance, so a road leaving the map keeps its width at the edge);
2. **connectivity check first**: the start is snapped to the drivable set and its
   8-connected component is labelled; if the goal snaps into that component the plan is
   *exact*;
3. otherwise an **intermediate goal**: the drivable pixel of the start's component on the
   frontier of the mapped area (8-adjacent to an unknown pixel or to the raster edge) that is
   nearest the goal. Dead ends and blocked roads never touch the frontier, so they are
   ignored without being traced; the plan is *approximate*;
4. no frontier pixel in the component: *unreachable*.

:class:`Replanner` keeps the last route and the last drivable raster: when the map grows or
a blockage appears it recomputes the clearance only around the changed pixels, keeps the
remaining route if it is still on road and still heads for the same target, and replans
from the vehicle's position otherwise.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.routing.astar import GridParams, plan_grid
from gcs.routing.collision import segments_free
from gcs.routing.grid import (
    as_road_mask,
    components,
    drivable_mask,
    pixels_within,
    snap_to_road,
    touches_unknown,
)
from gcs.routing.result import PlanResult, PlanStatus
from gcs.routing.rrt import RrtParams, ThesisRrtParams, plan_rrt, plan_thesis_rrt

__all__ = ["PLANNERS", "Replanner", "RouteParams", "Target", "choose_target", "drivable_area", "plan_route"]

PLANNERS = ("rrt", "astar", "thesis-rrt")


@dataclasses.dataclass(frozen=True, kw_only=True)
class RouteParams:
    """Knobs of :func:`plan_route`.

    Attributes
    ----------
    planner : str
        ``"rrt"`` (default), ``"astar"`` (grid optimum, any-angle) or ``"thesis-rrt"``.
    vehicle_width_px : float
        Vehicle width; the drivable set keeps this clearance from non-road pixels.
    snap_px : float
        A start farther than this from a drivable pixel is not on the road.
    goal_snap_px : float
        A goal farther than this from a drivable pixel is not on a mapped road.
    start_slack_px : float
        When the drivable pixel nearest the start lies on a piece of road that leads nowhere (not
        the goal's, no frontier: a sliver of detected road beside an offset prior corridor), the
        start snaps to a piece that does instead, if its nearest pixel is at most this much farther
        (within ``snap_px``; default 0: off). Not much more: a farther road may lie beyond a
        blockage. The daemon sets it from ``Settings.route_start_slack_m``.
    fallback_to_grid : bool
        If the RRT spends its budget on a connected pair, return the grid planner's path
        (``stats['fallback'] = True``) instead of ``unreachable``.
    retarget_px : float
        :class:`Replanner` keeps its route while the target moves less than this.
    switch_gain : float
        :class:`Replanner` switches to a fresh route on a grown map only if it is shorter
        than the kept one by more than this fraction.
    """

    planner: str = "rrt"
    vehicle_width_px: float = 0.0
    snap_px: float = 30.0
    goal_snap_px: float = 10.0
    start_slack_px: float = 0.0
    fallback_to_grid: bool = True
    retarget_px: float = 10.0
    switch_gain: float = 0.05
    rrt: RrtParams = dataclasses.field(default_factory=RrtParams)
    grid: GridParams = dataclasses.field(default_factory=GridParams)
    thesis: ThesisRrtParams = dataclasses.field(default_factory=ThesisRrtParams)

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise ValueError(f"planner must be one of {PLANNERS}, got {self.planner!r}")
        if self.vehicle_width_px < 0 or self.snap_px < 0 or self.start_slack_px < 0:
            raise ValueError("vehicle_width_px, snap_px and start_slack_px must be >= 0")


@dataclasses.dataclass(frozen=True)
class Target:
    """Where a plan should go: ``status`` exact/approximate/unreachable, snapped ``start``/``xy``."""

    status: PlanStatus
    start: tuple[int, int] | None
    xy: tuple[int, int] | None
    reason: str = ""


#: The last few :func:`drivable_area` results, by the content of the masks they were computed from (a
#: daemon plans several rovers' routes, and checks their pushes, on one road snapshot, each in a
#: worker process that receives its own copy: one distance transform of the whole raster per snapshot
#: and width, instead of one per plan and check).
_DRIVABLE_MEMO: list[tuple[Any, ...]] = []
_DRIVABLE_MEMO_SIZE = 4
_DRIVABLE_LOCK = threading.Lock()


def _digest(mask: npt.NDArray[np.bool_] | None) -> bytes | None:
    import hashlib

    if mask is None:
        return None
    m = np.ascontiguousarray(mask, dtype=bool)
    return hashlib.blake2b(np.packbits(m).tobytes(), digest_size=16).digest() + repr(m.shape).encode()


def drivable_area(
    road: npt.NDArray[np.bool_], known: npt.NDArray[np.bool_] | None, vehicle_width_px: float
) -> npt.NDArray[np.bool_]:
    """Known road pixels where the vehicle fits (unknown pixels count as road for clearance).

    Remembered for masks of the same content and the same width; the result is read-only."""
    key = (_digest(road), _digest(known), float(vehicle_width_px))
    with _DRIVABLE_LOCK:
        for k, out in _DRIVABLE_MEMO:
            if k == key:
                return out
    out = _drivable_area(road, known, vehicle_width_px)
    out.flags.writeable = False
    with _DRIVABLE_LOCK:
        _DRIVABLE_MEMO.insert(0, (key, out))
        del _DRIVABLE_MEMO[_DRIVABLE_MEMO_SIZE:]
    return out


def _drivable_area(
    road: npt.NDArray[np.bool_], known: npt.NDArray[np.bool_] | None, vehicle_width_px: float
) -> npt.NDArray[np.bool_]:
    road = as_road_mask(road, name="road")
    if known is None:
        return drivable_mask(road, vehicle_width_px)
    known = as_road_mask(known, name="known")
    if known.shape != road.shape:
        raise ValueError(f"known mask shape {known.shape} differs from road mask shape {road.shape}")
    return drivable_mask(road | ~known, vehicle_width_px) & road & known


def choose_target(
    drivable: npt.NDArray[np.bool_],
    start: tuple[float, float],
    goal: tuple[float, float],
    *,
    known: npt.NDArray[np.bool_] | None = None,
    snap_px: float = 30.0,
    goal_snap_px: float = 10.0,
    start_slack_px: float = 0.0,
    labels: npt.NDArray[np.int32] | None = None,
) -> Target:
    """Connectivity check, then the exact or intermediate goal (see the module docstring).

    The start snaps to the nearest drivable pixel within ``snap_px``; the goal, if it lies
    in the mapped area, to the nearest drivable pixel within ``goal_snap_px`` (of any
    component: the goal's own road). The plan is exact only when that pixel is in the
    start's component. Should the start's component lead nowhere (not the goal's, no
    frontier), the nearest pixel of one that does, at most ``start_slack_px`` farther than the
    nearest drivable pixel, is the start instead (the goal's component before a frontier one).
    """
    s = snap_to_road(drivable, start, max_px=snap_px)
    if s is None:
        return Target(PlanStatus.UNREACHABLE, None, None,
                      f"start ({start[0]:.1f}, {start[1]:.1f}) is not within {snap_px:g} px of a drivable road pixel")
    labels = components(drivable) if labels is None else labels
    h, w = drivable.shape
    gi = (round(goal[0]), round(goal[1]))
    goal_known = 0 <= gi[0] < w and 0 <= gi[1] < h and (known is None or bool(known[gi[1], gi[0]]))
    g = snap_to_road(drivable, goal, max_px=goal_snap_px) if goal_known else None
    goal_comp = int(labels[g[1], g[0]]) if g is not None else -1
    comp = int(labels[s[1], s[0]])
    if comp == goal_comp:
        return Target(PlanStatus.EXACT, s, g)
    edge = touches_unknown(drivable, known)
    target = _frontier_target(s, comp, goal, edge, labels)
    if target is not None:
        return target
    others = _starts_nearby(drivable, labels, start, s, min(snap_px, math.dist(s, start) + start_slack_px))
    for start_px, c in others:  # the rover stands beside a piece of road that leads nowhere
        if c == goal_comp:
            return Target(PlanStatus.EXACT, start_px, g)
    for start_px, c in others:
        target = _frontier_target(start_px, c, goal, edge, labels)
        if target is not None:
            return target
    return Target(PlanStatus.UNREACHABLE, s, None,
                  "goal is not connected to the start and no road from the start leaves the mapped area")


def _frontier_target(s: tuple[int, int], comp: int, goal: tuple[float, float], edge: npt.NDArray[np.bool_],
                     labels: npt.NDArray[np.int32]) -> Target | None:
    """The intermediate goal from start pixel ``s``: the frontier pixel of ``comp`` nearest the goal (None: none)."""
    ys, xs = np.nonzero(edge & (labels == comp))
    if len(xs) == 0:
        return None
    i = int(np.argmin((xs - goal[0]) ** 2 + (ys - goal[1]) ** 2))
    return Target(PlanStatus.APPROXIMATE, s, (int(xs[i]), int(ys[i])), "intermediate goal on the map frontier")


def _starts_nearby(drivable: npt.NDArray[np.bool_], labels: npt.NDArray[np.int32], start: tuple[float, float],
                   nearest: tuple[int, int], max_px: float) -> list[tuple[tuple[int, int], int]]:
    """The other components with a pixel within ``max_px`` of ``start``: (their nearest pixel, label), nearest first."""
    xs, ys, d2 = pixels_within(drivable, start, max_px)
    order = np.argsort(d2, kind="stable")
    lab = labels[ys[order], xs[order]]
    comps, first = np.unique(lab, return_index=True)  # each component's nearest pixel
    skip = int(labels[nearest[1], nearest[0]])
    return [((int(xs[order[i]]), int(ys[order[i]])), int(c)) for c, i in sorted(zip(comps, first), key=lambda t: t[1])
            if int(c) != skip]


def _plan(drivable, s, t, status: PlanStatus, params: RouteParams, rng) -> PlanResult:
    if params.planner == "astar":
        return plan_grid(drivable, s, t, params=params.grid, status=status)
    if params.planner == "thesis-rrt":
        res = plan_thesis_rrt(drivable, s, t, params=params.thesis, rng=rng)
    else:
        res = plan_rrt(drivable, s, t, params=params.rrt, rng=rng)
    if not res.ok and params.fallback_to_grid:
        grid = plan_grid(drivable, s, t, params=params.grid, status=status)
        return grid.with_(planner=res.planner, stats={**grid.stats, "fallback": True, "rrt": res.stats})
    return res.with_(status=status) if res.ok else res


def plan_route(
    road: npt.ArrayLike,
    start: tuple[float, float],
    goal: tuple[float, float],
    *,
    known: npt.ArrayLike | None = None,
    params: RouteParams = RouteParams(),
    rng: np.random.Generator | int | None = None,
    drivable: npt.NDArray[np.bool_] | None = None,
) -> PlanResult:
    """Plan from ``start`` to ``goal`` (pixels ``(x, y)``; the goal may be off the raster).

    Parameters
    ----------
    road : array_like of bool, shape (H, W)
        Detected road pixels.
    known : array_like of bool, optional
        The mapped area (``None``: the whole raster; beyond its edge is unknown).
    params : RouteParams
    rng : numpy Generator or seed
    drivable : ndarray, optional
        Precomputed :func:`drivable_area` (the :class:`Replanner` passes it).

    Returns
    -------
    PlanResult
        ``exact`` (ends at the goal), ``approximate`` (ends at the intermediate goal
        ``result.goal``) or ``unreachable`` (``stats['reason']``).
    """
    road_m = as_road_mask(road, name="road")
    known_m = None if known is None else as_road_mask(known, name="known")
    if drivable is None:
        drivable = drivable_area(road_m, known_m, params.vehicle_width_px)
    tgt = choose_target(drivable, start, goal, known=known_m, snap_px=params.snap_px,
                        goal_snap_px=params.goal_snap_px, start_slack_px=params.start_slack_px)
    if tgt.status is PlanStatus.UNREACHABLE:
        return PlanResult.unreachable(goal=(float(goal[0]), float(goal[1])), planner=params.planner,
                                      reason=tgt.reason)
    res = _plan(drivable, tgt.start, tgt.xy, tgt.status, params, rng)
    extra = {"start_snapped": list(tgt.start), "target_reason": tgt.reason}
    return res.with_(stats={**res.stats, **extra})


def _changed_bbox(a: np.ndarray, b: np.ndarray) -> tuple[int, int, int, int] | None:
    diff = a != b
    rows = np.flatnonzero(diff.any(axis=1))
    if len(rows) == 0:
        return None
    cols = np.flatnonzero(diff.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


class Replanner:
    """Replan a route as the road map grows or blockages appear, reusing unchanged work.

    Parameters
    ----------
    goal : (float, float)
        Final goal in raster pixels (may lie beyond the mapped area).
    params : RouteParams
    rng : numpy Generator or seed
        Shared by all replans (deterministic sequence for a seed).

    Notes
    -----
    The raster size must stay the same between updates (a growing mosaic is rendered onto
    a fixed canvas, or a new :class:`Replanner` is made).
    """

    def __init__(self, goal: tuple[float, float], *, params: RouteParams = RouteParams(),
                 rng: np.random.Generator | int | None = None) -> None:
        self.goal = (float(goal[0]), float(goal[1]))
        self.params = params
        self.rng = np.random.default_rng(rng)
        self.result: PlanResult | None = None
        self._road: np.ndarray | None = None
        self._known: np.ndarray | None = None
        self._drivable: np.ndarray | None = None
        self.last_stats: dict[str, Any] = {}

    def _update_drivable(self, road: np.ndarray, known: np.ndarray) -> float:
        """Recompute the drivable raster only around changed pixels; returns the recomputed fraction."""
        w = self.params.vehicle_width_px
        if self._drivable is None or self._road is None or self._road.shape != road.shape:
            self._drivable = drivable_area(road, known, w)
            return 1.0
        b1 = _changed_bbox(self._road, road)
        b2 = _changed_bbox(self._known, known)
        boxes = [b for b in (b1, b2) if b is not None]
        if not boxes:
            return 0.0
        r0 = min(b[0] for b in boxes); r1 = max(b[1] for b in boxes)
        c0 = min(b[2] for b in boxes); c1 = max(b[3] for b in boxes)
        m = math.ceil(w / 2.0 + 2.0)  # pixels whose clearance can change
        h, wd = road.shape
        i0, i1, j0, j1 = max(0, r0 - m), min(h, r1 + m), max(0, c0 - m), min(wd, c1 + m)
        o0, o1, q0, q1 = max(0, i0 - m), min(h, i1 + m), max(0, j0 - m), min(wd, j1 + m)
        crop = drivable_area(road[o0:o1, q0:q1], known[o0:o1, q0:q1], w)
        # crop edges touching the raster edge are real edges; interior crop edges lie >= m away
        self._drivable = self._drivable.copy()
        self._drivable[i0:i1, j0:j1] = crop[i0 - o0 : i1 - o0, j0 - q0 : j1 - q0]
        return (i1 - i0) * (j1 - j0) / float(h * wd)

    def _remaining(self, drivable: np.ndarray, pos: tuple[float, float]) -> np.ndarray | None:
        """The last route from the vertex after ``pos`` on, prefixed by ``pos``, if still on road."""
        if self.result is None or not self.result.ok or len(self.result.path) < 2:
            return None
        p = self.result.array
        a, b = p[:-1], p[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", np.asarray(pos) - a, ab) / np.maximum((ab * ab).sum(1), 1e-12), 0, 1)
        proj = a + t[:, None] * ab
        k = int(np.argmin(np.hypot(*(proj - np.asarray(pos)).T)))
        s = snap_to_road(drivable, pos, max_px=self.params.snap_px)
        if s is None:
            return None
        rest = np.vstack([np.asarray(s, float)[None], p[k + 1 :]])
        if len(rest) < 2 or not segments_free(drivable, rest[:-1], rest[1:]).all():
            return None
        return rest

    def update(self, road: npt.ArrayLike, position: tuple[float, float], *,
               known: npt.ArrayLike | None = None) -> tuple[PlanResult, bool]:
        """Route from ``position`` on the current map; returns ``(result, changed)``.

        The remaining part of the previous route is kept (``changed`` False) while it is on
        road and heads for the same target. If road was *added* since the last update
        (the map grew or a blockage cleared), a fresh plan is made as well and replaces the
        kept route only if it is shorter by more than ``params.switch_gain``, so a growing
        map does not make the rover switch between routes of the same length.
        ``self.last_stats`` says what was reused.
        """
        road_m = as_road_mask(road, name="road")
        known_m = np.ones_like(road_m) if known is None else as_road_mask(known, name="known")
        grew = self._drivable is not None and self._road is not None and \
            self._road.shape == road_m.shape and bool((road_m & ~self._road).any())
        frac = self._update_drivable(road_m, known_m)
        self._road, self._known = road_m, known_m
        drivable = self._drivable
        known_arg = None if known is None else known_m
        tgt = choose_target(drivable, position, self.goal, known=known_arg,
                            snap_px=self.params.snap_px, goal_snap_px=self.params.goal_snap_px,
                            start_slack_px=self.params.start_slack_px)
        stats = {"drivable_recomputed_frac": frac, "target": tgt.xy, "target_status": tgt.status.value}
        kept = self._kept_route(drivable, position, tgt)
        if kept is not None and not grew:
            return self._keep(kept, stats)
        res = plan_route(road_m, position, self.goal, known=known_arg,
                         params=self.params, rng=self.rng, drivable=drivable)
        if kept is not None and not res.length_px < (1.0 - self.params.switch_gain) * kept.length_px:
            return self._keep(kept, {**stats, "fresh_length_px": res.length_px})
        self.result = res
        self.last_stats = {**stats, "reused": False}
        return res, True

    def _kept_route(self, drivable: np.ndarray, position: tuple[float, float], tgt: Target) -> PlanResult | None:
        if self.result is None or not self.result.ok or tgt.xy is None or tgt.status is not self.result.status \
                or math.dist(tgt.xy, self.result.goal) > self.params.retarget_px:
            return None
        rest = self._remaining(drivable, position)
        if rest is None:
            return None
        return PlanResult.from_path(self.result.status, rest, goal=self.result.goal,
                                    planner=self.result.planner, stats={**self.result.stats, "reused": True})

    def _keep(self, kept: PlanResult, stats: dict[str, Any]) -> tuple[PlanResult, bool]:
        self.result = kept
        self.last_stats = {**stats, "reused": True}
        return kept, False
