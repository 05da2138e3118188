#!/usr/bin/env python3
"""Road detection benchmark: speed at 640x480 on one core, accuracy against truth.

Prints one table. Everything runs in this process: the thesis baseline on the same
images as the k-means and default detectors, so ratios are like for like.

* speed: per-frame ms of the k-means path between recalibrations and at
  recalibration, the thesis mode, and the default detector (with and without a
  prior raster), over rendered 640x480 frames of a synthetic world;
* synthetic world (seed 3, never trained on): per-frame IoU / precision / recall
  against the world truth with seeds from the truth and the prior raster, and the
  fused global map (RoadMapper over the whole survey, rover-start seed + prior);
* real masks: the 17 HELD-OUT ETH CIL tiles (tools/train_roads.py never reads them)
  and the 2 DeepGlobe pairs, seed = max of the mask's distance transform.

Usage: ``python bench/roads.py [--out-dir DIR] [--quick]``
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import tempfile
import time

os.environ["OMP_NUM_THREADS"] = "1"
os.environ["OPENBLAS_NUM_THREADS"] = "1"
os.environ["MKL_NUM_THREADS"] = "1"

import cv2
import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.roads.datasets import eth_cil_ids, eth_cil_split, load_deepglobe, load_eth_cil
from gcs.roads.detect import DetectParams, RoadDetector
from gcs.roads.metrics import Scores, score_masks, seed_from_mask
from gcs.roads.roadmap import RoadMapParams, RoadMapper
from tests.roads.worldkit import blockage_cuts, frame_seed, fuse_survey, make_survey

SHARED = REPO.parent / "shared" / "data"
MODES = ("thesis", "kmeans", "default")


def _timed(fn) -> tuple[float, float]:
    """(CPU ms of this single-threaded process, wall ms) of one call."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = fn()
    return (time.process_time() - c0) * 1e3, (time.perf_counter() - w0) * 1e3, out


def _med(v: list[tuple[float, float]]) -> str:
    return f"{statistics.median(c for c, _ in v):.1f} cpu / {statistics.median(w for _, w in v):.1f} wall"


def speed_rows(frames, rows: list[tuple[str, str, str]]) -> None:
    """Per-frame timings over the rendered frames (cycled to 60 frames)."""
    seq = [frames[i % len(frames)] for i in range(60)]
    seeds = [[frame_seed(f) or (320, 240)] for f in seq]
    det = RoadDetector(DetectParams(mode="kmeans"), rng=0)
    det.detect(seq[0].image_bgr, seeds[0])  # warm-up (OpenCV lazy init)
    det = RoadDetector(DetectParams(mode="kmeans"), rng=0)
    between, recal = [], []
    for f, sd in zip(seq, seeds):
        c, w, r = _timed(lambda f=f, sd=sd: det.detect(f.image_bgr, sd))
        (recal if r.recalibrated else between).append((c, w))
    rows.append(("speed", "kmeans between recalibrations (ms/frame, median)", f"{_med(between)}  (target <= 10)"))
    rows.append(("speed", "kmeans at recalibration (ms/frame, median)", f"{_med(recal)}  (target <= 50; n={len(recal)})"))
    th = RoadDetector(DetectParams(mode="thesis"), rng=0)
    t_th = [_timed(lambda f=f, sd=sd: th.detect(f.image_bgr, sd))[:2] for f, sd in zip(seq[:8], seeds[:8])]
    rows.append(("speed", "thesis mode (ms/frame, median)", _med(t_th)))
    dd = RoadDetector(DetectParams(mode="default"), rng=0)
    dd.detect(seq[0].image_bgr, seeds[0])  # warm-up
    t_d = [_timed(lambda f=f, sd=sd: dd.detect(f.image_bgr, sd))[:2] for f, sd in zip(seq, seeds)]
    t_dp = [_timed(lambda f=f, sd=sd: dd.detect(f.image_bgr, sd, prior_mask=f.prior))[:2] for f, sd in zip(seq, seeds)]
    rows.append(("speed", "default detector (ms/frame, median)", f"{_med(t_d)}  (target <= 50)"))
    rows.append(("speed", "default detector + prior raster (ms/frame, median)", f"{_med(t_dp)}  (p90 cpu {np.percentile([c for c, _ in t_dp], 90):.1f})"))
    mapper = RoadMapper(rng=0)
    t_m = [_timed(lambda f=f, sd=sd: mapper.add_frame(f.image_bgr, f.H_img_to_ortho, seeds_px=sd))[:2] for f, sd in zip(frames, seeds)]
    rows.append(("speed", "RoadMapper.add_frame, default (ms/frame, median)", _med(t_m)))
    ratio = statistics.median(c for c, _ in t_th) / statistics.median(c for c, _ in between)
    rows.append(("speed", "ratio thesis / kmeans-between (cpu)", f"{ratio:.0f}x"))


def _fmt(s: Scores) -> str:
    return f"IoU {s.iou:.3f}  P {s.precision:.3f}  R {s.recall:.3f}"


def world_rows(survey, rows: list[tuple[str, str, str]]) -> None:
    for mode in MODES:
        det = RoadDetector(DetectParams(mode=mode), rng=0)
        for use_prior in (False, True):
            sc = []
            for f in survey.frames:
                seed = frame_seed(f)
                if seed is None:
                    continue
                r = det.detect(f.image_bgr, [seed], prior_mask=f.prior if use_prior else None)
                sc.append(score_masks(r.mask, f.truth, f.footprint))
            label = f"frames ({len(sc)}), {mode}" + (" + prior" if use_prior else "")
            rows.append(("synthetic", label, _fmt(Scores.mean(sc))))
    for mode in MODES:
        road, seen = fuse_survey(survey, RoadMapper(RoadMapParams(detect=DetectParams(mode=mode)), rng=0))
        rows.append(("synthetic", f"fused global map, {mode} (seen {seen.mean():.0%} of world)", _fmt(score_masks(road, survey.truth, seen))))
    # blockages: prior-road pixels inside a blockage (and not truth road) that the map calls road
    road, seen = fuse_survey(survey, RoadMapper(rng=0))
    blocked = _blockage_raster(survey) & ~survey.truth & seen
    if blocked.any():
        rows.append(("synthetic", "seen blockage pixels on prior roads mapped as road (default)",
                     f"{(road & blocked).sum() / blocked.sum():.1%} of {int(blocked.sum())} px"))
    for mode in ("kmeans", "default"):
        r_m, s_m = (road, seen) if mode == "default" else fuse_survey(survey, RoadMapper(RoadMapParams(detect=DetectParams(mode=mode)), rng=0))
        cuts = [c for c in blockage_cuts(survey, r_m, s_m) if c[1]]
        rows.append(("synthetic", f"seen blockages cut in the fused map ({mode})",
                     f"{sum(c[2] for c in cuts)}/{len(cuts)}  " + " ".join(f"{k}:{'cut' if c else 'OPEN'}" for k, _, c in cuts)))


def _blockage_raster(survey) -> np.ndarray:
    """Blockage footprints (polygons filled, points as 4 m discs) on the prior raster, in ortho px."""
    import json

    prior = np.zeros(survey.truth.shape, np.uint8)
    for xy, wm in survey.prior_lines:
        cv2.polylines(prior, [np.round(xy).astype(np.int32).reshape(-1, 1, 2)], False, 1, thickness=max(1, int(wm / survey.gsd_m)))
    blk = np.zeros(survey.truth.shape, np.uint8)
    for f in json.loads((survey.world_dir / "blockages.geojson").read_text()).get("features", []):
        g = f["geometry"]
        rings = [g["coordinates"]] if g["type"] == "Point" else (g["coordinates"] if g["type"] == "Polygon" else [])
        for ring in rings:
            a = np.asarray(ring, float).reshape(-1, 2)
            x, y = survey.georef.lonlat_to_pixel(a[:, 0], a[:, 1])
            pts = np.round(np.stack([np.atleast_1d(x), np.atleast_1d(y)], -1)).astype(np.int32)
            if g["type"] == "Point":
                cv2.circle(blk, tuple(int(v) for v in pts[0]), int(4.0 / survey.gsd_m), 1, -1)
            else:
                cv2.fillPoly(blk, [pts.reshape(-1, 1, 2)], 1)
    return blk.astype(bool) & prior.astype(bool)


def real_rows(rows: list[tuple[str, str, str]]) -> None:
    eth = SHARED / "roads_eth_cil"
    dg = SHARED / "roads_deepglobe"
    sets = []
    if eth.is_dir():
        _, hold = eth_cil_split(eth_cil_ids(eth))
        sets.append((f"ETH CIL held-out ({len(hold)})", load_eth_cil(eth, hold), None))
    if dg.is_dir():
        sets.append(("DeepGlobe pairs (2)", load_deepglobe(dg), 0.5))
    pooled = []
    for name, data, gsd in sets:
        means = {}
        for mode in MODES:
            sc = [score_masks(RoadDetector(DetectParams(mode=mode, gsd_m=gsd), rng=0).detect(d.image_bgr, [seed_from_mask(d.mask)]).mask, d.mask)
                  for d in data]
            means[mode] = Scores.mean(sc)
            rows.append(("real", f"{name}, {mode}", _fmt(means[mode])))
        if means["thesis"].iou > 0:
            rows.append(("real", f"{name}: default / thesis IoU", f"{means['default'].iou / means['thesis'].iou:.2f}x  (target >= 2.5x)"))
        pooled.append((len(data), means))
    if len(pooled) > 1:
        n = sum(k for k, _ in pooled)
        for mode in ("thesis", "default"):
            rows.append(("real", f"all held-out real ({n}), {mode}: mean IoU", f"{sum(k * m[mode].iou for k, m in pooled) / n:.3f}"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out-dir", type=pathlib.Path, default=None, help="keep the world and frames here")
    ap.add_argument("--size-m", type=float, nargs=2, default=(320.0, 240.0), help="synthetic world size (m)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    rows: list[tuple[str, str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        out = args.out_dir or pathlib.Path(tmp)
        print(f"rendering a {args.size_m[0]:.0f}x{args.size_m[1]:.0f} m world (seed 3) ...", file=sys.stderr)
        survey = make_survey(out, seed=3, size_m=tuple(args.size_m), passes=3)
        print(f"{len(survey.frames)} frames; timing ...", file=sys.stderr)
        speed_rows(survey.frames, rows)
        print("synthetic accuracy ...", file=sys.stderr)
        world_rows(survey, rows)
    print("real masks ...", file=sys.stderr)
    real_rows(rows)
    w1 = max(len(r[1]) for r in rows)
    print(f"{'group':<10} {'measure':<{w1}} value")
    for g, m, v in rows:
        print(f"{g:<10} {m:<{w1}} {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
