"""Accuracy against the synthetic world's truth (engineer C's sitl.world / sitl.camera.sequence).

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

pytest.importorskip("sitl.camera.sequence")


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


@pytest.mark.slow
def test_kmeans_mode_is_deterministic_on_the_survey(survey) -> None:
    params = RoadMapParams(detect=DetectParams(mode="kmeans"))
    a, _ = fuse_survey(survey, RoadMapper(params, rng=5))
    b, _ = fuse_survey(survey, RoadMapper(params, rng=5))
    assert np.array_equal(a, b) and a.any()


@pytest.mark.slow
def test_gcs_mosaic_road_map_against_world_truth(survey, tmp_path) -> None:
    """End to end: ``gcs mosaic`` (engineer D's registration and georeference) + this road map."""
    import json

    import cv2

    from gcs.cli import main
    from gcs.geo.georef import GeoReference

    meta = json.loads((survey.world_dir / "world.json").read_text())
    rs = meta["rover_start"]
    out = tmp_path / "mosaic"
    rc = main(["mosaic", str(survey.world_dir.parent / "frames" / "images"), "--out", str(out),
               "--prior-roads", str(survey.world_dir / "prior_roads.geojson"),
               "--seed-lonlat", f"{rs['lon_deg']},{rs['lat_deg']}"])
    assert rc == 0
    road = cv2.imread(str(out / "roads.png"), cv2.IMREAD_GRAYSCALE) > 0
    mosaic = cv2.imread(str(out / "mosaic.png"))
    g = GeoReference.loads((out / "georef.json").read_text())
    assert g.epsg == survey.georef.epsg and road.shape == mosaic.shape[:2]
    h, w = road.shape
    ys, xs = np.mgrid[0:h, 0:w]
    cx, cy = survey.georef.crs_to_pixel(*g.pixel_to_crs(xs.ravel(), ys.ravel()))
    cx, cy = np.round(cx).astype(int), np.round(cy).astype(int)
    inside = (cx >= 0) & (cx < survey.truth.shape[1]) & (cy >= 0) & (cy < survey.truth.shape[0])
    truth = np.zeros(h * w, bool)
    truth[inside] = survey.truth[cy[inside], cx[inside]]
    valid = inside & (mosaic.reshape(-1, 3).max(1) > 0)
    s = score_masks(road.ravel(), truth, valid)
    assert s.iou >= 0.8, s  # measured 0.85 (registration error included)
    assert (out / "roads.tif").is_file() and (out / "roads.geojson").is_file()
