"""``gcs route``: plan a rover route on a road mask, optionally export it and push it to a rover.

Examples::

    gcs route --mask roads.png --start 120,840 --goal 1900,75 --json
    gcs route --mask roads.png --known coverage.png --start 120,840 --goal 2600,75 \\
        --georef georef.json --out route.waypoints --out route.geojson
    gcs route --mask roads.png --georef georef.json --lonlat --start 149.1652,-35.3632 \\
        --goal 149.1675,-35.3611 --push tcp:127.0.0.1:5770

``--json`` prints ``{"status", "path": [[x, y], ...], "length_px", "goal": [x, y], "planner",
"ms"}`` (plus ``path_lonlat``, ``goal_lonlat`` and ``length_m`` with ``--georef``, and
``reason`` when unreachable). Exit code 0 for an ``exact`` or ``approximate`` route, 3 when
the goal is ``unreachable`` (the JSON is still printed), 2 for bad input, 1 when a push fails.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import pathlib
import sys
import time
from typing import Any

import numpy as np

__all__ = ["parse_xy", "read_mask", "register", "run"]

logger = logging.getLogger(__name__)

VEHICLE_TYPE_ROVER = 10  # MAV_TYPE_GROUND_ROVER


class InputError(Exception):
    """Bad command-line input (the message says which)."""


def parse_xy(text: str, what: str) -> tuple[float, float]:
    """``"X,Y"`` -> ``(x, y)``; raises :class:`InputError` naming the option."""
    parts = text.split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        x, y = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(f"--{what}: expected X,Y (two numbers), got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise InputError(f"--{what}: coordinates must be finite, got {text!r}")
    return x, y


def read_mask(path: str, what: str = "mask") -> np.ndarray:
    """Read a road mask image (any 8/16-bit grey or colour PNG/TIFF): pixel > 50 % of max = road."""
    from PIL import Image, UnidentifiedImageError

    p = pathlib.Path(path)
    try:
        with Image.open(p) as im:
            a = np.asarray(im.convert("L") if im.mode not in ("L", "I;16", "I", "1") else im)
    except FileNotFoundError:
        raise InputError(f"--{what}: file not found: {p}") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"--{what}: {p} is not a readable image ({exc})") from None
    if a.ndim != 2 or a.size == 0:
        raise InputError(f"--{what}: {p} is not a 2-D raster (shape {a.shape})")
    a = a.astype(np.float64)
    top = a.max()
    return a > 0.5 * top if top > 0 else np.zeros(a.shape, bool)


def _read_georef(path: str):
    from gcs.geo.georef import GeoReference

    p = pathlib.Path(path)
    try:
        return GeoReference.loads(p.read_text())
    except FileNotFoundError:
        raise InputError(f"--georef: file not found: {p}") from None
    except (ValueError, TypeError) as exc:
        raise InputError(f"--georef: {p}: {exc}") from None


def _plan(args: argparse.Namespace, georef) -> tuple[Any, np.ndarray, np.ndarray]:
    from gcs.routing.frontier import RouteParams, drivable_area, plan_route
    from gcs.routing.smooth import thin

    road = read_mask(args.mask)
    known = read_mask(args.known, "known") if args.known else None
    if known is not None and known.shape != road.shape:
        raise InputError(f"--known: {args.known} is {known.shape[1]}x{known.shape[0]} px, "
                         f"the mask is {road.shape[1]}x{road.shape[0]} px")
    start, goal = parse_xy(args.start, "start"), parse_xy(args.goal, "goal")
    if args.lonlat:
        if georef is None:
            raise InputError("--lonlat needs --georef to convert lon,lat to pixels")
        start = tuple(float(v) for v in georef.lonlat_to_pixel(*start))
        goal = tuple(float(v) for v in georef.lonlat_to_pixel(*goal))
    width_px = args.vehicle_width_px
    if args.vehicle_width_m is not None:
        if georef is None:
            raise InputError("--vehicle-width-m needs --georef (pixel size)")
        width_px = args.vehicle_width_m / georef.gsd_m
    params = RouteParams(planner=args.planner, vehicle_width_px=width_px)
    t0 = time.perf_counter()
    drivable = drivable_area(road, known, width_px)
    res = plan_route(road, start, goal, known=known, params=params, rng=args.seed, drivable=drivable)
    path = thin(drivable, res.array) if res.ok else res.array
    res = res.with_(ms=(time.perf_counter() - t0) * 1000.0)
    return res, path, drivable


def _report(res, path: np.ndarray, georef) -> dict[str, Any]:
    from gcs.routing.push import path_to_lonlat

    out = res.to_json()
    out["path"] = [[round(float(x), 2), round(float(y), 2)] for x, y in path]
    if not res.ok:
        out["reason"] = res.stats.get("reason", "")
    if georef is not None:
        out["path_lonlat"] = [[round(a, 8), round(b, 8)] for a, b in path_to_lonlat(path, georef)]
        out["goal_lonlat"] = [round(v, 8) for v in path_to_lonlat([res.goal], georef)[0]]
        out["length_m"] = None if not res.ok else round(res.length_px * georef.gsd_m, 2)
    return out


def _write_outputs(args: argparse.Namespace, res, path: np.ndarray, georef) -> None:
    from gcs.routing.push import path_to_lonlat, route_items

    for out in args.out or []:
        p = pathlib.Path(out)
        if georef is None:
            raise InputError(f"--out {p}: needs --georef (files are in lon/lat)")
        if not res.ok:
            raise InputError(f"--out {p}: no route to write ({res.stats.get('reason', 'unreachable')})")
        wps = path_to_lonlat(path, georef)
        if p.suffix.lower() in (".waypoints", ".txt", ".plan"):
            from autopilot_bridge.missionfile import save_mission

            save_mission(p, route_items(wps, home_lonlat=wps[0]), vehicle_type=VEHICLE_TYPE_ROVER)
        elif p.suffix.lower() in (".geojson", ".json"):
            gj = {"type": "FeatureCollection", "features": [
                {"type": "Feature", "properties": {"kind": "route", "status": res.status.value,
                                                   "length_m": res.length_px * georef.gsd_m,
                                                   "planner": res.planner},
                 "geometry": {"type": "LineString", "coordinates": [list(w) for w in wps]}},
                {"type": "Feature", "properties": {"kind": "goal", "status": res.status.value},
                 "geometry": {"type": "Point", "coordinates": list(wps[-1])}}]}
            from gcs.atomic import atomic_write_text

            atomic_write_text(p, json.dumps(gj, indent=1))
        else:
            raise InputError(f"--out {p}: unknown extension (use .waypoints, .plan or .geojson)")
        print(f"wrote {p}", file=sys.stderr)


def _push(args: argparse.Namespace, path: np.ndarray, georef) -> int:
    from gcs.commands.mission import with_vehicle
    from gcs.routing.push import PushParams, RoutePusher, path_to_lonlat

    wps = path_to_lonlat(path, georef)

    async def op(v) -> int:
        await v.request_telemetry(4.0)
        pusher = RoutePusher(v, params=PushParams(force_arm=args.force_arm, arm=not args.no_arm))
        if args.guided:
            await pusher.goto(wps[-1])
            print(f"GUIDED go-to {wps[-1][1]:.7f}, {wps[-1][0]:.7f} sent", file=sys.stderr)
        else:
            await pusher.start(wps)
            print(f"route uploaded and verified ({len(wps)} waypoints); rover in AUTO", file=sys.stderr)
        return 0

    args.conn = args.push
    return with_vehicle(args, op)


def run(args: argparse.Namespace) -> int:
    """Plan, print, export and push (see the module docstring)."""
    try:
        georef = _read_georef(args.georef) if args.georef else None
        if args.push and georef is None:
            raise InputError("--push needs --georef to convert the route to lat/lon")
        res, path, _ = _plan(args, georef)
        report = _report(res, path, georef)
        if args.json:
            print(json.dumps(report))
        else:
            print(f"{res.status.value}: {len(path)} waypoints, {res.length_px:.1f} px to "
                  f"({res.goal[0]:.0f}, {res.goal[1]:.0f}) [{res.planner}, {res.ms:.0f} ms]")
        if not res.ok:
            print(f"route unreachable: {report['reason']}", file=sys.stderr)
            return 3
        _write_outputs(args, res, path, georef)
    except InputError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except ValueError as exc:  # a core rejected a parameter
        print(f"route: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # gcs.atomic.OutputWriteError names the file
        print(f"route: {exc}", file=sys.stderr)
        return 2
    if args.push:
        return _push(args, path, georef)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``gcs route``."""
    p = subparsers.add_parser(
        "route", help="plan a rover route on a road mask (RRT or grid optimum), export or push it",
        description="Plan a route on a road raster from --start to --goal (pixels x,y = col,row). "
                    "On an incomplete map (--known, or a goal beyond the raster) the route ends at "
                    "the road on the mapped area's edge nearest the goal (status 'approximate').",
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("Examples::")[1])
    p.add_argument("--mask", required=True, metavar="MASK.png", help="road mask image (road = bright)")
    p.add_argument("--known", metavar="KNOWN.png", help="mapped-area mask (default: the whole raster)")
    p.add_argument("--start", required=True, metavar="X,Y", help="start pixel (or lon,lat with --lonlat)")
    p.add_argument("--goal", required=True, metavar="X,Y", help="goal pixel (may lie off the raster)")
    p.add_argument("--lonlat", action="store_true", help="--start/--goal are lon,lat (needs --georef)")
    p.add_argument("--planner", choices=("rrt", "astar", "thesis-rrt"), default="rrt",
                   help="rrt (default), astar (grid optimum + any-angle) or the thesis' plain RRT")
    p.add_argument("--seed", type=int, default=0, help="random seed of the RRT (default 0)")
    p.add_argument("--vehicle-width-px", type=float, default=0.0, help="clearance width in pixels")
    p.add_argument("--vehicle-width-m", type=float, default=None, help="clearance width in metres")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.add_argument("--georef", metavar="georef.json", help="GeoReference of the mask (adds lat/lon)")
    p.add_argument("--out", action="append", metavar="FILE",
                   help="write route.waypoints / route.plan (QGC) or route.geojson (repeatable)")
    p.add_argument("--push", metavar="CONN", help="upload to a rover and start AUTO (e.g. tcp:127.0.0.1:5770)")
    p.add_argument("--guided", action="store_true", help="with --push: GUIDED go-to the route's end instead")
    p.add_argument("--no-arm", action="store_true", help="with --push: do not arm")
    p.add_argument("--force-arm", action="store_true", help="with --push: skip pre-arm checks")
    p.add_argument("--sysid", type=int, default=None, help="with --push: target sysid")
    p.add_argument("--timeout", type=float, default=60.0, help="with --push: give up after N s")
    p.add_argument("--source-system", type=int, default=255, help=argparse.SUPPRESS)
    p.add_argument("--source-component", type=int, default=190, help=argparse.SUPPRESS)
    p.set_defaults(func=run)
