"""The fleet sweep (issue 22): ``gcs demo --copters N --rovers M`` on the same worlds for each N.

For every world and copter count it prints whether every rover reached its goal, the blockages crossed
and the worst off-road share and excursion among the rovers (the world's truth), the time until every
rover is at its goal (rover clocks, from the mission start) against the slowest rover's oracle (its true
shortest passable route at cruise speed), the closest two rovers came and the closest two copters came
within one altitude band (their own GLOBAL_POSITION_INT); then, per copter count, the median of the time
until every rover is at its goal as a fraction of the one-copter time on the same worlds.

    python bench/fleet_worlds.py --first-seed 8600 --seeds 10 --size-m 1400x1000 --rovers 2 --copters 1,2,3 \\
        --out /tmp/fleet --json /tmp/fleet.json

Each world takes minutes (a 1400x1000 m world: generation ~20 s, survey and drive a few minutes at
speed-up 10); ``--jobs`` runs that many demos at once (each is several processes: keep it at 1-2 on 2 cores).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import math
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np


def make_world(seed: int, copters: int, rovers: int, size: str, out: pathlib.Path) -> pathlib.Path:
    """The world of ``seed`` with homes for the most copters compared, made once for every run."""
    world = out / f"world_{seed}"
    if not (world / "world.json").is_file():
        subprocess.run([sys.executable, "-m", "sitl", "world", "--out", str(world), "--seed", str(seed),
                        "--size-m", size, "--gsd-m", "0.15", "--copters", str(copters), "--rovers", str(rovers)],
                       check=True, stdout=subprocess.DEVNULL)
    return world


def run_one(seed: int, copters: int, rovers: int, size: str, out: pathlib.Path, speedup: float,
            timeout_s: float) -> dict:
    """One fleet demo as a subprocess, on the world :func:`make_world` made."""
    wdir = out / f"seed_{seed}_c{copters}"
    world = out / f"world_{seed}"
    wdir.mkdir(parents=True, exist_ok=True)
    if not (wdir / "world").exists():
        (wdir / "world").symlink_to(world.resolve(), target_is_directory=True)
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "gcs", "demo", "--seed", str(seed), "--size-m", size, "--out", str(wdir),
           "--speedup", str(speedup), "--timeout-s", str(timeout_s), "--api-port", "0",
           "--copters", str(copters), "--rovers", str(rovers), "--keep-world"]
    with open(out / f"seed_{seed}_c{copters}.log", "w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=False).returncode
    row: dict = {"seed": seed, "copters": copters, "rc": rc, "wall_s": round(time.monotonic() - t0, 1)}
    try:
        s = json.loads((wdir / "gcs" / "demo_summary.json").read_text())
    except (OSError, ValueError) as exc:
        row.update(all_reached=False, error=f"no summary ({exc})")
        return row
    rs = s.get("rovers") or [s]
    row.update(all_reached=bool(s.get("reached_goal")), reached=sum(bool(r.get("reached_goal")) for r in rs),
               rovers=len(rs), crossed=sum(len(r.get("blockages_crossed") or []) for r in rs),
               off_road=max((r.get("track_off_road_share") or 0.0) for r in rs),
               max_excursion_m=max((r.get("track_max_excursion_m") or 0.0) for r in rs),
               time_all_s=s.get("time_all_s"), oracle_all_s=s.get("oracle_all_s"),
               time_ratio_all=s.get("time_ratio_all"), min_rover_m=s.get("min_rover_separation_m"),
               min_copter_band_m=s.get("min_copter_separation_same_band_m"),
               images=(s.get("pipeline") or {}).get("images_ingested"),
               lat_p50_s=(s.get("pipeline") or {}).get("image_latency_p50_s"),
               lat_p95_s=(s.get("pipeline") or {}).get("image_latency_p95_s"),
               note=s.get("stuck_reason") or ("timeout" if s.get("timed_out") else ""))
    return row


def _f(v, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def _med(rows: list[dict], key: str) -> str:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return _f(float(np.median(vals)) if vals else None, ".2f")


def print_table(rows: list[dict], size: str, rovers: int) -> None:
    """Per world and copter count, then the medians against one copter."""
    print(f"\n### fleet sweep, {size} m, {rovers} rovers\n")
    print("| seed | copters | all at goal | blockages crossed | worst off road | worst excursion m | time all s "
          "| slowest oracle s | time / oracle | closest rovers m | closest copters in a band m | images "
          "| image-to-map p50 / p95 s | wall s | note |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["seed"], r["copters"])):
        print(f"| {r['seed']} | {r['copters']} | {r.get('reached', 0)}/{r.get('rovers', '-')} | {r.get('crossed', '-')} "
              f"| {_f(r.get('off_road'), '.1%')} | {_f(r.get('max_excursion_m'), '.1f')} | {_f(r.get('time_all_s'), '.0f')} "
              f"| {_f(r.get('oracle_all_s'), '.0f')} | {_f(r.get('time_ratio_all'), '.2f')} | {_f(r.get('min_rover_m'), '.1f')} "
              f"| {_f(r.get('min_copter_band_m'), '.0f') if r.get('min_copter_band_m') is not None else 'never'} "
              f"| {r.get('images', '-')} | {_f(r.get('lat_p50_s'), '.2f')} / {_f(r.get('lat_p95_s'), '.2f')} "
              f"| {r['wall_s']:.0f} | {str(r.get('error') or r.get('note') or '')[:60]} |")
    counts = sorted({r["copters"] for r in rows})
    base = {r["seed"]: r.get("time_all_s") for r in rows if r["copters"] == 1}
    print("\n| copters | worlds all at goal | median time all s | median vs 1 copter (same worlds) | crossed "
          "| image-to-map p50 / p95 s (median of worlds) |")
    print("|---|---|---|---|---|---|")
    for n in counts:
        rs = [r for r in rows if r["copters"] == n]
        ok = [r for r in rs if r.get("all_reached")]
        times = [r["time_all_s"] for r in ok if r.get("time_all_s") is not None]
        ratios = [r["time_all_s"] / base[r["seed"]] for r in ok
                  if r.get("time_all_s") is not None and base.get(r["seed"])]
        print(f"| {n} | {len(ok)}/{len(rs)} | {_f(float(np.median(times)) if times else None, '.0f')} "
              f"| {_f(float(np.median(ratios)) if ratios else None, '.2f')} | {sum(r.get('crossed') or 0 for r in rs)} "
              f"| {_med(rs, 'lat_p50_s')} / {_med(rs, 'lat_p95_s')} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=3, help="number of worlds")
    ap.add_argument("--first-seed", type=int, default=8600)
    ap.add_argument("--size-m", default="1400x1000")
    ap.add_argument("--rovers", type=int, default=2)
    ap.add_argument("--copters", default="1,2,3", help="copter counts to compare, e.g. 1,2,3")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--timeout-s", type=float, default=1200.0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=pathlib.Path, default=None)
    ap.add_argument("--json", type=pathlib.Path, default=None)
    a = ap.parse_args(argv)
    out = a.out or pathlib.Path(tempfile.mkdtemp(prefix="fleet_worlds_"))
    out.mkdir(parents=True, exist_ok=True)
    counts = [int(c) for c in a.copters.split(",")]
    seeds = range(a.first_seed, a.first_seed + a.seeds)
    rows: list[dict] = []
    for s in seeds:
        make_world(s, max(counts), a.rovers, a.size_m, out)
    with concurrent.futures.ThreadPoolExecutor(a.jobs) as pool:
        for n in counts:
            futs = [pool.submit(run_one, s, n, a.rovers, a.size_m, out, a.speedup, a.timeout_s) for s in seeds]
            for fut in concurrent.futures.as_completed(futs):
                r = fut.result()
                rows.append(r)
                print(f"seed {r['seed']} copters {r['copters']}: all at goal {r.get('all_reached')} "
                      f"time all {r.get('time_all_s')} crossed {r.get('crossed')} wall {r['wall_s']:.0f}s "
                      f"{r.get('error') or r.get('note') or ''}", flush=True)
            if a.json:
                a.json.write_text(json.dumps(rows, indent=1, default=str))
    print_table(rows, a.size_m, a.rovers)
    return 0


if __name__ == "__main__":
    sys.exit(main())
