"""Seeded k-means: determinism, empty clusters, refit schedule, drift, LUT assignment."""

from __future__ import annotations

import numpy as np

from gcs.roads.kmeans import (
    KMeansParams,
    KMeansTracker,
    assign_lut,
    assign_nearest,
    build_lut,
    fit_kmeans,
)
from tests.roads.synth import road_scene


def test_same_seed_same_centres_and_labels() -> None:
    img, _ = road_scene(seed=1)
    a = KMeansTracker(rng=7)
    b = KMeansTracker(rng=7)
    la, _ = a.labels(img)
    lb, _ = b.labels(img)
    assert np.array_equal(a.centres, b.centres)
    assert np.array_equal(la, lb)


def test_empty_clusters_do_not_raise() -> None:
    x = np.array([[0, 0, 0]] * 50 + [[255, 255, 255]] * 50, np.float32)
    fit = fit_kmeans(x, KMeansParams(k=6), np.random.default_rng(0))
    assert fit.centres.shape == (6, 3)
    assert np.all(np.isfinite(fit.centres))
    # both colours are represented by some centre
    assert np.abs(fit.centres - 0).sum(1).min() < 1.0 and np.abs(fit.centres - 255).sum(1).min() < 1.0


def test_single_pixel_and_uniform_inputs() -> None:
    for x in (np.zeros((1, 3), np.float32), np.full((400, 3), 17.0, np.float32)):
        fit = fit_kmeans(x, KMeansParams(k=4, init="random"), np.random.default_rng(1))
        assert np.all(np.isfinite(fit.centres))


def test_refit_every_n_frames() -> None:
    img, _ = road_scene(seed=2)
    t = KMeansTracker(KMeansParams(refit_every=10, drift_ratio=float("inf")), rng=0)
    refits = [i for i in range(25) if t.labels(img)[1]]
    assert refits == [0, 10, 20]


def test_drift_triggers_early_refit() -> None:
    img, _ = road_scene(seed=3)
    t = KMeansTracker(KMeansParams(refit_every=10, drift_ratio=1.5), rng=0)
    assert t.labels(img)[1]
    assert not t.labels(img)[1]
    dark = (img.astype(np.int16) // 3).astype(np.uint8)  # lighting change
    assert t.labels(dark)[1]


def test_lut_assignment_matches_exact_nearest_centre() -> None:
    img, _ = road_scene(seed=4)
    fit = fit_kmeans(img.reshape(-1, 3)[::16].astype(np.float32), KMeansParams(), np.random.default_rng(0))
    agree = (assign_lut(img, build_lut(fit.centres)) == assign_nearest(img, fit.centres)).mean()
    assert agree > 0.9  # 5-bit quantisation moves only pixels close to a cluster boundary
