#!/usr/bin/env python3
"""One survey split among 1, 2 and 3 copters (:func:`gcs.survey.fleet.split_survey`) on generated worlds.

Per world (``sitl world``: its prior roads, home and rover start/goal) the copters' homes are spaced
``--home-spacing-m`` apart eastwards from the world's home, at 60, 70, 80 m (the sim camera, 60 %
front and 30 % side overlap, 8 m/s, as the daemon flies). It prints, per world and fleet size, the
makespan (the slowest copter's transit from home + tour, in s), each share's tour length and
transit, the planning time, and the ratios of the 2- and 3-copter makespans to the 1-copter one.
``--variants`` also prints the split with only one of the two band policies per share
(``keep_band_width=True`` / ``False``), with one or eight rounds of cut/plan, and without the
early stop, for comparison.

    python bench/fleet_survey.py --seeds 4                       # generate 1400x1000 m worlds in a temp dir
    python bench/fleet_survey.py --worlds /tmp/w1 /tmp/w2 --variants
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

VARIANTS = {"default": {}, "kept-width": {"keep_band_width": True}, "own-bands": {"keep_band_width": False},
            "1-round": {"iterations": 1}, "8-rounds": {"iterations": 8}, "no-early-stop": {"balance_tol": 0.0}}


def run_world(world: pathlib.Path, *, spacing_m: float, variants: list[str]) -> list[dict]:
    from gcs.survey import SurveyParams, camera_by_name, load_road_network
    from gcs.survey.fleet import FleetParams, flight_time_s, make_fleet, split_survey

    meta = json.loads((world / "world.json").read_text())
    net = load_road_network(world / "prior_roads.geojson")
    ll = {k: (meta[k]["lon_deg"], meta[k]["lat_deg"]) for k in ("home", "rover_start", "rover_goal")}
    home = net.to_xy(*ll["home"])
    start, goal = net.to_xy(*ll["rover_start"]), net.to_xy(*ll["rover_goal"])
    params = SurveyParams(global_tour=False)
    rows = []
    for name in variants:
        for k in (1, 2, 3):
            homes = [tuple(map(float, net.to_lonlat(home + np.array([spacing_m * i, 0.0])))) for i in range(k)]
            fleet = make_fleet(homes, camera_by_name("sitl"), base_alt_m=60.0, overlap=0.6, sidelap=0.3,
                               speed_m_s=8.0)
            t0 = time.perf_counter()
            plans = split_survey(net, start, goal, fleet, params, fleet=FleetParams(**VARIANTS[name]))
            ms = 1000 * (time.perf_counter() - t0)
            times = [flight_time_s(p, a) for p, a in zip(plans, fleet)]
            transit = [float(np.hypot(*(net.to_xy(*a.home_lonlat) - p.waypoints_xy_m[0]))) if p.waypoints_xy_m.size
                       else 0.0 for p, a in zip(plans, fleet)]
            rows.append({"world": world.name, "variant": name, "copters": k, "makespan_s": max(times),
                         "tour_m": [p.length_m for p in plans], "transit_m": transit, "ms": ms})
    return rows


def _print(rows: list[dict]) -> None:
    print(f"{'world':<12}{'variant':<13}{'n':>2}{'makespan s':>11}{'ratio':>7}{'plan ms':>9}"
          "  shares: tour m (+transit m)")
    ratios: dict[tuple[str, int], list[float]] = {}
    one = {}
    for r in rows:
        key = (r["world"], r["variant"])
        if r["copters"] == 1:
            one[key] = r["makespan_s"]
        ratio = r["makespan_s"] / one[key]
        if r["copters"] > 1:
            ratios.setdefault((r["variant"], r["copters"]), []).append(ratio)
        shares = ", ".join(f"{t:.0f} (+{d:.0f})" for t, d in zip(r["tour_m"], r["transit_m"]))
        print(f"{r['world']:<12}{r['variant']:<13}{r['copters']:>2}{r['makespan_s']:>11.0f}{ratio:>7.3f}"
              f"{r['ms']:>9.0f}  {shares}")
    for (variant, k), v in sorted(ratios.items()):
        print(f"{variant:<13} {k}/1: mean {np.mean(v):.3f}  worst {np.max(v):.3f}  over {len(v)} worlds")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--first-seed", type=int, default=11)
    ap.add_argument("--size-m", default="1400x1000")
    ap.add_argument("--home-spacing-m", type=float, default=40.0)
    ap.add_argument("--variants", action="store_true", help="also the per-share bands and one-round splits")
    ap.add_argument("--work", type=pathlib.Path, default=None, help="keep the generated worlds here")
    ap.add_argument("--worlds", type=pathlib.Path, nargs="*", default=(),
                    help="existing world folders instead of generated ones")
    args = ap.parse_args()
    from sitl.world import generate_world

    size = tuple(float(v) for v in args.size_m.lower().split("x"))
    work = args.work or pathlib.Path(tempfile.mkdtemp(prefix="fleet_bench_"))
    worlds = list(args.worlds)
    for seed in range(args.first_seed, args.first_seed + (0 if worlds else args.seeds)):
        wdir = work / f"world_{seed}"
        if not (wdir / "world.json").is_file():
            generate_world(wdir, seed=seed, size_m=size, gsd_m=0.5)
        worlds.append(wdir)
    variants = list(VARIANTS) if args.variants else ["default"]
    rows = [r for w in worlds for r in run_world(w, spacing_m=args.home_spacing_m, variants=variants)]
    _print(rows)


if __name__ == "__main__":
    main()
