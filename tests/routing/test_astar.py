"""Grid optimum against hand-computed lengths."""

from __future__ import annotations

import math

import numpy as np

from gcs.routing.astar import GridParams, plan_grid
from gcs.routing.result import PlanStatus
from tests.routing.onroad import assert_on_road, euclid_length


def test_open_square_octile_length():
    m = np.ones((10, 10), bool)
    res = plan_grid(m, (0, 0), (3, 5), params=GridParams(any_angle=False))
    assert res.status is PlanStatus.EXACT
    assert math.isclose(res.stats["grid_length_px"], 3 * math.sqrt(2) + 2)
    # any-angle in open space is the straight line
    res = plan_grid(m, (0, 0), (3, 5))
    assert math.isclose(res.length_px, math.hypot(3, 5))
    assert len(res.path) == 2


def test_u_corridor_goes_around():
    m = np.zeros((20, 20), bool)
    m[1:4, 1:19] = True   # top, rows 1..3
    m[1:19, 15:18] = True  # right side
    m[16:19, 1:19] = True  # bottom
    res = plan_grid(m, (2, 2), (2, 17), params=GridParams(any_angle=False))
    # 8-connected optimum by hand: (2,2) -> (13,2) 11 straight, 2 diagonals to (15,4),
    # 11 down to (15,15), 2 diagonals to (13,17), 11 left to (2,17): 33 + 4 sqrt 2
    assert math.isclose(res.stats["grid_length_px"], 33 + 4 * math.sqrt(2))
    assert_on_road(m, res.path)
    pulled = plan_grid(m, (2, 2), (2, 17))
    assert_on_road(m, pulled.path)
    assert pulled.length_px < res.stats["grid_length_px"]
    assert math.isclose(euclid_length(pulled.path), pulled.length_px)


def test_unreachable_and_off_road():
    m = np.zeros((5, 9), bool)
    m[2, :4] = True
    m[2, 5:] = True
    assert plan_grid(m, (0, 2), (8, 2)).status is PlanStatus.UNREACHABLE
    res = plan_grid(m, (0, 0), (8, 2))
    assert res.status is PlanStatus.UNREACHABLE and "start" in res.stats["reason"]
    assert res.path == () and math.isinf(res.length_px)


def test_16_neighbours_is_closer_to_euclid():
    m = np.ones((30, 30), bool)
    g8 = plan_grid(m, (0, 0), (20, 10), params=GridParams(any_angle=False)).stats["grid_length_px"]
    g16 = plan_grid(m, (0, 0), (20, 10), params=GridParams(any_angle=False, neighbours=16)).stats["grid_length_px"]
    assert math.hypot(20, 10) <= g16 < g8
