"""Frames taken in a fixed-wing's banked turns, without attitude, register by features (issue 23, item 3).

A fixed-wing survey (``sitl.camera.banked``: lines joined by 30° turns, a picture every 15 m the
whole way) over a generated world, its geotags stripped of the XMP attitude and height as a
camera that only writes GPS does: the turn's frames look 46 m sideways from 80 m, in perspective.
Their placements are compared with the renderer's truth.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np
import pytest

from gcs.imagery.geometry import umeyama
from gcs.imagery.nadir import apply_h
from gcs.imagery.params import MosaicParams
from gcs.imagery.pipeline import MosaicPipeline, PipelineParams
from tests.imagery import synth

world_mod = pytest.importorskip("sitl.world.world")
banked = pytest.importorskip("sitl.camera.banked")

BANKED_DEG = 20.0  # frames banked more than this are the turn's


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> tuple[pathlib.Path, dict, list[pathlib.Path]]:
    wd = tmp_path_factory.mktemp("banked_world")
    meta = world_mod.generate_world(wd, seed=21, size_m=(360.0, 260.0), gsd_m=0.15, blockages=0)
    poses = banked.banked_lawnmower(x0_m=90.0, x1_m=270.0, first_y_m=105.0, lines=2, speed_m_s=12.0,
                                    max_roll_deg=30.0, spacing_m=15.0)
    seq = tmp_path_factory.mktemp("banked_seq")
    paths = banked.render_flight(wd, poses, seq, altitude_m=80.0, speed_m_s=12.0, seed=4, gps_noise_m=1.5)
    return seq, meta, paths


def _run(paths: list[pathlib.Path], meta: dict, mosaic: MosaicParams) -> MosaicPipeline:
    params = PipelineParams(mosaic=dataclasses.replace(mosaic, ground_msl_m=float(meta["ground_alt_m"])))
    pipe = MosaicPipeline(params)
    for p in paths:
        pipe.process(p.name, synth.strip_xmp(p.read_bytes()))
    pipe.adjust()
    pipe.mosaicker.close()
    return pipe


def _errors_m(pipe: MosaicPipeline, seq: pathlib.Path, gsd: float, only=None) -> tuple[np.ndarray, np.ndarray]:
    """Per placed frame (``only``: a mask over them): its bank (truth) and how far its four corners and
    its centre land from the truth (metres, after the one similarity that best maps them onto the world)."""
    g_pts, o_pts, rolls = [], [], []
    for k, pl in enumerate(pipe.placed):
        if only is not None and not only[k]:
            continue
        t = json.loads((seq / "truth" / f"{pathlib.Path(pl.file).stem}.json").read_text())
        w, h = t["image_size"]
        c = np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)
        g_pts.append(apply_h(pl.result.H_raw_to_global, c) * pipe.mosaicker.res_m_px)
        o_pts.append(apply_h(np.linalg.inv(np.asarray(t["H_ortho_to_image"], float)), c) * gsd)
        rolls.append(abs(t["roll_deg"]))
    s = umeyama(np.vstack(g_pts), np.vstack(o_pts))
    err = np.array([np.linalg.norm(apply_h(s, g) - o, axis=1) for g, o in zip(g_pts, o_pts)]).reshape(-1, 5)
    return np.array(rolls), err


@pytest.mark.slow
def test_frames_of_a_banked_turn_register_by_features_and_land_where_they_are(flight) -> None:
    seq, meta, paths = flight
    pipe = _run(paths, meta, MosaicParams())
    status = {pl.file: pl.result.status for pl in pipe.placed}
    assert len(status) == len(paths) and not pipe.rejected
    rolls, _ = _errors_m(pipe, seq, float(meta["gsd_m"]))
    turn = rolls > BANKED_DEG
    assert turn.sum() >= 5  # the turn's frames are in the flight
    reg = np.array([pl.result.status == "registered" for pl in pipe.placed])
    # every one, the turn's too: 34 deg of heading between them, the middle ones looking at ground only
    # the turn itself saw (they register around the bank the GPS track's turn predicts)
    assert reg.all(), [pl.file for pl, ok in zip(pipe.placed, reg) if not ok]
    rolls, err = _errors_m(pipe, seq, float(meta["gsd_m"]), only=reg)
    turn = rolls > BANKED_DEG
    # level frames within a metre or two; the turn's centres (46 m off the aircraft) within a few, their
    # far corners (up to 160 m out, where half a degree of tilt moves the ground by 3 m) within 10 m
    worst = err.max(1)
    assert np.median(worst[~turn]) < 2.0 and worst[~turn].max() < 4.0, worst[~turn]
    assert np.median(err[turn, 4]) < 3.0 and worst[turn].max() < 10.0, err[turn]
    # the tilt the adjustment held them with is the bank they were taken at
    held = [pl for pl, ok in zip(pipe.placed, reg) if ok]
    tilts = [pl.result.tilt_deg for pl, r in zip(held, rolls) if r > BANKED_DEG]
    truth = [json.loads((seq / "truth" / f"{pathlib.Path(pl.file).stem}.json").read_text())["roll_deg"]
             for pl, r in zip(held, rolls) if r > BANKED_DEG]
    assert all(t is not None and abs(abs(t[0]) - abs(r)) < 2.0 for t, r in zip(tilts, truth)), (tilts, truth)


@pytest.mark.slow
def test_without_the_tilt_fit_the_turn_falls_back_to_gps(flight) -> None:
    """The baseline: judged as a similarity at the image centre (as before), the turn's frames are
    rejected (their centre lies tens of metres off the GPS, their shape is a trapezium) and placed by
    GPS alone, tens of metres off."""
    seq, meta, paths = flight
    pipe = _run(paths, meta, MosaicParams(untagged_max_tilt_deg=0.0))
    rolls, err = _errors_m(pipe, seq, float(meta["gsd_m"]))
    status = np.array([pl.result.status for pl in pipe.placed])
    turn = rolls > BANKED_DEG
    assert (status[turn] != "registered").sum() >= 3
    assert err[turn].max() > 20.0
