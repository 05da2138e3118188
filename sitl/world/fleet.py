"""Starts, goals and homes for a fleet: more rovers, each with its own detour, and a home per copter.

The first rover is the world's suggested ``rover_start``/``rover_goal``
(:func:`sitl.world.route.choose_rover_route`) and the first copter's home is the world's
``home`` (its centre); this module adds the others. It draws from its own random stream
(``fleet_rng(seed)``), so a world with more vehicles is the same world, pixel for pixel.

* :func:`choose_more_rovers`: start/goal intersections whose prior shortest route crosses a
  blockage (the passable route is a verified detour: longer on the road graph and on the
  1 m road rasters, as for the first rover); each start is at least ``min_gap_m`` from every
  other rover's start and goal, and no two rovers share a goal.
* :func:`choose_homes`: take-off points on open ground that a rover can reach: on a passable
  road of the main (largest) connected road network, with no obstacle (:mod:`sitl.world.obstacles`)
  within ``clear_m``, ``edge_m`` inside the world, and at least ``spacing_m`` from every other home.
"""

from __future__ import annotations

import dataclasses
import logging
import math

import cv2
import numpy as np
import numpy.typing as npt
from scipy.sparse.csgraph import dijkstra

from sitl.world.roads import Blockage, RoadNetwork
from sitl.world.route import PairStats, RoverRoute, grid_graph, pair_stats

__all__ = ["TIERS", "FleetError", "GridRoutes", "HomeParams", "choose_homes", "choose_more_rovers", "fleet_rng"]

logger = logging.getLogger(__name__)

ROVER_STREAM, COPTER_STREAM = 1, 2


class FleetError(ValueError):
    """The world has no room for the fleet asked for (the message says how many fit)."""


def fleet_rng(seed: int, stream: int) -> np.random.Generator:
    """The random stream ``stream`` of the fleet for world ``seed`` (apart from the world's own)."""
    return np.random.default_rng([int(seed), 22, int(stream)])


class GridRoutes:
    """Shortest 8-connected path lengths over a mask, with its graph built once.

    Parameters
    ----------
    mask : (H, W) bool
        Passable cells.
    cell_m : float
        Cell size in metres.

    Examples
    --------
    >>> m = np.zeros((5, 9), bool); m[2, :] = True
    >>> GridRoutes(m, 1.0).length_m((0, 2), (8, 2))
    8.0
    """

    def __init__(self, mask: npt.NDArray[np.bool_], cell_m: float):
        self.mask = mask
        self.cell_m = float(cell_m)
        self.idx, self.graph = grid_graph(mask)

    def _snap(self, x: int, y: int, r: int = 6) -> int | None:
        h, w = self.mask.shape
        y0, y1, x0, x1 = max(0, y - r), min(h, y + r + 1), max(0, x - r), min(w, x + r + 1)
        ys, xs = np.nonzero(self.mask[y0:y1, x0:x1])
        if len(xs) == 0:
            return None
        k = int(np.argmin((xs + x0 - x) ** 2 + (ys + y0 - y) ** 2))
        return int(self.idx[ys[k] + y0, xs[k] + x0])

    def length_m(self, start_px: tuple[int, int], goal_px: tuple[int, int]) -> float:
        """Path length in metres between two cells (each snapped to the mask within 6 cells); ``inf`` if none."""
        s, g = self._snap(*start_px), self._snap(*goal_px)
        if s is None or g is None:
            return math.inf
        return float(dijkstra(self.graph, directed=False, indices=s)[g]) * self.cell_m


def _far(p: npt.NDArray[np.float64], others: list[npt.NDArray[np.float64]], gap_m: float) -> bool:
    return all(math.dist(p, q) >= gap_m for q in others)


#: Tiers of candidate pairs, tried in turn: the first rover's (a long detour, 15 % + 30 m
#: on the graph, 10 % + 20 m on the rasters), any detour (10 m on both), then any route.
TIERS = ("long_detour", "detour", "any")


def _tier_pairs(st: PairStats, tier: str, want: int, rng: np.random.Generator) -> npt.NDArray[np.intp]:
    """Pair indices of a tier to try: the best shuffled among the top ``max(40, 8 * want)``."""
    finite = np.isfinite(st.dp) & np.isfinite(st.dt)
    if tier == "long_detour":
        key = st.score
    elif tier == "detour":
        key = np.where(finite & (st.dt > st.dp + 10.0) & (st.dp >= 50.0) & ~np.isfinite(st.score),
                       st.dt - st.dp, -np.inf)
    else:
        key = np.where(finite, st.dp, -np.inf)
    order = np.argsort(-key, kind="stable")
    order = order[np.isfinite(key[order])]
    top = order[: max(40, 8 * want)]
    return rng.permutation(top) if tier != "any" else order


def _verified(tier: str, gp: float, gt: float) -> bool:
    if not (math.isfinite(gp) and math.isfinite(gt)):
        return False
    return gt > 1.1 * gp + 20.0 if tier == "long_detour" else gt > gp + 10.0


def choose_more_rovers(
    net: RoadNetwork,
    blocks: list[Blockage],
    truth_lo: npt.NDArray[np.bool_],
    prior_lo: npt.NDArray[np.bool_],
    cell_m: float,
    first: RoverRoute,
    count: int,
    rng: np.random.Generator,
    *,
    min_gap_m: float = 10.0,
) -> list[RoverRoute]:
    """Start/goal pairs for ``count`` rovers beside ``first``, each forced around a blockage.

    Parameters
    ----------
    net, blocks
        The road network and its blockages.
    truth_lo, prior_lo : (H, W) bool
        Passable-road and pre-disaster road masks at ``cell_m`` metres per cell.
    cell_m : float
        Cell size of the masks.
    first : RoverRoute
        The first rover's route (its start and goal are taken).
    count : int
        How many more rovers.
    rng : numpy.random.Generator
        The fleet's stream (:func:`fleet_rng`).
    min_gap_m : float
        Least distance of a start from every other rover's start and goal.

    Returns
    -------
    list of RoverRoute
        ``count`` routes. Pairs are tried by :data:`TIERS`; ``detour`` is True when the prior
        shortest route is blocked (the passable one is longer by 10 m or more on the road graph
        and on the rasters), False only when the world has too few of those left (the rover then
        gets one of the longest remaining prior routes, and a warning is logged).

    Raises
    ------
    FleetError
        When even the last tier leaves a rover without a start and goal.
    """
    if count <= 0:
        return []
    st = pair_stats(net, blocks)
    if st is None:
        raise FleetError(f"no intersections to place {count} more rovers on")
    grids = (GridRoutes(prior_lo, cell_m), GridRoutes(truth_lo, cell_m))
    starts, goals = [np.asarray(first.start_m)], [np.asarray(first.goal_m)]
    out: list[RoverRoute] = []
    for tier in TIERS:
        if tier == "any" and len(out) < count:
            logger.warning("world: only %d of %d more rovers have a verified detour", len(out), count)
        for k in _tier_pairs(st, tier, count, rng):
            if len(out) == count:
                return out
            a, b = st.nodes[st.i[k]], st.nodes[st.j[k]]
            if rng.random() < 0.5:
                a, b = b, a
            s, g = net.nodes_m[a], net.nodes_m[b]
            if not (_far(s, starts + goals, min_gap_m) and _far(g, starts, min_gap_m) and _far(g, goals, 1e-6)):
                continue
            route = _try_pair(net, (a, b), st, int(k), grids, cell_m, tier)
            if route is not None:
                starts.append(s)
                goals.append(g)
                out.append(route)
    if len(out) < count:
        raise FleetError(f"room for {len(out) + 1} rovers only (asked for {count + 1})")
    return out


def _try_pair(net: RoadNetwork, ab: tuple[int, int], st: PairStats, k: int, grids: tuple[GridRoutes, GridRoutes],
              cell_m: float, tier: str) -> RoverRoute | None:
    """The route from node ``a`` to ``b`` (pair ``k``), checked on the rasters; None if the tier wants more."""
    a, b = ab

    def cell(n: int) -> tuple[int, int]:
        p = net.nodes_m[n] / cell_m - 0.5
        return int(round(p[0])), int(round(p[1]))

    gp = grids[0].length_m(cell(a), cell(b))
    gt = grids[1].length_m(cell(a), cell(b))
    detour = _verified(tier, gp, gt) and (tier != "any" or st.dt[k] > st.dp[k] + 10.0)
    if tier != "any" and not detour:
        return None
    return RoverRoute(tuple(net.nodes_m[a]), tuple(net.nodes_m[b]), float(st.dp[k]), float(st.dt[k]),
                      gp, gt, bool(detour))


@dataclasses.dataclass(frozen=True)
class HomeParams:
    """Where a copter may take off.

    Attributes
    ----------
    spacing_m : float
        Least distance between two homes.
    clear_m : float
        No obstacle (building, tree trunk or wood, water, debris) within this radius.
    road_half_m : float
        The point is at least this far inside a passable road (so it is open tarmac).
    edge_m : float
        Least distance from the world's edge.
    """

    spacing_m: float = 40.0
    clear_m: float = 5.0
    road_half_m: float = 1.5
    edge_m: float = 30.0


def _open_cells(truth_lo: npt.NDArray[np.bool_], obst: npt.NDArray[np.uint8] | None, cell_m: float,
                p: HomeParams) -> npt.NDArray[np.bool_]:
    """Cells (``cell_m``) that are open, reachable road: the candidates for a home."""
    road = truth_lo.astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(road, connectivity=8)
    if n <= 1:
        return np.zeros_like(truth_lo)
    main = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    r = max(1, int(math.ceil(p.road_half_m / cell_m)))
    ok = cv2.erode(road, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))) > 0
    ok &= labels == main
    if obst is not None:  # any obstacle in a cell blocks it (INTER_AREA: a fraction > 0)
        blocked = cv2.resize((obst > 0).astype(np.uint8) * 255, truth_lo.shape[::-1],
                             interpolation=cv2.INTER_AREA) > 0
        rc = max(1, int(math.ceil(p.clear_m / cell_m)))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rc + 1, 2 * rc + 1))
        ok &= cv2.dilate(blocked.astype(np.uint8), kernel) == 0
    e = int(math.ceil(p.edge_m / cell_m))
    ok[:e], ok[-e:], ok[:, :e], ok[:, -e:] = False, False, False, False
    return ok


def choose_homes(
    first_m: tuple[float, float],
    count: int,
    truth_lo: npt.NDArray[np.bool_],
    obst: npt.NDArray[np.uint8] | None,
    cell_m: float,
    rng: np.random.Generator,
    params: HomeParams = HomeParams(),
) -> list[tuple[float, float]]:
    """Homes (raster metres, x east, y south) for ``count`` more copters beside the one at ``first_m``.

    Parameters
    ----------
    first_m : (float, float)
        The first copter's home (the world's centre).
    count : int
        How many more homes.
    truth_lo : (H, W) bool
        Passable roads at ``cell_m`` per cell.
    obst : (H', W') uint8 or None
        The obstacle classes (:mod:`sitl.world.obstacles`, finer cells over the same extent).
    cell_m : float
        Cell size of ``truth_lo``.
    rng : numpy.random.Generator
        The fleet's stream (:func:`fleet_rng`).
    params : HomeParams

    Raises
    ------
    FleetError
        When fewer than ``count`` homes fit (the message says how many do).
    """
    if count <= 0:
        return []
    ys, xs = np.nonzero(_open_cells(truth_lo, obst, cell_m, params))
    pts = np.stack([(xs + 0.5) * cell_m, (ys + 0.5) * cell_m], axis=1)
    homes = [np.asarray(first_m, float)]
    for k in rng.permutation(len(pts)):
        if len(homes) == count + 1:
            break
        if _far(pts[k], homes, params.spacing_m):
            homes.append(pts[k])
    if len(homes) < count + 1:
        raise FleetError(f"room for {len(homes)} copter homes only (asked for {count + 1}, "
                         f"{params.spacing_m:g} m apart on open road)")
    return [(float(h[0]), float(h[1])) for h in homes[1:]]
