"""The route pushed is the route driven: mission items the rover can drive between without leaving the road.

A real ArduPilot rover drives the straight line from where it is to its current mission item,
then from item to item, and rounds each item by its own rules (docs/routing.md). So what is
checked is not the planner's path but the polyline the rover will drive:
``rover position -> item 1 -> item 2 -> ...``.

* :func:`allowed_area`: the pixels where the rover's centre may be: routable road (passable
  corridors and accepted new tracks) whose distance to anything else is at least half the
  rover's width.
* :func:`route_items`: few items along a planned path (each leg reaching as far along it as it
  can) such that every leg, from the rover's position on, stays in the allowed area *shrunk by the
  corner margin* (room for the rover to round an item inside the corner), the path's own
  vertices kept where needed (dense on curves).
* :func:`check_route`: the guard before every push. Each leg is sampled densely against the
  allowed area; the first leg may start off it (the rover stands on the road's edge) but only comes
  back: it never goes farther from it than it has already come (:func:`comes_back`). The verdict says where and how far a leg leaves the
  road, and which items the rover may round off it (cautions).

Pure numpy/OpenCV on raster pixels ``(x, y)``.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

from gcs.routing.frontier import drivable_area
from gcs.routing.rover_turns import RoverTurnParams, corner_cut_m, corner_out_m
from gcs.routing.smooth import greedy_indices

__all__ = ["GuardVerdict", "allowed_area", "bad_corners", "check_route", "comes_back", "corners", "route_items"]

FloatArr = npt.NDArray[np.float64]


def allowed_area(road: npt.NDArray[np.bool_], known: npt.NDArray[np.bool_] | None,
                 rover_width_px: float) -> npt.NDArray[np.bool_]:
    """Known routable road where a rover of ``rover_width_px`` fits (its centre's admissible set)."""
    return drivable_area(road, known, rover_width_px)


def _shrunk(allowed: npt.NDArray[np.bool_], margin_px: float) -> npt.NDArray[np.bool_]:
    if margin_px <= 0:
        return allowed
    dist = cv2.distanceTransform(allowed.astype(np.uint8), cv2.DIST_L2, 5)
    return dist > margin_px


def corners(q: FloatArr, turns: RoverTurnParams, res_m_px: float) -> list[tuple[int, FloatArr, FloatArr]]:
    """For each interior vertex ``i`` of the driven polyline ``q`` (px): the point the rover may reach
    inside the corner (``corner_cut_m`` along the inner bisector) and outside it (``corner_out_m``)."""
    out = []
    for i in range(1, len(q) - 1):
        u, v = q[i] - q[i - 1], q[i + 1] - q[i]
        nu, nv = float(np.hypot(*u)), float(np.hypot(*v))
        if nu < 1e-9 or nv < 1e-9:
            continue
        u, v = u / nu, v / nv
        turn = math.degrees(math.acos(max(-1.0, min(1.0, float(u @ v)))))
        b = v - u
        nb = float(np.hypot(*b))
        if nb < 1e-9:  # no turn
            continue
        b = b / nb
        out.append((i, q[i] + b * corner_cut_m(turn, turns) / res_m_px, q[i] - b * corner_out_m(turn, turns) / res_m_px))
    return out


def _segment_on(mask: npt.NDArray[np.bool_], a: FloatArr, b: FloatArr) -> bool:
    pts = _samples(a, b, 0.5)
    h, w = mask.shape
    c, r = np.rint(pts[:, 0]).astype(np.int64), np.rint(pts[:, 1]).astype(np.int64)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    return bool(inside.all() and mask[r, c].all())


def bad_corners(q: FloatArr, allowed: npt.NDArray[np.bool_], road: npt.NDArray[np.bool_] | None,
                turns: RoverTurnParams, res_m_px: float) -> list[int]:
    """Interior vertices of ``q`` where the rover, rounding the corner, would leave ``allowed`` on the
    inside or ``road`` (default ``allowed``) on the outside."""
    road = allowed if road is None else road
    return [i for i, inner, outer in corners(q, turns, res_m_px)
            if not (_segment_on(allowed, q[i], inner) and _segment_on(road, q[i], outer))]


def route_items(allowed: npt.NDArray[np.bool_], rover_xy: tuple[float, float] | None, path: npt.ArrayLike,
                *, corner_margin_px: float = 0.0, turns: RoverTurnParams | None = None, res_m_px: float = 1.0,
                road: npt.NDArray[np.bool_] | None = None) -> FloatArr:
    """Item positions for ``path`` (px): few of its vertices (the last kept) whose legs, from the rover's
    position when given, stay on ``allowed`` shrunk by ``corner_margin_px``.

    The rover's own position is not an item (it is where the rover is); the path's first vertex is
    dropped when the rover can drive past it straight to a later one. With ``turns``, an item where
    the rover would round the corner off the road (:func:`bad_corners`) brings back the path's
    vertices on either side of it, so that the turn is taken in smaller steps.
    """
    p = np.asarray(path, float).reshape(-1, 2)
    if rover_xy is not None:
        p = np.vstack([np.asarray(rover_xy, float), p])
    if len(p) <= 2:
        out = p
    else:  # in the path's own window: the distance transform of the whole map is not needed
        pad = int(math.ceil(corner_margin_px)) + 4
        x0, y0 = np.maximum(np.floor(p.min(0)).astype(int) - pad, 0)
        x1, y1 = np.ceil(p.max(0)).astype(int) + pad + 1
        mask = _shrunk(allowed[y0:y1, x0:x1], corner_margin_px)
        if rover_xy is not None:  # the rover may stand off the shrunk area (the verge): its own first leg
            j = _first_leg(p, mask, [x0, y0])
            keep = [0, *(j + k for k in greedy_indices(mask, p[j:] - [x0, y0]))]
        else:
            keep = greedy_indices(mask, p - [x0, y0])
        if turns is not None:
            keep = _densify_corners(p, keep, allowed, road, turns, res_m_px)
        out = p[keep]
    return out[1:] if rover_xy is not None and len(out) > 1 else out


def comes_back(d: npt.ArrayLike, tol_px: float = 1.0) -> bool:
    """The first-leg rule on the distances off the allowed area along a leg (from the rover on): each
    sample at most ``tol_px`` farther off than the nearest the leg has come so far. A rover standing
    beside the allowed area (on the verge, or inside the extension the map drew round a blocked or
    unknown stretch where it stopped) drives back onto it; a leg that came back and then leaves again
    is a chord across the land beside the road. (A bound at the rover's own distance let a rover inside
    such an extension be sent on a 210 m leg that passed 7 m off the road, south of the junction it
    should have turned at: it drove into a wood and stuck there, sweep world 7309.)"""
    d = np.asarray(d, float)
    return bool(len(d) == 0 or np.all(d <= np.minimum.accumulate(d) + tol_px))


def _first_leg(p: FloatArr, window: npt.NDArray[np.bool_], offset, max_look: int = 400) -> int:
    """The farthest vertex of ``p`` (index >= 1) the rover at ``p[0]`` can drive to under the guard's
    first-leg rule (:func:`comes_back`, ending on ``window``'s allowed pixels)."""
    o = np.asarray(offset, float)
    dist = _distance_off(window, math.inf)

    def at(q: FloatArr) -> FloatArr:
        return _lookup(dist, q, math.inf)

    start = p[0] - o
    best = 1
    for j in range(1, min(len(p), max_look + 1)):
        d = at(_samples(start, p[j] - o, 0.5))
        if d[-1] <= 1.0 and comes_back(d):
            best = j
    return best


def _densify_corners(p: FloatArr, keep: list[int], allowed, road, turns, res_m_px, rounds: int = 3) -> list[int]:
    for _ in range(rounds):
        bad = bad_corners(p[keep], allowed, road, turns, res_m_px)
        if not bad:
            break
        more = set(keep)
        for k in bad:
            more.update(range(keep[k - 1], keep[k + 1] + 1))
        new = sorted(more)
        if new == keep:
            break
        keep = new
    return keep


@dataclasses.dataclass(frozen=True)
class GuardVerdict:
    """The guard's answer for a polyline the rover would drive.

    Attributes
    ----------
    ok : bool
    reason : str
        Empty when ok; else which leg leaves the road (how far: ``worst_px``, where: ``at_xy``).
    leg : int
        The first leg that leaves (0: rover -> item 1), -1 when ok.
    worst_px : float
        The farthest a sample lies from the allowed area (px): on the first leg that leaves it, or
        over the whole route when ok.
    at_xy : (float, float) or None
        Where that is.
    cautions : tuple of str
        Items where the rover, rounding the turn as ArduPilot does, may leave the mapped road although
        every leg stays on it (a sharp junction turn or a turn back on a narrow road: placing more
        items cannot soften a turn made at one point). Told, not refused: refusing would hold the
        rover for good where the only way on turns there.
    """

    ok: bool
    reason: str = ""
    leg: int = -1
    worst_px: float = 0.0
    at_xy: tuple[float, float] | None = None
    cautions: tuple[str, ...] = ()


def _distance_off(window: npt.NDArray[np.bool_], far: float) -> npt.NDArray[np.float32]:
    """Per pixel, the distance (px) to the nearest allowed pixel of ``window`` (0 on one), at most ``far``
    (none in the window: ``far``); beyond the window's border no allowed pixel is assumed."""
    dist = cv2.distanceTransform(np.pad(~window, 1, constant_values=True).astype(np.uint8), cv2.DIST_L2, 5)
    return np.minimum(dist[1:-1, 1:-1], far)


def _lookup(dist: npt.NDArray[np.float32], pts: FloatArr, far: float) -> FloatArr:
    """``dist`` at the pixels nearest ``pts`` (``far`` outside it)."""
    h, w = dist.shape
    c, r = np.rint(pts[:, 0]).astype(np.int64), np.rint(pts[:, 1]).astype(np.int64)
    inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
    out = np.full(len(pts), far)
    out[inside] = dist[r[inside], c[inside]]
    return out


def _samples(a: FloatArr, b: FloatArr, step_px: float) -> FloatArr:
    n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / step_px)) + 1)
    return a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]


def check_route(allowed: npt.NDArray[np.bool_], rover_xy: tuple[float, float] | None, items: npt.ArrayLike, *,
                tol_px: float = 1.0, step_px: float = 0.25, max_start_off_px: float = math.inf,
                turns: RoverTurnParams | None = None, res_m_px: float = 1.0,
                road: npt.NDArray[np.bool_] | None = None) -> GuardVerdict:
    """Whether the rover, driving ``rover_xy -> items[0] -> items[1] ...`` in straight legs, stays on
    ``allowed`` (within ``tol_px``, a pixel's rounding). Outside the raster counts as off the road.

    The first leg may begin off ``allowed`` (a rover on the verge, or inside a blocked stretch's
    extension that the map drew round it after it stopped) if the rover is at most
    ``max_start_off_px`` from it; the leg then only comes back to it (:func:`comes_back`).
    With ``turns`` (and the map's metres per pixel), each item is also rounded as the rover rounds it
    (:func:`corners`): inside the corner on ``allowed``, outside it on ``road`` (default ``allowed``);
    one that leaves them is a caution (``GuardVerdict.cautions``), not a refusal."""
    q = np.asarray(items, float).reshape(-1, 2)
    if rover_xy is not None:
        q = np.vstack([np.asarray(rover_xy, float), q])
    if len(q) < 2:
        return GuardVerdict(True)
    # only the window round the route matters (with room for the distance of the rover's start)
    H, W = allowed.shape
    pad = 8 + int(math.ceil(tol_px))
    if turns is not None:  # room for the corners' inside and outside points
        pad += int(math.ceil(max(corner_cut_m(180.0, turns), corner_out_m(180.0, turns)) / res_m_px))
    lo = np.floor(q.min(0)).astype(int) - pad
    hi = np.ceil(q.max(0)).astype(int) + pad + 1
    x0, y0 = max(0, lo[0]), max(0, lo[1])
    x1, y1 = min(W, hi[0]), min(H, hi[1])
    far = float(H + W)
    if x1 <= x0 or y1 <= y0:
        return GuardVerdict(False, "the route lies outside the map", 0, far, (float(q[0, 0]), float(q[0, 1])))
    window = allowed[y0:y1, x0:x1]
    if not window.any():
        return GuardVerdict(False, "no passable road wide enough for the rover along the route", 0, math.inf,
                            (float(q[0, 0]), float(q[0, 1])))
    # beyond the window's own border the distance is not known: outside the raster it is far, else
    # the border pixels' distance (a route is at least ``pad`` px inside its window unless at the raster edge)
    dist = _distance_off(window, far)
    q = q - np.array([x0, y0], float)

    def at(pts: FloatArr) -> FloatArr:
        return _lookup(dist, pts, far)

    start_off = float(at(q[:1])[0]) if rover_xy is not None else 0.0
    if start_off > max_start_off_px:
        at0 = (float(q[0, 0] + x0), float(q[0, 1] + y0))
        return GuardVerdict(False, "the rover stands off passable road", 0, start_off, at0)
    worst, where = 0.0, None
    for leg, (a, b) in enumerate(zip(q[:-1], q[1:])):
        pts = _samples(a, b, step_px)
        d = at(pts)
        first = leg == 0 and rover_xy is not None
        over = d - (np.minimum.accumulate(d) + tol_px if first else tol_px)  # > 0: leaves the road
        k = int(np.argmax(d))
        if d[k] > worst:
            worst, where = float(d[k]), (float(pts[k, 0]), float(pts[k, 1]))
        if over.max() > 0:
            k = int(np.argmax(over))
            item = leg + (0 if rover_xy is not None else 1) + 1
            name = "the leg from the rover to item 1" if leg == 0 and rover_xy is not None else f"the leg to item {item}"
            at = (float(pts[k, 0] + x0), float(pts[k, 1] + y0))
            return GuardVerdict(False, f"{name} leaves passable road", leg, float(d[k]), at)
    cautions: tuple[str, ...] = ()
    if turns is not None:  # what the legs cannot show: how the rover rounds each item
        win_road = None if road is None else road[y0:y1, x0:x1]
        cautions = tuple(f"item {i + (0 if rover_xy is not None else 1)}: a turn the rover may round off the "
                         f"mapped road (a car-like rover cannot turn tighter)"
                         for i in bad_corners(q, window, win_road, turns, res_m_px))
    return GuardVerdict(True, worst_px=worst, at_xy=None if where is None else (where[0] + x0, where[1] + y0),
                        cautions=cautions)
