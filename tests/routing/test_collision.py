"""Supercover segment checks against a brute-force cell/segment intersection test."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.routing.collision import (
    OffsetTable,
    first_blocked_segment,
    path_free,
    segment_cells,
    segment_free,
    segments_free,
)


def _touches_cell(a, b, cx, cy) -> bool:
    """Liang-Barsky: does the open segment a-b meet the open square of cell (cx, cy)?"""
    x0, x1, y0, y1 = cx - 0.5, cx + 0.5, cy - 0.5, cy + 0.5
    d = b - a
    t0, t1 = 0.0, 1.0
    for p, q in ((-d[0], a[0] - x0), (d[0], x1 - a[0]), (-d[1], a[1] - y0), (d[1], y1 - a[1])):
        if p == 0:
            if q <= 0:
                return False
            continue
        r = q / p
        if p < 0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
    return t1 - t0 > 1e-9


def _brute_free(mask, a, b) -> bool:
    h, w = mask.shape
    lo = np.floor(np.minimum(a, b) - 1).astype(int)
    hi = np.ceil(np.maximum(a, b) + 1).astype(int)
    for cy in range(lo[1], hi[1] + 1):
        for cx in range(lo[0], hi[0] + 1):
            if _touches_cell(a, b, cx, cy) and not (0 <= cx < w and 0 <= cy < h and mask[cy, cx]):
                return False
    return True


def test_cells_of_a_shallow_segment_by_hand():
    _, cx, cy = segment_cells([0, 0], [3, 1])
    # y crosses 0.5 at x = 1.5: cells (0,0) (1,0) | (2,1) (3,1)
    assert list(zip(cx.tolist(), cy.tolist())) == [(0, 0), (1, 0), (2, 1), (3, 1)]


def test_diagonal_through_corner_touches_only_end_cells():
    m = np.eye(3, dtype=bool)  # only the diagonal is road
    assert segment_free(m, (0, 0), (2, 2))
    assert not segment_free(m, (0, 0), (2, 1.9))


def test_corner_clip_is_blocked():
    m = np.ones((4, 4), bool)
    m[1, 2] = False
    assert not segment_free(m, (0, 0), (3, 2))  # passes through cell (2, 1)
    assert segment_free(m, (0, 0), (3, 0))


def test_outside_raster_is_not_road():
    m = np.ones((3, 3), bool)
    assert not segment_free(m, (0, 0), (-1, 0))
    assert segment_free(m, (0, 0), (2, 2))


@pytest.mark.parametrize("seed", [0, 1])
def test_matches_brute_force_on_random_segments(seed):
    rng = np.random.default_rng(seed)
    m = rng.random((12, 14)) < 0.8
    a = rng.uniform(-1, 14, (300, 2))
    b = a + rng.normal(0, 4, (300, 2))
    a[::3] = np.round(a[::3])
    b[::4] = np.round(b[::4])
    got = segments_free(m, a, b)
    want = np.array([_brute_free(m, p, q) for p, q in zip(a, b)])
    assert (got == want).all(), np.flatnonzero(got != want)[:5]


def test_offset_table_agrees_with_general_check():
    rng = np.random.default_rng(3)
    m = rng.random((60, 60)) < 0.9
    table = OffsetTable(12)
    a = rng.integers(-2, 62, (2000, 2))
    b = a + rng.integers(-12, 13, (2000, 2))
    assert (table.free(m, a, b) == segments_free(m, a, b)).all()


def test_path_helpers():
    m = np.zeros((5, 5), bool)
    m[0, :] = True
    m[:, 4] = True
    assert path_free(m, [(0, 0), (4, 0), (4, 4)])
    assert first_blocked_segment(m, [(0, 0), (4, 0), (0, 4)]) == 1
    assert first_blocked_segment(m, [(0, 0), (4, 0)]) == -1
    assert not path_free(m, [])
