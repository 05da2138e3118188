#!/usr/bin/env python3
"""Train a stretch passability classifier (``gcs/roads/passability_v5.npz``) on generated worlds.

For every training seed: generate a world with extra blockages (``python -m sitl world``
code), fly a lawnmower over it with the simulated camera (``sitl.camera.sequence``), run each
frame through the live road mapper (the same :class:`gcs.roads.roadmap.RoadMapper` the
daemon uses, with the prior network misregistered by a random offset as GPS and
mosaic drift do), and label every stretch a frame saw fully from the world's ground
truth: **blocked** when its centreline runs through a blockage polygon for at least
``--block-min-m``, **passable** when the truth raster is road under all of it and no
blockage is near, otherwise left out. Then fit the one-hidden-layer MLP of
:class:`gcs.roads.classifier.RoadModel` (Adam, blocked views up-weighted).

Usage (how ``passability_v5.npz`` was made, on all 53 features; ``passability_v4.npz`` the same
on the first 49, before the ``sanom_`` ones; v3: ``--seeds 9001-9030 --eval-seeds 9101-9103`` on
the 39 features it names)::

    python tools/train_passability.py --seeds 9001-9060 --eval-seeds 9101-9106 --blockages 12 \
        --hidden 32 --epochs 80 --pos-weight 3 --work /tmp/passtrain --out gcs/roads/passability_v5.npz

Training and evaluation seeds are disjoint from every seed the tests, benches and
the world sweep (``bench/demo_worlds.py``) use (those are all below 9000).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pathlib
import sys
import tempfile
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import cv2
import numpy as np
import shapely

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from gcs.geo.georef import GeoReference
from gcs.roads.classifier import RoadModel
from gcs.roads.prior import prior_lines_from_geojson
from gcs.roads.roadmap import RoadMapper
from gcs.roads.stretches import ACROSS, ALONG, FEATURE_NAMES, StretchGrid

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from train_roads import train_mlp  # noqa: E402


def parse_seeds(text: str) -> list[int]:
    """``"9001-9004,9010"`` -> [9001, 9002, 9003, 9004, 9010]."""
    out: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def lawnmower(georef: GeoReference, size_px: tuple[int, int], gsd_m: float, line_m: float = 40.0,
              margin_m: float = 20.0) -> list[tuple[float, float]]:
    """A boustrophedon over the world, as (lat, lon)."""
    w, h = size_px
    m = margin_m / gsd_m
    pts = []
    for k, y in enumerate(np.arange(m, h - m + 1e-6, line_m / gsd_m)):
        xs = (m, w - m) if k % 2 == 0 else (w - m, m)
        pts += [(xs[0], y), (xs[1], y)]
    lon, lat = georef.pixel_to_lonlat(np.array([p[0] for p in pts]), np.array([p[1] for p in pts]))
    return [(float(b), float(a)) for a, b in zip(lon, lat)]


def stretch_labels(grid: StretchGrid, truth: np.ndarray, blocks_px: list[np.ndarray], gsd_m: float,
                   block_min_m: float) -> np.ndarray:
    """1 blocked, 0 passable, -1 left out, per stretch (geometry in ortho pixels)."""
    centre = grid.grid[:, :, ACROSS // 2]  # (n, A, 2)
    n = len(grid)
    inside = np.zeros((n, ALONG), bool)
    near = np.zeros((n, ALONG), bool)
    for poly in blocks_px:
        pg = shapely.Polygon(poly)
        inside |= shapely.contains_xy(pg, centre[..., 0], centre[..., 1])
        near |= shapely.contains_xy(pg.buffer(4.0 / gsd_m), centre[..., 0], centre[..., 1])
    step_m = np.array([s.length_m for s in grid.stretches]) / ALONG
    hh, ww = truth.shape
    u = np.clip(np.round(centre[..., 0]).astype(int), 0, ww - 1)
    v = np.clip(np.round(centre[..., 1]).astype(int), 0, hh - 1)
    road = truth[v, u]
    lab = np.full(n, -1, np.int64)
    lab[(road.mean(1) >= 0.97) & ~near.any(1)] = 0
    lab[inside.sum(1) * step_m >= block_min_m] = 1
    return lab


def _training_blockages(rng, net, n, *, margin_m: float = 40.0):
    """Like ``sitl.world.roads.choose_blockages`` but without keeping the network connected.

    Training only: more blockages per world (of every kind, on every kind of road) give the
    classifier more positive views; the world's rover route is not used here.
    """
    from sitl.world.roads import Blockage, _blockage_polygon, point_at

    margin_m = min(margin_m, 0.12 * min(net.size_m))
    cands = [r for r in net.routable_roads(margin_m) if r.length_m >= 25.0]
    out = []
    for k in rng.permutation(len(cands))[:n]:
        r = cands[int(k)]
        kind = ("debris", "flood", "trees")[len(out) % 3]
        centre, heading = point_at(r.pts_m, float(rng.uniform(0.3, 0.7)))
        out.append(Blockage(len(out) + 1, r.id, kind, centre, _blockage_polygon(rng, kind, centre, heading, r.width_m),
                            heading))
    return out


def _generate_training_world(wdir: pathlib.Path, seed: int, size_m: tuple[float, float], blockages: int) -> None:
    import sitl.world.world as sw

    original = sw.choose_blockages
    sw.choose_blockages = _training_blockages
    try:
        sw.generate_world(wdir, seed=seed, size_m=size_m, gsd_m=0.15, blockages=blockages)
    except Exception as exc:  # noqa: BLE001 - e.g. no detouring rover route: fall back to the normal world
        print(f"world {seed}: training blockages failed ({exc}); normal world", file=sys.stderr)
        sw.choose_blockages = original
        sw.generate_world(wdir, seed=seed, size_m=size_m, gsd_m=0.15, blockages=blockages)
    finally:
        sw.choose_blockages = original


def collect_world(seed: int, work: pathlib.Path, *, size_m: tuple[float, float], blockages: int,
                  block_min_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Features and labels of every full stretch view of one generated world."""
    from sitl.camera import render_sequence
    from sitl.world import load_world

    wdir = work / f"world_{seed}"
    if not (wdir / "world.json").is_file():
        _generate_training_world(wdir, seed, size_m, blockages)
    world = load_world(wdir)
    meta = world.meta
    gsd = float(meta["gsd_m"])
    georef = GeoReference.from_matrix(int(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float))
    prior = prior_lines_from_geojson(json.loads((wdir / "prior_roads.geojson").read_text()))
    lines_px = []
    for lonlat, width in prior:
        c, r = georef.lonlat_to_pixel(lonlat[:, 0], lonlat[:, 1])
        lines_px.append((np.column_stack([c, r]), width))
    blocks = json.loads((wdir / "blockages.geojson").read_text())["features"]
    blocks_px = []
    for f in blocks:
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        c, r = georef.lonlat_to_pixel(ring[:, 0], ring[:, 1])
        blocks_px.append(np.column_stack([c, r]))
    mapper = RoadMapper(rng=seed, passability_model=False)
    mapper.set_prior_px(lines_px, gsd)
    assert mapper.passability is not None
    grid = mapper.passability.grid
    labels = stretch_labels(grid, world.roads_truth, blocks_px, gsd, block_min_m)
    fdir = work / f"flight_{seed}"
    # drawn whether or not the flight is already in ``work``: the offsets below must not depend on it
    spacing_m, altitude_m = float(rng.uniform(16, 24)), float(rng.uniform(50, 75))
    if not (fdir / "truth").is_dir():
        route = lawnmower(georef, tuple(meta["size_px"]), gsd)
        render_sequence(wdir, route, fdir, spacing_m=spacing_m, altitude_m=altitude_m, seed=seed)
    world_off = rng.normal(0, 1.2, 2) / gsd
    xs, ys = [], []
    for tj in sorted((fdir / "truth").glob("*.json")):
        t = json.loads(tj.read_text())
        img = cv2.imread(str(fdir / "images" / t["image"]), cv2.IMREAD_COLOR)
        if img is None:
            continue
        off = world_off + rng.normal(0, 0.4, 2) / gsd
        shift = np.array([[1, 0, off[0]], [0, 1, off[1]], [0, 0, 1]], float)
        h_g2i = np.asarray(t["H_ortho_to_image"], float) @ shift
        seeds = _truth_seeds(grid, labels, h_g2i, img.shape[1], img.shape[0], rng)
        mapper.add_frame(img, np.linalg.inv(h_g2i), seeds_px=seeds)
        ev = mapper.passability.last_evidence if mapper.passability is not None else None
        if ev is None or not len(ev.ids):
            continue
        keep = labels[ev.ids] >= 0
        xs.append(ev.features[keep])
        ys.append(labels[ev.ids][keep])
    if not xs:
        return np.zeros((0, len(FEATURE_NAMES)), np.float32), np.zeros(0)
    return np.concatenate(xs), np.concatenate(ys).astype(np.float32)


def world_size_m(seed: int) -> tuple[float, float]:
    """Training worlds alternate between the two sizes the sweep uses: odd seeds 700x500 m, even 500x400 m."""
    return (700.0, 500.0) if seed % 2 else (500.0, 400.0)


def _cached_world(seed: int, work: pathlib.Path, blockages: int, block_min_m: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`collect_world`, its views kept in ``work`` (re-used while the feature set is the same)."""
    size = world_size_m(seed)
    cache = work / f"views_{seed}_{size[0]:.0f}x{size[1]:.0f}_b{blockages}_m{block_min_m:g}.npz"
    if cache.is_file():
        z = np.load(cache, allow_pickle=False)
        if tuple(str(n) for n in z["feature_names"]) == FEATURE_NAMES:
            return z["x"], z["y"]
    t0 = time.time()
    x, y = collect_world(seed, work, size_m=size, blockages=blockages, block_min_m=block_min_m,
                         rng=np.random.default_rng(seed))
    np.savez_compressed(cache, x=x, y=y, feature_names=np.array(FEATURE_NAMES))
    print(f"world {seed}: {len(y)} views, {int((y == 1).sum())} blocked ({time.time() - t0:.0f} s)", file=sys.stderr)
    return x, y


def _truth_seeds(grid: StretchGrid, labels: np.ndarray, h_g2i: np.ndarray, w: int, h: int,
                 rng: np.random.Generator) -> list[tuple[float, float]]:
    """A few road pixels of the frame (as the rover start and map seeds give the live mapper)."""
    ok = np.flatnonzero(labels == 0)
    if ok.size == 0:
        return []
    c = grid.centre[ok]
    q = h_g2i @ np.vstack([c.T, np.ones(len(c))])
    u, v = q[0] / q[2], q[1] / q[2]
    inside = np.flatnonzero((u > 8) & (u < w - 8) & (v > 8) & (v < h - 8))
    pick = rng.permutation(inside)[:4]
    return [(float(u[i]), float(v[i])) for i in pick]


def evaluate(model: RoadModel, x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    """Per-view accuracy figures at p = 0.5."""
    z = model.logits(x.astype(np.float32))
    pred = z > 0
    pos, neg = y == 1, y == 0
    return {"views": int(len(y)), "blocked_views": int(pos.sum()),
            "recall_blocked": float(pred[pos].mean()) if pos.any() else float("nan"),
            "false_block_rate": float(pred[neg].mean()) if neg.any() else float("nan")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="9001-9024", help="training world seeds (e.g. 9001-9024)")
    ap.add_argument("--eval-seeds", default="9101-9104", help="held-out world seeds for the report")
    ap.add_argument("--blockages", type=int, default=9, help="blockages per training world")
    ap.add_argument("--block-min-m", type=float, default=1.0, help="blocked label: centreline inside a blockage (m)")
    ap.add_argument("--hidden", type=int, default=24)
    ap.add_argument("--epochs", type=int, default=60)
    ap.add_argument("--pos-weight", type=float, default=4.0, help="replicate blocked views this many times")
    ap.add_argument("--work", type=pathlib.Path, default=None,
                    help="keep worlds, flights and their views here (re-used by later runs)")
    ap.add_argument("--jobs", type=int, default=1, help="worlds gathered in parallel")
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("gcs/roads/passability_v1.npz"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    work = args.work or pathlib.Path(tempfile.mkdtemp(prefix="passtrain_"))
    work.mkdir(parents=True, exist_ok=True)

    def gather(seeds: list[int]) -> tuple[np.ndarray, np.ndarray]:
        jobs = [(s, work, args.blockages, args.block_min_m) for s in seeds]
        if args.jobs > 1:
            with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
                got = pool.starmap(_cached_world, jobs)
        else:
            got = [_cached_world(*j) for j in jobs]
        return np.concatenate([g[0] for g in got]), np.concatenate([g[1] for g in got])

    x, y = gather(parse_seeds(args.seeds))
    rep = np.concatenate([np.arange(len(y))] + [np.flatnonzero(y == 1)] * int(max(args.pos_weight - 1, 0)))
    w = train_mlp(x[rep], y[rep], args.hidden, args.epochs, rng)
    model = RoadModel(w["mean"], w["std"], w["w1"], w["b1"], w["w2"], float(w["b2"]),
                      feature_names=FEATURE_NAMES, version=args.out.stem.replace("_", "-"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    model.save(args.out)
    print(json.dumps({"train": evaluate(model, x, y)}))
    if args.eval_seeds:
        xe, ye = gather(parse_seeds(args.eval_seeds))
        print(json.dumps({"held_out": evaluate(model, xe, ye)}))
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
