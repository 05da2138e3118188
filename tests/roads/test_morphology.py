"""The bwmorph-like steps on hand-built masks."""

from __future__ import annotations

import cv2
import numpy as np

from gcs.roads.morphology import MorphParams, apply_chain, clean, spur, thicken


def test_clean_removes_isolated_pixels_only() -> None:
    m = np.zeros((10, 10), bool)
    m[2, 2] = True
    m[5:7, 5:7] = True
    out = clean(m)
    assert not out[2, 2] and out[5:7, 5:7].all()


def test_spur_removes_end_points() -> None:
    m = np.zeros((9, 9), bool)
    m[4, 1:8] = True  # a horizontal segment
    out = spur(m, 1)
    assert not out[4, 1] and not out[4, 7] and out[4, 2:7].all()


def test_thicken_never_joins_separate_objects() -> None:
    m = np.zeros((20, 30), bool)
    m[5:15, 2:12] = True
    m[5:15, 15:25] = True  # gap of 3 columns
    out = thicken(m, 3)
    n, _ = cv2.connectedComponents(out.astype(np.uint8), connectivity=8)
    assert n - 1 == 2
    assert out.sum() > m.sum()
    # plain dilation would have merged them
    n_d, _ = cv2.connectedComponents(cv2.dilate(m.astype(np.uint8), np.ones((3, 3), np.uint8), iterations=3), connectivity=8)
    assert n_d - 1 == 1


def test_chain_keeps_a_wide_band_and_drops_noise() -> None:
    rng = np.random.default_rng(0)
    m = rng.random((120, 160)) > 0.97  # salt noise
    m[50:70, :] = True
    out = apply_chain(m, MorphParams())
    assert out[55:65, 10:150].all()
    assert out[:30].sum() < 30  # noise gone


def test_chain_on_empty_and_tiny() -> None:
    assert not apply_chain(np.zeros((0, 0), bool)).size
    assert not apply_chain(np.zeros((2, 3), bool)).any()
    apply_chain(np.ones((2, 3), bool))
