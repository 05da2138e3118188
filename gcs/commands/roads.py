"""``gcs roads IMAGE --seed X,Y --out MASK.png``: detect the roads of one image."""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

__all__ = ["register", "run"]

_DESCRIPTION = """\
Detect the road connected to known road pixel(s) in one aerial image and write
a 0/255 mask of the same size.

Modes: 'default' (per-pixel features + a small trained classifier), 'kmeans'
(the thesis chain made repeatable: seeded k-means++ on a pixel subsample, the
cluster(s) under the seeds, clean/erode x2/spur/open/thicken x2/dilate x3,
8-connected components from the seeds), 'thesis' (the original: random
k-means start on all pixels) and 'learned' (a small encoder-decoder CNN,
trained on real aerial tiles and generated worlds, run with onnxruntime; give
--gsd-m when the image's ground sample distance is known).

Exit status: 0 road found, 1 no road at the seed (an empty mask is still
written), 2 bad input.
"""


def _seed(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"seed must be X,Y in pixels, got {text!r}") from exc
    return x, y


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``roads`` sub-command."""
    p = subparsers.add_parser(
        "roads", help="detect roads in one image from a known road pixel", description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("image", type=pathlib.Path, help="input image (any format OpenCV reads)")
    p.add_argument("--seed", type=_seed, action="append", required=True, metavar="X,Y",
                   help="known road pixel (column,row); repeat for several")
    p.add_argument("--out", type=pathlib.Path, required=True, metavar="MASK.png", help="output mask (0/255)")
    p.add_argument("--mode", choices=("default", "kmeans", "thesis", "learned"), default="default")
    p.add_argument("--k", type=int, default=4, help="k-means clusters (kmeans/thesis modes; default 4)")
    p.add_argument("--rng-seed", type=int, default=0, help="random seed of the k-means start (default 0)")
    p.add_argument("--gsd-m", type=float, default=None, help="ground sample distance of the image (m/px), default and learned modes")
    p.add_argument("--model", type=pathlib.Path, default=None, help="classifier .npz (default: packaged model_v1)")
    p.add_argument("--net", type=pathlib.Path, default=None, metavar="ONNX",
                   help="learned mode's network (default: packaged roadnet_v1.onnx)")
    p.add_argument("--overlay", type=pathlib.Path, default=None, metavar="PNG", help="also write the roads over the image")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``gcs roads``."""
    import cv2
    import numpy as np

    from gcs.roads.classifier import load_model
    from gcs.roads.detect import DetectParams, detect_roads
    from gcs.roads.kmeans import KMeansParams
    from gcs.roads.learned import load_roadnet

    img = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
    if img is None:
        print(f"gcs roads: cannot read image {args.image}", file=sys.stderr)
        return 2
    try:
        params = DetectParams(mode=args.mode, kmeans=KMeansParams(k=args.k), gsd_m=args.gsd_m)
        model = load_model(args.model) if args.mode == "default" else None
        net = load_roadnet(args.net) if args.mode == "learned" else None
    except ValueError as exc:
        print(f"gcs roads: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    res = detect_roads(img, args.seed, params=params, rng=args.rng_seed, model=model, net=net)
    ms = (time.perf_counter() - t0) * 1e3
    mask = res.mask.astype(np.uint8) * 255
    from gcs.atomic import atomic_write_image
    from gcs.roads.outputs import overlay

    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_image(args.out, mask)
        if args.overlay is not None:
            args.overlay.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_image(args.overlay, overlay(img, res.mask, np.ones_like(res.mask)))
    except OSError as exc:  # gcs.atomic.OutputWriteError names the file
        print(f"gcs roads: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({
            "image": str(args.image), "out": str(args.out), "mode": args.mode, "status": res.status.value,
            "road_px": int(res.mask.sum()), "road_share": round(float(res.mask.mean()), 5) if res.mask.size else 0.0,
            "seeds_used": res.seeds_used, "road_clusters": list(res.road_clusters), "ms": round(ms, 1),
        }))
    if not res.ok:
        seeds = " ".join(f"({x:g},{y:g})" for x, y in args.seed)
        print(f"gcs roads: {res.status.value}: {res.message} at {seeds} in {args.image}", file=sys.stderr)
        return 1
    return 0
