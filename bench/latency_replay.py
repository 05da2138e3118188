"""Image-to-map latency on a finished demo's images, replayed at the pace the cameras wrote them.

Every copter's images of a ``gcs demo`` run (``images/``, ``images_copter2/`` ...) are written again,
into fresh folders, at the times they were first written (their modification times, relative;
``--speed`` replays faster). The daemon's own stages (:class:`gcs.daemon.DefaultStages`: one folder
watcher per copter, the frames' lock, the adjustment) take them as the daemon does,
and a road snapshot for routing is taken every ``--snapshot-s`` as the daemon's outputs task does. No
vehicle simulators run, so a demo's own figures (``bench/fleet_worlds.py``) are higher on 2 cores;
but every configuration here sees the same images at the same times, where two demos fly different
flights (a replan, more frames) and cannot be compared frame for frame.

``--load-cores X`` keeps X cores busy meanwhile (duty-cycled busy loops in other processes, standing in
for what the simulators and the planning worker take in a demo: about 0.9 of a core with 2 copters
and 2 rovers).

For each configuration it prints the latency from a file's arrival to its frame in the road map (or
its skip): p50, p95, max, frames skipped, and the ratio to the first configuration:

* ``in-thread``: the adjustment's background solves in a thread of the daemon (``adjust_workers=0``);
* ``daemon``: the defaults (those solves in a worker process).

    python bench/latency_replay.py /tmp/fleet/seed_9600_c2 [--speed 1] [--frames N]
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import pathlib
import shutil
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent.parent))

from gcs.daemon import DefaultStages  # noqa: E402
from gcs.settings import Settings  # noqa: E402

CONFIGS = {"in-thread": {"adjust_workers": 0}, "daemon": {"adjust_workers": 1}}


def _images(demo: pathlib.Path, limit: int | None) -> list[tuple[float, str, pathlib.Path]]:
    """(mtime, frame-name prefix, file) of every copter's images, in the order they were written."""
    out = []
    for folder in sorted(demo.glob("images*")):
        prefix = "" if folder.name == "images" else folder.name.removeprefix("images_") + "/"
        out += [(p.stat().st_mtime, prefix, p) for p in folder.glob("*.jpg")]
    out.sort()
    return out[:limit] if limit else out


def _burn(share: float) -> None:
    """Busy ``share`` of every 10 ms, forever (a load process)."""
    while True:
        t = time.perf_counter()
        while time.perf_counter() - t < 0.01 * share:
            pass
        time.sleep(0.01 * (1.0 - share))


def _load(cores: float) -> list:
    import multiprocessing

    procs = []
    while cores > 1e-3:
        share = min(1.0, cores)
        procs.append(multiprocessing.get_context("spawn").Process(target=_burn, args=(share,), daemon=True))
        procs[-1].start()
        cores -= share
    return procs


async def _replay(demo: pathlib.Path, images, overrides: dict, speed: float, snapshot_s: float) -> dict:
    world = demo / "world"
    meta = json.loads((world / "world.json").read_text())
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="latency_replay_"))
    try:
        settings = dataclasses.replace(Settings.for_world(world, out_dir=tmp / "out", seed=int(meta["seed"])),
                                       **overrides)
        stages = DefaultStages(settings)
        stages.ground_msl_m = float(meta.get("ground_alt_m", 0.0))
        stop = asyncio.Event()
        folders = {prefix: tmp / (f"images_{prefix[:-1]}" if prefix else "images") for _, prefix, _ in images}
        outcomes: list = []

        async def watch(prefix: str) -> None:
            async for o in stages.watch_images(folders[prefix], stop, prefix):
                outcomes.append(o)

        async def snapshots() -> None:
            while not stop.is_set():
                await asyncio.sleep(snapshot_s)
                await asyncio.to_thread(stages.road_snapshot)

        for f in folders.values():
            f.mkdir(parents=True)
        t0, m0 = time.monotonic(), images[0][0]
        async with asyncio.TaskGroup() as tg:
            for prefix in folders:
                tg.create_task(watch(prefix))
            snap = tg.create_task(snapshots())
            for k, (mtime, prefix, path) in enumerate(images):
                wait = t0 + (mtime - m0) / speed - time.monotonic()
                if wait > 0:
                    await asyncio.sleep(wait)
                (folders[prefix] / path.name).write_bytes(path.read_bytes())
                if k % 100 == 0:
                    print(f"  {k}/{len(images)} images written, {len(outcomes)} taken", flush=True)
            while len(outcomes) < len(images):
                await asyncio.sleep(0.1)
            stop.set()
            snap.cancel()
        lat = np.array(stages.image_latencies_s())
        stages.close()
        skipped = sum(o.status == "skipped_redundant" for o in outcomes)
        return {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)), "max": float(lat.max()),
                "n": int(lat.size), "skipped": skipped}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("demo", type=pathlib.Path, help="a gcs demo --out folder (world/, images*/)")
    ap.add_argument("--speed", type=float, default=1.0, help="replay this many times faster than written")
    ap.add_argument("--frames", type=int, default=None, help="only the first N images")
    ap.add_argument("--snapshot-s", type=float, default=5.0, help="a road snapshot every this many seconds")
    ap.add_argument("--load-cores", type=float, default=0.0, help="keep this many cores busy meanwhile")
    ap.add_argument("--configs", default=",".join(CONFIGS), help=f"comma-separated, of {', '.join(CONFIGS)}")
    args = ap.parse_args(argv)
    images = _images(args.demo, args.frames)
    if not images:
        print(f"no images under {args.demo}/images*", file=sys.stderr)
        return 2
    span = (images[-1][0] - images[0][0]) / args.speed
    print(f"{len(images)} images of {args.demo}, written over {span:.0f} s (replay speed {args.speed:g}, "
          f"{args.load_cores:g} cores kept busy)")
    rows = []
    for name in args.configs.split(","):
        print(f"{name}: {CONFIGS[name]}")
        load = _load(args.load_cores)
        try:
            rows.append((name, asyncio.run(_replay(args.demo, images, CONFIGS[name], args.speed, args.snapshot_s))))
        finally:
            for proc in load:
                proc.terminate()
    base = rows[0][1]
    print("\n| configuration | images | skipped | p50 s | p95 s | max s | p95 / first |")
    print("|---|---|---|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['n']} | {r['skipped']} | {r['p50']:.2f} | {r['p95']:.2f} | {r['max']:.2f} | "
              f"{r['p95'] / max(base['p95'], 1e-9):.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
