"""``python -m sitl world|render|camera``: make a world, render a sequence, follow a camera.

``sitl/__main__.py`` dispatches these three sub-commands here (``main(argv) -> int``)::

    python -m sitl world  --out DIR [--seed S] [--size-m 1200x900] [--gsd-m 0.1]
                          [--origin LAT,LON] [--blockages N] [--ground-alt-m 584]
                          [--rovers M] [--copters N]
    python -m sitl render --world DIR --route FILE.waypoints|FILE.geojson --out OUT
                          [--spacing-m 20] [--altitude-m 60] [--gps-noise-m 0] [--seed S]
    python -m sitl camera --world DIR --link tcp:127.0.0.1:5762 --images OUT [--truth DIR]
                          [--mission FILE.waypoints] [--count N] [--timeout S]

Errors exit non-zero with one line on stderr; progress goes to stderr; the summary JSON of
``world`` and ``render`` goes to stdout.
"""

from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
from collections.abc import Sequence

__all__ = ["build_parser", "main"]

logger = logging.getLogger(__name__)


def _size(text: str) -> tuple[float, float]:
    try:
        w, h = text.lower().split("x")
        return float(w), float(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH in metres (e.g. 1200x900), got {text!r}") from None


def _latlon(text: str) -> tuple[float, float]:
    try:
        lat, lon = (float(v) for v in text.split(","))
        return lat, lon
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON in degrees, got {text!r}") from None


def _add_world(sub) -> None:
    from sitl.world.world import DEFAULT_GROUND_ALT_M, DEFAULT_ORIGIN

    p = sub.add_parser("world", help="generate a synthetic disaster world (ortho + road truth)",
                       description="Write ortho.tif/.png, roads_truth.png, prior_roads.geojson, "
                                   "blockages.geojson and world.json into --out.")
    p.add_argument("--out", required=True, type=pathlib.Path, help="output folder")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--size-m", type=_size, default=(1200.0, 900.0), help="WxH metres (default 1200x900)")
    p.add_argument("--gsd-m", type=float, default=0.1, help="ortho metres per pixel (default 0.1)")
    p.add_argument("--origin", type=_latlon, default=DEFAULT_ORIGIN,
                   help="LAT,LON of the world centre (default ArduPilot SITL's CMAC home)")
    p.add_argument("--blockages", type=int, default=3, help="number of blocked roads (default 3)")
    p.add_argument("--rovers", type=int, default=1,
                   help="rovers: a start and goal each, forced around a blockage (world.json 'rovers'; default 1)")
    p.add_argument("--copters", type=int, default=1,
                   help="copters: a home each, 40 m apart on open road (world.json 'copters'; default 1)")
    p.add_argument("--ground-alt-m", type=float, default=DEFAULT_GROUND_ALT_M,
                   help=f"ground altitude AMSL (default {DEFAULT_GROUND_ALT_M})")
    p.set_defaults(func=_run_world)


def _add_render(sub) -> None:
    p = sub.add_parser("render", help="render a geotagged image sequence along a route (no vehicle)",
                       description="Writes OUT/images/IMG_%%05d.jpg and OUT/truth/IMG_%%05d.json.")
    p.add_argument("--world", required=True, type=pathlib.Path, help="world folder")
    p.add_argument("--route", required=True, type=pathlib.Path,
                   help="QGC WPL 110 .waypoints/.txt (NAV_WAYPOINT items) or GeoJSON LineString")
    p.add_argument("--out", required=True, type=pathlib.Path, help="output folder")
    p.add_argument("--spacing-m", type=float, default=20.0, help="distance between pictures (20)")
    p.add_argument("--altitude-m", type=float, default=60.0, help="altitude above ground (60)")
    p.add_argument("--gps-noise-m", type=float, default=0.0, help="EXIF position noise sigma (0)")
    p.add_argument("--attitude-noise-deg", type=float, default=2.0, help="attitude noise sigma (2)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.set_defaults(func=_run_render)


def _add_camera(sub) -> None:
    p = sub.add_parser("camera", help="take a picture per CAMERA_FEEDBACK on a MAVLink link",
                       description="Follow CAMERA_FEEDBACK (plus GLOBAL_POSITION_INT/ATTITUDE) from "
                                   "any ArduPilot-like vehicle and write a geotagged JPEG per event.")
    p.add_argument("--world", required=True, type=pathlib.Path, help="world folder")
    p.add_argument("--link", required=True,
                   help="pymavlink connection string, e.g. tcp:127.0.0.1:5762 or udpin:0.0.0.0:14551")
    p.add_argument("--images", required=True, type=pathlib.Path, help="image output folder")
    p.add_argument("--truth", type=pathlib.Path, default=None, help="truth folder (IMAGES/../truth)")
    p.add_argument("--seed", type=int, default=0, help="noise seed (0)")
    p.add_argument("--count", type=int, default=0, help="stop after N images (0 = run until killed)")
    p.add_argument("--timeout", type=float, default=0.0,
                   help="stop after S seconds without a message (0 = never)")
    p.add_argument("--mission", type=pathlib.Path, default=None,
                   help="QGC WPL 110 file to upload, arm and fly in AUTO first (plain pymavlink); "
                        "the run ends when the vehicle disarms after it")
    p.add_argument("--connect-timeout", type=float, default=30.0,
                   help="give up if no autopilot HEARTBEAT arrives within S seconds (30)")
    p.set_defaults(func=_run_camera)


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m sitl`` parser for the world/render/camera sub-commands."""
    parser = argparse.ArgumentParser(prog="python -m sitl", description=__doc__.split("\n")[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    _add_world(sub)
    _add_render(sub)
    _add_camera(sub)
    return parser


def _run_world(args: argparse.Namespace) -> int:
    from sitl.world.world import generate_world

    print(f"sitl world: generating {args.size_m[0]:g}x{args.size_m[1]:g} m at {args.gsd_m} m/px "
          f"into {args.out} ...", file=sys.stderr)
    meta = generate_world(args.out, seed=args.seed, size_m=args.size_m, gsd_m=args.gsd_m,
                          origin=args.origin, blockages=args.blockages, ground_alt_m=args.ground_alt_m,
                          rovers=args.rovers, copters=args.copters)
    summary = {k: meta[k] for k in ("seed", "epsg", "gsd_m", "size_m", "size_px", "rover_start",
                                    "rover_goal", "rover_route", "blockages", "home", "rovers", "copters")}
    summary["out"] = str(args.out)
    print(json.dumps(summary))
    return 0


def _run_render(args: argparse.Namespace) -> int:
    from sitl.camera.sequence import load_route, render_sequence

    route = load_route(args.route)
    paths = render_sequence(args.world, route, args.out, spacing_m=args.spacing_m,
                            altitude_m=args.altitude_m, seed=args.seed,
                            attitude_noise_deg=args.attitude_noise_deg, gps_noise_m=args.gps_noise_m,
                            progress=lambda i, n: print(f"sitl render: {i}/{n}", file=sys.stderr)
                            if i % 25 == 0 or i == n else None)
    print(json.dumps({"images": len(paths), "images_dir": str(pathlib.Path(args.out) / "images"),
                      "truth_dir": str(pathlib.Path(args.out) / "truth")}))
    return 0


def _run_camera(args: argparse.Namespace) -> int:
    import signal
    import threading

    from sitl.camera.fly import read_wpl_items
    from sitl.camera.follow import follow

    mission = read_wpl_items(args.mission) if args.mission is not None else None
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    print(f"sitl camera: following CAMERA_FEEDBACK on {args.link} into {args.images}", file=sys.stderr)
    n = follow(args.world, args.link, args.images, truth_dir=args.truth, seed=args.seed,
               count=args.count, idle_timeout_s=args.timeout, connect_timeout_s=args.connect_timeout,
               stop=stop, mission=mission)
    print(json.dumps({"images": n, "images_dir": str(args.images)}))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``world``, ``render`` or ``camera``; return the exit code."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                            format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print(f"sitl {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError, RuntimeError) as exc:
        print(f"sitl {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
