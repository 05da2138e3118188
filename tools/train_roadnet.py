#!/usr/bin/env python3
"""Train the learned road segmenter (``gcs/roads/roadnet_v1.onnx``) from scratch, on the CPU.

Needs the dev-only extra: ``pip install -e '.[train]'`` (torch, onnx). The product runs the
exported ONNX file with onnxruntime (:mod:`gcs.roads.learned`); torch is never imported there.

Data (every pair held out by :mod:`gcs.roads.datasets` is never read here):

* ``../shared/data/roads_train``: the training split of :func:`roads_train_split` (whole Dubai
  tiles, Ottawa areas and Massachusetts tiles held out, SpaceNet entirely);
* ``../shared/data/roads_deepglobe``: the pairs but :data:`DEEPGLOBE_HOLDOUT`;
* ``../shared/data/roads_eth_cil``: the training ids of :func:`eth_cil_split`;
* generated worlds (``sitl.world``, seeds ``--world-seeds``; bench and tests use seed 3).

Each crop is resampled to the working GSD (``--work-gsd-m``) from its source's nominal GSD, then
scaled again by a random factor (so the network sees GSD from 0.45x to 2x the working one: 0.18-0.8 m
at the default 0.4 m, which also covers most tiles of unknown GSD run at their own size), rotated,
flipped, colour-jittered, hazed, shadowed, blurred, and now and then turned to false colour
(NIR, red, green as R, G, B: vegetation red, as a colour-infrared camera shows it).

Usage (how ``roadnet_v1.onnx`` was made)::

    python tools/train_roadnet.py --data ../shared/data --minutes 50 --out gcs/roads/roadnet_v1.onnx   # 1350 steps here
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import tempfile
import time

import cv2
import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from gcs.roads.datasets import (DEEPGLOBE_HOLDOUT, SOURCE_GSD_M, LabelledImage, deepglobe_ids, eth_cil_ids, eth_cil_split,
                                load_deepglobe, load_eth_cil, load_roads_train, roads_train_pairs,
                                roads_train_split)

#: Share of the crops drawn from each group.
GROUP_WEIGHT = {"dubai_hitl": 0.24, "roadnet_ottawa": 0.12, "massachusetts": 0.12, "deepglobe": 0.08,
                "eth": 0.2, "world": 0.24}


def group_of(name: str) -> str:
    """The sampling group of a :class:`LabelledImage` name."""
    if name.startswith("eth_"):
        return "eth"
    if name.startswith("deepglobe"):
        return "deepglobe"
    if name.startswith("world"):
        return "world"
    return name.split("/", 1)[0]


def load_data(data: pathlib.Path, world_seeds: list[int]) -> list[LabelledImage]:
    """Every training image (held-out pairs never read)."""
    out: list[LabelledImage] = []
    rt = data / "roads_train"
    if rt.is_dir():
        train, _ = roads_train_split(roads_train_pairs(rt))
        out += load_roads_train(rt, train)
    dg = data / "roads_deepglobe"
    if dg.is_dir():
        out += load_deepglobe(dg, [i for i in deepglobe_ids(dg) if i not in DEEPGLOBE_HOLDOUT])
    eth = data / "roads_eth_cil"
    if eth.is_dir():
        out += load_eth_cil(eth, eth_cil_split(eth_cil_ids(eth))[0])
    if world_seeds:
        from sitl.world import generate_world

        with tempfile.TemporaryDirectory() as tmp:
            for ws in world_seeds:
                wd = pathlib.Path(tmp) / f"world_{ws}"
                generate_world(wd, seed=ws, size_m=(400.0, 300.0), gsd_m=0.1, blockages=6)
                img = cv2.imread(str(wd / "ortho.png"), cv2.IMREAD_COLOR)
                gt = cv2.imread(str(wd / "roads_truth.png"), cv2.IMREAD_GRAYSCALE)
                out.append(LabelledImage(f"world_{ws}", img, gt >= 128))
    return out


# -- augmentation (numpy / OpenCV) -------------------------------------------------------------------

def false_colour(bgr: np.ndarray) -> np.ndarray:
    """A colour-infrared look: NIR estimated from vegetation greenness shown as red, red as green, green as blue."""
    f = bgr.astype(np.float32)
    b, g, r = f[..., 0], f[..., 1], f[..., 2]
    veg = np.clip(g - np.maximum(r, b) + 10.0, 0.0, None)
    nir = np.clip(0.8 * (r + g + b) / 3.0 + 3.0 * veg, 0, 255)
    return np.stack([g, r, nir], -1).astype(np.uint8)


def augment_colour(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Colour, haze, shadow, blur, noise and false colour, each at random."""
    if rng.random() < 0.12:
        img = false_colour(img)
    f = img.astype(np.float32)
    f = f * rng.uniform(0.85, 1.15, 3)[None, None, :]  # white balance
    mean = f.mean()
    f = (f - mean) * rng.uniform(0.6, 1.4) + mean * rng.uniform(0.7, 1.3)  # contrast, brightness
    if rng.random() < 0.3:  # saturation
        grey = f.mean(-1, keepdims=True)
        f = grey + (f - grey) * rng.uniform(0.3, 1.5)
    if rng.random() < 0.3:  # haze
        a = rng.uniform(0.1, 0.5)
        f = f * (1 - a) + a * rng.uniform(170, 235)
    if rng.random() < 0.35:  # cast shadows: dark blobs
        h, w = f.shape[:2]
        m = np.zeros((h, w), np.float32)
        for _ in range(int(rng.integers(1, 5))):
            c = (int(rng.integers(0, w)), int(rng.integers(0, h)))
            ax = (int(rng.integers(8, w // 3)), int(rng.integers(4, h // 5)))
            cv2.ellipse(m, c, ax, float(rng.uniform(0, 180)), 0, 360, 1.0, -1)
        m = cv2.GaussianBlur(m, (0, 0), 2.0)
        f = f * (1 - m[..., None] * rng.uniform(0.3, 0.6))
    f = np.clip(f, 0, 255)
    gamma = rng.uniform(0.7, 1.4)
    f = 255.0 * (f / 255.0) ** gamma
    if rng.random() < 0.25:
        f = cv2.GaussianBlur(f, (0, 0), rng.uniform(0.5, 1.5))
    if rng.random() < 0.3:
        f = f + rng.normal(0, rng.uniform(2, 8), f.shape)
    out = np.clip(f, 0, 255).astype(np.uint8)
    if rng.random() < 0.3:
        ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(40, 90))])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)
    return out


def random_crop(item: LabelledImage, size: int, work_gsd_m: float, rng: np.random.Generator
                ) -> tuple[np.ndarray, np.ndarray]:
    """A ``size`` x ``size`` crop at a random place, scale, rotation and flip (image, mask float)."""
    f = SOURCE_GSD_M[group_of(item.name)] / work_gsd_m * math.exp(rng.uniform(math.log(0.5), math.log(2.2)))
    h, w = item.mask.shape
    ang = rng.uniform(0, 360)
    # a window of side size/f around a centre that keeps most of it on the tile
    half = 0.5 * size / f
    cx = rng.uniform(min(half, w / 2), max(w - half, w / 2))
    cy = rng.uniform(min(half, h / 2), max(h - half, h / 2))
    m = cv2.getRotationMatrix2D((cx, cy), ang, f)
    m[:, 2] += (size / 2 - cx, size / 2 - cy)
    img = item.image_bgr
    if f < 0.7:  # pre-blur against aliasing
        img = cv2.GaussianBlur(img, (0, 0), 0.45 / f)
    crop = cv2.warpAffine(img, m, (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT_101)
    lab = cv2.warpAffine(item.mask.astype(np.float32), m, (size, size), flags=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REFLECT_101)
    if rng.random() < 0.5:
        crop, lab = crop[:, ::-1], lab[:, ::-1]
    return augment_colour(np.ascontiguousarray(crop), rng), np.ascontiguousarray(lab)


class Sampler:
    """Crops drawn by :data:`GROUP_WEIGHT`, then by tile area within the group."""

    def __init__(self, data: list[LabelledImage], size: int, work_gsd_m: float, seed: int) -> None:
        self.size, self.work_gsd_m = size, work_gsd_m
        self.rng = np.random.default_rng(seed)
        self.groups: dict[str, list[LabelledImage]] = {}
        for it in data:
            self.groups.setdefault(group_of(it.name), []).append(it)
        names = sorted(self.groups)
        wts = np.array([GROUP_WEIGHT.get(n, 0.1) for n in names])
        self.names, self.p = names, wts / wts.sum()

    def batch(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        xs, ys = [], []
        for _ in range(n):
            g = self.groups[self.names[self.rng.choice(len(self.names), p=self.p)]]
            area = np.array([it.mask.size for it in g], float)
            it = g[self.rng.choice(len(g), p=area / area.sum())]
            for _ in range(4):  # mostly crops with some road in them (a road-free one now and then)
                x, y = random_crop(it, self.size, self.work_gsd_m, self.rng)
                if y.mean() >= 0.01 or self.rng.random() < 0.25:
                    break
            xs.append(x.transpose(2, 0, 1))
            ys.append(y[None])
        return np.stack(xs).astype(np.float32), np.stack(ys).astype(np.float32)


# -- the network (torch) --------------------------------------------------------------------------------

def build_model(widths: tuple[int, ...] = (16, 32, 64, 96, 128)):
    """A U-Net-like encoder-decoder: stride-2 stem, four stride-2 stages, a dilated centre, a decoder to 1/4."""
    import torch
    from torch import nn

    def conv(cin: int, cout: int, stride: int = 1, dil: int = 1) -> nn.Sequential:
        return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, padding=dil, dilation=dil, bias=False),
                             nn.BatchNorm2d(cout), nn.ReLU(inplace=True))

    class RoadNetTorch(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            c0, c1, c2, c3, c4 = widths
            # BGR 0..255 in; ImageNet-like statistics, BGR order
            self.register_buffer("mean", torch.tensor([104.0, 117.0, 124.0]).view(1, 3, 1, 1))
            self.register_buffer("std", torch.tensor([57.0, 57.0, 58.0]).view(1, 3, 1, 1))
            self.stem = conv(3, c0, 2)
            self.e1 = nn.Sequential(conv(c0, c1, 2), conv(c1, c1))
            self.e2 = nn.Sequential(conv(c1, c2, 2), conv(c2, c2))
            self.e3 = nn.Sequential(conv(c2, c3, 2), conv(c3, c3))
            self.e4 = nn.Sequential(conv(c3, c4, 2), conv(c4, c4, dil=2), conv(c4, c4, dil=4))
            self.d3 = nn.Sequential(conv(c4 + c3, c3), conv(c3, c3))
            self.d2 = nn.Sequential(conv(c3 + c2, c2), conv(c2, c2))
            self.d1 = nn.Sequential(conv(c2 + c1, c1), conv(c1, c1))
            self.head = nn.Conv2d(c1, 1, 1)
            self.up = nn.Upsample(scale_factor=2, mode="bilinear", align_corners=False)
            self.up4 = nn.Upsample(scale_factor=4, mode="bilinear", align_corners=False)

        def forward(self, x):
            x = (x - self.mean) / self.std
            a = self.e1(self.stem(x))
            b = self.e2(a)
            c = self.e3(b)
            d = self.e4(c)
            u = self.d3(torch.cat([self.up(d), c], 1))
            u = self.d2(torch.cat([self.up(u), b], 1))
            u = self.d1(torch.cat([self.up(u), a], 1))
            return self.up4(self.head(u))

    return RoadNetTorch()


def free_cores(mine: int) -> int:
    """Threads to use beside whatever else runs: the cores the 1-minute load leaves free, at least one."""
    n = os.cpu_count() or 1
    other = max(0.0, os.getloadavg()[0] - mine)
    return max(1, min(n, round(n - other)))


def loss_fn(logits, target):
    """Binary cross-entropy plus soft Dice over the batch."""
    import torch.nn.functional as F

    bce = F.binary_cross_entropy_with_logits(logits, target)
    p = logits.sigmoid()
    inter = (p * target).sum()
    dice = 1 - (2 * inter + 1) / (p.sum() + target.sum() + 1)
    return bce + dice


def train(args: argparse.Namespace) -> None:
    import torch

    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads or free_cores(1))
    data = load_data(args.data, args.world_seeds)
    groups = {}
    for it in data:
        groups[group_of(it.name)] = groups.get(group_of(it.name), 0) + 1
    print(f"training images: {len(data)} {groups}", flush=True)
    sampler = Sampler(data, args.crop, args.work_gsd_m, args.seed)
    model = build_model()
    n_par = sum(p.numel() for p in model.parameters())
    print(f"parameters: {n_par} ({n_par * 4 / 1e6:.1f} MB as float32)", flush=True)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    budget = args.minutes * 60.0
    t0 = time.monotonic()
    step, ema = 0, None
    while True:
        frac = (time.monotonic() - t0) / budget
        if frac >= 1.0 or (args.max_steps and step >= args.max_steps):
            break
        lr = args.lr * (0.5 * (1 + math.cos(math.pi * min(frac, 1.0)))) * min(1.0, (step + 1) / 100)
        for g in opt.param_groups:
            g["lr"] = lr
        x, y = sampler.batch(args.batch)
        model.train()
        loss = loss_fn(model(torch.from_numpy(x)), torch.from_numpy(y))
        opt.zero_grad()
        loss.backward()
        opt.step()
        ema = loss.item() if ema is None else 0.98 * ema + 0.02 * loss.item()
        step += 1
        if args.threads == 0 and step % 25 == 0:
            torch.set_num_threads(free_cores(torch.get_num_threads()))
        if step % 50 == 0:
            print(f"step {step:5d}  {time.monotonic() - t0:6.0f} s  lr {lr:.2e}  loss {ema:.3f}"
                  f"  threads {torch.get_num_threads()}", flush=True)
    model.eval()
    thr = choose_threshold(model, data, args)
    export(model, args, thr, sorted(groups), step)


def choose_threshold(model, data: list[LabelledImage], args: argparse.Namespace) -> float:
    """The probability cut of best IoU over crops of the TRAINING images (never the held-out ones)."""
    import torch

    rng = np.random.default_rng(args.seed + 1)
    s = Sampler(data, 384, args.work_gsd_m, args.seed + 1)
    s.rng = rng
    cuts = np.linspace(0.2, 0.8, 13)
    inter, union = np.zeros_like(cuts), np.zeros_like(cuts)
    with torch.no_grad():
        for _ in range(6):
            x, y = s.batch(8)
            p = model(torch.from_numpy(x)).sigmoid().numpy()
            t = y >= 0.5
            for i, c in enumerate(cuts):
                m = p >= c
                inter[i] += (m & t).sum()
                union[i] += (m | t).sum()
    iou = inter / np.maximum(union, 1)
    best = float(cuts[int(np.argmax(iou))])
    print(f"threshold {best:.2f} (training-crop IoU {iou.max():.3f})", flush=True)
    return best


def export(model, args: argparse.Namespace, threshold: float, groups: list[str], steps: int) -> None:
    import onnx
    import torch

    args.out.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, 3, 256, 320)
    torch.onnx.export(model, dummy, str(args.out), input_names=["bgr"], output_names=["logit"], opset_version=17,
                      dynamic_axes={"bgr": {2: "h", 3: "w"}, "logit": {2: "h", 3: "w"}}, dynamo=False)
    m = onnx.load(str(args.out))
    meta = {"work_gsd_m": f"{args.work_gsd_m}", "threshold": f"{threshold:.3f}", "version": "v1",
            "trained_on": "roads_train (train split), roads_deepglobe (not held out), roads_eth_cil (train ids), "
                          f"generated worlds {args.world_seeds}; groups {groups}",
            "recipe": json.dumps({"minutes": args.minutes, "steps": steps, "batch": args.batch, "crop": args.crop,
                                  "lr": args.lr, "seed": args.seed})}
    for k, v in meta.items():
        p = m.metadata_props.add()
        p.key, p.value = k, v
    onnx.save(m, str(args.out))
    print(f"wrote {args.out} ({args.out.stat().st_size / 1e6:.2f} MB)", flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=pathlib.Path, default=pathlib.Path("../shared/data"),
                    help="the shared data folder (roads_train, roads_deepglobe, roads_eth_cil)")
    ap.add_argument("--world-seeds", type=int, nargs="*", default=[11, 12, 13, 14, 15, 16])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("gcs/roads/roadnet_v1.onnx"))
    ap.add_argument("--minutes", type=float, default=40.0, help="training time budget (wall)")
    ap.add_argument("--max-steps", type=int, default=0, help="stop after this many steps (0: the time budget)")
    ap.add_argument("--batch", type=int, default=12)
    ap.add_argument("--crop", type=int, default=256)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--work-gsd-m", type=float, default=0.4)
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: the cores other work leaves free)")
    ap.add_argument("--seed", type=int, default=0)
    train(ap.parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
