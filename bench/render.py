"""Benchmark the synthetic world and the camera: world generation time, ms per 640x480 frame.

Usage::

    python bench/render.py                       # 1200x900 m at 0.1 m/px, 200 frames
    python bench/render.py --world DIR --frames 500   # reuse a world, only time rendering
    python bench/render.py --size-m 600x450 --gsd-m 0.1

Runs OpenCV on one thread (``cv2.setNumThreads(1)``) so the figures are single-core. The
baseline in the same process is the naive renderer: ``cv2.warpPerspective`` of the whole
level-0 ortho (no ROI, no pyramid) under the same homography.
"""

from __future__ import annotations

import argparse
import pathlib
import statistics
import sys
import tempfile
import time

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from sitl.camera import CaptureEvent, TriggeredCamera
from sitl.camera_model import CameraModel, ground_homography
from sitl.render import RenderParams, finish, render_frame
from sitl.world import generate_world, load_world
from sitl.world_paint import paint_world
from sitl.world_roads import choose_blockages, make_network


def _stats(ms: list[float]) -> tuple[float, float]:
    s = sorted(ms)
    return statistics.median(s), s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))]


def bench_world(out: pathlib.Path, size_m: tuple[float, float], gsd_m: float, seed: int) -> dict[str, float]:
    """Time the in-memory painting alone, then the whole generate_world (with file writes)."""
    size_px = (int(round(size_m[0] / gsd_m)), int(round(size_m[1] / gsd_m)))
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    net = make_network(rng, size_m)
    blocks = choose_blockages(rng, net, 3)
    cv, _ = paint_world(net, blocks, size_px, gsd_m, rng, seed)
    paint_s = time.perf_counter() - t0
    del cv
    t0 = time.perf_counter()
    generate_world(out, seed=seed, size_m=size_m, gsd_m=gsd_m)
    total_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    load_world(out)
    load_s = time.perf_counter() - t0
    return {"paint_s": paint_s, "total_s": total_s, "load_s": load_s}


def _poses(world, n: int, rng: np.random.Generator):
    w, h = world.meta["size_px"]
    for _ in range(n):
        col, row = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        lon, lat = world.px_to_lonlat(col, row)
        yield (float(lon), float(lat), float(rng.uniform(40, 90)), *rng.normal(0, 3, 2), float(rng.uniform(0, 360)))


def bench_render(world, frames: int, seed: int, tmp: pathlib.Path) -> dict[str, tuple[float, float]]:
    """ms per frame: our renderer, the full capture (JPEG + EXIF/XMP + files) and the naive baseline."""
    cam = CameraModel()
    rng = np.random.default_rng(seed)
    poses = list(_poses(world, frames, rng))
    world.level(3)  # build the pyramid once (as a long-running camera does)
    ours, naive, capture = [], [], []
    tc = TriggeredCamera(world, tmp / "images", seed=seed)
    for i, (lon, lat, alt, roll, pitch, yaw) in enumerate(poses):
        t0 = time.perf_counter()
        render_frame(world, cam, lon_deg=lon, lat_deg=lat, alt_agl_m=alt, roll_deg=roll, pitch_deg=pitch,
                     yaw_deg=yaw, rng=i)
        ours.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        h = ground_homography(cam, world.georef, lon, lat, alt, roll, pitch, yaw)
        view = cv2.warpPerspective(world.ortho, h, (cam.width_px, cam.height_px), flags=cv2.INTER_LINEAR)
        finish(view, RenderParams(), np.random.default_rng(i))
        naive.append((time.perf_counter() - t0) * 1e3)
        if i < max(20, frames // 4):
            t0 = time.perf_counter()
            tc.capture(CaptureEvent(i + 1, 0, lat, lon, world.ground_alt_m + alt, alt, roll, pitch, yaw))
            capture.append((time.perf_counter() - t0) * 1e3)
    return {"ours": _stats(ours), "naive": _stats(naive), "capture": _stats(capture)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--world", type=pathlib.Path, default=None, help="existing world (skip generation)")
    ap.add_argument("--size-m", default="1200x900")
    ap.add_argument("--gsd-m", type=float, default=0.1)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix="bench_render_") as td:
        tmp = pathlib.Path(td)
        rows = []
        if args.world is None:
            size = tuple(float(v) for v in args.size_m.split("x"))
            print(f"generating {args.size_m} m at {args.gsd_m} m/px (twice: paint only, then with files) ...",
                  file=sys.stderr)
            wt = bench_world(tmp / "world", size, args.gsd_m, args.seed)
            wdir = tmp / "world"
            rows += [(f"world {args.size_m} m @ {args.gsd_m} m: paint (in memory)", f"{wt['paint_s']:.1f} s", "target < 30 s"),
                     ("world: generate_world incl. GeoTIFF/PNG writes", f"{wt['total_s']:.1f} s", ""),
                     ("world: load_world (GeoTIFF + truth)", f"{wt['load_s']:.1f} s", "")]
        else:
            wdir = args.world
        world = load_world(wdir, truth=False)
        r = bench_render(world, args.frames, args.seed, tmp)
        o, n, c = r["ours"], r["naive"], r["capture"]
        rows += [
            (f"render 640x480 (ROI + pyramid), {args.frames} frames", f"{o[0]:.2f} / {o[1]:.2f} ms", "median / p95; target < 20 ms"),
            ("baseline: warp of the whole ortho", f"{n[0]:.2f} / {n[1]:.2f} ms", f"x{n[0] / o[0]:.1f} slower (median)"),
            ("capture: render + JPEG + EXIF/XMP + truth files", f"{c[0]:.2f} / {c[1]:.2f} ms", "median / p95"),
        ]
    width = max(len(a) for a, _, _ in rows)
    print(f"{'measure'.ljust(width)}  {'value':>18}  note")
    for a, b, note in rows:
        print(f"{a.ljust(width)}  {b:>18}  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
