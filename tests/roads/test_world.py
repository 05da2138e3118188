"""Accuracy against the synthetic world's truth (engineer C's sitl.world / sitl.render).

The default model was trained on worlds with seeds 11-16 (tools/train_roads.py); these
tests use seed 3, never trained on.
"""

from __future__ import annotations

import numpy as np
import pytest

from gcs.roads.detect import DetectParams, RoadDetector
from gcs.roads.metrics import Scores, score_masks
from gcs.roads.roadmap import RoadMapParams, RoadMapper
from tests.roads.worldkit import frame_seed, fuse_survey, make_survey

pytest.importorskip("sitl.render")


@pytest.fixture(scope="module")
def survey(tmp_path_factory):
    return make_survey(tmp_path_factory.mktemp("roads_world"), seed=3, size_m=(240.0, 180.0), passes=2)


def test_rendered_frames_default_detector_iou(survey) -> None:
    det = RoadDetector(DetectParams(mode="default"), rng=0)
    scores = []
    for f in survey.frames:
        seed = frame_seed(f)
        if seed is None:
            continue
        r = det.detect(f.image_bgr, [seed], prior_mask=f.prior)
        scores.append(score_masks(r.mask, f.truth, f.footprint))
    assert len(scores) >= 10
    assert Scores.mean(scores).iou >= 0.85


def test_fused_global_map_iou(survey) -> None:
    road, seen = fuse_survey(survey, RoadMapper(rng=0))
    assert seen.mean() > 0.3
    s = score_masks(road, survey.truth, seen)
    assert s.iou >= 0.85, s


def test_kmeans_mode_is_deterministic_on_the_survey(survey) -> None:
    params = RoadMapParams(detect=DetectParams(mode="kmeans"))
    a, _ = fuse_survey(survey, RoadMapper(params, rng=5))
    b, _ = fuse_survey(survey, RoadMapper(params, rng=5))
    assert np.array_equal(a, b) and a.any()
