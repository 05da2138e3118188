"""``gcs plan``: plan a camera survey of the roads between a rover's start and goal.

Writes ``survey.waypoints`` (QGC WPL 110), ``survey.plan`` (QGC plan with the
survey parameters), ``survey.geojson`` (corridor points, waypoints with bands,
bands, flight path, shortest road path) and ``summary.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys
import time
from typing import Any

__all__ = ["register", "run"]

logger = logging.getLogger(__name__)

_EPILOG = """\
examples:
  gcs plan --roads area.osm.pbf --start 60.525,26.935 --goal 60.537,26.965 --out out/
  gcs plan --roads world/prior_roads.geojson --start 48.1,10.0 --goal 48.11,10.01 \\
           --camera "DJI FC6310" --altitude-m 80 --overlap 0.75 --sidelap 0.7 --out out/ --json
  gcs plan ... --bands 1 --no-prune        # one plain fixed-start open tour over the corridor points

The survey camera fires by distance (DO_SET_CAM_TRIGG_DIST): trigger distance =
along-track footprint x (1 - overlap); lanes (lawnmower) = across-track footprint x (1 - sidelap).
Cameras: "sitl" (the simulator's, the default), DJI FC300S, DJI FC6310, Sony RX100 II,
Sony a6000 16mm, MicaSense RedEdge, GoPro Hero 4; or --sensor-mm/--focal-mm/--image-px.
"""


class _UsageError(ValueError):
    pass


def _pair(text: str, what: str, kind: type = float) -> tuple[Any, Any]:
    parts = [p.strip() for p in text.replace(";", ",").split(",")]
    if len(parts) != 2:
        raise _UsageError(f"{what}: expected two comma-separated numbers, got {text!r}")
    try:
        return kind(parts[0]), kind(parts[1])
    except ValueError:
        raise _UsageError(f"{what}: not numbers: {text!r}") from None


def _latlon(text: str, what: str) -> tuple[float, float]:
    lat, lon = _pair(text, what)
    if not (-90 <= lat <= 90 and -180 <= lon <= 180):
        raise _UsageError(f"{what}: {text!r} is not LAT,LON in degrees")
    return lat, lon


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``plan`` sub-command."""
    p = subparsers.add_parser(
        "plan",
        help="plan a traveling-wave camera survey of the roads between start and goal",
        description=(
            "Plan the UAV survey over a prior road network (GeoJSON LineStrings or OpenStreetMap "
            ".osm/.osm.bz2/.osm.pbf): Dijkstra shortest path start->goal plus every road point within "
            "--corridor-m of the start-goal line, footprint pruning, then fixed-start open TSP tours "
            "in --bands distance bands from the start (nearest first), or a lawnmower over the corridor."
        ),
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--roads", required=True, metavar="FILE", help="road network: .geojson, .osm, .osm.bz2, .osm.pbf")
    p.add_argument("--start", required=True, metavar="LAT,LON", help="rover start (the survey starts here)")
    p.add_argument("--goal", required=True, metavar="LAT,LON", help="rover goal")
    p.add_argument("--altitude-m", type=float, default=60.0, help="survey height above home (default 60)")
    p.add_argument("--overlap", type=float, default=0.5, help="front overlap fraction (default 0.5)")
    p.add_argument("--sidelap", type=float, default=0.3, help="side overlap fraction (default 0.3)")
    p.add_argument("--camera", default=None, metavar="NAME", help='built-in camera (default "sitl")')
    p.add_argument("--sensor-mm", metavar="W,H", help="custom camera sensor size (mm)")
    p.add_argument("--focal-mm", type=float, metavar="F", help="custom camera focal length (mm)")
    p.add_argument("--image-px", metavar="W,H", help="custom camera image size (px)")
    p.add_argument("--speed-ms", type=float, default=8.0, help="cruise ground speed m/s (default 8)")
    p.add_argument("--corridor-m", type=float, default=150.0, help="half-width of the start-goal box (default 150)")
    p.add_argument("--spacing-m", type=float, default=10.0, help="road densification spacing (default 10)")
    p.add_argument("--max-snap-m", type=float, default=300.0, help="max start/goal distance from a road (default 300)")
    p.add_argument("--bands", type=int, default=8, help="traveling-wave bands (default 8)")
    p.add_argument("--band-width-m", type=float, default=None, help="band width instead of --bands")
    p.add_argument("--no-prune", action="store_true", help="keep every corridor point (no footprint pruning)")
    p.add_argument("--pattern", choices=("wave", "lawnmower", "auto"), default="wave",
                   help="wave (default), lawnmower, or auto (the shorter flight)")
    p.add_argument("--highways", default="drivable", metavar="drivable|all|V1,V2",
                   help="OSM highway=* values kept: drivable (default), all, or a comma list")
    p.add_argument("--solver", choices=("elkai", "numpy"), default="elkai", help="TSP solver (default elkai = LKH-3)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)


def _camera(args: argparse.Namespace):
    from gcs.survey.camera import camera_by_name, custom_camera

    custom = [args.sensor_mm, args.focal_mm, args.image_px]
    if any(v is not None for v in custom):
        if args.camera:
            raise _UsageError("give either --camera or --sensor-mm/--focal-mm/--image-px, not both")
        if any(v is None for v in custom):
            raise _UsageError("a custom camera needs all of --sensor-mm W,H --focal-mm F --image-px W,H")
        return custom_camera(_pair(args.sensor_mm, "--sensor-mm"), args.focal_mm,
                             _pair(args.image_px, "--image-px", int))
    try:
        return camera_by_name(args.camera or "sitl")
    except KeyError as exc:
        raise _UsageError(f"--camera: {exc.args[0]}") from None


def _road_params(args: argparse.Namespace):
    from gcs.survey.roadnet import DRIVABLE_HIGHWAYS, RoadParams

    choice = (args.highways or "drivable").strip()
    if choice == "drivable":
        return RoadParams(highways=DRIVABLE_HIGHWAYS)
    if choice == "all":
        return RoadParams(highways=None)
    values = frozenset(v.strip() for v in choice.split(",") if v.strip())
    if not values:
        raise _UsageError("--highways: give drivable, all or a comma-separated list of highway values")
    return RoadParams(highways=values)


def _params(args: argparse.Namespace):
    from gcs.survey.corridor import CorridorParams
    from gcs.survey.planner import SurveyParams

    if args.bands is not None and args.bands < 1:
        raise _UsageError(f"--bands must be >= 1, got {args.bands}")
    for name in ("corridor_m", "spacing_m", "max_snap_m"):
        if not getattr(args, name) > 0:
            raise _UsageError(f"--{name.replace('_', '-')} must be > 0")
    corridor = CorridorParams(corridor_m=args.corridor_m, spacing_m=args.spacing_m, max_snap_m=args.max_snap_m)
    return SurveyParams(corridor=corridor, bands=args.bands, band_width_m=args.band_width_m,
                        prune=not args.no_prune, pattern=args.pattern, solver=args.solver)


def _write_outputs(out: pathlib.Path, plan: Any, summary: dict[str, Any]) -> dict[str, str]:
    from autopilot_bridge.missionfile import save_mission
    from gcs.atomic import atomic_write_text

    out.mkdir(parents=True, exist_ok=True)
    items = plan.mission_items()
    files = {
        "waypoints": save_mission(out / "survey.waypoints", items),
        "plan": save_mission(out / "survey.plan", items, survey=plan.survey_dict(), vehicle_type=2),
    }
    files["geojson"] = atomic_write_text(out / "survey.geojson", json.dumps(plan.geojson()) + "\n")
    summary = dict(summary, files={k: str(v) for k, v in files.items()})
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    return summary


def run(args: argparse.Namespace) -> int:
    """Plan the survey and write the files; return the exit code."""
    from autopilot_bridge.missionfile import MissionFileError
    from gcs.survey.camera import survey_geometry
    from gcs.survey.planner import plan_survey
    from gcs.survey.roadnet import RoadNetworkError, load_road_network

    try:
        start_lat, start_lon = _latlon(args.start, "--start")
        goal_lat, goal_lon = _latlon(args.goal, "--goal")
        camera = _camera(args)
        geometry = survey_geometry(camera, alt_m=args.altitude_m, overlap=args.overlap, sidelap=args.sidelap,
                                   speed_m_s=args.speed_ms)
        params = _params(args)
        t0 = time.perf_counter()
        print(f"plan: reading {args.roads}", file=sys.stderr)
        net = load_road_network(args.roads, params=_road_params(args))
        print(f"plan: {net.n_edges} road segments, {net.total_length_m / 1000:.1f} km; planning", file=sys.stderr)
        plan = plan_survey(net, net.to_xy(start_lon, start_lat), net.to_xy(goal_lon, goal_lat), geometry,
                           params=params)
        ms = (time.perf_counter() - t0) * 1000.0
        if plan.waypoints_xy_m.shape[0] == 0:
            raise _UsageError("no road points in the corridor: widen --corridor-m or check --start/--goal")
        summary = dict(plan.summary(), ms=round(ms, 1))
        summary = _write_outputs(pathlib.Path(args.out), plan, summary)
    except (_UsageError, RoadNetworkError, MissionFileError, ValueError, OSError) as exc:
        print(f"gcs plan: error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['pattern']}: {summary['waypoints']} waypoints, {summary['length_m']:.0f} m "
              f"(one tour {summary['global_tour_m']} m), trigger {summary['trigger_distance_m']:.1f} m, "
              f"GSD {summary['gsd_cm']:.2f} cm/px, {summary['bands']} bands, {summary['ms']:.0f} ms -> {args.out}")
    return 0


