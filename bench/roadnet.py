#!/usr/bin/env python3
"""The learned road network against the hand-feature classifier and the thesis, on held-out real tiles.

Per held-out source (:data:`gcs.roads.datasets.ROADS_TRAIN_HOLDOUT`, the held-out ETH CIL ids and
DeepGlobe pair 343: none of them read by ``tools/train_roadnet.py``) it prints the mean IoU of

* ``learned`` whole mask: the network's mask at its threshold, every pixel (no seed);
* ``learned`` / ``default`` / ``thesis`` seeded: :class:`gcs.roads.detect.RoadDetector` with the seed at
  the mask's deepest road pixel, the road connected to it (as ``bench/roads.py`` scores them);

each run twice where it applies: with the source's nominal GSD given, and with none (as a user with
an unknown tile runs ``gcs roads``). Then the pooled IoU over all held-out tiles, and the network's
per-frame time on a 640x480 frame at 2 threads: GSD 0.1 m given (resampled to its working GSD, as
the daemon runs it) and none (at 640x480).

Usage: ``python bench/roadnet.py [--net ONNX] [--quick]``  (``--quick``: learned only, no thesis)
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.roads.datasets import (DEEPGLOBE_HOLDOUT, SOURCE_GSD_M, LabelledImage, eth_cil_ids, eth_cil_split, load_deepglobe,
                                load_eth_cil, load_roads_train, roads_train_pairs, roads_train_split)
from gcs.roads.detect import DetectParams, RoadDetector
from gcs.roads.learned import RoadNet
from gcs.roads.metrics import Scores, score_masks, seed_from_mask

SHARED = REPO.parent / "shared" / "data"




def held_out_sets() -> list[tuple[str, list[LabelledImage]]]:
    sets: dict[str, list[LabelledImage]] = {}
    rt = SHARED / "roads_train"
    if rt.is_dir():
        for it in load_roads_train(rt, roads_train_split(roads_train_pairs(rt))[1]):
            sets.setdefault(it.name.split("/", 1)[0], []).append(it)
    dg = SHARED / "roads_deepglobe"
    if dg.is_dir():
        sets.setdefault("deepglobe", []).extend(load_deepglobe(dg, list(DEEPGLOBE_HOLDOUT)))
    eth = SHARED / "roads_eth_cil"
    if eth.is_dir():
        sets["eth"] = load_eth_cil(eth, eth_cil_split(eth_cil_ids(eth))[1])
    return sorted(sets.items())


def timing(net: RoadNet) -> list[tuple[str, str]]:
    rng = np.random.default_rng(0)
    frame = cv2.GaussianBlur((rng.random((480, 640, 3)) * 255).astype(np.uint8), (0, 0), 2)
    rows = []
    for label, gsd in (("640x480, GSD 0.1 m given", 0.1), ("640x480, no GSD (full size)", None)):
        net.probability(frame, gsd)
        ts = []
        for _ in range(10):
            t = time.perf_counter()
            net.probability(frame, gsd)
            ts.append((time.perf_counter() - t) * 1e3)
        rows.append((f"learned, ms per frame, {label}", f"median {statistics.median(ts):.1f}  max {max(ts):.1f}"))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--net", type=pathlib.Path, default=None, help="the .onnx network (default: packaged)")
    ap.add_argument("--quick", action="store_true", help="the learned network only")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    net = RoadNet(args.net, threads=2)
    sets = held_out_sets()
    if not sets:
        print(f"no held-out real tiles under {SHARED}", file=sys.stderr)
        return 1
    print(f"network {net.path.name} {net.version}, work GSD {net.work_gsd_m} m, threshold {net.threshold}", file=sys.stderr)
    rows: list[tuple[str, str]] = []
    pooled: dict[str, list[float]] = {}

    def add(key: str, name: str, scores: list[Scores]) -> None:
        m = Scores.mean(scores)
        rows.append((f"{name}: {key}", f"IoU {m.iou:.3f}  P {m.precision:.3f}  R {m.recall:.3f}"))
        pooled.setdefault(key, []).extend(s.iou for s in scores)

    for name, data in sets:
        label = f"{name} ({len(data)})"
        print(f"{label} ...", file=sys.stderr)
        for gsd, tag in ((SOURCE_GSD_M.get(name), "GSD given"), (None, "no GSD")):
            add(f"learned whole mask, {tag}", label, [score_masks(net.mask(d.image_bgr, gsd), d.mask) for d in data])
            modes = ("learned",) if args.quick else ("learned", "default", "thesis")
            for mode in modes:
                if mode == "thesis" and gsd is None:
                    continue  # the thesis has no GSD: one row
                det = lambda: RoadDetector(DetectParams(mode=mode, gsd_m=gsd), rng=0, net=net)  # noqa: E731
                add(f"{mode} seeded, {tag}" if mode != "thesis" else "thesis seeded", label,
                    [score_masks(det().detect(d.image_bgr, [seed_from_mask(d.mask)]).mask, d.mask) for d in data])
    n = max(len(v) for v in pooled.values())
    for key, v in pooled.items():
        rows.append((f"all held-out real ({len(v)}): {key}", f"mean IoU {statistics.fmean(v):.3f}"))
    rows += timing(net)
    w = max(len(r[0]) for r in rows)
    for k, v in rows:
        print(f"{k:<{w}}  {v}")
    print(f"({n} held-out tiles)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
