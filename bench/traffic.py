#!/usr/bin/env python3
"""Several rovers on one generated world: groups (pairs by default) of routes on its prior road
network, driven with and without the traffic controller (:mod:`gcs.routing.traffic`).

The world (``python -m sitl world --seed S --out DIR``, written to ``/tmp/traffic_world_S`` unless
``--world`` names one) gives the prior centrelines and their widths (``prior_roads.geojson``). Per
group: a shortest route on the network (ends 150-450 m apart), then ``--rovers - 1`` more,
``random`` (independent, ends 150-450 m apart), ``reverse`` (from near the first's goal to near its
start: head-on on every shared road) or ``overlap`` (between nodes 15-60 m from two points of the
first's route, in either direction: a shared piece driven the same way or the other). Every start
and goal keeps >= 6 m off the other routes (a rover parked on another's way blocks it for good,
which the controller reports but cannot cure). With ``--keep-right`` each route is offset to the
right of its centreline where the road is wide enough for two lanes 4.5 m apart. Rovers 1 m wide
at 1.5-2.5 m/s are stepped in time (tests/routing/traffic_sim.py), the controller called every
``--call-s`` with the live positions, the free half-width from the nearest centreline's width.

Printed per group: the zones of the first call (kinds, one-lane ones), the least body gap driven
without the controller and with it, how many arrived, the total wait, calls ending in ``no-hold``,
deadlocks untied (``broken``) and calls with one left, and the controller's time per call (ms,
median and max).

    python bench/traffic.py --seed 1 --pairs 15 [--rovers 2] [--keep-right]
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import subprocess
import sys
from collections import Counter

import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.routing.traffic import TrafficController, TrafficStatus  # noqa: E402
from gcs.survey.roadnet import load_road_network  # noqa: E402
from tests.routing.traffic_sim import SimRover, simulate  # noqa: E402

HALF_WIDTH_M = 0.5
MODES = ("random", "reverse", "overlap")
LANE_HALF_GAP_M = 2.25  # two lanes 4.5 m apart: 3 m between 1 m wide rovers + the 0.5 m margin


def _world(seed: int, world: str | None) -> pathlib.Path:
    out = pathlib.Path(world) if world else pathlib.Path(f"/tmp/traffic_world_{seed}")
    if not (out / "prior_roads.geojson").exists():
        subprocess.run([sys.executable, "-m", "sitl", "world", "--seed", str(seed), "--out", str(out)], check=True,
                       cwd=REPO)
    return out


class Roads:
    """The prior network in a local metric frame, with edge widths and a half-width lookup."""

    def __init__(self, world: pathlib.Path) -> None:
        import shapely
        from scipy.sparse.csgraph import connected_components

        self.net = load_road_network(world / "prior_roads.geojson")
        self.o = self.net.xy_m.mean(axis=0)
        self.xy = self.net.xy_m - self.o
        feats = json.loads((world / "prior_roads.geojson").read_text())["features"]
        width = {str(f["properties"]["id"]): float(f["properties"]["width_m"]) for f in feats}
        self.edge_w = {(int(u), int(v)): width.get(r, 6.0) for (u, v), r in zip(self.net.edges, self.net.road_id)}
        lines, self.line_w = [], []
        for f in feats:
            ll = np.asarray(f["geometry"]["coordinates"], float)
            lines.append(shapely.LineString(self.net.to_xy(ll[:, 0], ll[:, 1]) - self.o))
            self.line_w.append(float(f["properties"]["width_m"]))
        self.tree = shapely.STRtree(lines)
        self.line_w = np.asarray(self.line_w)
        self.graph = self.net.graph()
        _, lab = connected_components(self.graph, directed=False)
        self.nodes = np.flatnonzero(lab == np.bincount(lab).argmax())

    def half_width_at(self, xy: np.ndarray) -> np.ndarray:
        import shapely

        idx = self.tree.query_nearest(shapely.points(np.asarray(xy, float)), all_matches=False)
        return self.line_w[idx[1]] / 2.0

    def route(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Node coordinates of the shortest route a -> b and each segment's road width."""
        from scipy.sparse.csgraph import dijkstra

        dist, pred = dijkstra(self.graph, indices=a, return_predecessors=True)
        if not np.isfinite(dist[b]):
            return None
        path = [b]
        while path[-1] != a:
            path.append(int(pred[path[-1]]))
        path.reverse()
        w = np.array([self.edge_w[(min(u, v), max(u, v))] for u, v in zip(path[:-1], path[1:])])
        return self.xy[path], w


def keep_right(route: np.ndarray, width_m: np.ndarray) -> np.ndarray:
    """Each segment moved right of its centreline by ``LANE_HALF_GAP_M`` where the road holds two lanes
    (``width/2 - half-width - 0.25 >= LANE_HALF_GAP_M``), consecutive ones joined at their lines' meeting."""
    d = np.diff(route, axis=0)
    n = np.column_stack([d[:, 1], -d[:, 0]]) / np.hypot(*d.T)[:, None]  # right of travel
    off = np.where(width_m / 2 - HALF_WIDTH_M - 0.25 >= LANE_HALF_GAP_M, LANE_HALF_GAP_M, 0.0)
    a, b = route[:-1] + n * off[:, None], route[1:] + n * off[:, None]
    pts = [a[0]]
    for k in range(len(a) - 1):
        u, v = b[k] - a[k], b[k + 1] - a[k + 1]
        den = u[0] * v[1] - u[1] * v[0]
        if abs(den) < 1e-6 * np.hypot(*u) * np.hypot(*v):
            pts.append((b[k] + a[k + 1]) / 2)
        else:
            w = a[k + 1] - a[k]
            t = (w[0] * v[1] - w[1] * v[0]) / den
            p = a[k] + t * u
            pts.append(p if np.hypot(*(p - route[k + 1])) < 3 * LANE_HALF_GAP_M else (b[k] + a[k + 1]) / 2)
    pts.append(b[-1])
    return np.asarray(pts)


def _off(route: np.ndarray, pts: np.ndarray) -> float:
    import shapely

    line = shapely.LineString(route)
    return float(min(line.distance(shapely.Point(p)) for p in pts))


def _ends(roads: Roads, rng: np.random.Generator, mode: str, a0: int, a1: int, ra: np.ndarray):
    """Start and goal nodes of a further rover for ``mode`` (see the module docstring), or None."""
    def within(p: np.ndarray, lo: float, hi: float) -> np.ndarray:
        d = np.hypot(*(roads.xy[roads.nodes] - p).T)
        return roads.nodes[(d >= lo) & (d <= hi)]

    if mode == "overlap":  # between nodes near two points of a's route, in either order
        u, v = sorted(rng.uniform(0.1, 0.9, 2))
        near = [within(ra[int(f * (len(ra) - 1))], 15, 60) for f in (u, v)]
        ends = None if min(len(n) for n in near) == 0 else [int(rng.choice(n)) for n in near]
        return ends[::-1] if ends is not None and rng.random() < 0.5 else ends
    if mode == "reverse":
        near, back = within(roads.xy[a1], 20, 70), within(roads.xy[a0], 20, 70)
        return None if len(near) == 0 or len(back) == 0 else [int(rng.choice(near)), int(rng.choice(back))]
    b0, b1 = (int(x) for x in rng.choice(roads.nodes, 2, replace=False))
    return [b0, b1] if 150 <= np.hypot(*(roads.xy[b0] - roads.xy[b1])) <= 450 else None


def _group(roads: Roads, rng: np.random.Generator, mode: str, right: bool, k: int) -> list[np.ndarray]:
    """``k`` routes: a first one, then ``k - 1`` for ``mode``, every start and goal >= 6 m off every
    other route."""
    for _ in range(500):
        a0, a1 = (int(x) for x in rng.choice(roads.nodes, 2, replace=False))
        ra = roads.route(a0, a1) if 150 <= np.hypot(*(roads.xy[a0] - roads.xy[a1])) <= 450 else None
        if ra is None or len(ra[0]) < 8:
            continue
        polys = [keep_right(*ra) if right else ra[0]]
        for _ in range(50 * (k - 1)):
            if len(polys) == k:
                break
            ends = _ends(roads, rng, mode, a0, a1, ra[0])
            rb = None if ends is None or ends[0] == ends[1] else roads.route(*ends)
            if rb is None or len(rb[0]) < 2:
                continue
            pb = keep_right(*rb) if right else rb[0]
            if all(_off(p, pb[[0, -1]]) >= 6.0 and _off(pb, p[[0, -1]]) >= 6.0 for p in polys):
                polys.append(pb)
        if len(polys) == k:
            return polys
    raise RuntimeError(f"no {k} routes found")


def run_group(roads: Roads, rng: np.random.Generator, mode: str, args) -> dict:
    """Drive one group of ``args.rovers`` rovers without and with the controller."""
    polys = _group(roads, rng, mode, args.keep_right, args.rovers)
    speeds = rng.uniform(1.5, 2.5, len(polys))
    lengths = [float(np.hypot(*np.diff(p, axis=0).T).sum()) for p in polys]
    rovers = [SimRover(chr(ord("a") + i), p, HALF_WIDTH_M, float(v)) for i, (p, v) in enumerate(zip(polys, speeds))]
    t_max = sum(ln / v for ln, v in zip(lengths, speeds)) + 120  # room for one after the other
    free = simulate(rovers, None, dt_s=args.dt, t_max_s=t_max)
    every = max(1, round(args.call_s / args.dt))
    res = simulate(rovers, TrafficController(), roads.half_width_at, dt_s=args.dt, call_every=every, t_max_s=t_max)
    zones = Counter(z.kind.value + ("/1-lane" if z.narrow else "") for z in res.plans[0][1].zones)
    no_hold = sum(any(a.status == TrafficStatus.NO_HOLD for a in p.allowances.values()) for _, p in res.plans)
    return {"mode": mode, "len_m": "/".join(f"{ln:.0f}" for ln in lengths), "zones": dict(zones),
            "free_gap_m": free.min_gap_m, "gap_m": res.min_gap_m, "arrived": len(res.arrived),
            "wait_s": sum(res.wait_s.values()), "no_hold": no_hold,
            "deadlock": sum(bool(p.deadlocks) for _, p in res.plans),
            "broken": sum(len(p.broken) for _, p in res.plans), "calls": len(res.call_ms),
            "ms_med": statistics.median(res.call_ms), "ms_max": max(res.call_ms)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=1, help="world seed (default 1)")
    ap.add_argument("--world", default=None, help="an existing world folder instead of /tmp/traffic_world_SEED")
    ap.add_argument("--pairs", type=int, default=15, help="groups per mode (default 15)")
    ap.add_argument("--rovers", type=int, default=2, help="rovers per group (default 2: pairs)")
    ap.add_argument("--dt", type=float, default=0.5, help="simulation step s (default 0.5)")
    ap.add_argument("--call-s", type=float, default=1.0, help="controller period s (default 1)")
    ap.add_argument("--keep-right", action="store_true", help="offset routes to the right on two-lane roads")
    args = ap.parse_args(argv)
    roads = Roads(_world(args.seed, args.world))
    rng = np.random.default_rng(args.seed)
    rows = [run_group(roads, rng, mode, args) for mode in MODES for _ in range(args.pairs)]
    print(f"world seed {args.seed}: {roads.net.n_nodes} nodes, {roads.net.total_length_m:.0f} m of road; "
          f"{args.rovers} rovers a group; keep-right {args.keep_right}; dt {args.dt} s, controller every "
          f"{args.call_s} s")
    print(f"{'mode':8} {'lengths m':>15} {'zones (first call)':34} {'gap free':>8} {'gap':>6} {'arr':>3} "
          f"{'wait s':>7} {'nohold':>6} {'broken':>6} {'dlock':>5} {'calls':>5} {'ms med':>6} {'ms max':>6}")
    for r in rows:
        z = ", ".join(f"{k} x{v}" for k, v in sorted(r["zones"].items())) or "-"
        print(f"{r['mode']:8} {r['len_m']:>15} {z:34} {r['free_gap_m']:8.1f} {r['gap_m']:6.2f} "
              f"{r['arrived']:>3} {r['wait_s']:7.1f} {r['no_hold']:>6} {r['broken']:>6} {r['deadlock']:>5} "
              f"{r['calls']:>5} "
              f"{r['ms_med']:6.1f} {r['ms_max']:6.1f}")
    for mode in MODES:
        sel = [r for r in rows if r["mode"] == mode]
        conflict = [r for r in sel if r["free_gap_m"] < 3.0]
        print(f"{mode}: {len(sel)} groups, {sum(bool(r['zones']) for r in sel)} with zones, {len(conflict)} within "
              f"3 m uncontrolled; controlled: min gap {min(r['gap_m'] for r in sel):.2f} m, all arrived in "
              f"{sum(r['arrived'] == args.rovers for r in sel)}, wait {sum(r['wait_s'] for r in sel):.0f} s in all "
              f"(max {max(r['wait_s'] for r in sel):.0f}), no-hold in {sum(r['no_hold'] > 0 for r in sel)} groups, "
              f"deadlocks untied {sum(r['broken'] for r in sel)}, left in {sum(r['deadlock'] > 0 for r in sel)}; "
              f"ms/call median "
              f"{statistics.median([r['ms_med'] for r in sel]):.1f}, max {max(r['ms_max'] for r in sel):.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
