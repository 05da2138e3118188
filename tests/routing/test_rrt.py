"""RRT: statistical success over seeds on generated maps, on-road paths, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.routing.astar import plan_grid
from gcs.routing.maps import organic, pick_endpoints, street_grid
from gcs.routing.result import PlanStatus
from gcs.routing.rrt import RrtParams, ThesisRrtParams, plan_rrt, plan_thesis_rrt
from tests.routing.onroad import assert_on_road


@pytest.fixture(scope="module")
def maps_400():
    return {"grid": street_grid(400, rng=11), "organic": organic(400, rng=12)}


@pytest.mark.parametrize("kind", ["grid", "organic"])
def test_success_rate_and_length_over_seeds(maps_400, kind):
    m = maps_400[kind]
    ok, ratios = 0, []
    for seed in range(10):
        s, g = pick_endpoints(m, rng=100 + seed)
        res = plan_rrt(m, s, g, rng=seed)
        if res.status is PlanStatus.EXACT:
            ok += 1
            assert_on_road(m, res.path)
            assert res.path[0] == s and res.path[-1] == g
            ratios.append(res.length_px / plan_grid(m, s, g).length_px)
    assert ok == 10
    assert np.median(ratios) <= 1.10
    assert max(ratios) <= 1.25


def test_same_seed_same_path(maps_400):
    m = maps_400["organic"]
    s, g = pick_endpoints(m, rng=5)
    a = plan_rrt(m, s, g, rng=np.random.default_rng(7))
    b = plan_rrt(m, s, g, rng=np.random.default_rng(7))
    assert a.path == b.path


def test_single_tree_stops_within_goal_threshold(maps_400):
    m = maps_400["grid"]
    s, g = pick_endpoints(m, rng=3)
    res = plan_rrt(m, s, g, rng=1, params=RrtParams(bidirectional=False))
    assert res.status is PlanStatus.EXACT
    assert_on_road(m, res.path)


def test_disconnected_goal_exhausts_component():
    m = np.zeros((60, 60), bool)
    m[10:15, 5:55] = True
    m[40:45, 5:55] = True
    res = plan_rrt(m, (6, 12), (50, 42), rng=0)
    assert res.status is PlanStatus.UNREACHABLE
    assert res.stats["reason"] == "road component exhausted"


def test_thesis_rrt_finds_a_path_on_a_small_map(maps_400):
    m = maps_400["organic"]
    s, g = pick_endpoints(m, rng=8, min_dist_frac=0.3)
    res = plan_thesis_rrt(m, s, g, rng=0, params=ThesisRrtParams(max_iters=20000))
    assert res.status is PlanStatus.EXACT
    assert_on_road(m, res.path)


def test_bad_params_rejected():
    with pytest.raises(ValueError, match="goal_bias"):
        RrtParams(goal_bias=2.0)
