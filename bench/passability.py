#!/usr/bin/env python3
"""Passability of the known network vs the pixel road map, on generated worlds with ground truth.

For each world seed: generate a world (``sitl.world``), fly a lawnmower over it with the simulated
camera (``sitl.camera.sequence``), run every frame through the live
:class:`gcs.roads.roadmap.RoadMapper`
(prior network misregistered by a random offset, as GPS and mosaic drift do), then compare the
rover's raster two ways in the same process:

* **baseline**: the detector's fused log-odds raster (what the rover was routed on before);
* **passability**: ``RoadMapper.routable`` (stretch verdicts, docs/passability.md).

Printed per world and in total: blockages with a drivable pixel inside (a route could cross
them), blockages with a blocked verdict, share of the truly passable prior road (centrelines,
1 m samples) that is drivable, and the stretch verdicts against truth.

Usage::

    python bench/passability.py --seeds 300-302
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import tempfile
import time

import cv2
import numpy as np
import shapely

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from gcs.geo.georef import GeoReference  # noqa: E402
from gcs.roads.prior import prior_lines_from_geojson  # noqa: E402
from gcs.roads.roadmap import RoadMapper  # noqa: E402
from gcs.roads.stretches import ACROSS  # noqa: E402


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def _lawnmower(georef: GeoReference, size_px, gsd: float, line_m: float = 40.0) -> list[tuple[float, float]]:
    w, h = size_px
    m = 20.0 / gsd
    pts = []
    for k, y in enumerate(np.arange(m, h - m + 1e-6, line_m / gsd)):
        xs = (m, w - m) if k % 2 == 0 else (w - m, m)
        pts += [(xs[0], y), (xs[1], y)]
    lon, lat = georef.pixel_to_lonlat(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
    return [(float(b), float(a)) for a, b in zip(lon, lat)]


def world_figures(seed: int, work: pathlib.Path, size_m: tuple[float, float]) -> dict:
    from sitl.camera import render_sequence
    from sitl.world import generate_world, load_world

    wdir = work / f"world_{seed}"
    generate_world(wdir, seed=seed, size_m=size_m, gsd_m=0.15, blockages=3)
    world = load_world(wdir)
    meta = world.meta
    gsd = float(meta["gsd_m"])
    georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    lines = []
    for lonlat, width in prior_lines_from_geojson(json.loads((wdir / "prior_roads.geojson").read_text())):
        c, r = georef.lonlat_to_pixel(lonlat[:, 0], lonlat[:, 1])
        lines.append((np.column_stack([c, r]), width))
    blocks = []
    for f in json.loads((wdir / "blockages.geojson").read_text())["features"]:
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        c, r = georef.lonlat_to_pixel(ring[:, 0], ring[:, 1])
        blocks.append((f["properties"]["kind"], np.column_stack([c, r])))
    flight = work / f"flight_{seed}"
    render_sequence(wdir, _lawnmower(georef, meta["size_px"], gsd), flight, spacing_m=18.0, altitude_m=60.0,
                    seed=seed)
    rng = np.random.default_rng(seed)
    off = rng.normal(0, 1.2, 2) / gsd
    mapper = RoadMapper(rng=0)
    mapper.set_prior_px(lines, gsd)
    t0 = time.perf_counter()
    n = 0
    for tj in sorted((flight / "truth").glob("*.json")):
        t = json.loads(tj.read_text())
        img = cv2.imread(str(flight / "images" / t["image"]), cv2.IMREAD_COLOR)
        o = off + rng.normal(0, 0.4, 2) / gsd
        h_g2i = np.asarray(t["H_ortho_to_image"], float) @ np.array([[1, 0, o[0]], [0, 1, o[1]], [0, 0, 1]])
        mapper.add_frame(img, np.linalg.inv(h_g2i))
        n += 1
    ms = (time.perf_counter() - t0) / max(n, 1) * 1000
    h, w = world.roads_truth.shape
    canvas = (0, 0, w, h)
    base_road, base_known = mapper.raster(canvas), mapper.seen(canvas) > 0
    new_road, new_known = mapper.routable(canvas)
    out = {"seed": seed, "frames": n, "ms_per_frame": ms, "blockages": len(blocks)}
    for name, road, known in (("baseline", base_road, base_known), ("passability", new_road, new_known)):
        drivable = road & known
        crossable = 0
        for _, poly in blocks:
            m = np.zeros((h, w), np.uint8)
            cv2.fillPoly(m, [np.round(poly).astype(np.int32)], 1)
            crossable += int((drivable & m.astype(bool)).any())
        out[f"{name}_crossable"] = crossable
        out[f"{name}_reach"] = _reach(drivable, world.roads_truth, mapper)
    pm = mapper.passability
    codes = pm.state_codes()
    cen = pm.grid.grid[:, :, ACROSS // 2]
    blocked_verdicts = 0
    for _, poly in blocks:
        cov = shapely.contains_xy(shapely.Polygon(poly), cen[..., 0], cen[..., 1]).mean(1)
        blocked_verdicts += int((codes[cov > 0] == -1).any())
    out["blocked_verdicts"] = blocked_verdicts
    out["stretches"] = pm.counts()
    return out


def _reach(drivable: np.ndarray, truth: np.ndarray, mapper: RoadMapper) -> float:
    """Share of the seen, truly passable prior centreline samples (1 m) within 1 m of a drivable pixel."""
    pm = mapper.passability
    h, w = truth.shape
    dist = cv2.distanceTransform((~drivable).astype(np.uint8), cv2.DIST_L2, 5)
    ok = hit = 0
    for s in pm.stretches:
        if s.layer or pm.frames[s.id] == 0:
            continue
        pts = s.pts_px
        u = np.clip(np.round(pts[:, 0]).astype(int), 0, w - 1)
        v = np.clip(np.round(pts[:, 1]).astype(int), 0, h - 1)
        on = truth[v, u]
        if not on.all():
            continue
        ok += len(u)
        hit += int((dist[v, u] * pm.res_m_px <= 1.0).sum())
    return hit / ok if ok else float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="300-302")
    ap.add_argument("--size-m", default="400x300")
    args = ap.parse_args(argv)
    size = tuple(float(v) for v in args.size_m.lower().split("x"))
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_pass_") as tmp:
        for seed in _seeds(args.seeds):
            rows.append(world_figures(seed, pathlib.Path(tmp), size))
            print(f"seed {seed}: done", file=sys.stderr, flush=True)
    print("\n| seed | frames | road map ms/frame | blockages | crossable: baseline / passability "
          "| blocked verdicts | passable road drivable: baseline / passability | stretches pass/block/unknown |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        st = r["stretches"]
        print(f"| {r['seed']} | {r['frames']} | {r['ms_per_frame']:.0f} | {r['blockages']} | "
              f"{r['baseline_crossable']} / {r['passability_crossable']} | {r['blocked_verdicts']} | "
              f"{r['baseline_reach']:.1%} / {r['passability_reach']:.1%} | "
              f"{st['passable']}/{st['blocked']}/{st['unknown']} |")
    tot = {k: sum(r[k] for r in rows) for k in ("blockages", "baseline_crossable", "passability_crossable",
                                                 "blocked_verdicts")}
    print(f"\n**total**: {tot['blockages']} blockages; crossable on the baseline map {tot['baseline_crossable']}, "
          f"on the passability map {tot['passability_crossable']}; blocked verdicts {tot['blocked_verdicts']}; "
          f"mean passable road drivable {np.mean([r['baseline_reach'] for r in rows]):.1%} (baseline) vs "
          f"{np.mean([r['passability_reach'] for r in rows]):.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
