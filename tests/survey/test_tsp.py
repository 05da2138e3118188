"""TSP tours against the TSPLIB optima (closed) and bounds derived from them (open)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs.survey.tsp import (
    GaParams,
    TspParams,
    closed_tour,
    distance_matrix,
    ga_open_tour,
    open_tour,
    tour_length,
)
from gcs.survey.tsplib import parse_tour, parse_tsplib
from tests.conftest import shared_path

# shared/data/tsplib/SOURCE.md
OPTIMA = {"berlin52": 7542, "eil51": 426, "eil76": 538, "pr76": 108159, "st70": 675, "kroA100": 21282,
          "lin105": 14379, "ch150": 6528}


def _instance(name):
    return parse_tsplib(shared_path("tsplib", f"{name}.tsp").read_text(), source=name)


@pytest.mark.parametrize("name", ["berlin52", "pr76"])
def test_shipped_optimal_tours_have_the_published_length(name):
    D = _instance(name).distances()
    tour = parse_tour(shared_path("tsplib", f"{name}.opt.tour").read_text())
    assert sorted(tour.tolist()) == list(range(len(D)))
    assert tour_length(D, tour, closed=True) == OPTIMA[name]


@pytest.mark.parametrize("name", sorted(OPTIMA))
def test_elkai_closed_tour_is_optimal(name):
    D = _instance(name).distances()
    tour = closed_tour(D)
    assert sorted(tour.tolist()) == list(range(len(D)))
    assert tour_length(D, tour, closed=True) == OPTIMA[name]


@pytest.mark.parametrize("name", ["eil51", "berlin52", "st70", "kroA100"])
def test_numpy_closed_tour_is_a_good_local_optimum(name):
    D = _instance(name).distances()
    tour = closed_tour(D, solver="numpy")
    assert sorted(tour.tolist()) == list(range(len(D)))
    assert tour_length(D, tour, closed=True) <= 1.10 * OPTIMA[name]


def _open_bounds(D, opt_closed, opt_tour, start):
    """Lower and upper bounds of the optimal open path from ``start``.

    Upper: drop the longer of the start's two edges from the optimal closed tour.
    Lower: closing any open path s..e adds d(e, s) <= max_j d(s, j) and gives a tour >= the optimum.
    """
    k = int(np.flatnonzero(opt_tour == start)[0])
    prev, nxt = opt_tour[k - 1], opt_tour[(k + 1) % len(opt_tour)]
    return opt_closed - D[start].max(), opt_closed - max(D[start, prev], D[start, nxt])


@pytest.mark.parametrize("name", ["berlin52", "pr76"])
@pytest.mark.parametrize("start", [0, 17])
def test_open_tours_from_a_fixed_start_within_tsplib_bounds(name, start):
    D = _instance(name).distances()
    opt_tour = parse_tour(shared_path("tsplib", f"{name}.opt.tour").read_text())
    lo, hi = _open_bounds(D, OPTIMA[name], opt_tour, start)
    for solver, slack in (("elkai", 1.0), ("numpy", 1.06)):
        tour = open_tour(D, start=start, solver=solver)
        assert tour[0] == start and sorted(tour.tolist()) == list(range(len(D)))
        length = tour_length(D, tour)
        assert lo <= length <= hi * slack, solver


def test_open_tours_match_brute_force_on_small_instances():
    rng = np.random.default_rng(7)
    for _ in range(15):
        xy = rng.uniform(0, 100, (8, 2))
        D = distance_matrix(xy)
        best = min(tour_length(D, (2, *p)) for p in itertools.permutations([i for i in range(8) if i != 2]))
        assert tour_length(D, open_tour(D, start=2)) == pytest.approx(best, abs=1e-6)
        assert tour_length(D, open_tour(D, start=2, solver="numpy")) <= best * 1.05


def test_fixed_end_paths_match_brute_force():
    rng = np.random.default_rng(11)
    for _ in range(10):
        D = distance_matrix(rng.uniform(0, 100, (8, 2)))
        best = min(tour_length(D, (1, *p, 6)) for p in itertools.permutations([0, 2, 3, 4, 5, 7]))
        for solver, slack in (("elkai", 1.0), ("numpy", 1.05)):
            tour = open_tour(D, start=1, end=6, solver=solver)
            assert tour[0] == 1 and tour[-1] == 6 and sorted(tour.tolist()) == list(range(8))
            assert tour_length(D, tour) <= best * slack + 1e-6


def _road_points(seed: int = 0, n: int = 640) -> np.ndarray:
    """The start (0, 0), then ``n`` points on 14 wavy crossing roads of a 1000 x 900 m area (one every ~10 m)."""
    rng = np.random.default_rng(seed)
    pts = []
    for k in range(7):
        y0 = 100 + 110 * k + rng.uniform(-20, 20)
        x = np.arange(0, 1000, 10.0)
        pts.append(np.c_[x, y0 + 25 * np.sin(x / rng.uniform(80, 200) + rng.uniform(0, 6))])
        x0 = 80 + 140 * k + rng.uniform(-20, 20)
        y = np.arange(0, 900, 10.0)
        pts.append(np.c_[x0 + 25 * np.sin(y / rng.uniform(80, 200) + rng.uniform(0, 6)), y])
    P = np.vstack(pts)
    P = P[rng.choice(len(P), n, replace=False)] + rng.normal(0, 2.0, (n, 2))
    return np.vstack(([0.0, 0.0], P))


#: LKH's best open tour from the start over :func:`_road_points` (10 runs of n trials after its full
#: ascent: ``TspParams(runs=10, max_trials=None, trial_work=None, ascent_period=None)``, 36 s).
ROAD_640_BEST_M = 13860.77


@pytest.mark.slow
def test_one_open_tour_over_640_road_points_is_within_1_percent_of_lkh_best():
    """One band of a large survey: the planner's default effort (one LKH run, a short ascent, 10
    trials; about 0.3 s) is within 1 % of LKH's best (without the ascent it was 1.6 % longer)."""
    D = distance_matrix(_road_points())
    tour = open_tour(D, start=0)
    assert tour[0] == 0 and sorted(tour.tolist()) == list(range(len(D)))
    assert np.array_equal(tour, open_tour(D, start=0))  # deterministic
    assert ROAD_640_BEST_M * 0.999 <= tour_length(D, tour) <= ROAD_640_BEST_M * 1.01
    fallback = open_tour(D, start=0, solver="numpy")
    assert fallback[0] == 0 and sorted(fallback.tolist()) == list(range(len(D)))
    assert tour_length(D, fallback) <= ROAD_640_BEST_M * 1.08


def test_lkh_trials_and_ascent_settings():
    assert [TspParams().trials(n) for n in (30, 200, 600, 1000)] == [30, 50, 16, 10]
    assert TspParams(max_trials=None, trial_work=None).trials(700) is None  # LKH's default: n
    D = distance_matrix(_road_points(n=300))
    no_ascent = open_tour(D, start=0, params=TspParams(ascent_period=0))
    assert sorted(no_ascent.tolist()) == list(range(len(D)))
    assert tour_length(D, open_tour(D, start=0)) <= tour_length(D, no_ascent) + 1e-6


def test_tiny_and_bad_inputs():
    D = distance_matrix([[0, 0], [1, 0], [3, 0]])
    assert open_tour(D, start=1).tolist() == [1, 0, 2]
    with pytest.raises(ValueError, match="square"):
        open_tour(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="unknown solver"):
        open_tour(distance_matrix(np.random.default_rng(0).uniform(size=(6, 2))), solver="concorde")
    with pytest.raises(ValueError, match="start 9 out of range"):
        open_tour(D, start=9)


def test_thesis_ga_baseline_improves_on_random_routes():
    D = _instance("eil51").distances()
    rng = np.random.default_rng(0)
    tour = ga_open_tour(D, start=0, params=GaParams(population=60, iterations=300), rng=rng)
    assert tour[0] == 0 and sorted(tour.tolist()) == list(range(len(D)))
    random_len = np.mean([tour_length(D, np.concatenate(([0], rng.permutation(np.arange(1, 51)))))
                          for _ in range(20)])
    assert tour_length(D, tour) < 0.6 * random_len
    assert tour_length(D, tour) >= tour_length(D, open_tour(D, start=0)) - 1e-9
