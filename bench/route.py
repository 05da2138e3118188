"""Rover routing benchmark: RRT vs the thesis' RRT, OMPL RRTConnect / BIT* and the grid optimum.

Maps: generated street-grid and organic road rasters (:mod:`gcs.routing.maps`, seed 0) at
1000² and 2000² px; per map ``--seeds`` start/goal pairs (``pick_endpoints(rng=1000 + seed)``,
at least 0.6 x size apart), all planners on the same pairs in this process.

References per pair: the 8-connected grid optimum (Dijkstra, ``grid``) and the any-angle
length ``min(pulled 8-connected, pulled 16-connected)`` (string-pulled optimal grid paths).

Planners:

* ``rrt``         - :func:`gcs.routing.rrt.plan_rrt` (defaults), smoothed;
* ``astar``       - :func:`gcs.routing.astar.plan_grid` (8-connected optimum, string-pulled);
* ``thesis-rrt``  - :func:`gcs.routing.rrt.plan_thesis_rrt` (uniform road samples, nearest
  node by brute force, distance cap 40 px, 20000 samples), same smoothing;
* ``ompl-rrtc``   - OMPL RRTConnect, ``--ompl-s`` s, then ``simplifySolution``;
* ``ompl-bitstar``- OMPL BIT*, path-length objective, ``--ompl-s`` s.

OMPL checks states on the road raster (nearest pixel) with a motion resolution of 0.5 px;
``onroad`` counts its paths that also pass the exact supercover check the other planners
satisfy by construction. ``ms ÷ astar`` is the per-pair time ratio to the grid planner
(median), the load-independent speed figure. The RRT's segment lookup table is built once per process before
timing starts (as OMPL's planners are constructed outside ``solve``). Timing columns are wall-clock medians on a shared machine; read
them as ratios between rows. Run: ``python bench/route.py [--seeds 20] [--sizes 1000,2000]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import defaultdict

import numpy as np

from gcs.routing.astar import GridParams, plan_grid
from gcs.routing.collision import path_free
from gcs.routing.maps import make_map, pick_endpoints
from gcs.routing.result import path_length_px
from gcs.routing.rrt import RrtParams, ThesisRrtParams, plan_rrt, plan_thesis_rrt


def _ompl(mask: np.ndarray, s, g, planner: str, seconds: float, seed: int):
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(seed + 1)
    h, w = mask.shape
    space = ob.RealVectorStateSpace(2)
    b = ob.RealVectorBounds(2)
    b.setLow(0, -0.49); b.setHigh(0, w - 0.51)
    b.setLow(1, -0.49); b.setHigh(1, h - 0.51)
    space.setBounds(b)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda st: bool(mask[int(st[1] + 0.5), int(st[0] + 0.5)]))
    a = space.allocState(); a[0], a[1] = float(s[0]), float(s[1])
    z = space.allocState(); z[0], z[1] = float(g[0]), float(g[1])
    ss.setStartAndGoalStates(a, z)
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(0.5 / max(h, w))
    if planner == "ompl-bitstar":
        ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        ss.setPlanner(og.BITstar(si))
    else:
        ss.setPlanner(og.RRTConnect(si))
    t0 = time.perf_counter()
    ss.solve(seconds)
    ok = ss.haveExactSolutionPath()
    if ok and planner == "ompl-rrtc":
        ss.simplifySolution()
    ms = (time.perf_counter() - t0) * 1000.0
    if not ok:
        return False, ms, None, None
    p = ss.getSolutionPath()
    pts = np.array([(p.getState(i)[0], p.getState(i)[1]) for i in range(p.getStateCount())])
    return True, ms, path_length_px(pts), path_free(mask, pts)


def _timed(fn, *a, **k):
    t0 = time.perf_counter()
    r = fn(*a, **k)
    return r, (time.perf_counter() - t0) * 1000.0


def bench_map(kind: str, size: int, seeds: int, ompl_s: float, planners: list[str]) -> dict:
    mask = make_map(kind, size, seed=0)
    rows: dict[str, list[tuple]] = defaultdict(list)
    for seed in range(seeds):
        s, g = pick_endpoints(mask, rng=1000 + seed)
        ref8, ms8 = _timed(plan_grid, mask, s, g)
        ref16 = plan_grid(mask, s, g, params=GridParams(neighbours=16))
        grid_len = ref8.stats["grid_length_px"]
        aa = min(ref8.length_px, ref16.length_px)
        rows["astar"].append((True, ms8, ref8.length_px / grid_len, ref8.length_px / aa, True, 1.0))
        for name in planners:
            if name == "rrt":
                r, ms = _timed(plan_rrt, mask, s, g, rng=seed, params=RrtParams())
                rows[name].append((r.ok, ms, r.length_px / grid_len, r.length_px / aa, r.ok, ms / ms8))
            elif name == "thesis-rrt":
                r, ms = _timed(plan_thesis_rrt, mask, s, g, rng=seed, params=ThesisRrtParams())
                rows[name].append((r.ok, ms, r.length_px / grid_len, r.length_px / aa, r.ok, ms / ms8))
            else:
                ok, ms, length, onroad = _ompl(mask, s, g, name, ompl_s, seed)
                rows[name].append((ok, ms, (length or np.inf) / grid_len, (length or np.inf) / aa, onroad,
                                   ms / ms8))
        print(f"  {kind} {size} seed {seed}: " + " ".join(
            f"{n}={'ok' if v[-1][0] else 'FAIL'}" for n, v in rows.items()), file=sys.stderr, flush=True)
    return rows


def _summary(rows: list[tuple]) -> dict:
    ok = [r for r in rows if r[0]]
    med = lambda xs: statistics.median(xs) if xs else float("nan")
    return {
        "success": len(ok), "n": len(rows),
        "median_ms": med([r[1] for r in rows]),
        "ms_over_astar": med([r[5] for r in rows]),
        "len_over_grid": med([r[2] for r in ok]),
        "len_over_anyangle": med([r[3] for r in ok]),
        "max_over_anyangle": max([r[3] for r in ok], default=float("nan")),
        "onroad": sum(1 for r in ok if r[4]),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--sizes", default="1000,2000")
    ap.add_argument("--kinds", default="grid,organic")
    ap.add_argument("--ompl-s", type=float, default=1.0, help="OMPL time budget per query (s)")
    ap.add_argument("--planners", default="rrt,thesis-rrt,ompl-rrtc,ompl-bitstar")
    ap.add_argument("--json", help="also write the summary here")
    args = ap.parse_args(argv)
    planners = args.planners.split(",")
    from gcs.routing.collision import offset_table

    offset_table(int(RrtParams().step_px))  # the RRT's per-process segment table (~0.2 s, cached)
    table = {}
    for size in map(int, args.sizes.split(",")):
        for kind in args.kinds.split(","):
            print(f"map {kind} {size}²", file=sys.stderr, flush=True)
            rows = bench_map(kind, size, args.seeds, args.ompl_s, planners)
            table[f"{kind}-{size}"] = {name: _summary(r) for name, r in rows.items()}
    print("| map | planner | success | median ms | ms ÷ astar | len ÷ grid opt | len ÷ any-angle (median) "
          "| (max) | on road |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mp, res in table.items():
        for name in ["rrt", "astar", *[p for p in planners if p != "rrt"]]:
            if name not in res:
                continue
            r = res[name]
            print(f"| {mp} | {name} | {r['success']}/{r['n']} | {r['median_ms']:.0f} | {r['ms_over_astar']:.2f} | "
                  f"{r['len_over_grid']:.3f} | {r['len_over_anyangle']:.3f} | {r['max_over_anyangle']:.3f} | "
                  f"{r['onroad']}/{r['success']} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(table, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
