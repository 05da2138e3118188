"""Traffic control for several rovers on one road map: never head-on on a stretch too narrow for both,
never within ``gap_m`` (3 m) of each other.

Each call is driven by the rovers' live positions and their current routes (re-planned as the map
grows): no timetable is kept, only which rover holds which zone (:class:`TrafficController`).

Model
-----
* **Zones** (:func:`gcs.routing.traffic_geom.pair_zones`): the pieces of two rovers' routes that come
  within ``clear = gap_m + both half-widths + margin_m`` of each other (centre distances between
  samples every ``step_m``). Each is classed ``head-on``, ``crossing`` or ``follow`` by the routes'
  directions there, and ``narrow`` when the road's free width there (``2 * half_width_at``) is less
  than both rovers' widths + ``gap_m``. Routes on a wide road that stay ``clear`` apart laterally
  have no zone: they pass without waiting.
* **Reservation**: a zone is held by one rover at a time: the one already inside it (standing within
  ``clear`` of the other's route: it is on the other's way), both inside: the one nearer the zone's
  end, else the one reaching it first at its speed (within ``tie_s``: the caller's order). A zone
  seen in the previous calls (same pair, within ``match_m`` of its samples) keeps its holder
  (hysteresis) unless exactly one rover is inside it now.
* **Hold points**: the other rover stops on its own route before the zone, at the farthest sample at
  least ``clear + stop_m`` from the holder's remaining route up to the zone's end (never on the way
  the holder drives while it waits; a rover waiting at the exit of a one-lane stretch would block
  it). Not from its *whole* route: two routes meeting twice in opposite orders, and 4.5-5.5 m apart
  in between (two lanes: no zone, but no hold point either), then deadlocked, each rover waiting
  before its first zone for the other.
  A waiter never stops inside a zone the holder holds (its cut for that zone comes first), so where
  it waits lies on the holder's later route only inside a zone it holds itself, which the holder
  then waits for. A waiter already nearer than ``clear + stop_m``, but not inside, holds where it
  stands (it is off the holder's way). In a ``follow`` zone the point moves with the leader (whose
  remaining route starts where it is), ``clear + stop_m`` behind it; a follower nearer than that
  already is only kept from closing in. A waiter *inside* the zone has no place to wait before it:
  the zone is then its own, unless the holder is inside too (both on a one-lane stretch, facing
  each other): it stops where it is with status ``NO_HOLD`` and the caller re-plans one of them.
* **Distances to rovers**: every rover also stops before coming within ``clear`` of another rover's
  current position (the follower's hold point moves with the leader; nobody drives into a rover
  stopped on its way).
* **Deadlocks**: rovers each held for good by the next in a cycle (a rover standing in its way, no
  place to wait, or already standing at its hold point) are untied where possible: a zone one of
  them waits at, whose holder (the next) is not inside it, goes to the waiter (the first such in the
  caller's order), and the call is worked out again (``TrafficPlan.broken``); cycles left (everyone
  inside: a face-off on a one-lane stretch) are ``TrafficPlan.deadlocks``.
* **Release**: routes are remaining routes, so a zone is gone once the holder's remaining route is
  ``clear`` from the waiter's (the holder's body ``gap_m + margin_m`` off the waiter's way); the next
  call lets the waiter go. Reservations whose zone is not seen for ``forget_calls`` calls are dropped.

API
---
``TrafficController(params).step(plans, half_width_at) -> TrafficPlan``; ``plans`` is a sequence
of :class:`RoverPlan` (position, route from it to the goal, half-width, speed), ``half_width_at`` a
callable ``(M, 2) metres -> (M,)`` free half-widths (:func:`gcs.routing.traffic_geom.raster_half_width`:
the routing raster's distance transform) or None. ``TrafficPlan.allowances[rover_id]`` says how far
the rover may go now (``s_allowed_m``, the route ``prefix_m`` to push, ending at the hold point) and
why (``waits``: which rover it yields to, at which zone). Only :class:`TrafficController` has state (the
reservations); the geometry is pure (:mod:`gcs.routing.traffic_geom`).
"""

from __future__ import annotations

import dataclasses
import enum
import logging
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcs.routing.traffic_geom import (HalfWidthFn, Samples, Zone, ZoneKind, hold_point, pair_zones, position_cut,
                                      route_prefix, sample_route)

__all__ = ["Allowance", "RoverPlan", "TrafficController", "TrafficParams", "TrafficPlan", "TrafficStatus", "Wait",
           "ZoneKind"]

logger = logging.getLogger(__name__)

FloatArr = npt.NDArray[np.float64]


@dataclasses.dataclass(frozen=True)
class TrafficParams:
    """Tuning of :class:`TrafficController` (metres, seconds).

    Attributes
    ----------
    gap_m : float
        The least distance between two rovers' bodies (issue 22: 3 m).
    margin_m : float
        Added to every zone's distance (sampling, the rover stopping a little late); >= ``step_m / 2``.
    stop_m : float
        How much farther than a zone's distance a hold point keeps from the holder's route.
    step_m : float
        Route sampling step.
    tie_s : float
        Arrival times closer than this are a tie, decided by the caller's order of the rovers.
    match_m : float
        A zone within this of a zone of the same pair in the previous calls is that zone.
    forget_calls : int
        Calls a reservation is kept while its zone is not seen.
    """

    gap_m: float = 3.0
    margin_m: float = 0.5
    stop_m: float = 1.0
    step_m: float = 0.5
    tie_s: float = 0.5
    match_m: float = 2.0
    forget_calls: int = 3

    def __post_init__(self) -> None:
        if self.step_m <= 0 or self.gap_m < 0 or self.margin_m < 0 or self.stop_m < 0:
            raise ValueError(f"TrafficParams: step_m must be > 0 and gap_m, margin_m, stop_m >= 0, got {self}")


@dataclasses.dataclass(frozen=True, eq=False)
class RoverPlan:
    """One rover as the controller sees it: where it is and where its route goes.

    Attributes
    ----------
    rover_id : str
    xy_m : (float, float)
        Its live position in the routes' local frame.
    route_m : (N, 2) array
        Its planned route from (about) its position to its goal; the position is prepended when the
        route does not start there.
    half_width_m : float
        Half the rover's width.
    speed_m_s : float
        Its cruise speed (to say who reaches a zone first).
    """

    rover_id: str
    xy_m: tuple[float, float]
    route_m: npt.ArrayLike
    half_width_m: float = 0.5
    speed_m_s: float = 2.0


class TrafficStatus(str, enum.Enum):
    """What a rover may do now."""

    GO = "go"  # its whole route
    HOLD = "hold"  # up to a hold point
    NO_HOLD = "no-hold"  # it must wait for a zone but has no place to: it stops where it is


@dataclasses.dataclass(frozen=True)
class Wait:
    """One reason a rover stops short of its goal.

    Attributes
    ----------
    other : str
        The rover it yields to.
    kind : str
        The zone's kind (``head-on``, ``crossing``, ``follow``) or ``rover`` (keeping clear of where
        ``other`` stands).
    s_hold_m : float
        Where along its route this reason stops it.
    reason : str
    """

    other: str
    kind: str
    s_hold_m: float
    reason: str


@dataclasses.dataclass(frozen=True, eq=False)
class Allowance:
    """How far one rover may go now.

    Attributes
    ----------
    rover_id : str
    status : TrafficStatus
    s_allowed_m : float
        Arc length along its route (from its position) it may drive.
    route_len_m : float
    prefix_m : (K, 2) float array
        Its route from its position to the hold point (the route itself when ``GO``).
    waits : tuple of Wait
        Every reason it stops short, the binding one (smallest ``s_hold_m``) first.
    """

    rover_id: str
    status: TrafficStatus
    s_allowed_m: float
    route_len_m: float
    prefix_m: FloatArr
    waits: tuple[Wait, ...] = ()

    @property
    def hold_xy_m(self) -> tuple[float, float]:
        """Where the allowed prefix ends."""
        return float(self.prefix_m[-1, 0]), float(self.prefix_m[-1, 1])

    @property
    def yields_to(self) -> tuple[str, ...]:
        """The rovers it waits for, binding one first."""
        return tuple(dict.fromkeys(w.other for w in self.waits))


@dataclasses.dataclass(frozen=True, eq=False)
class TrafficPlan:
    """One call's answer.

    Attributes
    ----------
    allowances : dict of str to Allowance
    zones : tuple of Zone
    holders : tuple of str
        The rover holding each zone.
    deadlocks : tuple of tuple of str
        Cycles of rovers each held for good by the next (:func:`_deadlocks`) left after breaking.
    broken : tuple of tuple of str
        Cycles broken in this call: a zone in it whose holder was not inside it went to the rover
        waiting for it (the first such in the caller's order).
    """

    allowances: dict[str, Allowance]
    zones: tuple[Zone, ...]
    holders: tuple[str, ...]
    deadlocks: tuple[tuple[str, ...], ...] = ()
    broken: tuple[tuple[str, ...], ...] = ()


class _Cut(NamedTuple):
    k: int  # the sample the rover may reach
    wait: Wait
    no_hold: bool
    zone: int  # the zone's number, -1 for keeping clear of a rover


def _breaker(cycles: tuple[tuple[str, ...], ...], zones: list[Zone], holders: list[str],
             cuts: dict[str, list[_Cut]], allowances: dict[str, Allowance], order: dict[str, int]) -> int | None:
    """The zone whose holder to change to break the first cycle that can be broken: one a rover of the
    cycle waits at now, held by the next rover of the cycle, who is not inside it (the waiter first in
    the caller's order); None when none can be."""
    for cyc in cycles:
        nxt = dict(zip(cyc, cyc[1:] + cyc[:1]))
        flips = [(order[w], c.zone) for w in cyc for c in cuts[w]
                 if c.zone >= 0 and holders[c.zone] == nxt[w] and not zones[c.zone].inside(nxt[w])
                 and c.wait.s_hold_m <= allowances[w].s_allowed_m + 1e-9]
        if flips:
            return min(flips)[1]
    return None


@dataclasses.dataclass
class _Reservation:
    pair: tuple[str, str]
    tree: cKDTree
    holder: str
    unseen: int = 0


def _eta_s(zone: Zone, rover: str, speed_m_s: float) -> float:
    return zone.start_m(rover) / speed_m_s if speed_m_s > 0 else float("inf")


def _left_in_zone(zone: Zone, rover: str) -> float:
    return (zone.s_a if rover == zone.a else zone.s_b)[1]


def _first_holder(zone: Zone, plans: dict[str, RoverPlan], order: dict[str, int], tie_s: float) -> str:
    """Who holds a zone seen for the first time (none of it decided yet)."""
    a, b = zone.a, zone.b
    if zone.inside(a) and zone.inside(b):
        key = {r: _left_in_zone(zone, r) for r in (a, b)}
    else:
        key = {r: (0.0 if zone.inside(r) else _eta_s(zone, r, plans[r].speed_m_s)) for r in (a, b)}
    if abs(key[a] - key[b]) <= (0.0 if zone.inside(a) and zone.inside(b) else tie_s):
        return min((a, b), key=order.__getitem__)
    return min((a, b), key=key.__getitem__)


def _cycles(edges: dict[str, set[str]]) -> tuple[tuple[str, ...], ...]:
    """Elementary cycles found by a depth-first walk (each once, from its smallest rover id)."""
    found: set[tuple[str, ...]] = set()

    def walk(path: list[str]) -> None:
        for nxt in sorted(edges.get(path[-1], ())):
            if nxt == path[0]:
                found.add(tuple(path))
            elif nxt not in path and nxt > path[0]:
                walk([*path, nxt])

    for r in sorted(edges):
        walk([r])
    return tuple(sorted(found))


def _deadlocks(allowances: dict[str, Allowance], step_m: float) -> tuple[tuple[str, ...], ...]:
    """Cycles of rovers each held by the next for good: its binding wait is on a rover standing in its
    way, or it has no place to wait, or it already stands at its hold point. (A cycle of zone waits
    ahead is not one yet: each is released when the other has passed its zone.)"""
    edges: dict[str, set[str]] = {}
    for r, a in allowances.items():
        stuck = a.status == TrafficStatus.NO_HOLD or a.s_allowed_m <= step_m
        edges[r] = {w.other for w in a.waits if w.s_hold_m <= a.s_allowed_m + step_m and (stuck or w.kind == "rover")}
    return _cycles(edges)


class TrafficController:
    """Reservations of conflict zones between rovers, kept from call to call (the module docstring
    describes the model).

    Parameters
    ----------
    params : TrafficParams

    Examples
    --------
    Two rovers heading for each other on one straight one-lane road: the first one (in the caller's
    order, at equal distances) goes, the other waits before the stretch... which here is everywhere,
    so it has no place to wait:

    >>> ctl = TrafficController()
    >>> a = RoverPlan("a", (0.0, 0.0), [[40.0, 0.0]])
    >>> b = RoverPlan("b", (40.0, 0.0), [[0.0, 0.0]])
    >>> plan = ctl.step([a, b], lambda xy: np.full(len(xy), 1.5))
    >>> [(z.kind.value, z.narrow) for z in plan.zones], plan.holders
    ([('head-on', True)], ('a',))
    >>> plan.allowances["b"].status.value, plan.allowances["b"].s_allowed_m
    ('no-hold', 0.0)
    """

    def __init__(self, params: TrafficParams = TrafficParams()) -> None:
        self.params = params
        self._reservations: list[_Reservation] = []

    def step(self, plans: Sequence[RoverPlan], half_width_at: HalfWidthFn | None = None) -> TrafficPlan:
        """How far each rover may go now (see the module docstring).

        Parameters
        ----------
        plans : sequence of RoverPlan
            Every rover on the map, in priority order for ties; ids unique.
        half_width_at : callable, optional
            ``(M, 2)`` metres -> ``(M,)`` free half-width of the road there (m).

        Returns
        -------
        TrafficPlan

        Raises
        ------
        ValueError
            Duplicate rover ids.
        """
        by_id = {p.rover_id: p for p in plans}
        if len(by_id) != len(plans):
            raise ValueError("plans: rover ids must be unique")
        order = {p.rover_id: k for k, p in enumerate(plans)}
        prm = self.params
        samples = {p.rover_id: sample_route(p.xy_m, p.route_m, prm.step_m) for p in plans}
        zones = [z for i, p in enumerate(plans) for q in plans[i + 1:]
                 for z in pair_zones(p.rover_id, samples[p.rover_id], p.half_width_m, q.rover_id,
                                     samples[q.rover_id], q.half_width_m, gap_m=prm.gap_m, margin_m=prm.margin_m,
                                     half_width_at=half_width_at)]
        holders, matched = self._holders(zones, by_id, order)
        broken: list[tuple[str, ...]] = []
        while True:
            cuts: dict[str, list[_Cut]] = {r: [] for r in by_id}
            for k, (z, h) in enumerate(zip(zones, holders)):
                self._wait_at(k, z, h, samples, cuts)
            self._rover_cuts(plans, samples, cuts)
            allowances = {r: self._allowance(r, samples[r], cuts[r]) for r in by_id}
            cycles = _deadlocks(allowances, prm.step_m)
            flip = _breaker(cycles, zones, holders, cuts, allowances, order)
            if flip is None or len(broken) >= len(zones):
                break
            broken.append(next(c for c in cycles if holders[flip] in c))
            logger.info("traffic: deadlock %s: the %s zone of %s and %s goes to %s", broken[-1], zones[flip].kind.value,
                        zones[flip].a, zones[flip].b, zones[flip].other(holders[flip]))
            holders[flip] = zones[flip].other(holders[flip])
        self._remember(zones, holders, matched)
        return TrafficPlan(allowances, tuple(zones), tuple(holders), cycles, tuple(broken))

    # ------------------------------------------------------------------ reservations
    def _holders(self, zones: list[Zone], plans: dict[str, RoverPlan],
                 order: dict[str, int]) -> tuple[list[str], set[int]]:
        """Each zone's holder, and the reservations (``id``) that matched a zone."""
        out, matched = [], set()
        for z in zones:
            inside = [r for r in (z.a, z.b) if z.inside(r)]
            stored = self._match(z)
            if stored is not None:
                matched.add(id(stored))
            if len(inside) == 1:
                out.append(inside[0])
            elif stored is not None:
                out.append(stored.holder)
            else:
                out.append(_first_holder(z, plans, order, self.params.tie_s))
        return out, matched

    def _match(self, zone: Zone) -> _Reservation | None:
        for res in self._reservations:
            if res.pair == (zone.a, zone.b):
                d, _ = res.tree.query(zone.xy_m, distance_upper_bound=self.params.match_m)
                if np.isfinite(d).any():
                    return res
        return None

    def _remember(self, zones: list[Zone], holders: list[str], matched: set[int]) -> None:
        kept = []
        for res in self._reservations:
            if id(res) not in matched:
                res.unseen += 1
                if res.unseen < self.params.forget_calls:
                    kept.append(res)
        self._reservations = [_Reservation((z.a, z.b), cKDTree(z.xy_m), h) for z, h in zip(zones, holders)] + kept

    # ------------------------------------------------------------------ cuts
    def _wait_at(self, k_zone: int, z: Zone, holder: str, samples: dict[str, Samples],
                 cuts: dict[str, list[_Cut]]) -> None:
        """Put the waiter's hold point for zone ``z`` (number ``k_zone``) into ``cuts``."""
        waiter = z.other(holder)
        where = f"{z.kind.value} zone at {z.start_m(waiter):.1f} m" + (" (one lane)" if z.narrow else "")
        k = hold_point(samples[waiter], _start(z, waiter), samples[holder], z.clear_m + self.params.stop_m,
                       other_end=(z.ia if holder == z.a else z.ib)[1])
        if k is None and not z.inside(waiter):
            k = 0  # nearer than clear + stop_m already, but clear of the holder's way: it stays there
        if k is not None:
            s = float(samples[waiter].s_m[k])
            cuts[waiter].append(_Cut(k, Wait(holder, z.kind.value, s, f"waits for {holder} at the {where}"),
                                     False, k_zone))
        elif z.kind != ZoneKind.FOLLOW:  # (close behind the leader, the distance to rovers keeps it back)
            cuts[waiter].append(_Cut(0, Wait(holder, z.kind.value, 0.0, f"no place to wait for {holder} before the "
                                             f"{where}: stopped"), True, k_zone))

    def _rover_cuts(self, plans: Sequence[RoverPlan], samples: dict[str, Samples],
                    cuts: dict[str, list[_Cut]]) -> None:
        prm = self.params
        for p in plans:
            w = samples[p.rover_id]
            for q in plans:
                if q is p:
                    continue
                clear = prm.gap_m + p.half_width_m + q.half_width_m + prm.margin_m
                k = position_cut(w, samples[q.rover_id].xy_m[0], clear)
                if k < len(w.s_m) - 1:
                    s = float(w.s_m[k])
                    cuts[p.rover_id].append(_Cut(k, Wait(q.rover_id, "rover", s, f"keeps {clear:.1f} m from where "
                                                         f"{q.rover_id} stands"), False, -1))

    def _allowance(self, rover: str, w: Samples, cuts: list[_Cut]) -> Allowance:
        ordered = sorted(cuts, key=lambda c: c.k)
        k = ordered[0].k if ordered else len(w.s_m) - 1
        status = (TrafficStatus.NO_HOLD if any(c.no_hold for c in cuts) else
                  TrafficStatus.HOLD if k < len(w.s_m) - 1 else TrafficStatus.GO)
        return Allowance(rover, status, float(w.s_m[k]), w.length_m, route_prefix(w, k),
                         tuple(c.wait for c in ordered))


def _start(z: Zone, rover: str) -> int:
    return (z.ia if rover == z.a else z.ib)[0]
