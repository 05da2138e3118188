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
import os
import pathlib
import statistics
import sys
import tempfile
import time

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from sitl.camera import CaptureEvent, TriggeredCamera
from sitl.camera.model import CameraModel, ground_homography
from sitl.camera.render import RenderParams, finish, render_frame, render_view
from sitl.world import generate_world, load_world
from sitl.world.paint import paint_world
from sitl.world.roads import choose_blockages, make_network


def _timed(fn, wall: list[float], cpu: list[float]) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    wall.append((time.perf_counter() - t0) * 1e3)
    cpu.append((time.process_time() - c0) * 1e3)


def _stats(ms: list[float]) -> tuple[float, float]:
    s = sorted(ms)
    return statistics.median(s), s[min(len(s) - 1, int(round(0.95 * (len(s) - 1))))]


def bench_world(out: pathlib.Path, size_m: tuple[float, float], gsd_m: float, seed: int) -> dict[str, float]:
    """Time the in-memory painting alone, then the whole generate_world (with file writes)."""
    size_px = (int(round(size_m[0] / gsd_m)), int(round(size_m[1] / gsd_m)))
    t0, c0 = time.perf_counter(), time.process_time()
    rng = np.random.default_rng(seed)
    net = make_network(rng, size_m)
    blocks = choose_blockages(rng, net, 3)
    cv, _ = paint_world(net, blocks, size_px, gsd_m, rng, seed)
    paint = (time.perf_counter() - t0, time.process_time() - c0)
    del cv
    t0, c0 = time.perf_counter(), time.process_time()
    generate_world(out, seed=seed, size_m=size_m, gsd_m=gsd_m)
    total = (time.perf_counter() - t0, time.process_time() - c0)
    t0, c0 = time.perf_counter(), time.process_time()
    load_world(out)
    load = (time.perf_counter() - t0, time.process_time() - c0)
    return {"paint": paint, "total": total, "load": load}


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
    ours, naive, capture, ours_cpu, naive_cpu, capture_cpu = [], [], [], [], [], []
    tc = TriggeredCamera(world, tmp / "images", seed=seed)
    for i, (lon, lat, alt, roll, pitch, yaw) in enumerate(poses):
        _timed(lambda: render_frame(world, cam, lon_deg=lon, lat_deg=lat, alt_agl_m=alt, roll_deg=roll,
                                    pitch_deg=pitch, yaw_deg=yaw, rng=i), ours, ours_cpu)

        def naive_frame() -> None:
            h = ground_homography(cam, world.georef, lon, lat, alt, roll, pitch, yaw)
            view = cv2.warpPerspective(world.ortho, h, (cam.width_px, cam.height_px), flags=cv2.INTER_LINEAR)
            finish(view, RenderParams(), np.random.default_rng(i))

        _timed(naive_frame, naive, naive_cpu)
        if i < max(20, frames // 4):
            ev = CaptureEvent(i + 1, 0, lat, lon, world.ground_alt_m + alt, alt, roll, pitch, yaw)
            _timed(lambda: tc.capture(ev), capture, capture_cpu)
    return {"ours": _stats(ours), "naive": _stats(naive), "capture": _stats(capture),
            "ours_cpu": _stats(ours_cpu), "naive_cpu": _stats(naive_cpu), "capture_cpu": _stats(capture_cpu)}


def bench_aliasing(world, n: int, alt_m: float, seed: int) -> tuple[float, float]:
    """RMS grey-level error vs a 4x-supersampled reference at ``alt_m``: (ours, naive level-0 warp)."""
    cam = CameraModel()
    big = CameraModel(width_px=4 * cam.width_px, height_px=4 * cam.height_px)
    rng = np.random.default_rng(seed + 1)
    err_ours, err_naive = [], []
    for lon, lat, _alt, roll, pitch, yaw in _poses(world, n, rng):
        h = ground_homography(cam, world.georef, lon, lat, alt_m, roll, pitch, yaw)
        hb = ground_homography(big, world.georef, lon, lat, alt_m, roll, pitch, yaw)
        ref = cv2.resize(cv2.warpPerspective(world.ortho, hb, (big.width_px, big.height_px)),
                         (cam.width_px, cam.height_px), interpolation=cv2.INTER_AREA).astype(float)
        c, r = world.lonlat_to_px(lon, lat)
        ours = render_view(world, cam, h, alt_m, (float(c), float(r))).astype(float)
        naive = cv2.warpPerspective(world.ortho, h, (cam.width_px, cam.height_px)).astype(float)
        err_ours.append(np.sqrt(np.mean((ours - ref) ** 2)))
        err_naive.append(np.sqrt(np.mean((naive - ref) ** 2)))
    return float(np.median(err_ours)), float(np.median(err_naive))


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
            p, t, ld = wt["paint"], wt["total"], wt["load"]
            rows += [(f"world {args.size_m} m @ {args.gsd_m} m: paint (in memory)", f"{p[0]:.1f} s", f"{p[1]:.1f} s", "target < 30 s"),
                     ("world: generate_world incl. GeoTIFF/PNG writes", f"{t[0]:.1f} s", f"{t[1]:.1f} s", ""),
                     ("world: load_world (GeoTIFF + truth)", f"{ld[0]:.1f} s", f"{ld[1]:.1f} s", "")]
        else:
            wdir = args.world
        world = load_world(wdir, truth=False)
        r = bench_render(world, args.frames, args.seed, tmp)
        def ms(key: str) -> str:
            return f"{r[key][0]:.2f} / {r[key][1]:.2f} ms"

        rows += [
            (f"render 640x480 (ROI + pyramid), {args.frames} frames", ms("ours"), ms("ours_cpu"),
             "median / p95; target < 20 ms"),
            ("baseline: warp of the whole ortho", ms("naive"), ms("naive_cpu"),
             f"ratio baseline/ours (median wall) {r['naive'][0] / r['ours'][0]:.2f}"),
            ("capture: render + JPEG + EXIF/XMP + truth files", ms("capture"), ms("capture_cpu"), "median / p95"),
        ]
        alt = 150.0
        ea, en = bench_aliasing(world, 12, alt, args.seed)
        rows.append((f"aliasing at {alt:.0f} m: RMS vs 4x-supersampled view", f"{ea:.1f}", f"{en:.1f}",
                     "ours (pyramid) | naive level-0 warp, grey levels"))
    load = os.getloadavg()[0]
    width = max(len(a) for a, _, _, _ in rows)
    print(f"{'measure'.ljust(width)}  {'wall':>18}  {'cpu':>18}  note")
    for a, wall, cpu, note in rows:
        print(f"{a.ljust(width)}  {wall:>18}  {cpu:>18}  {note}")
    print(f"(load average {load:.1f} on {os.cpu_count()} cores; cv2 threads = 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
