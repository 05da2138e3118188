"""``gcs mosaic IMAGES_DIR --out DIR``: mosaic and georeference a folder of geotagged images."""

from __future__ import annotations

import argparse
import asyncio
import json
import pathlib
import sys
import time
from typing import Any

__all__ = ["register", "run"]

_DESCRIPTION = """\
Mosaic a folder of geotagged aerial JPEGs into one north-up map and
georeference it from the frames' nadir points and their GPS (a robust fit,
residual RMS in metres). EXIF GPS is enough: attitude (DJI-style XMP) and the
height above take-off (XMP RelativeAltitude) are used when present; otherwise
the heading comes from the GPS track (with its 180 degree ambiguity) and the
height from the home altitude (--ground-alt-m) or from the images themselves.

Each frame is nadir-corrected from its attitude (if any), its placement
predicted, and registered by ORB features matched inside the predicted overlap
(MAGSAC); when the prediction is wrong, by an ungated rotation- and
scale-tolerant match against its GPS-nearest frames. All frames are then
adjusted together over every feature link (also across flight lines) and
their GPS (sparse least squares; a frame without a gimbal gets its tilt
estimated). A frame that cannot be registered is placed from GPS (status
"geotag", the reason given); a file without GPS, corrupt or truncated, or with
absurd values is rejected, kept aside in OUT/rejected/ with the reason, and the
run goes on. An internal error never rejects a frame. See docs/imagery.md.

Writes OUT/mosaic.png, OUT/mosaic.tif (GeoTIFF), OUT/frames.json (per image:
status, 3x3 homography image->mosaic px, estimated and EXIF centre lat/lon,
inliers, error; plus the rejected list), OUT/georef.json and, with a road
mapper, roads.png/.tif/.geojson/roads_overlay.png. --watch keeps watching the
folder for new images (the live path) until Ctrl-C or --watch-idle-s.

Exit status: 0 done, 1 nothing could be placed, 2 bad arguments.
"""


def _window(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--window must be WxH in pixels, got {text!r}") from exc
    if w < 64 or h < 64:
        raise argparse.ArgumentTypeError(f"--window must be at least 64x64, got {text!r}")
    return w, h


def _lonlat(text: str) -> tuple[float, float]:
    try:
        lon, lat = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"--seed-lonlat must be LON,LAT in degrees, got {text!r}") from exc
    if not (-180 <= lon <= 180 and -90 <= lat <= 90):
        raise argparse.ArgumentTypeError(f"--seed-lonlat out of range: {text!r}")
    return lon, lat


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``mosaic`` sub-command."""
    p = subparsers.add_parser("mosaic", help="mosaic + georeference a folder of geotagged images",
                              description=_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("images", type=pathlib.Path, metavar="IMAGES_DIR", help="folder of geotagged JPEGs")
    p.add_argument("--out", type=pathlib.Path, required=True, metavar="DIR", help="output folder")
    p.add_argument("--camera", default=None, metavar="CAM",
                   help="camera: profile name (e.g. FC300S), 'fx,fy,cx,cy,W,H', 'sensor_mm:WIDTH' or a .json "
                        "(default: from EXIF)")
    p.add_argument("--window", type=_window, default=(1920, 1080), metavar="WxH",
                   help="travelling working window in mosaic px (default 1920x1080)")
    p.add_argument("--max-side", type=int, default=1024, metavar="PX",
                   help="downscale frames whose longer side exceeds PX before mosaicking (default 1024; 0: never)")
    p.add_argument("--features", type=int, default=3000, metavar="N",
                   help="ORB features per frame (default 3000; 1500 is enough on textured 640x480 frames)")
    p.add_argument("--scale", type=float, default=1.0, help="output mosaic pixels per working-grid pixel (default 1)")
    p.add_argument("--model", choices=("similarity", "affine", "homography"), default="similarity",
                   help="frame registration model (default similarity: frames are nadir-corrected)")
    p.add_argument("--georef-model", choices=("similarity", "affine", "homography"), default="similarity")
    p.add_argument("--ground-alt-m", type=float, default=None, metavar="M",
                   help="ground (home) altitude AMSL: heights from EXIF GPS altitude minus this (default: estimated)")
    p.add_argument("--no-adjust", action="store_true", help="no global adjustment (registration only)")
    p.add_argument("--roads", action=argparse.BooleanOptionalAction, default=True,
                   help="also map roads with gcs.roads (default on)")
    p.add_argument("--seed-lonlat", type=_lonlat, action="append", default=[], metavar="LON,LAT",
                   help="known road position (the rover's), a seed for road detection; repeatable (write --seed-lonlat=-91.99,46.84 for a negative longitude)")
    p.add_argument("--prior-roads", type=pathlib.Path, default=None, metavar="FILE.geojson",
                   help="prior road network (LineStrings lon/lat, property width_m)")
    p.add_argument("--watch", action="store_true", help="keep watching IMAGES_DIR for new images (live ingest)")
    p.add_argument("--watch-idle-s", type=float, default=None, metavar="S",
                   help="with --watch: stop after S seconds without a new image")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=run)


def _progress(i: int, n: int, outcome: Any, t0: float) -> None:
    from gcs.imagery.pipeline import Rejected

    if isinstance(outcome, Rejected):
        what = f"REJECTED {outcome.field}: {outcome.reason}"
    else:
        r = outcome.result
        if outcome.result.status == "skipped_redundant":
            what = f"skipped: {r.error}"
        else:
            what = f"{r.status} ({r.method + ', ' if r.method else ''}{r.inliers} inliers)" + (f" - {r.error}" if r.error else "")
    bar = f"[{'#' * int(20 * i / n):<20}] {i}/{n}" if n else f"[live] {i}"
    print(f"{bar} {outcome.file}: {what} ({time.monotonic() - t0:.1f}s)", file=sys.stderr)


def _build(args: argparse.Namespace) -> tuple[Any, Any]:
    from gcs.imagery.camera import parse_camera_arg
    from gcs.imagery.features import FeatureParams
    from gcs.imagery.georef_fit import GeorefFitParams
    from gcs.imagery.mosaic import AdjustParams, MosaicParams
    from gcs.imagery.pipeline import MosaicPipeline, PipelineParams

    camera = parse_camera_arg(args.camera) if args.camera else None
    params = PipelineParams(mosaic=MosaicParams(window_px=args.window, model=args.model,
                                                features=FeatureParams(n_features=args.features),
                                                ground_msl_m=args.ground_alt_m,
                                                adjust=AdjustParams(enabled=not args.no_adjust)),
                            georef=GeorefFitParams(model=args.georef_model), camera=camera,
                            max_side_px=args.max_side or None)
    from gcs.roads.prior import load_prior_lines

    prior = load_prior_lines(args.prior_roads) if args.prior_roads else []
    mapper = _road_mapper() if args.roads else None
    pipe = MosaicPipeline(params, road_mapper=mapper, seeds_lonlat=args.seed_lonlat, prior_lines_lonlat=prior)
    return pipe, (json.loads(args.prior_roads.read_text()) if args.prior_roads else None)


_ROADS_SKIPPED: list[str] = []


def _road_mapper() -> Any | None:
    """The road hook: gcs.roads' RoadMapper when it is there and loads (else the mosaic goes on without)."""
    try:
        from gcs.roads.roadmap import RoadMapper

        return RoadMapper(rng=0)
    except Exception as exc:  # noqa: BLE001 - a broken road step must not stop the mosaic
        _ROADS_SKIPPED.append(f"{type(exc).__name__}: {exc}")
        print(f"gcs mosaic: road mapping skipped: {exc}", file=sys.stderr)
        return None


async def _watch(args: argparse.Namespace, pipe: Any, qdir: pathlib.Path, t0: float) -> None:
    from gcs.imagery.ingest import FolderWatcher

    stop = asyncio.Event()
    count, last = 0, time.monotonic()

    async def idle() -> None:
        while not stop.is_set():
            await asyncio.sleep(0.2)
            if args.watch_idle_s is not None and time.monotonic() - last > args.watch_idle_s:
                stop.set()

    async with asyncio.TaskGroup() as tg:
        tg.create_task(idle(), name="mosaic.watch.idle")
        async for outcome in FolderWatcher(args.images, pipe, quarantine_dir=qdir).events(stop):
            count, last = count + 1, time.monotonic()
            _progress(count, 0, outcome, t0)
        stop.set()


def run(args: argparse.Namespace) -> int:
    """Run ``gcs mosaic``."""
    import cv2

    from gcs.imagery.ingest import image_files, run_batch
    from gcs.imagery.outputs import write_mosaic_outputs

    if not args.images.is_dir():
        print(f"gcs mosaic: not a folder: {args.images}", file=sys.stderr)
        return 2
    try:
        pipe, prior = _build(args)
    except (ValueError, OSError, KeyError) as exc:
        print(f"gcs mosaic: {exc}", file=sys.stderr)
        return 2
    qdir = args.out / "rejected"
    t0 = time.monotonic()
    files = image_files(args.images)
    if not files and not args.watch:
        print(f"gcs mosaic: no .jpg/.jpeg files in {args.images}", file=sys.stderr)
        return 1
    if args.watch:
        try:
            asyncio.run(_watch(args, pipe, qdir, t0))
        except KeyboardInterrupt:
            print("gcs mosaic: stopped watching", file=sys.stderr)
    else:
        run_batch(pipe, files, quarantine_dir=qdir, progress=lambda i, n, o: _progress(i, n, o, t0))

    def load(name: str) -> Any:
        img = cv2.imread(str(args.images / name), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"cannot re-read {name}")
        return img

    try:
        summary = write_mosaic_outputs(args.out, pipe, load, scale=args.scale,
                                       roads_kwargs={"prior_geojson": prior} if prior else None)
    except ValueError as exc:
        print(f"gcs mosaic: {exc}", file=sys.stderr)
        return 1
    finally:
        pipe.mosaicker.close()
    summary["seconds"] = round(time.monotonic() - t0, 2)
    if pipe.road_mapper is None and args.roads:
        summary["roads"] = "skipped: " + ("; ".join(_ROADS_SKIPPED) or "gcs.roads.roadmap.RoadMapper not available")
    print(f"gcs mosaic: {summary['placed']}/{summary['frames_in']} placed ({summary['registered']} registered, "
          f"{summary['rejected']} rejected), georef RMS {summary['georef_residual_rms_m']} m -> {args.out}",
          file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    return 0
