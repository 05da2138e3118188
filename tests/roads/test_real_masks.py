"""Accuracy on the shared real road masks: HELD-OUT ETH CIL tiles (never trained on) and DeepGlobe.

Seeds are chosen deterministically from the mask (max of the distance transform).
The thesis mode runs on the same images for the ratio.
"""

from __future__ import annotations

import pytest

from gcs.roads.datasets import eth_cil_ids, eth_cil_split, load_deepglobe, load_eth_cil
from gcs.roads.detect import DetectParams, RoadStatus, detect_roads
from gcs.roads.metrics import Scores, score_masks, seed_from_mask
from tests.conftest import shared_path

pytestmark = pytest.mark.shared_data


def _mean(data, mode: str, **kw) -> Scores:
    return Scores.mean([
        score_masks(detect_roads(d.image_bgr, [seed_from_mask(d.mask)], params=DetectParams(mode=mode, **kw), rng=0).mask, d.mask)
        for d in data
    ])


@pytest.fixture(scope="module")
def eth_holdout():
    root = shared_path("roads_eth_cil")
    _, hold = eth_cil_split(eth_cil_ids(root))
    assert len(hold) == 17
    return load_eth_cil(root, hold)


def test_split_is_disjoint_and_fixed() -> None:
    ids = eth_cil_ids(shared_path("roads_eth_cil"))
    train, hold = eth_cil_split(ids)
    assert not set(train) & set(hold) and len(train) + len(hold) == len(ids) == 50
    assert hold[:3] == ["001", "007", "013"]


@pytest.mark.slow
def test_default_detector_beats_thesis_on_held_out_eth(eth_holdout) -> None:
    default = _mean(eth_holdout, "default")
    thesis = _mean(eth_holdout, "thesis")
    assert default.iou >= 0.35
    assert default.iou >= 2.5 * thesis.iou


@pytest.mark.slow
def test_deepglobe_pairs() -> None:
    # thin rural roads at 0.5 m/px, unlike anything trained on: the default model finds no road at
    # the seed there (a status, not an exception); the k-means path finds some (measured 0.064)
    data = load_deepglobe(shared_path("roads_deepglobe"))
    assert len(data) == 2
    for d in data:
        r = detect_roads(d.image_bgr, [seed_from_mask(d.mask)], params=DetectParams(mode="default", gsd_m=0.5))
        assert r.mask.shape == d.mask.shape
        assert r.status in (RoadStatus.OK, RoadStatus.NO_ROAD_AT_SEED)
    assert _mean(data, "kmeans").iou >= 0.04
