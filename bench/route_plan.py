#!/usr/bin/env python3
"""The daemon's route step on whole generated worlds, with the map a perfect survey would give.

Per world (``sitl world``, seeds ``--first-seed``..): the prior roads become a passability map
whose verdicts come from the world's truth (a stretch over a blockage blocked, the rest passable),
the detector's raster is the true road surface, and the rover's start and goal are the world's.
The route is planned as the daemon plans it (:func:`gcs.daemon.route_plan.plan_rover_route`) and
the polyline the rover would drive (its position, then every item) is judged against
``roads_truth.png`` (:mod:`gcs.geo.track_truth`): off-road share and largest excursion. It
prints, per world and planner mode (``network``: the daemon's default, the prior network first;
``raster``: the raster planner alone, as before), the items, length vs the true shortest route,
the excursion and the planning time.

    python bench/route_plan.py --seeds 5 --size-m 700x500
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


def _scene(world: pathlib.Path):
    import cv2
    import shapely

    from gcs.daemon.types import RoadSnapshot
    from gcs.geo.georef import GeoReference
    from gcs.roads.passability import PassabilityMap
    from gcs.roads.prior import load_prior_lines
    from gcs.roads.routable import routing_layers
    from gcs.routing.network import RoadGraph

    meta = json.loads((world / "world.json").read_text())
    g = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    gsd = float(meta["gsd_m"])
    truth = cv2.imread(str(world / "roads_truth.png"), cv2.IMREAD_GRAYSCALE) > 0
    lines = []
    for ll, width in load_prior_lines(world / "prior_roads.geojson"):
        c, r = g.lonlat_to_pixel(ll[:, 0], ll[:, 1])
        lines.append((np.column_stack([c, r]), width))
    pm = PassabilityMap(lines, gsd, model=False)
    blocks = []
    for f in json.loads((world / "blockages.geojson").read_text())["features"]:
        ring = np.asarray(f["geometry"]["coordinates"][0], float)[:, :2]
        c, r = g.lonlat_to_pixel(ring[:, 0], ring[:, 1])
        blocks.append(shapely.Polygon(np.column_stack([c, r])))
    codes = np.array([-1 if any(shapely.LineString(s.pts_px).intersects(b) for b in blocks) else 1
                      for s in pm.stretches], np.int8)
    pm.state_codes = lambda: codes  # type: ignore[method-assign]
    h, w = truth.shape
    known = np.ones((h, w), bool)
    road, kn = routing_layers(pm, (0, 0, w, h), truth, known, seen=np.full((h, w), 9, np.uint16))
    snap = RoadSnapshot(road, g, 100, known=kn, network=RoadGraph.build(pm.lines))
    start = (meta["rover_start"]["lon_deg"], meta["rover_start"]["lat_deg"])
    goal = (meta["rover_goal"]["lon_deg"], meta["rover_goal"]["lat_deg"])
    return snap, start, goal, meta


def run_world(world: pathlib.Path, planner: str) -> list[dict]:
    from gcs.daemon.route_plan import plan_rover_route
    from gcs.geo.track_truth import load_truth, track_on_truth
    from gcs.settings import Settings

    snap, start, goal, meta = _scene(world)
    truth = load_truth(world)
    rows = []
    for mode in ("network", "raster"):
        s = snap if mode == "network" else type(snap)(snap.road, snap.georef, snap.frames, known=snap.known)
        t0 = time.perf_counter()
        plan = plan_rover_route(s, start, goal, Settings(route_planner=planner))
        ms = (time.perf_counter() - t0) * 1000
        row = {"seed": meta["seed"], "mode": mode, "status": plan.status, "planner": plan.planner, "ms": ms,
               "refused": plan.refused, "items": max(0, len(plan.waypoints_lonlat) - 1)}
        if plan.ok:
            a = track_on_truth(truth, plan.waypoints_lonlat)
            best = (meta.get("rover_route") or {}).get("grid_truth_m")
            row.update(off=a.off_road_share, exc=a.max_excursion_m,
                       ratio=(plan.length_m / best) if best else None)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=7000)
    ap.add_argument("--size-m", default="700x500")
    ap.add_argument("--planner", default="rrt", help="raster planner (rrt | astar)")
    ap.add_argument("--work", type=pathlib.Path, default=None, help="keep the generated worlds here")
    ap.add_argument("--worlds", type=pathlib.Path, nargs="*", default=(),
                    help="existing world folders (e.g. a demo's OUT/world) instead of generated ones")
    args = ap.parse_args(argv)
    from sitl.world import generate_world

    work = args.work or pathlib.Path(tempfile.mkdtemp(prefix="route_plan_"))
    size = tuple(float(v) for v in args.size_m.lower().split("x"))
    print(f"| seed | mode | status | planner | items | length / true shortest | off road | largest excursion m "
          f"| ms |\n|---|---|---|---|---|---|---|---|---|")
    worlds = list(args.worlds)
    for seed in range(args.first_seed, args.first_seed + (0 if worlds else args.seeds)):
        wdir = work / f"world_{seed}"
        if not (wdir / "world.json").is_file():
            generate_world(wdir, seed=seed, size_m=size, gsd_m=0.15)
        worlds.append(wdir)
    for wdir in worlds:
        for r in run_world(wdir, args.planner):
            fmt = lambda v, f: "-" if v is None else format(v, f)  # noqa: E731
            print(f"| {r['seed']} | {r['mode']} | {r['status']}{' (refused)' if r['refused'] else ''} | "
                  f"{r['planner']} | {r['items']} | {fmt(r.get('ratio'), '.2f')} | {fmt(r.get('off'), '.1%')} | "
                  f"{fmt(r.get('exc'), '.1f')} | {r['ms']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
