#!/usr/bin/env python3
"""One survey split among 1, 2 and 3 copters (:func:`gcs.survey.fleet.split_survey`) on generated worlds.

Per world (``sitl world``: its prior roads, home and rover start/goal) the copters' homes are spaced
``--home-spacing-m`` apart eastwards from the world's home, at 60, 70, 80 m (the sim camera, 60 %
front and 30 % side overlap, 8 m/s, as the daemon flies). It prints, per world and fleet size, the
makespan (the slowest copter's transit from home + tour, in s), each share's tour length and
transit, the planning time, when the first 25 %, 50 % and all of the rover's road path are imaged
(``path imaged s``: what lets the rover set off), and the ratios of the 2- and 3-copter makespans to the 1-copter one.
``--variants`` also prints the split with only one of the two band policies per share
(``keep_band_width=True`` / ``False``), with one or eight rounds of cut/plan, without the
early stop, and with the rover's own share always starting at the rover (``rover_first=True``),
for comparison.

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
            "1-round": {"iterations": 1}, "8-rounds": {"iterations": 8}, "no-early-stop": {"balance_tol": 0.0},
            "rover-first": {"rover_first": True}}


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
            front = _front_times(plans, fleet, start)
            side = ["r" if p.waypoints_xy_m.size and _rover_side(p, start) else "h" for p in plans]
            rows.append({"world": world.name, "variant": name, "copters": k, "makespan_s": max(times),
                         "tour_m": [p.length_m for p in plans], "transit_m": transit, "side": side, "front_s": front,
                         "ms": ms})
    return rows


FRACTIONS = (0.25, 0.5, 1.0)


def _imaged_at_s(plan, aircraft, points) -> np.ndarray:
    """When the copter's flight (from home) first passes within its cover radius of each point (inf: never)."""
    from scipy.spatial import cKDTree

    if plan.waypoints_xy_m.size == 0 or len(points) == 0:
        return np.full(len(points), np.inf)
    path = np.vstack((plan.network.to_xy(*aircraft.home_lonlat)[None, :], plan.waypoints_xy_m))
    seg = np.hypot(*np.diff(path, axis=0).T)
    cum = np.concatenate(([0.0], np.cumsum(seg)))
    s = np.arange(0.0, cum[-1] + 2.0, 2.0)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    t = np.where(seg[k] > 0, (s - cum[k]) / np.maximum(seg[k], 1e-9), 0.0).clip(0, 1)
    samples = path[k] + t[:, None] * (path[k + 1] - path[k])
    out = np.full(len(points), np.inf)
    for i, near in enumerate(cKDTree(samples).query_ball_point(points, aircraft.geometry.cover_radius_m)):
        if near:
            out[i] = s[min(near)] / aircraft.speed_m_s
    return out


def _front_times(plans, fleet, rover_xy) -> list[float]:
    """When the first 25 %, 50 % and 100 % of the rover's road path (its corridor points on it) are imaged."""
    import shapely

    line = shapely.LineString(plans[0].corridor.path_xy_m)
    s0 = line.project(shapely.Point(rover_xy))
    pts, when = [], []
    for plan, a in zip(plans, fleet):
        on = plan.corridor.points_xy_m[plan.corridor.on_path]
        pts.append(on)
        when.append(_imaged_at_s(plan, a, on))
    P, T = np.vstack(pts), np.concatenate(when)
    along = np.abs(shapely.line_locate_point(line, shapely.points(P)) - s0)
    return [float(T[along <= f * line.length + 1e-6].max()) for f in FRACTIONS]


def _rover_side(plan, rover_xy) -> bool:
    """Whether the share's tour starts at its point nearest the rover."""
    pts = plan.corridor.points_xy_m
    nearest = pts[int(np.argmin(np.hypot(*(pts - rover_xy).T)))]
    return bool(np.hypot(*(plan.waypoints_xy_m[0] - nearest)) < 1.0)


def _print(rows: list[dict]) -> None:
    print(f"{'world':<12}{'variant':<13}{'n':>2}{'makespan s':>11}{'ratio':>7}{'plan ms':>9}"
          f"{'path imaged s':>17}  shares: tour m (+transit m), r/h: from the rover's / the home's side")
    ratios: dict[tuple[str, int], list[float]] = {}
    fronts: dict[tuple[str, int], list[float]] = {}
    one, one_front = {}, {}
    for r in rows:
        key = (r["world"], r["variant"])
        if r["copters"] == 1:
            one[key], one_front[key] = r["makespan_s"], r["front_s"]
        ratio = r["makespan_s"] / one[key]
        if r["copters"] > 1:
            ratios.setdefault((r["variant"], r["copters"]), []).append(ratio)
            fronts.setdefault((r["variant"], r["copters"]), []).append(
                [t / t1 for t, t1 in zip(r["front_s"], one_front[key])])
        shares = ", ".join(f"{t:.0f} (+{d:.0f}){s}" for t, d, s in zip(r["tour_m"], r["transit_m"], r["side"]))
        front = "/".join(f"{t:.0f}" for t in r["front_s"])
        print(f"{r['world']:<12}{r['variant']:<13}{r['copters']:>2}{r['makespan_s']:>11.0f}{ratio:>7.3f}"
              f"{r['ms']:>9.0f}{front:>17}  {shares}")
    for (variant, k), v in sorted(ratios.items()):
        f = np.mean(fronts[(variant, k)], axis=0)
        print(f"{variant:<13} {k}/1: mean {np.mean(v):.3f}  worst {np.max(v):.3f}  over {len(v)} worlds;"
              f"  path imaged 25/50/100 %: {f[0]:.3f}/{f[1]:.3f}/{f[2]:.3f} of one copter's")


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
