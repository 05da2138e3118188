#!/usr/bin/env python3
"""World sweep: ``gcs demo`` on N generated worlds, judged against each world's ground truth.

Per world it prints: reached goal, blockages crossed (rover track vs ``blockages.geojson``);
the track against the true passable roads (``roads_truth.png``, the full road surface; the track
sampled every 1 m): the share of it more than 3 m off the road surface, the largest excursion (m)
and whether it left the road as ``gcs demo`` judges it (:mod:`gcs.geo.track_truth`); driven
length vs the true shortest passable route (``world.json`` ``rover_route.grid_truth_m``, on the world's
picture, to which the demo fences the rover); time to
goal on the rover's clock vs an oracle driving that route at the rover's cruise speed (from the
demo's summary, :mod:`gcs.commands.demo_track`); wall time, and images ingested vs written by the
camera. Then the totals, with the median and the worst world of each figure.

Usage::

    python bench/demo_worlds.py --seeds 20 --size-m 700x500            # seeds 100..119
    python bench/demo_worlds.py --seeds 10 --first-seed 200 --size-m 500x400 --out /tmp/sweep

None of these seeds is used for training (``tools/train_passability.py`` uses seeds >= 9000,
``tools/train_roads.py`` 11-16).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

def track_metrics(world: pathlib.Path, track_lonlat: list[list[float]]) -> dict[str, float | bool | None]:
    """Driven length (m) and the road figures of :mod:`gcs.geo.track_truth` (the same check as ``gcs demo``)."""
    from gcs.geo.track_truth import load_truth, track_on_truth

    a = track_on_truth(load_truth(world), track_lonlat or [])
    return {"driven_m": a.driven_m, "off_road_share": a.off_road_share, "max_excursion_m": a.max_excursion_m,
            "left_road": a.left_road() if a.samples else None}


def _as_dict(value) -> dict:
    """A mapping from the summary (older summaries hold its repr as a string)."""
    if isinstance(value, dict):
        return value
    if isinstance(value, str):
        import ast

        try:
            got = ast.literal_eval(value.replace("mappingproxy(", "").rstrip(")"))
            return got if isinstance(got, dict) else {}
        except (ValueError, SyntaxError):
            return {}
    return {}


def run_world(seed: int, size: str, out: pathlib.Path, speedup: float, timeout_s: float) -> dict:
    """One ``gcs demo`` as a subprocess; the figures of its summary and world."""
    wdir = out / f"seed_{seed}"
    t0 = time.monotonic()
    cmd = [sys.executable, "-m", "gcs", "demo", "--seed", str(seed), "--size-m", size, "--out", str(wdir),
           "--speedup", str(speedup), "--timeout-s", str(timeout_s), "--api-port", "0"]
    with open(out / f"seed_{seed}.log", "w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, check=False).returncode
    wall = time.monotonic() - t0
    row: dict = {"seed": seed, "rc": rc, "wall_s": round(wall, 1)}
    try:
        summary = json.loads((wdir / "gcs" / "demo_summary.json").read_text())
    except (OSError, ValueError) as exc:
        row.update(reached=False, error=f"no summary ({exc})")
        return row
    meta = json.loads((wdir / "world" / "world.json").read_text())
    p = summary.get("pipeline", {})
    crossed = summary.get("blockages_crossed") or []
    tm = track_metrics(wdir / "world", summary.get("track_lonlat") or [])
    best = summary.get("true_shortest_m") or (meta.get("rover_route") or {}).get("grid_truth_m")
    written = len(list((wdir / "images").glob("*.jpg")))
    row.update(reached=bool(summary.get("reached_goal")), crossed=len(crossed),
               crossed_kinds=",".join(c.get("kind", "?") for c in crossed),
               off_road=tm["off_road_share"], max_excursion_m=tm["max_excursion_m"], left_road=tm["left_road"],
               driven_m=tm["driven_m"],
               length_ratio=(tm["driven_m"] / best) if best and summary.get("reached_goal") else None,
               time_to_goal_s=summary.get("time_to_goal_s"), oracle_time_s=summary.get("oracle_time_s"),
               time_ratio=summary.get("time_ratio"),
               ingested=p.get("images_ingested", 0), written=written,
               stretches=_as_dict(p.get("stretches")), stuck=summary.get("stuck_reason"),
               timed_out=summary.get("timed_out"))
    return row


def _fmt(v, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


#: The figures the totals give a median and a worst world for: (row key, label, format); larger is worse.
FIGURES = (("off_road", "track off road", ".1%"), ("max_excursion_m", "largest excursion m", ".1f"),
           ("length_ratio", "driven/shortest", ".2f"), ("time_ratio", "time to goal/oracle", ".2f"))


def totals(rows: list[dict]) -> dict[str, dict]:
    """Per figure of :data:`FIGURES`: ``{"median", "worst", "worst_seed", "n"}`` over the worlds that have it."""
    out = {}
    for key, _, _ in FIGURES:
        have = [r for r in rows if r.get(key) is not None and not (isinstance(r[key], float) and math.isnan(r[key]))]
        if not have:
            out[key] = {"median": None, "worst": None, "worst_seed": None, "n": 0}
            continue
        worst = max(have, key=lambda r: r[key])
        out[key] = {"median": float(np.median([r[key] for r in have])), "worst": float(worst[key]),
                    "worst_seed": worst["seed"], "n": len(have)}
    return out


def table_lines(rows: list[dict], size: str) -> list[str]:
    """Markdown table per world, then the totals lines."""
    out = [f"### gcs demo sweep, {size} m, {len(rows)} worlds", "",
           "| seed | reached | blockages crossed | track off road (> 3 m from the true road surface, 1 m samples) "
           "| largest excursion m | left road | driven / shortest | time to goal s (rover clock) | oracle s "
           "| time / oracle | wall s | images ingested / written | stretches pass/block/unk | note |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        st = _as_dict(r.get("stretches"))
        note = r.get("error") or r.get("stuck") or ("timeout" if r.get("timed_out") else "")
        left = "-" if r.get("left_road") is None else ("yes" if r["left_road"] else "no")
        out.append(
            f"| {r['seed']} | {'yes' if r.get('reached') else 'no'} | {r.get('crossed', '-')}"
            f"{' (' + r['crossed_kinds'] + ')' if r.get('crossed_kinds') else ''} | {_fmt(r.get('off_road'), '.1%')} "
            f"| {_fmt(r.get('max_excursion_m'), '.1f')} | {left} | {_fmt(r.get('length_ratio'), '.2f')} "
            f"| {_fmt(r.get('time_to_goal_s'), '.0f')} | {_fmt(r.get('oracle_time_s'), '.0f')} "
            f"| {_fmt(r.get('time_ratio'), '.2f')} | {r['wall_s']:.0f} "
            f"| {r.get('ingested', '-')} / {r.get('written', '-')} "
            f"| {st.get('passable', '-')}/{st.get('blocked', '-')}/{st.get('unknown', '-')} | {str(note)[:80]} |")
    ok = [r for r in rows if r.get("reached") and not r.get("crossed")]
    on_road = [r for r in ok if r.get("left_road") is False]
    crossed = sum(r.get("crossed") or 0 for r in rows)
    out += ["", f"**total: {len(ok)}/{len(rows)} reached the goal with 0 blockages crossed, {len(on_road)}/{len(rows)} "
                f"of them without leaving the road**; blockages crossed in all: {crossed}; left the road: "
                f"{sum(1 for r in rows if r.get('left_road'))}; "
                f"images ingested {sum(r.get('ingested', 0) for r in rows)} of {sum(r.get('written', 0) for r in rows)} "
                f"written; wall {sum(r['wall_s'] for r in rows) / 60:.1f} min",
            "", "| figure | median | worst (seed) | worlds |", "|---|---|---|---|"]
    tot = totals(rows)
    for key, label, spec in FIGURES:
        t = tot[key]
        worst = "-" if t["worst"] is None else f"{_fmt(t['worst'], spec)} ({t['worst_seed']})"
        out.append(f"| {label} | {_fmt(t['median'], spec)} | {worst} | {t['n']} |")
    return out


def print_table(rows: list[dict], size: str) -> None:
    """Print :func:`table_lines`."""
    print("\n" + "\n".join(table_lines(rows, size)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="number of worlds")
    ap.add_argument("--first-seed", type=int, default=100, help="first world seed (then +1 each)")
    ap.add_argument("--size-m", default="700x500", help="world size WxH in metres")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--timeout-s", type=float, default=600.0, help="per world, wall seconds (gcs demo's own default)")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="keep every world's demo folder here")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="also write the rows as JSON")
    ap.add_argument("--copters", default="1",
                    help="copters: N, or several counts to compare on the same worlds (1,2,3); with more than "
                         "one copter or rover the fleet sweep (bench/fleet_worlds.py) runs")
    ap.add_argument("--rovers", type=int, default=1, help="rovers, each to its own goal")
    args = ap.parse_args(argv)
    if args.copters != "1" or args.rovers > 1:  # the fleet: time until every rover is at its goal, per count
        sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
        import fleet_worlds

        fleet = ["--seeds", str(args.seeds), "--first-seed", str(args.first_seed), "--size-m", args.size_m,
                 "--rovers", str(args.rovers), "--copters", args.copters, "--speedup", str(args.speedup),
                 "--timeout-s", str(args.timeout_s)]
        fleet += ["--out", str(args.out)] if args.out else []
        fleet += ["--json", str(args.json)] if args.json else []
        return fleet_worlds.main(fleet)
    out = args.out or pathlib.Path(tempfile.mkdtemp(prefix="demo_worlds_"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        row = run_world(seed, args.size_m, out, args.speedup, args.timeout_s)
        rows.append(row)
        print(f"seed {seed}: reached={row.get('reached')} crossed={row.get('crossed')} wall={row['wall_s']:.0f}s "
              f"{row.get('error') or row.get('stuck') or ''}", file=sys.stderr, flush=True)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=1, default=str))
    print_table(rows, args.size_m)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
