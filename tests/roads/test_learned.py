"""The learned road network (gcs.roads.learned): the packaged ONNX file, its accuracy and its failures.

Accuracy is against truth it never saw: the synthetic world of seed 3 (training used 11-16) and the
real tiles ``gcs.roads.datasets`` holds out (whole places and a whole source; tools/train_roadnet.py
never reads them).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from gcs.roads.datasets import (DEEPGLOBE_HOLDOUT, eth_cil_ids, eth_cil_split, load_deepglobe, load_eth_cil,
                                load_roads_train, roads_train_pairs, roads_train_split)
from gcs.roads.detect import DetectParams, RoadDetector, RoadStatus
from gcs.roads.learned import DEFAULT_ROADNET_PATH, RoadNet, load_roadnet
from gcs.roads.metrics import Scores, score_masks
from tests.conftest import shared_path
from tests.roads.worldkit import frame_seed, make_survey


def test_packaged_network_loads_with_its_metadata_and_fits_the_package() -> None:
    net = load_roadnet()
    assert DEFAULT_ROADNET_PATH.stat().st_size <= 10e6
    assert 0.05 <= net.work_gsd_m <= 2.0 and 0.0 < net.threshold < 1.0
    assert net.version == "v1" and "roads_train" in net.trained_on


def test_probability_is_at_the_working_gsd_and_the_mask_at_the_image_size() -> None:
    net = load_roadnet()
    img = np.full((480, 640, 3), 120, np.uint8)
    out = net.probability(img, gsd_m=0.1)
    assert out.prob.shape == (round(480 * out.scale), round(640 * out.scale))
    assert math.isclose(out.scale, 0.1 / net.work_gsd_m, rel_tol=0.02)
    assert net.probability(img).scale == 1.0  # no GSD: as it is
    assert net.mask(img, 0.1).shape == (480, 640)
    odd = np.full((37, 53, 3), 90, np.uint8)  # not a multiple of 32: padded, then cut back
    assert net.logits(odd).shape == (37, 53)


def test_a_file_that_is_not_a_network_is_refused_naming_it(tmp_path) -> None:
    bad = tmp_path / "roadnet.onnx"
    bad.write_bytes(b"not an onnx model")
    with pytest.raises(ValueError, match="roadnet.onnx"):
        RoadNet(bad)
    with pytest.raises(ValueError, match="missing.onnx"):
        RoadNet(tmp_path / "missing.onnx")


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    return make_survey(tmp_path_factory.mktemp("learned_world"), seed=3, size_m=(240.0, 180.0), passes=2)


@pytest.mark.slow
def test_learned_mode_on_a_world_it_never_saw(survey) -> None:
    det = RoadDetector(DetectParams(mode="learned"), rng=0)
    scores = []
    for f in survey.frames:
        seed = frame_seed(f)
        if seed is None:
            continue
        gsd = survey.gsd_m * math.sqrt(abs(np.linalg.det(f.H_img_to_ortho[:2, :2])))
        det.params = DetectParams(mode="learned", gsd_m=gsd)
        r = det.detect(f.image_bgr, [seed], prior_mask=f.prior)
        assert r.status in (RoadStatus.OK, RoadStatus.NO_ROAD_AT_SEED)
        scores.append(score_masks(r.mask, f.truth, f.footprint))
    assert len(scores) >= 10
    # v1 measured 0.58 here (the default detector 0.93): a floor against regressions, not a target
    assert Scores.mean(scores).iou >= 0.5


def _held_out():
    rt = shared_path("roads_train")
    data = load_roads_train(rt, roads_train_split(roads_train_pairs(rt))[1])
    data += load_deepglobe(shared_path("roads_deepglobe"), list(DEEPGLOBE_HOLDOUT))
    eth = shared_path("roads_eth_cil")
    return data + load_eth_cil(eth, eth_cil_split(eth_cil_ids(eth))[1])


@pytest.mark.slow
@pytest.mark.shared_data
def test_learned_network_on_held_out_real_tiles() -> None:
    data = _held_out()
    assert len(data) >= 30
    net = load_roadnet()
    learned = [score_masks(net.mask(d.image_bgr), d.mask).iou for d in data]
    # v1 (1350 training steps on the CPU) measured 0.215 as a whole mask with no GSD, below the
    # default detector's 0.37 (bench/roadnet.py): a floor against regressions, not issue 23's 0.6
    assert float(np.mean(learned)) >= 0.18
    assert max(learned) >= 0.4  # it finds roads somewhere, not a constant


@pytest.mark.shared_data
def test_held_out_pairs_are_never_training_pairs() -> None:
    pairs = roads_train_pairs(shared_path("roads_train"))
    train, hold = roads_train_split(pairs)
    assert not {(p.source, p.stem) for p in train} & {(p.source, p.stem) for p in hold}
    assert {p.source for p in hold} >= {"dubai_hitl", "roadnet_ottawa", "massachusetts", "spacenet", "deepglobe"}
    assert not any(p.source == "spacenet" for p in train)  # a whole source held out
    # by place: no Dubai tile has parts on both sides
    tiles = lambda ps: {p.stem.split("_")[0] for p in ps if p.source == "dubai_hitl"}  # noqa: E731
    assert not tiles(train) & tiles(hold)


def test_gcs_roads_learned_mode_writes_the_mask(tmp_path) -> None:
    from gcs.cli import main

    img = np.full((200, 300, 3), (60, 140, 70), np.uint8)  # green field
    cv2.line(img, (0, 100), (299, 100), (128, 128, 128), 18)  # a grey road across
    src, out = tmp_path / "tile.png", tmp_path / "mask.png"
    cv2.imwrite(str(src), img)
    rc = main(["roads", str(src), "--seed", "150,100", "--out", str(out), "--mode", "learned", "--gsd-m", "0.3"])
    mask = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert mask is not None and mask.shape == (200, 300)
    assert rc == 0
    assert mask[100, 150] == 255 and mask[20, 150] == 0 and mask[180, 40] == 0
