"""Traveling-wave flight order (thesis §4.1.2) and the lawnmower alternative.

:func:`plan_wave` splits the waypoints into bands by their distance from the
start ("a traveling wave of increasing distance"), then solves a fixed-start
open TSP in each band, the first starting at the start and each next one where
the previous ended, so near roads are imaged first and the rover can leave
early. Unlike the thesis, each band's tour is steered to end near the next band
(``lookahead``: a virtual last node at the distance to the next band), which cuts
the price of banding from ~17 % to ~14-15 % on the benchmark's road points. Beside the banded length it reports the length of one global fixed-start
open tour over the same points (the cost of prioritising).

:func:`plan_lawnmower` flies parallel lanes across the start-goal direction over
the corridor polygon, stepping from the start towards the goal (a "Zamboni"
pattern, good for dense networks); lanes are ``lane_spacing_m`` apart and each
lane runs over the part of the polygon its image strip touches, so everything
inside the polygon is imaged.

Examples
--------
>>> import numpy as np
>>> pts = np.array([[10, 0], [15, 0], [30, 0], [35, 0]], float)
>>> plan = plan_wave(pts, np.zeros(2), bands=2, solver="numpy")
>>> plan.order.tolist(), plan.band_of.tolist(), round(plan.length_m, 1)
([0, 1, 2, 3], [0, 0, 1, 1], 35.0)
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
import numpy.typing as npt

from gcs.survey.tsp import TspParams, distance_matrix, open_tour

__all__ = [
    "LawnmowerPlan",
    "WavePlan",
    "band_edges",
    "band_lengths",
    "open_tour_length_ratio",
    "path_length",
    "plan_lawnmower",
    "plan_wave",
]

logger = logging.getLogger(__name__)


def path_length(xy_m: npt.ArrayLike) -> float:
    """Length of a polyline."""
    p = np.asarray(xy_m, float)
    return float(np.hypot(*np.diff(p, axis=0).T).sum()) if len(p) > 1 else 0.0


@dataclasses.dataclass(frozen=True, eq=False)
class WavePlan:
    """A banded flight order over waypoints.

    Attributes
    ----------
    order : (N,) int array
        Waypoint indices in flight order.
    band_of : (N,) int array
        Band of each waypoint in flight order (non-decreasing).
    edges_m : (B+1,) array
        Band limits (distance from the start).
    path_xy_m : (N+1, 2) array
        Start then the waypoints in order.
    length_m : float
        Flight length from the start through all waypoints.
    band_lengths_m : tuple of float
        Length flown inside each non-empty band (including the leg into it).
    global_tour_m : float
        Length of one fixed-start open tour over the same waypoints (NaN if not computed).
    solver : str
    global_path_xy_m : (N+1, 2) array or None
        That tour (start first).
    """

    order: npt.NDArray[np.int64]
    band_of: npt.NDArray[np.int64]
    edges_m: npt.NDArray[np.float64]
    path_xy_m: npt.NDArray[np.float64]
    length_m: float
    band_lengths_m: tuple[float, ...]
    global_tour_m: float
    solver: str
    global_path_xy_m: npt.NDArray[np.float64] | None = None

    @property
    def n_bands(self) -> int:
        """Number of non-empty bands."""
        return len(self.band_lengths_m)


def band_edges(
    dist_m: npt.ArrayLike, *, bands: int | None = 8, band_width_m: float | None = None
) -> npt.NDArray[np.float64]:
    """Band limits from 0 to the farthest distance: ``bands`` equal bands or bands ``band_width_m`` wide.

    Examples
    --------
    >>> band_edges([0, 50, 100], bands=4).tolist()
    [0.0, 25.0, 50.0, 75.0, 100.0]
    >>> band_edges([0, 50, 100], band_width_m=40).tolist()
    [0.0, 40.0, 80.0, 120.0]
    """
    d = np.asarray(dist_m, float)
    far = float(d.max()) if d.size else 0.0
    if band_width_m is not None:
        if not band_width_m > 0:
            raise ValueError(f"band_width_m must be > 0, got {band_width_m}")
        n = max(1, int(np.ceil(far / band_width_m - 1e-12)))
        return np.arange(n + 1) * float(band_width_m)
    if bands is None or bands < 1:
        raise ValueError(f"bands must be >= 1, got {bands}")
    return np.linspace(0.0, max(far, 1e-9), int(bands) + 1)


def _band_index(dist: npt.NDArray[np.float64], edges: npt.NDArray[np.float64]) -> npt.NDArray[np.int64]:
    return np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, len(edges) - 2).astype(np.int64)


def plan_wave(
    points_xy_m: npt.ArrayLike,
    start_xy_m: npt.ArrayLike,
    *,
    bands: int | None = 8,
    band_width_m: float | None = None,
    solver: str = "elkai",
    tsp: TspParams = TspParams(),
    global_tour: bool = True,
    lookahead: bool = True,
) -> WavePlan:
    """Order waypoints as a traveling wave of fixed-start open tours, one per distance band.

    Parameters
    ----------
    points_xy_m : (N, 2) array_like
        Waypoints (metres).
    start_xy_m : (2,) array_like
        Where the flight starts (the first band's fixed start).
    bands, band_width_m
        ``bands`` equal-width bands, or bands of ``band_width_m`` (takes precedence).
    solver : {"elkai", "numpy"}
    tsp : TspParams
    global_tour : bool
        Also solve one tour over all points for comparison (``global_tour_m``).
    lookahead : bool
        End each band's tour near the next band: the tour runs to a virtual last node
        whose distance from a point is its distance to the nearest point of the next
        band (the thesis' bands were solved blind to the transition, §4.1.2). False
        gives the thesis' free-end tours.
    """
    P = np.asarray(points_xy_m, float).reshape(-1, 2)
    start = np.asarray(start_xy_m, float)
    dist = np.hypot(*(P - start).T)
    edges = band_edges(dist, bands=bands, band_width_m=band_width_m)
    band = _band_index(dist, edges)
    order: list[int] = []
    lengths: list[float] = []
    cur = start
    nonempty = [b for b in range(len(edges) - 1) if np.any(band == b)]
    for k, b in enumerate(nonempty):
        members = np.flatnonzero(band == b)
        ahead = P[band == nonempty[k + 1]] if lookahead and k + 1 < len(nonempty) else None
        seq = _open_from(P[members], cur, solver, tsp, ahead=ahead)
        leg = np.vstack((cur, P[members[seq]]))
        lengths.append(path_length(leg))
        order.extend(members[seq].tolist())
        cur = P[members[seq[-1]]]
    o = np.asarray(order, np.int64)
    path = np.vstack((start, P[o])) if o.size else start[None, :]
    glob, gpath = float("nan"), None
    if global_tour and P.shape[0] > 0:
        seq = _open_from(P, start, solver, dataclasses.replace(tsp, max_trials=min(tsp.max_trials or 50, 50)))
        gpath = np.vstack((start, P[seq]))
        glob = path_length(gpath)
    return WavePlan(o, band[o], edges, path, path_length(path), tuple(lengths), glob, solver, gpath)


def band_lengths(path_xy_m: npt.ArrayLike, band_of: npt.ArrayLike) -> tuple[float, ...]:
    """Length flown per band: each leg counts for the band of the waypoint it flies to."""
    p = np.asarray(path_xy_m, float)
    b = np.asarray(band_of, np.int64)
    legs = np.hypot(*np.diff(p, axis=0).T)
    return tuple(float(legs[b == k].sum()) for k in np.unique(b))


def _open_from(
    P: npt.NDArray[np.float64],
    start: npt.NDArray[np.float64],
    solver: str,
    tsp: TspParams,
    *,
    ahead: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.int64]:
    """Open tour over ``P`` from the external point ``start``; indices into ``P``.

    With ``ahead`` (the next band's points) the tour ends at a virtual node at each
    point's distance to the nearest of them, so it finishes close to the next band.
    """
    if P.shape[0] == 1:
        return np.zeros(1, np.int64)
    D = distance_matrix(np.vstack((start, P)))
    if ahead is None or ahead.shape[0] == 0:
        return open_tour(D, start=0, solver=solver, params=tsp)[1:] - 1
    from scipy.spatial import cKDTree

    to_next, _ = cKDTree(ahead).query(np.vstack((start, P)))
    n = D.shape[0]
    A = np.zeros((n + 1, n + 1))
    A[:n, :n] = D
    A[:n, n] = A[n, :n] = to_next
    tour = open_tour(A, start=0, end=n, solver=solver, params=tsp)
    return tour[1:-1] - 1


# ----------------------------------------------------------------------------- lawnmower


@dataclasses.dataclass(frozen=True, eq=False)
class LawnmowerPlan:
    """Lanes across the start-goal direction over a polygon.

    Attributes
    ----------
    path_xy_m : (K, 2) array
        Start, then the lane ends in flight order.
    lanes : tuple of ((2,), (2,)) arrays
        Each lane segment as flown (entry, exit).
    length_m : float
    lane_spacing_m : float
    """

    path_xy_m: npt.NDArray[np.float64]
    lanes: tuple[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]], ...]
    length_m: float
    lane_spacing_m: float


def plan_lawnmower(
    polygon: object,
    start_xy_m: npt.ArrayLike,
    goal_xy_m: npt.ArrayLike,
    *,
    lane_spacing_m: float,
) -> LawnmowerPlan:
    """Boustrophedon lanes perpendicular to start->goal, stepping from the start to the goal.

    Parameters
    ----------
    polygon : shapely Polygon or MultiPolygon (metres)
        The area to image.
    start_xy_m, goal_xy_m : (2,) array_like
    lane_spacing_m : float
        Distance between lanes (the side-overlap spacing); a lane's image strip is
        ``lane_spacing_m`` wide and the lane runs wherever that strip meets the polygon.
    """
    import shapely

    if not lane_spacing_m > 0:
        raise ValueError(f"lane_spacing_m must be > 0, got {lane_spacing_m}")
    start, goal = np.asarray(start_xy_m, float), np.asarray(goal_xy_m, float)
    axis = goal - start
    norm = float(np.hypot(*axis))
    u = axis / norm if norm > 0 else np.array([1.0, 0.0])  # progress direction
    v = np.array([-u[1], u[0]])  # lane direction
    coords = shapely.get_coordinates(shapely.boundary(polygon))
    if coords.size == 0:
        return LawnmowerPlan(start[None, :], (), 0.0, lane_spacing_m)
    s = (coords - start) @ u
    t = (coords - start) @ v
    s0, s1, t0, t1 = s.min(), s.max(), t.min() - 1.0, t.max() + 1.0
    n_lanes = max(1, int(np.ceil((s1 - s0) / lane_spacing_m)))
    lanes: list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]] = []
    half = lane_spacing_m / 2.0
    for k in range(n_lanes):
        c = s0 + half + k * lane_spacing_m
        pieces = _lane_pieces(polygon, start, u, v, c, half, t0, t1)
        if k % 2 == 1:
            pieces = [(b, a) for a, b in reversed(pieces)]
        for a, b in pieces:
            lanes.append((start + c * u + a * v, start + c * u + b * v))
    pts = [start] + [p for lane in lanes for p in lane]
    path = np.asarray(pts)
    return LawnmowerPlan(path, tuple(lanes), path_length(path), lane_spacing_m)


def _lane_pieces(polygon: object, start: npt.NDArray[np.float64], u: npt.NDArray[np.float64],
                 v: npt.NDArray[np.float64], c: float, half: float, t0: float, t1: float) -> list[tuple[float, float]]:
    """Extents along the lane of where the lane's strip ``[c-half, c+half]`` meets the polygon."""
    import shapely

    corners = [start + (c - half) * u + t0 * v, start + (c + half) * u + t0 * v,
               start + (c + half) * u + t1 * v, start + (c - half) * u + t1 * v]
    strip = shapely.Polygon(corners)
    inter = shapely.intersection(strip, polygon)
    if inter.is_empty:
        return []
    parts = list(getattr(inter, "geoms", [inter]))
    spans = []
    for part in parts:
        xy = shapely.get_coordinates(part)
        if xy.size == 0:
            continue
        tt = (xy - start) @ v
        spans.append((float(tt.min()), float(tt.max())))
    spans.sort()
    merged: list[list[float]] = []
    for a, b in spans:
        if merged and a <= merged[-1][1] + half:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    return [(a, b) for a, b in merged]


def open_tour_length_ratio(plan: WavePlan) -> float:
    """Banded length over the global-tour length (thesis: the price of prioritising)."""
    return plan.length_m / plan.global_tour_m if plan.global_tour_m > 0 else float("nan")

