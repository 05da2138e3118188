"""The route pushed is the route driven: mission items the rover can drive between without leaving the road.

A real ArduPilot rover drives the straight line from where it is to its current mission item,
then from item to item, and rounds each item by its own rules (docs/routing.md). So what is
checked is not the planner's path but the polyline the rover will drive:
``rover position -> item 1 -> item 2 -> ...``.

* :func:`allowed_area`: the pixels where the rover's centre may be: routable road (passable
  corridors and accepted new tracks) whose distance to anything else is at least half the
  rover's width.
* :func:`route_items`: the fewest items along a planned path such that every leg, from the rover's
  position on, stays in the allowed area *shrunk by the corner margin* (room for the rover to round
  an item inside the corner), the path's own vertices kept where needed (dense on curves).
* :func:`check_route`: the guard before every push. Each leg is sampled densely against the
  allowed area; the first leg may start off it (the rover stands on the road's edge) but never goes
  farther from it than the rover already is. The verdict says where and how far a leg leaves the
  road.

Pure numpy/OpenCV on raster pixels ``(x, y)``.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import numpy.typing as npt

from gcs.routing.frontier import drivable_area
from gcs.routing.smooth import thin

__all__ = ["GuardVerdict", "allowed_area", "check_route", "route_items"]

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


def route_items(allowed: npt.NDArray[np.bool_], rover_xy: tuple[float, float] | None, path: npt.ArrayLike,
                *, corner_margin_px: float = 0.0) -> FloatArr:
    """Item positions for ``path`` (px): its fewest vertices (the last kept) whose legs, from the rover's
    position when given, stay on ``allowed`` shrunk by ``corner_margin_px``.

    The rover's own position is not an item (it is where the rover is); the path's first vertex is
    dropped when the rover can drive past it straight to a later one.
    """
    p = np.asarray(path, float).reshape(-1, 2)
    if rover_xy is not None:
        p = np.vstack([np.asarray(rover_xy, float), p])
    mask = _shrunk(allowed, corner_margin_px)
    out = thin(mask, p)
    return out[1:] if rover_xy is not None and len(out) > 1 else out


@dataclasses.dataclass(frozen=True)
class GuardVerdict:
    """The guard's answer for a polyline the rover would drive.

    Attributes
    ----------
    ok : bool
    reason : str
        Empty when ok; else which leg leaves the road, where (px) and how far.
    leg : int
        The first leg that leaves (0: rover -> item 1), -1 when ok.
    worst_px : float
        The farthest a sample lies from the allowed area (px): on the first leg that leaves it, or
        over the whole route when ok.
    at_xy : (float, float) or None
        Where that is.
    """

    ok: bool
    reason: str = ""
    leg: int = -1
    worst_px: float = 0.0
    at_xy: tuple[float, float] | None = None


def _samples(a: FloatArr, b: FloatArr, step_px: float) -> FloatArr:
    n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / step_px)) + 1)
    return a + (b - a) * np.linspace(0.0, 1.0, n)[:, None]


def check_route(allowed: npt.NDArray[np.bool_], rover_xy: tuple[float, float] | None, items: npt.ArrayLike, *,
                tol_px: float = 1.0, step_px: float = 0.25) -> GuardVerdict:
    """Whether the rover, driving ``rover_xy -> items[0] -> items[1] ...`` in straight legs, stays on
    ``allowed`` (within ``tol_px``, a pixel's rounding). Outside the raster counts as off the road."""
    q = np.asarray(items, float).reshape(-1, 2)
    if rover_xy is not None:
        q = np.vstack([np.asarray(rover_xy, float), q])
    if len(q) < 2:
        return GuardVerdict(True)
    h, w = allowed.shape
    far = float(h + w)
    dist = cv2.distanceTransform((~allowed).astype(np.uint8), cv2.DIST_L2, 5)

    def at(pts: FloatArr) -> FloatArr:
        c, r = np.rint(pts[:, 0]).astype(np.int64), np.rint(pts[:, 1]).astype(np.int64)
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        out = np.full(len(pts), far)
        out[inside] = dist[r[inside], c[inside]]
        return out

    start_off = float(at(q[:1])[0]) if rover_xy is not None else 0.0
    worst, where = 0.0, None
    for leg, (a, b) in enumerate(zip(q[:-1], q[1:])):
        pts = _samples(a, b, step_px)
        d = at(pts)
        limit = tol_px + (start_off if leg == 0 and rover_xy is not None else 0.0)
        k = int(np.argmax(d))
        if d[k] > worst:
            worst, where = float(d[k]), (float(pts[k, 0]), float(pts[k, 1]))
        if d[k] > limit:
            item = leg + (0 if rover_xy is not None else 1) + 1
            name = "the leg from the rover to item 1" if leg == 0 and rover_xy is not None else f"the leg to item {item}"
            return GuardVerdict(False, f"{name} leaves passable road by {d[k]:.1f} px at "
                                f"({pts[k, 0]:.1f}, {pts[k, 1]:.1f})", leg, float(d[k]),
                                (float(pts[k, 0]), float(pts[k, 1])))
    return GuardVerdict(True, worst_px=worst, at_xy=where)
