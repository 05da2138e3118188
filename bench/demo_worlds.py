#!/usr/bin/env python3
"""World sweep: ``gcs demo`` on N generated worlds, judged against each world's ground truth.

Per world it prints: reached goal, blockages crossed (rover track vs ``blockages.geojson``),
share of the rover's track off the true passable roads (``roads_truth.png``, 2 m tolerance),
driven length vs the true shortest passable route (``world.json`` ``rover_route.grid_truth_m``),
wall time, and images ingested vs written by the camera; then the totals.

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

import cv2
import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

#: A track point this close to a true road pixel is on the road (GPS noise and the rover's width).
ON_ROAD_TOL_M = 2.0


def track_metrics(world: pathlib.Path, track_lonlat: list[list[float]]) -> dict[str, float | None]:
    """Driven length (m) and share of track samples (every 1 m) farther than ``ON_ROAD_TOL_M`` from true road."""
    from gcs.geo.georef import GeoReference

    meta = json.loads((world / "world.json").read_text())
    georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    truth = cv2.imread(str(world / "roads_truth.png"), cv2.IMREAD_GRAYSCALE) > 0
    if len(track_lonlat) < 2:
        return {"driven_m": 0.0, "off_road_share": None}
    ll = np.asarray(track_lonlat, float)
    e, n = georef.lonlat_to_pixel(ll[:, 0], ll[:, 1])
    xy = np.column_stack([e, n])
    gsd = float(meta["gsd_m"])
    seg = np.hypot(*np.diff(xy, axis=0).T) * gsd
    driven = float(seg.sum())
    pts = [xy[0]]
    for a, b, d in zip(xy[:-1], xy[1:], seg):
        k = max(1, int(d))
        pts += [a + (b - a) * t for t in np.arange(1, k + 1) / k]
    pts = np.asarray(pts)
    dist_px = cv2.distanceTransform((~truth).astype(np.uint8), cv2.DIST_L2, 5)
    h, w = truth.shape
    c = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
    r = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    off = ~inside | (dist_px[r, c] * gsd > ON_ROAD_TOL_M)
    return {"driven_m": driven, "off_road_share": float(off.mean())}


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
    best = (meta.get("rover_route") or {}).get("grid_truth_m")
    written = len(list((wdir / "images").glob("*.jpg")))
    row.update(reached=bool(summary.get("reached_goal")), crossed=len(crossed),
               crossed_kinds=",".join(c.get("kind", "?") for c in crossed),
               off_road=tm["off_road_share"], driven_m=tm["driven_m"],
               length_ratio=(tm["driven_m"] / best) if best and summary.get("reached_goal") else None,
               ingested=p.get("images_ingested", 0), written=written,
               stretches=_as_dict(p.get("stretches")), stuck=summary.get("stuck_reason"),
               timed_out=summary.get("timed_out"))
    return row


def _fmt(v, spec: str) -> str:
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)


def print_table(rows: list[dict], size: str) -> None:
    """Markdown table per world and a totals line."""
    print(f"\n### gcs demo sweep, {size} m, {len(rows)} worlds\n")
    print("| seed | reached | blockages crossed | track off road | driven / shortest | wall s | images ingested / written "
          "| stretches pass/block/unk | note |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        st = _as_dict(r.get("stretches"))
        note = r.get("error") or r.get("stuck") or ("timeout" if r.get("timed_out") else "")
        print(f"| {r['seed']} | {'yes' if r.get('reached') else 'no'} | {r.get('crossed', '-')}"
              f"{' (' + r['crossed_kinds'] + ')' if r.get('crossed_kinds') else ''} | {_fmt(r.get('off_road'), '.1%')} "
              f"| {_fmt(r.get('length_ratio'), '.2f')} | {r['wall_s']:.0f} | {r.get('ingested', '-')} / {r.get('written', '-')} "
              f"| {st.get('passable', '-')}/{st.get('blocked', '-')}/{st.get('unknown', '-')} | {str(note)[:80]} |")
    ok = [r for r in rows if r.get("reached") and not r.get("crossed")]
    crossed = sum(r.get("crossed") or 0 for r in rows)
    ratios = [r["length_ratio"] for r in rows if r.get("length_ratio")]
    offs = [r["off_road"] for r in rows if r.get("off_road") is not None]
    print(f"\n**total: {len(ok)}/{len(rows)} reached the goal with 0 blockages crossed**; blockages crossed in all: "
          f"{crossed}; median driven/shortest {_fmt(float(np.median(ratios)) if ratios else None, '.2f')}; "
          f"median track off road {_fmt(float(np.median(offs)) if offs else None, '.1%')}; "
          f"images ingested {sum(r.get('ingested', 0) for r in rows)} of {sum(r.get('written', 0) for r in rows)} written; "
          f"wall {sum(r['wall_s'] for r in rows) / 60:.1f} min")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=10, help="number of worlds")
    ap.add_argument("--first-seed", type=int, default=100, help="first world seed (then +1 each)")
    ap.add_argument("--size-m", default="700x500", help="world size WxH in metres")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--timeout-s", type=float, default=420.0, help="per world, wall seconds")
    ap.add_argument("--out", type=pathlib.Path, default=None, help="keep every world's demo folder here")
    ap.add_argument("--json", type=pathlib.Path, default=None, help="also write the rows as JSON")
    args = ap.parse_args(argv)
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
