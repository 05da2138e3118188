"""``bench/mosaic.py --banked``: a fixed-wing survey whose turns are banked, its frames without attitude.

A generated 700x500 m world (``sitl.world``) flown as ``sitl.camera.banked`` lays it out: four
east-west lines joined by coordinated turns at 30° of bank (12 m/s, a 25 m radius), a frame every
20 m from 100 m the whole way round, 2 m of GPS noise, and the XMP attitude and height stripped
(a camera that writes GPS only; the ground's height is given, as the daemon has it from the copter
at home). Through :class:`gcs.imagery.pipeline.MosaicPipeline` twice in this process: as it is,
and without the tilt fit (``MosaicParams(untagged_max_tilt_deg=0)``: every frame judged as a
similarity at its centre, as before). Per run: frames registered by features, of them the turn's
(banked over 20°), where they land against the renderer's truth (centre and worst corner, after the
similarity that best maps the mosaic onto the world), the worst frame's link RMS after the
adjustment, and the GPS residual.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import tempfile

import numpy as np

from gcs.imagery.geometry import umeyama
from gcs.imagery.nadir import apply_h
from gcs.imagery.params import MosaicParams
from gcs.imagery.pipeline import MosaicPipeline, PipelineParams

BANKED_DEG = 20.0


def fly(tmp: pathlib.Path, seed: int) -> tuple[dict, list[pathlib.Path]]:
    from sitl.camera.banked import banked_lawnmower, render_flight, turn_radius_m
    from sitl.world import generate_world

    meta = generate_world(tmp / "world", seed=seed, size_m=(700.0, 500.0), gsd_m=0.15, blockages=0)
    r = turn_radius_m(12.0, 30.0)
    poses = banked_lawnmower(x0_m=120.0, x1_m=580.0, first_y_m=120.0, lines=4, speed_m_s=12.0, max_roll_deg=30.0,
                             spacing_m=20.0)
    assert 120.0 + 6 * r < 480.0
    return meta, render_flight(tmp / "world", poses, tmp / "seq", altitude_m=100.0, speed_m_s=12.0, seed=seed,
                               gps_noise_m=2.0)


def run(meta: dict, paths: list[pathlib.Path], strip, mosaic: MosaicParams) -> dict:
    params = PipelineParams(mosaic=dataclasses.replace(mosaic, ground_msl_m=float(meta["ground_alt_m"])))
    pipe = MosaicPipeline(params)
    for p in paths:
        pipe.process(p.name, strip(p.read_bytes()))
    pipe.adjust()
    pipe.mosaicker.close()
    seq = paths[0].parent.parent
    g_pts, o_pts, rolls, reg = [], [], [], []
    for pl in pipe.placed:
        t = json.loads((seq / "truth" / f"{pathlib.Path(pl.file).stem}.json").read_text())
        w, h = t["image_size"]
        c = np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)
        g_pts.append(apply_h(pl.result.H_raw_to_global, c) * pipe.mosaicker.res_m_px)
        o_pts.append(apply_h(np.linalg.inv(np.asarray(t["H_ortho_to_image"], float)), c) * float(meta["gsd_m"]))
        rolls.append(abs(t["roll_deg"]))
        reg.append(pl.result.status == "registered")
    reg_a, rolls_a = np.array(reg), np.array(rolls)
    s = umeyama(np.vstack([g for g, k in zip(g_pts, reg) if k]), np.vstack([o for o, k in zip(o_pts, reg) if k]))
    err = np.array([np.linalg.norm(apply_h(s, g) - o, axis=1) for g, o in zip(g_pts, o_pts)])
    turn = rolls_a > BANKED_DEG
    links = [pl.result.pair_rms_px for pl in pipe.placed if pl.result.pair_rms_px is not None]
    gps = np.array([pl.result.gps_residual_m for pl in pipe.placed if pl.result.gps_residual_m is not None])
    return {"frames": len(paths), "registered": int(reg_a.sum()), "turn": int(turn.sum()),
            "turn_registered": int(reg_a[turn].sum()), "level_corner_max": float(err[~turn].max()),
            "turn_centre_median": float(np.median(err[turn, 4])), "turn_centre_max": float(err[turn, 4].max()),
            "turn_corner_max": float(err[turn].max()), "worst_link_px": float(max(links)) if links else float("nan"),
            "gps_max": float(gps.max()), "gps_rms": float(np.sqrt(np.mean(gps ** 2)))}


def banked_table(seed: int, strip) -> int:
    with tempfile.TemporaryDirectory(prefix="bench_banked_") as tmp_s:
        meta, paths = fly(pathlib.Path(tmp_s), seed)
        rows = [("ours (tilt fitted)", run(meta, paths, strip, MosaicParams())),
                ("without the tilt fit (before)", run(meta, paths, strip, MosaicParams(untagged_max_tilt_deg=0.0)))]
    print(f"\nbanked fixed-wing survey (seed {seed}): {rows[0][1]['frames']} frames from 100 m, turns at 30 deg of "
          f"bank, XMP stripped; errors against the renderer's truth, m")
    print("| run | registered by features | of the turn's (> 20 deg) | level frames, worst corner | turn: centre "
          "median / max | turn: worst corner | worst frame link RMS px | GPS residual worst / RMS m |")
    print("|---|---|---|---|---|---|---|---|")
    for name, r in rows:
        print(f"| {name} | {r['registered']}/{r['frames']} ({r['registered'] / r['frames']:.0%}) | "
              f"{r['turn_registered']}/{r['turn']} | {r['level_corner_max']:.1f} | {r['turn_centre_median']:.1f} / "
              f"{r['turn_centre_max']:.1f} | {r['turn_corner_max']:.1f} | {r['worst_link_px']:.2f} | "
              f"{r['gps_max']:.1f} / {r['gps_rms']:.1f} |")
    return 0
