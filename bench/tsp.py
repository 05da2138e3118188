"""Benchmark the survey TSP solvers and the traveling-wave planner; prints markdown tables.

    python bench/tsp.py            # TSPLIB table + wave planner on 100/200/400 road points
    python bench/tsp.py --quick    # fewer GA iterations, smaller instances only

Table 1 (TSPLIB, ``../shared/data/tsplib``): closed tours ÷ the published optimum and
open fixed-start tours (start = node 1) ÷ the best open tour known here (the shortest
of LKH-3 with 10 runs, of every solver in the table, and of the optimal closed tour
minus the start's longer edge); ms per solve. Solvers: LKH-3 via elkai (1 run, what the
planner uses), numpy 2-opt + Or-opt, and the thesis' GA (Kirk's fixed-start open GA,
population 100, 1000 generations) in the same process.

Table 2 (wave planner, thesis §4.1.2): ``n`` road points drawn from the densified
road network of ``osm/pyrosm_test.osm.pbf``, 8 bands from the south-west corner; length
and ms (best of 5) of the planner (elkai 1 run per band), ratios to elkai with 10 runs per band,
to the numpy solver and to the GA per band; and the one-tour length (band cost).

Table 3 (one band): 600, 800 and 1000 of those road points (3 draws each), one open tour from
the corner: the planner's length and ms (best of 3) ÷ the best known (LKH's best: 10 runs of
n trials after its full ascent, or the numpy solver's if shorter).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.survey.corridor import densify
from gcs.survey.roadnet import load_road_network
from gcs.survey.tsp import (
    GaParams,
    TspParams,
    closed_tour,
    distance_matrix,
    ga_open_tour,
    open_tour,
    tour_length,
)
from gcs.survey.tsplib import parse_tour, parse_tsplib
from gcs.survey.wave import path_length, plan_wave

DATA = REPO.parent / "shared" / "data"
OPTIMA = {"eil51": 426, "berlin52": 7542, "st70": 675, "eil76": 538, "pr76": 108159, "kroA100": 21282,
          "lin105": 14379, "ch150": 6528, "a280": 2579}
#: LKH's best here: elkai's default effort (10 runs of n trials) after LKH's own full ascent.
REF = TspParams(runs=10, max_trials=None, trial_work=None, ascent_period=None)


def _timed(fn, *args, repeat=1, **kwargs):
    """Result and best-of-``repeat`` wall time in ms (the machine is shared)."""
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        best = min(best, (time.perf_counter() - t) * 1000.0)
    return out, best


def _open_upper_bound(D, name, opt):
    tour_file = DATA / "tsplib" / f"{name}.opt.tour"
    if not tour_file.exists():
        return float("inf")
    tour = parse_tour(tour_file.read_text())
    k = int(np.flatnonzero(tour == 0)[0])
    return opt - max(D[0, tour[k - 1]], D[0, tour[(k + 1) % len(tour)]])


def tsplib_table(ga: GaParams, names: list[str]) -> None:
    print("| instance | n | closed elkai ÷opt | ms | closed numpy ÷opt | ms | open elkai ÷best | ms "
          "| open numpy ÷best | ms | open GA ÷best | ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        inst = parse_tsplib((DATA / "tsplib" / f"{name}.tsp").read_text(), source=name)
        D, opt = inst.distances(), OPTIMA[name]
        ce, ce_ms = _timed(closed_tour, D, repeat=3)
        cn, cn_ms = _timed(closed_tour, D, solver="numpy", repeat=3)
        oe, oe_ms = _timed(open_tour, D, start=0, repeat=3)
        on, on_ms = _timed(open_tour, D, start=0, solver="numpy", repeat=3)
        og, og_ms = _timed(ga_open_tour, D, start=0, params=ga, rng=0)
        ref = open_tour(D, start=0, params=REF)
        lengths = {k: tour_length(D, t) for k, t in (("e", oe), ("n", on), ("g", og), ("r", ref))}
        best = min(min(lengths.values()), _open_upper_bound(D, name, opt))
        print(f"| {name} | {len(D)} | {tour_length(D, ce, closed=True) / opt:.4f} | {ce_ms:.0f} "
              f"| {tour_length(D, cn, closed=True) / opt:.4f} | {cn_ms:.0f} "
              f"| {lengths['e'] / best:.4f} | {oe_ms:.0f} | {lengths['n'] / best:.4f} | {on_ms:.0f} "
              f"| {lengths['g'] / best:.4f} | {og_ms:.0f} |")


def _ga_wave(points, start, bands, ga):
    """The thesis' wave: the GA per band, chained (same bands as plan_wave)."""
    plan = plan_wave(points, start, bands=bands, solver="numpy", global_tour=False)
    cur, path = np.asarray(start, float), [np.asarray(start, float)]
    for b in range(len(plan.edges_m) - 1):
        dist = np.hypot(*(points - start).T)
        members = np.flatnonzero(np.clip(np.searchsorted(plan.edges_m, dist, side="right") - 1, 0,
                                         len(plan.edges_m) - 2) == b)
        if members.size == 0:
            continue
        D = distance_matrix(np.vstack((cur, points[members])))
        seq = ga_open_tour(D, start=0, params=ga, rng=b)[1:] - 1
        path.extend(points[members[seq]])
        cur = points[members[seq[-1]]]
    return path_length(np.asarray(path))


def wave_table(ga: GaParams, sizes: list[int], bands: int = 8) -> None:
    net = load_road_network(DATA / "osm" / "pyrosm_test.osm.pbf")
    xy, _, _ = densify(net, 10.0)
    start = xy.min(axis=0)
    rng = np.random.default_rng(0)
    print("\n| n | bands | wave ms | wave m | ÷ elkai 10 runs/band | elkai-10 ms | numpy ÷ | numpy ms "
          "| GA ÷ | GA ms | one tour m | band cost | with one tour ms |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        pts = xy[rng.choice(len(xy), n, replace=False)]
        fast, ms = _timed(plan_wave, pts, start, bands=bands, global_tour=False, repeat=5)
        ref, ref_ms = _timed(plan_wave, pts, start, bands=bands, tsp=REF, global_tour=False)
        nump, n_ms = _timed(plan_wave, pts, start, bands=bands, solver="numpy", global_tour=False, repeat=3)
        ga_len, ga_ms = _timed(_ga_wave, pts, start, bands, ga)
        full, full_ms = _timed(plan_wave, pts, start, bands=bands)
        print(f"| {n} | {fast.n_bands} | {ms:.0f} | {fast.length_m:.0f} | {fast.length_m / ref.length_m:.4f} "
              f"| {ref_ms:.0f} | {nump.length_m / ref.length_m:.4f} | {n_ms:.0f} | {ga_len / ref.length_m:.3f} "
              f"| {ga_ms:.0f} | {full.global_tour_m:.0f} | {full.length_m / full.global_tour_m - 1:+.1%} "
              f"| {full_ms:.0f} |")


def one_band_table(sizes: list[int], seeds: tuple[int, ...] = (0, 1, 2)) -> None:
    """One band (one open tour from the start over every point), as a survey over few roads
    or ``--bands 1`` flies it: the planner's tour ÷ the best known (LKH's best, :data:`REF`,
    or any solver's here if shorter)."""
    net = load_road_network(DATA / "osm" / "pyrosm_test.osm.pbf")
    xy, _, _ = densify(net, 10.0)
    start = xy.min(axis=0)
    print("\n| n | seed | one-band tour m | ms | ÷ best | best m | LKH best ms | numpy ÷ best | numpy ms |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        for seed in seeds:
            pts = xy[np.random.default_rng(seed).choice(len(xy), n, replace=False)]
            fast, ms = _timed(plan_wave, pts, start, bands=1, global_tour=False, repeat=3)
            ref, ref_ms = _timed(plan_wave, pts, start, bands=1, tsp=REF, global_tour=False)
            nump, n_ms = _timed(plan_wave, pts, start, bands=1, solver="numpy", global_tour=False)
            best = min(fast.length_m, ref.length_m, nump.length_m)
            print(f"| {n} | {seed} | {fast.length_m:.0f} | {ms:.0f} | {fast.length_m / best:.4f} | {best:.0f} "
                  f"| {ref_ms:.0f} | {nump.length_m / best:.4f} | {n_ms:.0f} |", flush=True)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="GA 200 generations, instances up to 105 nodes")
    args = ap.parse_args(argv)
    if not (DATA / "tsplib").is_dir():
        print(f"bench: shared data not found at {DATA}", file=sys.stderr)
        return 1
    ga = GaParams(iterations=200 if args.quick else 1000)
    names = [k for k in OPTIMA if not args.quick or len(k) and OPTIMA[k] and k not in ("ch150", "a280")]
    print(f"GA: population {ga.population}, {ga.iterations} generations\n")
    tsplib_table(ga, names)
    wave_table(ga, [100, 200] if args.quick else [100, 200, 400])
    one_band_table([600] if args.quick else [600, 800, 1000], (0,) if args.quick else (0, 1, 2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
