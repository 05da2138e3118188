"""Benchmark the continuous mosaic against cv2.Stitcher (SCANS) and the thesis method, on one core.

Usage::

    python bench/mosaic.py [--frames-per-line 18] [--lines 3] [--gps-noise-m 2] [--seed 0] [--no-stitcher]
    python bench/mosaic.py --real                      # the real flights (../shared/data), no baselines
    python bench/mosaic.py --banked                    # a fixed-wing's banked turns, no attitude (mosaic_banked.py)
    python bench/mosaic.py --live --no-thesis --no-stitcher   # latency arrival -> placed + road-mapped
    python bench/mosaic.py --gps-lag-s 2 --no-thesis --no-stitcher  # a camera GPS 2 s behind its exposures

``--real`` runs ``aerial_caliterra`` (Canon SX260: EXIF GPS + AMSL altitude only),
``aerial_brighton_beach`` (DJI, XMP attitude and height) and the same DJI frames
with the XMP stripped: frames registered by features, placed, rejected, the
worst and RMS GPS residual of the adjustment (each fix against the image track at
the fix's time, i.e. with the GPS lag it found) and without the lag model (adjusted
nadir point against its fix), CPU ms per frame (all threads of the process: the
background adjustment and the final one included); then how consistent the
camera's GPS is with itself and with the images (its noise floor): the lag found,
the RMS of the best similarity of the adjusted image track onto the fixes (what
any map that keeps the images consistent can reach; the adjustment's RMS should
equal it), the fix-to-fix noise (each step between consecutive fixes against the
image track's step, over sqrt 2: the white part of the GPS error; far below the
floor when the error wanders slowly), and the feature links the adjustment kept
between frames whose fixes are further apart than a frame's footprint (pairs the
GPS says cannot overlap, yet their images match).
Without ``--real`` the sitl flight (below) is also flown a second time with the
XMP stripped (no attitude, no height). ``--live`` writes the sitl frames into a
folder at the rate the camera would at ``--speedup`` (``--speed-ms`` / spacing,
and at the demo's 31 m trigger distance) and runs the daemon's path on them
(FolderWatcher -> MosaicPipeline -> gcs.roads RoadMapper): latency from the file
landing to its frame being placed and road-mapped, and frames skipped as redundant.

A 640x480 sequence with exact truth is flown over engineer C's simulated world
(``--world sitl``, default: ``sitl.world.generate_world`` 400x300 m +
``sitl.camera.render_sequence``, a 3-line lawnmower, 10 m between frames, 60 m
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

``--gps-lag-s`` moves each sitl frame's EXIF position to where the camera was that
long before the exposure (its GPS noise kept; ours only: the baselines read the
files as rendered) and prints the lag the adjustment found.

Per-frame times are CPU seconds of this thread (``time.thread_time``; the
machine is shared, wall time is printed too). Drift = per-frame RMS error of
the frame's corners and centre in mosaic px against truth after one best
similarity over all frames; "worst" is the worst frame. Georef RMS = error of
the fitted georeference at the true frame centres (metres).
"""

from __future__ import annotations

import argparse
import json
import math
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


def run_ours(shots: list[synth.Shot], datas: list[bytes] | None = None) -> dict:
    pipe = MosaicPipeline(PipelineParams())
    cpu, wall = [], []
    p0 = time.process_time()
    for k, s in enumerate(shots):
        t0, c0 = time.perf_counter(), time.thread_time()
        pipe.process(s.path.name, s.path.read_bytes() if datas is None else datas[k])
        cpu.append((time.thread_time() - c0) * 1e3)
        wall.append((time.perf_counter() - t0) * 1e3)
    pipe.adjust()  # the final adjustment over every frame, as before writing outputs
    total = (time.process_time() - p0) * 1e3 / len(shots)
    pipe.mosaicker.close()
    exposure_en = pipe.mosaicker.exposure_en_m()  # the GPS at the exposures (with the lag it found), as fit_georef
    hs = [p.result.H_raw_to_global for p in pipe.placed]
    centres = [p.result.centre_global_px for p in pipe.placed]
    en = [(p.tag.lon_deg, p.tag.lat_deg) for p in pipe.placed]
    n_reg = sum(p.result.status == "registered" for p in pipe.placed)
    return {"cpu": cpu, "wall": wall, "H": hs, "centres": centres, "lonlat": en, "res": pipe.mosaicker.res_m_px,
            "local": pipe.mosaicker.local, "origin": pipe.mosaicker.origin_en_m, "registered": n_reg,
            "total_cpu": total, "en": exposure_en, "lag": pipe.mosaicker.gps_lag_s}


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
    if "en" in run:  # ours: the GPS at the exposures, as the pipeline's own georeference fit takes it
        en = np.asarray(run["en"], float)
    else:
        lon, lat = zip(*run["lonlat"])
        en = np.column_stack(local.to_xy(lon, lat))
    fit = fit_georeference(c, en, epsg=local.epsg)
    true_en = np.asarray([s.true_en_m for s in shots])
    # where the georef puts each frame's *true* nadir point, via the frame's own placement
    est = np.column_stack(fit.georef.pixel_to_crs(c[:, 0], c[:, 1]))
    geo_rms = float(np.sqrt(np.mean(np.sum((est - true_en) ** 2, axis=1))))
    return float(err.max()), float(err.mean()), geo_rms


def sitl_shots(tmp: pathlib.Path, *, lines: int, gps_noise_m: float, seed: int) -> tuple[list[synth.Shot], float]:
    """Fly a lawnmower over a generated sitl world; return the shots with truth and the ortho GSD."""
    from gcs.geo.crs import LocalFrame
    from sitl.camera import render_sequence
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


REAL = REPO.parent / "shared" / "data"


def run_real(name: str, files: list[pathlib.Path], transform=None) -> dict:
    """One real set through the pipeline (+ final adjustment); the figures of the table."""
    pipe = MosaicPipeline(PipelineParams())
    p0 = time.process_time()
    for f in files:
        data = f.read_bytes()
        pipe.process(f.name, transform(data) if transform else data)
    pipe.adjust()
    cpu = (time.process_time() - p0) * 1e3 / len(files)
    pipe.mosaicker.close()
    g = np.array([p.result.gps_residual_m for p in pipe.placed if p.result.gps_residual_m is not None])
    reg = sum(p.result.status == "registered" for p in pipe.placed)
    return {"set": name, "frames": len(files), "registered": reg, "placed": len(pipe.placed),
            "rejected": len(pipe.rejected), "ungated": sum(p.result.method == "ungated" for p in pipe.placed),
            "gps_max": float(g.max()) if g.size else float("nan"), "gps_rms": float(np.sqrt(np.mean(g**2))) if g.size else float("nan"),
            "cpu": cpu, "sigma_gps": pipe.mosaicker.adjuster.last.sigmas[1] if pipe.mosaicker.adjuster.last else float("nan"),
            **gps_consistency(pipe)}


def gps_consistency(pipe: MosaicPipeline) -> dict:
    """The GPS's noise floor against the images: lag, best-similarity floor, short-term scatter, contradictions."""
    from gcs.imagery.gps_lag import track_at

    m = pipe.mosaicker
    fr = m.frames
    t = np.array([np.nan if f.tag.time_s is None else f.tag.time_s for f in fr])
    en = np.array([f.en_m for f in fr])
    c = np.array([f.result.centre_global_px for f in fr]) * m.res_m_px
    img = np.column_stack([m.origin_en_m[0] + c[:, 0], m.origin_en_m[1] - c[:, 1]])  # adjusted nadir points (E, N)
    timed = np.isfinite(t)
    nadir = np.sqrt(np.mean(np.sum((img - en) ** 2, 1)))  # each adjusted nadir point against its own fix
    at_fix = img.copy()
    if m.gps_lag_s and timed.sum() >= 2:
        at_fix[timed] = track_at(t[timed], img[timed], t[timed] - m.gps_lag_s)
    za, zb = at_fix @ [1, 1j], en @ [1, 1j]
    za, zb = za - za.mean(), zb - zb.mean()
    floor = float(np.sqrt(np.mean(np.abs(np.vdot(za, zb) / np.vdot(za, za) * za - zb) ** 2)))
    # fix-to-fix: each step between consecutive fixes against the image track's step (white-noise equivalent)
    order = np.argsort(np.where(timed, t, np.inf), kind="stable")
    step = np.diff(en[order], axis=0) - np.diff(at_fix[order], axis=0)
    f2f = float(np.sqrt(np.mean(np.sum(step**2, 1)) / 2.0)) if len(step) else float("nan")
    job = m.adjuster.build(m)
    last = m.adjuster.last
    beyond = 0
    if job is not None and last is not None and len(last.kept) == len(job.links):
        for lk, kept in zip(job.links, last.kept):
            a, b = fr[job.index[lk.i]], fr[job.index[lk.j]]
            side = max(a.size_px) * math.exp(a.params[2]) * m.res_m_px if a.params is not None else np.inf
            beyond += bool(kept and np.hypot(*np.subtract(a.en_m, b.en_m)) > side)
    return {"lag": m.gps_lag_s, "nadir_rms": float(nadir), "floor": floor, "beyond": beyond, "f2f": f2f}


def real_table() -> int:
    from gcs.imagery.ingest import image_files

    sets = [("aerial_caliterra (Canon SX260, GPS + AMSL only)", REAL / "aerial_caliterra" / "images", None),
            ("aerial_brighton_beach (DJI, XMP attitude + height)", REAL / "aerial_brighton_beach" / "images", None),
            ("aerial_brighton_beach, XMP stripped", REAL / "aerial_brighton_beach" / "images", synth.strip_xmp)]
    rows = []
    for name, folder, tf in sets:
        if not folder.is_dir():
            print(f"bench/mosaic.py: {folder} missing, {name} left out", file=sys.stderr)
            continue
        rows.append(run_real(name, image_files(folder), tf))
        print(f"{name}: done", file=sys.stderr)
    print("\nreal flights (1024 px frames); GPS residual = each fix vs the adjusted image track at the fix's time "
          "(the lag found); CPU = all threads")
    print("| set | frames | registered by features | of them ungated | placed | rejected | worst GPS residual m | RMS m | "
          "adjusted nadir point vs its fix, RMS m | GPS sigma found m | CPU ms/frame |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['set']} | {r['frames']} | {r['registered']} ({100 * r['registered'] / r['frames']:.0f} %) | "
              f"{r['ungated']} | {r['placed']} | {r['rejected']} | {r['gps_max']:.1f} | {r['gps_rms']:.1f} | "
              f"{r['nadir_rms']:.1f} | {r['sigma_gps']:.1f} | {r['cpu']:.0f} |")
    print("\nthe camera's GPS against itself and the images (its noise floor)")
    print("| set | GPS lag found s | floor: best similarity of the image track onto the fixes, RMS m | "
          "fix-to-fix GPS noise m | kept links between frames the GPS puts a footprint apart |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['set']} | {r['lag']:.2f} | {r['floor']:.1f} | {r['f2f']:.1f} | {r['beyond']} |")
    return 0


async def _live_run(shots: list[synth.Shot], folder: pathlib.Path, rate_hz: float, poll_s: float) -> dict:
    import asyncio

    from gcs.imagery.ingest import FolderWatcher, WatchParams

    try:
        from gcs.roads.roadmap import RoadMapper

        mapper = RoadMapper(rng=0)
    except Exception as exc:  # noqa: BLE001 - the bench still measures the mosaic
        print(f"bench/mosaic.py: no road mapper ({exc}); latency without road detection", file=sys.stderr)
        mapper = None
    folder.mkdir(parents=True)
    pipe = MosaicPipeline(PipelineParams(), road_mapper=mapper)
    watcher = FolderWatcher(folder, pipe, params=WatchParams(poll_s=poll_s))
    stop = asyncio.Event()
    landed: dict[str, float] = {}
    done: dict[str, float] = {}

    async def camera() -> None:
        t0 = time.monotonic()
        for k, s in enumerate(shots):
            await asyncio.sleep(max(0.0, t0 + k / rate_hz - time.monotonic()))
            await asyncio.to_thread((folder / s.path.name).write_bytes, s.path.read_bytes())
            landed[s.path.name] = time.monotonic()

    async def consume() -> None:
        async for o in watcher.events(stop):
            done[o.file] = time.monotonic()
            if len(done) == len(shots):
                stop.set()

    c0 = time.process_time()
    async with asyncio.timeout(30 + 5 * len(shots)), asyncio.TaskGroup() as tg:
        tg.create_task(camera())
        tg.create_task(consume())
    cpu = (time.process_time() - c0) * 1e3 / len(shots)
    pipe.mosaicker.close()
    lat = np.array([done[n] - landed[n] for n in landed])
    return {"rate": rate_hz, "n": len(shots), "p50": float(np.median(lat)), "p95": _pct(list(lat), 95),
            "max": float(lat.max()), "within_1s": float(np.mean(lat <= 1.0)), "skipped": pipe.skipped_redundant,
            "cpu": cpu, "roads": mapper is not None}


def live_table(shots: list[synth.Shot], tmp: pathlib.Path, *, speedup: float, speed_ms: float, spacing_m: float,
               poll_s: float) -> None:
    import asyncio

    rates = [speedup * speed_ms / spacing_m, speedup * speed_ms / 30.8]
    rows = [asyncio.run(_live_run(shots, tmp / f"live{k}", r, poll_s)) for k, r in enumerate(rates)]
    print(f"\nlive (FolderWatcher, poll {poll_s} s -> MosaicPipeline -> RoadMapper), speed-up {speedup}, "
          f"{speed_ms} m/s: latency from the file landing to placed + road-mapped")
    print("| frames/s | trigger m | frames | p50 s | p95 s | max s | <= 1 s | skipped redundant | CPU ms/frame (all threads) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r, d in zip(rows, (spacing_m, 30.8)):
        print(f"| {r['rate']:.1f} | {d:.1f} | {r['n']} | {r['p50']:.2f} | {r['p95']:.2f} | {r['max']:.2f} | "
              f"{100 * r['within_1s']:.0f} % | {r['skipped']} | {r['cpu']:.0f}{'' if r['roads'] else ' (no roads)'} |")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--world", choices=("sitl", "tiles"), default="sitl")
    ap.add_argument("--lines", type=int, default=3)
    ap.add_argument("--frames-per-line", type=int, default=18, help="tiles world only")
    ap.add_argument("--gps-noise-m", type=float, default=2.0)
    ap.add_argument("--gps-lag-s", type=float, default=0.0,
                    help="sitl world: the EXIF GPS reports where the camera was this long before the exposure")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stitcher-frames", type=int, default=20)
    ap.add_argument("--no-stitcher", action="store_true")
    ap.add_argument("--no-thesis", action="store_true")
    ap.add_argument("--real", action="store_true", help="the real flights of ../shared/data instead")
    ap.add_argument("--banked", action="store_true",
                    help="a fixed-wing survey with banked turns, frames without attitude (bench/mosaic_banked.py)")
    ap.add_argument("--live", action="store_true", help="also the live latency at --speedup")
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--speed-ms", type=float, default=8.0)
    ap.add_argument("--poll-s", type=float, default=0.5, help="watcher poll (the daemon's poll_interval_s)")
    args = ap.parse_args(argv)
    if args.real:
        cv2.setNumThreads(1)
        return real_table()
    if args.banked:
        from mosaic_banked import banked_table

        cv2.setNumThreads(1)
        return banked_table(args.seed, synth.strip_xmp)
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
        print(f"{len(shots)} frames 640x480 ({args.world} world), GPS noise {args.gps_noise_m} m, "
              f"GPS lag {args.gps_lag_s} s, one core", file=sys.stderr)
        datas = [s.path.read_bytes() for s in shots]
        if args.gps_lag_s and args.world == "sitl":
            truths = [json.loads((s.path.parent.parent / "truth" / f"{s.path.stem}.json").read_text()) for s in shots]
            datas = synth.lag_gps(datas, truths, args.gps_lag_s)
        ours = run_ours(shots, datas)
        rows = [("ours (ORB guided + MAGSAC, adjusted)", ours, _accuracy(ours, shots, gsd, ours["res"], ours["local"]))]
        bare = run_ours(shots, [synth.strip_xmp(d) for d in datas])
        rows.append(("ours, XMP stripped (no attitude, no height)", bare,
                     _accuracy(bare, shots, gsd, bare["res"], bare["local"])))
        if not args.no_thesis:
            th = run_thesis(shots, ours["res"], ours["origin"], ours["local"])
            rows.append(("thesis (SIFT on window)", th, _accuracy(th, shots, gsd, ours["res"], ours["local"])))
        if not args.no_stitcher:
            n = min(args.stitcher_frames, len(shots))
            stt = run_stitcher(shots, n)
            rows.append((f"cv2.Stitcher SCANS, first {n} frames (status {stt['status']})", stt, None))
        if args.live:
            live_table(shots, tmp, speedup=args.speedup, speed_ms=args.speed_ms, spacing_m=10.0, poll_s=args.poll_s)
    base = statistics.median(ours["cpu"])
    print(f"\n{args.world} world, {len(shots)} frames; ours: {ours['registered']}/{len(shots)} registered; GPS lag "
          f"{args.gps_lag_s} s, found {ours['lag']:.2f} s (XMP stripped: {bare['lag']:.2f} s); "
          "times are CPU ms of this thread per frame (wall in brackets)")
    print("| method | median ms | p95 ms | x ours (median) | all threads ms/frame | worst drift px | mean drift px | "
          "georef RMS m |")
    print("|---|---|---|---|---|---|---|---|")
    for name, run, acc in rows:
        med, p95 = statistics.median(run["cpu"]), _pct(run["cpu"], 95)
        wmed = statistics.median(run["wall"])
        tot = f"{run['total_cpu']:.1f}" if "total_cpu" in run else "-"
        accs = "| - | - | - |" if acc is None else f"| {acc[0]:.2f} | {acc[1]:.2f} | {acc[2]:.2f} |"
        print(f"| {name} | {med:.1f} ({wmed:.1f}) | {p95:.1f} | {med / base:.1f} | {tot} {accs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
