"""Per-frame detector: determinism, degenerate images, accuracy on a drawn scene."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.roads.detect import DetectParams, RoadDetector, RoadStatus, detect_roads
from gcs.roads.metrics import score_masks, seed_from_mask
from tests.roads.synth import road_scene

MODES = ("default", "kmeans", "thesis")


@pytest.mark.parametrize("mode", MODES)
def test_deterministic_for_a_seed(mode: str) -> None:
    img, truth = road_scene(seed=5)
    seed = seed_from_mask(truth)
    a = detect_roads(img, [seed], params=DetectParams(mode=mode), rng=3)
    b = detect_roads(img, [seed], params=DetectParams(mode=mode), rng=3)
    assert np.array_equal(a.mask, b.mask)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(
    "name,image",
    [
        ("uniform", np.full((48, 64, 3), 128, np.uint8)),
        ("black", np.zeros((48, 64, 3), np.uint8)),
        ("tiny", np.arange(18, dtype=np.uint8).reshape(2, 3, 3)),
        ("one_pixel", np.full((1, 1, 3), 9, np.uint8)),
        ("road_free_grass", np.random.default_rng(0).normal((60, 130, 70), 12, (96, 128, 3)).clip(0, 255).astype(np.uint8)),
    ],
)
def test_degenerate_images_give_a_status_not_an_exception(mode: str, name: str, image: np.ndarray) -> None:
    res = detect_roads(image, [(0, 0)], params=DetectParams(mode=mode))
    assert res.mask.shape == image.shape[:2]
    assert res.status in (RoadStatus.OK, RoadStatus.NO_ROAD_AT_SEED)
    if res.status is RoadStatus.NO_ROAD_AT_SEED:
        assert not res.mask.any() and "no road" in res.message


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("value", [0, 90, 255])
def test_uniform_or_black_image_has_no_road_at_seed(mode: str, value: int) -> None:
    res = detect_roads(np.full((40, 40, 3), value, np.uint8), [(20, 20)], params=DetectParams(mode=mode))
    assert res.status is RoadStatus.NO_ROAD_AT_SEED and not res.mask.any() and "uniform" in res.message


def test_road_free_grass_has_no_road_at_seed() -> None:
    grass = np.random.default_rng(0).normal((60, 130, 70), 12, (96, 128, 3)).clip(0, 255).astype(np.uint8)
    for mode in MODES:
        assert detect_roads(grass, [(64, 48)], params=DetectParams(mode=mode)).status is RoadStatus.NO_ROAD_AT_SEED


def test_no_seed_inside_the_image() -> None:
    img, _ = road_scene(seed=6)
    for seeds in ([], [(-5, 10)], [(10_000, 3)]):
        res = detect_roads(img, seeds, params=DetectParams(mode="kmeans"))
        assert res.status is RoadStatus.NO_SEED and not res.mask.any()


def test_empty_image() -> None:
    res = detect_roads(np.zeros((0, 5, 3), np.uint8), [(0, 0)])
    assert res.status is RoadStatus.EMPTY_IMAGE


def test_bad_shape_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="shape"):
        detect_roads(np.zeros((4, 4, 2), np.uint8), [(0, 0)])


def test_seed_on_a_roof_finds_no_road_connected_to_the_roads() -> None:
    img, truth = road_scene(seed=0)
    ys, xs = np.nonzero((img[..., 2] > 150) & (img[..., 1] < 90))  # a red roof pixel
    res = detect_roads(img, [(int(xs[len(xs) // 2]), int(ys[len(ys) // 2]))], params=DetectParams(mode="kmeans"))
    assert (res.mask & truth).sum() < 0.05 * truth.sum()


def test_kmeans_accuracy_on_drawn_scene() -> None:
    img, truth = road_scene(seed=7)
    res = detect_roads(img, [seed_from_mask(truth)], params=DetectParams(mode="kmeans"), rng=0)
    assert res.ok
    assert score_masks(res.mask, truth).iou >= 0.8  # the chain's dilate x3 widens roads by 3 px a side


def test_default_detector_on_drawn_scene_is_precise() -> None:
    # the toy scene is outside the model's training domain: require no false road, road at the seed
    img, truth = road_scene(seed=7)
    seed = seed_from_mask(truth)
    res = detect_roads(img, [seed], params=DetectParams(mode="default"))
    assert res.ok
    assert score_masks(res.mask, truth).precision >= 0.95


def test_prior_mask_alone_selects_the_road() -> None:
    img, truth = road_scene(seed=8)
    prior = np.zeros_like(truth)
    prior[truth.shape[0] // 2 - 8 : truth.shape[0] // 2 + 16, 100:500] = True  # along the first road
    prior &= truth
    res = detect_roads(img, [], params=DetectParams(mode="kmeans"), prior_mask=prior)
    assert res.ok and score_masks(res.mask, truth).iou > 0.8


def test_tracker_reuses_centres_between_refits() -> None:
    img, truth = road_scene(seed=9)
    det = RoadDetector(DetectParams(mode="kmeans"), rng=0)
    flags = [det.detect(img, [seed_from_mask(truth)]).recalibrated for _ in range(11)]
    assert flags == [True] + [False] * 9 + [True]
