"""Smoothing and thinning: stay on road, get shorter, reach the hand-computed taut length."""

from __future__ import annotations

import math

import numpy as np

from gcs.routing.maps import organic
from gcs.routing.smooth import densify, shortcut, thin
from tests.routing.onroad import assert_on_road, euclid_length


def _l_corridor():
    m = np.zeros((60, 60), bool)
    m[5:16, 5:56] = True    # horizontal arm, rows 5..15
    m[5:56, 45:56] = True   # vertical arm, cols 45..55
    return m


def test_shortcut_l_corridor_reaches_taut_length():
    m = _l_corridor()
    raw = [(6, 10), (30, 14), (40, 6), (50, 12), (52, 30), (47, 54)]
    out = shortcut(m, raw)
    assert_on_road(m, out)
    # taut path from (6,10) to (47,54) bends around the inner corner cell (44, 16):
    # the corner point (44.5, 15.5) is the only obstacle vertex the string rests on
    c = (44.5, 15.5)
    taut = math.dist((6, 10), c) + math.dist(c, (47, 54))
    assert euclid_length(out) <= taut * 1.01
    assert euclid_length(out) >= taut - 1e-6


def test_shortcut_never_lengthens_and_stays_on_random_maps():
    m = organic(300, rng=4)
    ys, xs = np.nonzero(m)
    rng = np.random.default_rng(0)
    # a random walk along road pixels: consecutive 8-neighbours
    from gcs.routing.astar import GridParams, plan_grid
    for _ in range(3):
        i, j = rng.integers(len(xs), size=2)
        res = plan_grid(m, (xs[i], ys[i]), (xs[j], ys[j]), params=GridParams(any_angle=False))
        if not res.ok:
            continue
        out = shortcut(m, res.array)
        assert_on_road(m, out)
        assert euclid_length(out) <= euclid_length(res.array) + 1e-9


def test_thin_gives_fewest_vertices():
    m = _l_corridor()
    dense = densify([(6, 10), (50, 10), (50, 54)], 2.0)
    out = thin(m, dense)
    assert len(out) == 3  # a straight run cannot see around the corner
    assert_on_road(m, out)
    assert tuple(out[0]) == (6, 10) and tuple(out[-1]) == (50, 54)


def test_densify_spacing():
    d = densify([(0, 0), (10, 0)], 3.0)
    assert np.allclose(d[:, 0], [0, 2.5, 5, 7.5, 10])
