#!/usr/bin/env python3
"""Train the default road classifier (``gcs/roads/model_v1.npz``) on PART of the shared masks.

Only the ETH CIL *training* ids of :func:`gcs.roads.datasets.eth_cil_split` are read
(every third tile is held out for validation and never seen here); the DeepGlobe
pairs are not used at all. Optionally crops of synthetic worlds (``--world DIR``,
``ortho.png`` + ``roads_truth.png``) are added; report synthetic accuracy only on a
world with a different seed.

Usage (how ``model_v1.npz`` was made)::

    python tools/train_roads.py --eth ../shared/data/roads_eth_cil --world-seeds 11 12 13 14 15 16 \
        --world-crops 16 --hidden 32 --eth-weight 2.5 --out gcs/roads/model_v1.npz

Tests and bench use world seed 3 (never trained on).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from gcs.geo.georef import GeoReference
from gcs.roads.classifier import FEATURE_NAMES, FeatureParams, RoadModel, compute_features
from gcs.roads.datasets import LabelledImage, eth_cil_ids, eth_cil_split, load_eth_cil
from gcs.roads.detect import DetectParams, detect_roads
from gcs.roads.metrics import Scores, score_masks, seed_from_mask
from gcs.roads.vectorize import prior_lines_px

#: Assumed ETH CIL ground sample distance (roads ~30 px wide, streets ~9 m).
ETH_GSD_M = 0.3


@dataclasses.dataclass(frozen=True)
class TrainImage:
    """A training image: labelled pixels and, for synthetic worlds, the prior road raster."""

    image: LabelledImage
    prior: np.ndarray | None = None


def _world_rasters(world_dir: pathlib.Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """ortho (BGR), truth (bool), prior raster (bool, full road width) and blockage centres (px)."""
    ortho = cv2.imread(str(world_dir / "ortho.png"), cv2.IMREAD_COLOR)
    truth = cv2.imread(str(world_dir / "roads_truth.png"), cv2.IMREAD_GRAYSCALE)
    if ortho is None or truth is None:
        raise SystemExit(f"{world_dir}: needs ortho.png and roads_truth.png")
    meta = json.loads((world_dir / "world.json").read_text())
    geo = GeoReference.from_matrix(int(meta["epsg"]), meta["ortho_px_to_crs"])
    gsd = float(meta["gsd_m"])
    prior = np.zeros(truth.shape, np.uint8)
    for xy, width_m in prior_lines_px(json.loads((world_dir / "prior_roads.geojson").read_text()), geo):
        cv2.polylines(prior, [np.round(xy).astype(np.int32).reshape(-1, 1, 2)], False, 1,
                      thickness=max(1, int(round(width_m / gsd))))
    centres = []
    for f in json.loads((world_dir / "blockages.geojson").read_text()).get("features", []):
        c = np.asarray(f["geometry"]["coordinates"], float).reshape(-1, 2)
        x, y = geo.lonlat_to_pixel(c[:, 0], c[:, 1])
        centres.append((float(np.mean(x)), float(np.mean(y))))
    return ortho, truth >= 128, prior.astype(bool), centres


def world_crops(world_dir: pathlib.Path, n: int, size: tuple[int, int], rng: np.random.Generator) -> list[TrainImage]:
    """Crops of a world's ortho with its road truth and prior raster, resized to ``size`` (w, h).

    Crops span 1.25, 1.5, 2 or 3 times ``size`` (frames of ~0.12-0.3 m/px from a 0.1 m ortho);
    half are centred on blockages. Two crops in three keep their prior raster.
    """
    ortho, truth, prior, centres = _world_rasters(world_dir)
    out: list[TrainImage] = []
    tries = 0
    while len(out) < n and tries < 50 * n:
        tries += 1
        f = float(rng.choice([1.25, 1.5, 2.0, 3.0]))
        w, h = int(size[0] * f), int(size[1] * f)
        if centres and len(out) % 2 == 0:
            cx, cy = centres[int(rng.integers(len(centres)))]
            x = int(np.clip(cx - w / 2 + rng.integers(-w // 4, w // 4 + 1), 0, ortho.shape[1] - w))
            y = int(np.clip(cy - h / 2 + rng.integers(-h // 4, h // 4 + 1), 0, ortho.shape[0] - h))
        else:
            x = int(rng.integers(0, ortho.shape[1] - w))
            y = int(rng.integers(0, ortho.shape[0] - h))
        m = truth[y : y + h, x : x + w]
        if m.mean() < 0.02:
            continue
        img = cv2.resize(ortho[y : y + h, x : x + w], size, interpolation=cv2.INTER_AREA)
        lab = cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        pr = cv2.resize(prior[y : y + h, x : x + w].astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool)
        out.append(TrainImage(LabelledImage(f"{world_dir.name}_{x}_{y}_{f}", img, lab), pr if len(out) % 3 != 2 else None))
    return out


def samples(
    data: list[TrainImage], fp: FeatureParams, per_image: int, rng: np.random.Generator,
    gsds: tuple[float | None, ...] = (None,), eth_weight: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows and labels: each image with its max-distance seed, random road seeds, and no seed,
    at each of the assumed ground sample distances ``gsds`` (scale augmentation)."""
    xs, ys = [], []
    for t, gsd in ((t, g) for t in data for g in gsds):
        d = t.image
        seed = seed_from_mask(d.mask)
        eroded = cv2.erode(d.mask.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
        pts = np.argwhere(eroded if eroded.any() else d.mask)
        rand_seeds = [(int(p[1]), int(p[0])) for p in pts[rng.choice(len(pts), size=min(3, len(pts)), replace=False)]]
        for seeds in ([seed] if seed else [], rand_seeds, []):
            f = compute_features(d.image_bgr, seeds, fp, gsd_m=gsd, prior_mask=t.prior)
            hs, ws = f.shape[:2]
            lab = cv2.resize(d.mask.astype(np.float32), (ws, hs), interpolation=cv2.INTER_AREA) >= 0.5
            n = int(per_image * (eth_weight if d.name.startswith("eth_") else 1.0))
            idx = rng.choice(hs * ws, size=min(n, hs * ws), replace=False)
            xs.append(f.reshape(-1, f.shape[-1])[idx])
            ys.append(lab.ravel()[idx])
    return np.concatenate(xs), np.concatenate(ys).astype(np.float32)


def train_mlp(
    x: np.ndarray, y: np.ndarray, hidden: int, epochs: int, rng: np.random.Generator, lr: float = 3e-3
) -> dict[str, np.ndarray]:
    """Adam on binary cross-entropy; returns the weights (standardisation included)."""
    mean = x.mean(0).astype(np.float32)
    std = (x.std(0) + 1e-3).astype(np.float32)
    xn = ((x - mean) / std).astype(np.float32)
    n, f = xn.shape
    params = {
        "w1": (rng.standard_normal((f, hidden)) * np.sqrt(2.0 / f)).astype(np.float32),
        "b1": np.zeros(hidden, np.float32),
        "w2": (rng.standard_normal(hidden) * np.sqrt(1.0 / hidden)).astype(np.float32),
        "b2": np.zeros((), np.float32),
    }
    m = {k: np.zeros_like(v) for k, v in params.items()}
    v = {k: np.zeros_like(v) for k, v in params.items()}
    b1_, b2_, eps, t, batch = 0.9, 0.999, 1e-8, 0, 2048
    for ep in range(epochs):
        order = rng.permutation(n)
        loss_sum = 0.0
        for s in range(0, n, batch):
            bi = order[s : s + batch]
            xb, yb = xn[bi], y[bi]
            hpre = xb @ params["w1"] + params["b1"]
            h = np.maximum(hpre, 0)
            z = h @ params["w2"] + params["b2"]
            p = 1.0 / (1.0 + np.exp(-z))
            loss_sum += float(-(yb * np.log(p + 1e-7) + (1 - yb) * np.log(1 - p + 1e-7)).sum())
            dz = (p - yb) / len(bi)
            grads = {"w2": h.T @ dz, "b2": np.asarray(dz.sum(), np.float32)}
            dh = np.outer(dz, params["w2"]) * (hpre > 0)
            grads["w1"] = xb.T @ dh
            grads["b1"] = dh.sum(0)
            t += 1
            for k in params:
                m[k] = b1_ * m[k] + (1 - b1_) * grads[k]
                v[k] = b2_ * v[k] + (1 - b2_) * grads[k] ** 2
                mh = m[k] / (1 - b1_**t)
                vh = v[k] / (1 - b2_**t)
                params[k] = (params[k] - lr * mh / (np.sqrt(vh) + eps)).astype(np.float32)
        print(f"epoch {ep + 1}/{epochs}: loss {loss_sum / n:.4f}", file=sys.stderr)
    return {"mean": mean, "std": std, **params}


def tune_threshold(model: RoadModel, data: list[TrainImage]) -> tuple[float, float, float]:
    """``(threshold, link_threshold, mean IoU)`` of the full detector, best on the TRAINING images."""
    best = (0.5, 0.5, -1.0)
    for lo in (0.05, 0.1, 0.15, 0.2, 0.3):
        for hi in (0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.6):
            if hi < lo:
                continue
            params = DetectParams(mode="default", threshold=hi, link_threshold=lo)
            sc = [score_masks(detect_roads(t.image.image_bgr, [seed_from_mask(t.image.mask)], params=params,
                                           model=model, prior_mask=t.prior).mask, t.image.mask) for t in data]
            miou = Scores.mean(sc).iou
            print(f"link {lo:.2f} threshold {hi:.2f}: train mean IoU {miou:.3f}", file=sys.stderr)
            if miou > best[2]:
                best = (hi, lo, miou)
    return best


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--eth", type=pathlib.Path, required=True, help="roads_eth_cil folder (training ids only are read)")
    ap.add_argument("--world", type=pathlib.Path, action="append", default=[], help="synthetic world folder(s) to add crops of")
    ap.add_argument("--world-seeds", type=int, nargs="*", default=[],
                    help="generate synthetic worlds with these seeds (sitl.world, 400x300 m, 6 blockages) and add them")
    ap.add_argument("--world-crops", type=int, default=12, help="crops per world (640x480)")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("gcs/roads/model_v1.npz"))
    ap.add_argument("--hidden", type=int, default=24)
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--per-image", type=int, default=6000, help="pixels sampled per image and seed variant")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--eth-weight", type=float, default=2.0, help="sample this many times more pixels per ETH tile")
    ap.add_argument("--gsd-aug", type=float, nargs="*", default=[],
                    help="ground sample distances (m/px) to extract features at, as scale augmentation "
                         f"(ETH CIL is ~{ETH_GSD_M} m/px); default: none, the longer side scaled to work_px")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    train_ids, hold_ids = eth_cil_split(eth_cil_ids(args.eth))
    print(f"training on {len(train_ids)} ETH CIL tiles; {len(hold_ids)} held out: {' '.join(hold_ids)}", file=sys.stderr)
    data = [TrainImage(d) for d in load_eth_cil(args.eth, train_ids)]
    worlds = list(args.world)
    tmp = tempfile.TemporaryDirectory()
    for ws in args.world_seeds:
        from sitl.world import generate_world

        wd = pathlib.Path(tmp.name) / f"world_{ws}"
        generate_world(wd, seed=ws, size_m=(400.0, 300.0), gsd_m=0.1, blockages=6)
        worlds.append(wd)
    for wd in worlds:
        data += world_crops(wd, args.world_crops, (640, 480), rng)
    tmp.cleanup()
    fp = FeatureParams()
    x, y = samples(data, fp, args.per_image, rng, tuple(args.gsd_aug) or (None,), args.eth_weight)
    print(f"{len(y)} samples, road share {y.mean():.3f}", file=sys.stderr)
    w = train_mlp(x, y, args.hidden, args.epochs, rng)
    model = RoadModel(mean=w["mean"], std=w["std"], w1=w["w1"], b1=w["b1"], w2=w["w2"], b2=float(w["b2"]),
                      threshold=0.5, feature_names=FEATURE_NAMES, version="v1", feature_params=fp)
    thr, lo, miou = tune_threshold(model, data)
    model = dataclasses.replace(model, threshold=thr, link_threshold=lo)
    model.save(args.out)
    print(f"wrote {args.out} ({args.out.stat().st_size} B): threshold {thr:.2f} link {lo:.2f}, train mean IoU {miou:.3f}, "
          f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
