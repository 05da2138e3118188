"""Benchmark the continuous mosaic against cv2.Stitcher (SCANS) and the thesis method, on one core.

Usage::

    python bench/mosaic.py [--frames-per-line 18] [--lines 3] [--gps-noise-m 2] [--seed 0] [--no-stitcher]

A 640x480 sequence with exact truth is flown over engineer C's simulated world
(``--world sitl``, default: ``sitl.world.generate_world`` 400x300 m +
``sitl.render.render_sequence``, a 3-line lawnmower, 10 m between frames, 60 m
above ground, 2 deg attitude noise, ``gps_noise_m`` GPS noise in the EXIF) or over
a mosaic of real aerial tiles (``--world tiles``, ``../shared/data/roads_eth_cil``,
see ``tests/imagery/synth.py``). The same frames then go, in this process, through:

* ``ours``: :class:`gcs.imagery.pipeline.MosaicPipeline` (read + geotag + decode +
  nadir + predict + ORB guided match + MAGSAC + warp into the travelling window);
* ``thesis``: SIFT re-detected on the whole 1920x1080 travelling window every
  frame, ratio-test matched to the new (nadir-corrected) frame, MAGSAC homography;
* ``stitcher``: ``cv2.Stitcher_create(cv2.Stitcher_SCANS).stitch(frames)`` on the first
  ``--stitcher-frames`` frames (it matches all pairs, so it is run on a prefix; time per
  frame = total / n; it gives no per-frame poses, so no drift).

Per-frame times are CPU seconds of this thread (``time.thread_time``; the
machine is shared, wall time is printed too). Drift = per-frame RMS error of
the frame's corners and centre in mosaic px against truth after one best
similarity over all frames; "worst" is the worst frame. Georef RMS = error of
the fitted georeference at the true frame centres (metres).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import statistics
import sys
import tempfile
import time

import cv2
import numpy as np

REPO = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from gcs.imagery.camera import intrinsics_for
from gcs.imagery.exif import parse_geotag
from gcs.imagery.georef_fit import fit_georeference
from gcs.imagery.nadir import apply_h, nadir_homography, nadir_to_global
from gcs.imagery.pipeline import MosaicPipeline, PipelineParams
from gcs.imagery.window import TravellingWindow
from tests.imagery import metrics, synth

TILES = REPO.parent / "shared" / "data" / "roads_eth_cil" / "images"


def _pct(v: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(v), q))


def run_ours(shots: list[synth.Shot]) -> dict:
    pipe = MosaicPipeline(PipelineParams())
    cpu, wall = [], []
    for s in shots:
        t0, c0 = time.perf_counter(), time.thread_time()
        pipe.process(s.path.name, s.path.read_bytes())
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    hs = [p.result.H_raw_to_global for p in pipe.placed]
    centres = [p.result.centre_global_px for p in pipe.placed]
    en = [(p.tag.lon_deg, p.tag.lat_deg) for p in pipe.placed]
    n_reg = sum(p.result.status == "registered" for p in pipe.placed)
    return {"cpu": cpu, "wall": wall, "H": hs, "centres": centres, "lonlat": en, "res": pipe.mosaicker.res_m_px,
            "local": pipe.mosaicker.local, "origin": pipe.mosaicker.origin_en_m, "registered": n_reg}


def _thesis_frame(sift: cv2.SIFT, win: TravellingWindow, img: np.ndarray, h_pred: np.ndarray,
                  model: str = "homography") -> np.ndarray:
    """Place one frame the thesis way; returns H (nadir image -> global px)."""
    ox, oy = win.offset_px
    gray_w = cv2.cvtColor(win.canvas, cv2.COLOR_BGR2GRAY)
    kw, dw = sift.detectAndCompute(gray_w, win.filled.astype(np.uint8) * 255)
    kf, df = sift.detectAndCompute(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY), None)
    if dw is None or df is None or len(kw) < 8 or len(kf) < 8:
        return h_pred
    pairs = cv2.BFMatcher(cv2.NORM_L2).knnMatch(df, dw, k=2)
    good = [p[0] for p in pairs if len(p) == 2 and p[0].distance < 0.75 * p[1].distance]
    if len(good) < 8:
        return h_pred
    src = np.float32([kf[m.queryIdx].pt for m in good])
    dst = np.float32([kw[m.trainIdx].pt for m in good]) + np.float32([ox, oy])
    if model == "homography":
        h, mask = cv2.findHomography(src, dst, cv2.USAC_MAGSAC, 3.0)
    else:
        a, mask = cv2.estimateAffine2D(src, dst, method=cv2.USAC_MAGSAC, ransacReprojThreshold=3.0)
        h = None if a is None else np.vstack([a, [0.0, 0.0, 1.0]])
    if h is None or mask.sum() < 8:
        return h_pred
    return h


def run_thesis(shots: list[synth.Shot], res_m: float, origin: tuple[float, float], local,
               model: str = "homography") -> dict:
    sift = cv2.SIFT_create()
    win = TravellingWindow((1920, 1080))
    cpu, wall, hs, centres, lonlat = [], [], [], [], []
    for i, s in enumerate(shots):
        t0, c0 = time.perf_counter(), time.thread_time()
        data = s.path.read_bytes()
        tag = parse_geotag(data)
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
        cam = intrinsics_for(tag, img.shape[1], img.shape[0])
        r, p, y = tag.camera_attitude_deg
        hn = nadir_homography(cam.K, r, p)
        nadir = cv2.warpPerspective(img, hn, (img.shape[1], img.shape[0]))
        e, n = local.to_xy(tag.lon_deg, tag.lat_deg)
        h_pred = nadir_to_global(cam.K, yaw_deg=y, alt_agl_m=tag.alt_rel_m, east_m=float(e), north_m=float(n),
                                 origin_en_m=origin, res_m_px=res_m)
        h = h_pred if i == 0 else _thesis_frame(sift, win, nadir, h_pred, model)
        win.add(nadir, h)
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
        hs.append(h @ hn)
        centres.append(tuple(apply_h(h, [[cam.cx_px, cam.cy_px]])[0]))
        lonlat.append((tag.lon_deg, tag.lat_deg))
    return {"cpu": cpu, "wall": wall, "H": hs, "centres": centres, "lonlat": lonlat}


def run_stitcher(shots: list[synth.Shot], n: int) -> dict:
    imgs = [cv2.imread(str(s.path)) for s in shots[:n]]
    st = cv2.Stitcher_create(cv2.Stitcher_SCANS)
    t0, c0 = time.perf_counter(), time.thread_time()
    status, pano = st.stitch(imgs)
    cpu = (time.thread_time() - c0) * 1e3 / len(imgs)
    wall = (time.perf_counter() - t0) * 1e3 / len(imgs)
    return {"cpu": [cpu], "wall": [wall], "status": int(status), "pano": None if pano is None else pano.shape}


def _accuracy(run: dict, shots: list[synth.Shot], gsd_m: float, res_m: float, local) -> tuple[float, float, float]:
    err = metrics.frame_errors_px(run["H"], [s.H_ortho_to_image for s in shots], (640, 480),
                                  ortho_px_per_global_px=res_m / gsd_m)
    c = np.asarray(run["centres"], float)
    lon, lat = zip(*run["lonlat"])
    e, n = local.to_xy(lon, lat)
    fit = fit_georeference(c, np.column_stack([e, n]), epsg=local.epsg)
    true_en = np.asarray([s.true_en_m for s in shots])
    # where the georef puts each frame's *true* nadir point, via the frame's own placement
    est = np.column_stack(fit.georef.pixel_to_crs(c[:, 0], c[:, 1]))
    geo_rms = float(np.sqrt(np.mean(np.sum((est - true_en) ** 2, axis=1))))
    return float(err.max()), float(err.mean()), geo_rms


def sitl_shots(tmp: pathlib.Path, *, lines: int, gps_noise_m: float, seed: int) -> tuple[list[synth.Shot], float]:
    """Fly a lawnmower over a generated sitl world; return the shots with truth and the ortho GSD."""
    from gcs.geo.crs import LocalFrame
    from sitl.render import render_sequence
    from sitl.world import generate_world

    meta = generate_world(tmp / "world", seed=seed, size_m=(400.0, 300.0), gsd_m=0.1, blockages=1)
    fr, h = LocalFrame(meta["epsg"]), np.asarray(meta["ortho_px_to_crs"], float)

    def latlon(x_m: float, y_m: float) -> tuple[float, float]:
        e, n, _ = h @ [x_m / meta["gsd_m"], y_m / meta["gsd_m"], 1.0]
        lon, lat = fr.to_lonlat(e, n)
        return float(lat), float(lon)

    route = []
    for i in range(lines):
        y = 60.0 + 35.0 * i
        route += [latlon(60, y), latlon(340, y)] if i % 2 == 0 else [latlon(340, y), latlon(60, y)]
    paths = render_sequence(tmp / "world", route, tmp / "seq", spacing_m=10.0, altitude_m=60.0, seed=seed,
                            gps_noise_m=gps_noise_m)
    shots = []
    for p in paths:
        t = json.loads((p.parent.parent / "truth" / f"{p.stem}.json").read_text())
        shots.append(synth.Shot(p, np.asarray(t["H_ortho_to_image"]), (t["easting_m"], t["northing_m"]),
                                (0.0, 0.0), np.asarray(t["K"])))
    return shots, float(meta["gsd_m"])


def tile_shots(tmp: pathlib.Path, *, lines: int, per_line: int, gps_noise_m: float, seed: int) -> tuple[list[synth.Shot], float]:
    """Render a lawnmower over real aerial tiles (tests/imagery/synth.py)."""
    o = synth.make_ortho(TILES)
    poses = synth.lawnmower(o, n_lines=lines, per_line=per_line)
    return synth.render_sequence(o, tmp, poses, rng=np.random.default_rng(seed), gps_noise_m=gps_noise_m), o.gsd_m


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", choices=("sitl", "tiles"), default="sitl")
    ap.add_argument("--lines", type=int, default=3)
    ap.add_argument("--frames-per-line", type=int, default=18, help="tiles world only")
    ap.add_argument("--gps-noise-m", type=float, default=2.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stitcher-frames", type=int, default=20)
    ap.add_argument("--no-stitcher", action="store_true")
    ap.add_argument("--no-thesis", action="store_true")
    args = ap.parse_args(argv)
    if args.world == "tiles" and not TILES.is_dir():
        print(f"bench/mosaic.py: needs {TILES}", file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as tmp_s:
        tmp = pathlib.Path(tmp_s)
        if args.world == "sitl":
            shots, gsd = sitl_shots(tmp, lines=args.lines, gps_noise_m=args.gps_noise_m, seed=args.seed)
        else:
            shots, gsd = tile_shots(tmp, lines=args.lines, per_line=args.frames_per_line,
                                    gps_noise_m=args.gps_noise_m, seed=args.seed)
        print(f"{len(shots)} frames 640x480 ({args.world} world), GPS noise {args.gps_noise_m} m, one core",
              file=sys.stderr)
        ours = run_ours(shots)
        rows = [("ours (ORB guided + MAGSAC)", ours, _accuracy(ours, shots, gsd, ours["res"], ours["local"]))]
        if not args.no_thesis:
            th = run_thesis(shots, ours["res"], ours["origin"], ours["local"])
            rows.append(("thesis (SIFT on window)", th, _accuracy(th, shots, gsd, ours["res"], ours["local"])))
        if not args.no_stitcher:
            n = min(args.stitcher_frames, len(shots))
            stt = run_stitcher(shots, n)
            rows.append((f"cv2.Stitcher SCANS, first {n} frames (status {stt['status']})", stt, None))
    base = statistics.median(ours["cpu"])
    print(f"\n{args.world} world, {len(shots)} frames; ours: {ours['registered']}/{len(shots)} registered; "
          "times are CPU ms of this thread per frame (wall in brackets)")
    print("| method | median ms | p95 ms | x ours (median) | worst drift px | mean drift px | georef RMS m |")
    print("|---|---|---|---|---|---|---|")
    for name, run, acc in rows:
        med, p95 = statistics.median(run["cpu"]), _pct(run["cpu"], 95)
        wmed = statistics.median(run["wall"])
        accs = "| - | - | - |" if acc is None else f"| {acc[0]:.2f} | {acc[1]:.2f} | {acc[2]:.2f} |"
        print(f"| {name} | {med:.1f} ({wmed:.1f}) | {p95:.1f} | {med / base:.1f} {accs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
