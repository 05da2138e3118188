"""What one image costs the daemon, and what a road snapshot costs, on a finished demo's frames.

Replays the frames a ``gcs demo`` placed (its ``gcs/frames.json``, skipped ones left out, in the
order the daemon took them) through the daemon's own stages (:class:`gcs.daemon.DefaultStages`:
mosaic, road detection, stretch passability), one thread, nothing else running, and prints

* CPU seconds per frame: median, p95, and the share of the mosaic, the road detector, the prior
  mask, the stretch features and the fusion (cProfile over the replay);
* the road snapshot for routing at the end: its time, the part of it under the frames' lock, and
  the raster's size.

Several cameras multiply the image rate: at speed-up 10 a 1400x1000 m demo's copter writes about
2.9 images a second, so two copters leave a single-threaded pipeline ~0.17 s a frame.

    python bench/frame_cost.py /tmp/fleet/seed_8700_c1 [--frames N]
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pathlib
import pstats
import sys
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from gcs.daemon import DefaultStages  # noqa: E402
from gcs.settings import Settings  # noqa: E402

#: (file, function) -> the part of a frame's work it is counted in (cumulative time).
PARTS = {("gcs/imagery/mosaic.py", "add"): "mosaic", ("gcs/roads/roadmap.py", "_detect"): "detector",
         ("gcs/roads/roadmap.py", "_prior_mask"): "prior mask", ("gcs/roads/passability.py", "add_frame"): "stretches",
         ("gcs/roads/roadmap.py", "_fuse"): "fusion"}


def _frames(demo: pathlib.Path) -> list[tuple[str, pathlib.Path]]:
    images = json.loads((demo / "gcs" / "frames.json").read_text())["images"]
    out = []
    for im in images:
        if im["status"] == "skipped_redundant":
            continue
        name = im["file"]
        folder = demo / "images" if "/" not in name else demo / f"images_{name.split('/')[0]}"
        out.append((name, folder / name.split("/")[-1]))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demo", type=pathlib.Path, help="a gcs demo --out folder (world/, images*/, gcs/frames.json)")
    ap.add_argument("--frames", type=int, default=None, help="replay only the first N frames")
    args = ap.parse_args(argv)
    world = args.demo / "world"
    meta = json.loads((world / "world.json").read_text())
    settings = Settings.for_world(world, out_dir=args.demo / "frame_cost_out", seed=int(meta["seed"]))
    stages = DefaultStages(settings)
    stages.ground_msl_m = float(meta.get("ground_alt_m", 0.0))
    pipe = stages._pipeline()
    frames = _frames(args.demo)[: args.frames]
    per, prof = [], cProfile.Profile()
    for i, (name, path) in enumerate(frames):
        data = path.read_bytes()
        t = time.process_time()
        prof.enable()
        pipe.process(name, data)
        prof.disable()
        per.append(time.process_time() - t)
        if i % 100 == 0:
            print(f"  {i}/{len(frames)} frames", file=sys.stderr)
    st = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    cum: dict[str, float] = {}
    whole = 0.0  # MosaicPipeline.process, the frame's whole time as the profiler timed it
    for (path, _, fn), (_, _, _, ct, _) in st.items():
        path = path.replace("\\", "/")
        if fn == "process" and path.endswith("gcs/imagery/pipeline.py"):
            whole += ct
        for (suffix, name), col in PARTS.items():
            if fn == name and path.endswith(suffix):
                cum[col] = cum.get(col, 0.0) + ct
    total = float(np.sum(per))
    print(f"{len(per)} frames of {args.demo}: CPU per frame (every thread) median {np.median(per):.3f} s, "
          f"p95 {np.percentile(per, 95):.3f} s, mean {total / len(per):.3f} s")
    print("  share of a frame's time: " + ", ".join(f"{col} {100 * cum.get(col, 0.0) / max(whole, 1e-9):.0f} %"
                                                    for col in PARTS.values()))
    for k in range(2):
        t = time.perf_counter()
        with stages._lock:
            parts = stages._snapshot_parts()
        locked = time.perf_counter() - t
        snap = stages._snapshot_from(parts)
        print(f"  road snapshot {'(first)' if k == 0 else '(again)'}: {time.perf_counter() - t:.2f} s, "
              f"{locked:.2f} s of it under the frames' lock; raster {snap.road.shape[1]}x{snap.road.shape[0]} px")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
