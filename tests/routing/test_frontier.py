"""Incomplete maps on small literal rasters whose right answer can be checked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.routing.frontier import Replanner, RouteParams, choose_target, drivable_area, plan_route
from gcs.routing.result import PlanStatus
from tests.routing.onroad import assert_on_road


def _h(m, row0, row1, col0, col1):
    m[row0:row1 + 1, col0:col1 + 1] = True


@pytest.mark.parametrize("planner", ["rrt", "astar"])
def test_goal_off_the_map_aims_at_the_exit_nearest_the_goal(planner):
    # 40 x 60 raster: a road along rows 18..22 leaving at the right edge (x = 59) and a
    # road along cols 8..12 leaving at the top edge (y = 0). Goal far to the right.
    m = np.zeros((40, 60), bool)
    _h(m, 18, 22, 5, 59)
    _h(m, 0, 22, 8, 12)
    res = plan_route(m, (6, 20), (200, 21), params=RouteParams(planner=planner), rng=0)
    assert res.status is PlanStatus.APPROXIMATE
    assert res.goal == (59.0, 21.0)  # the right-edge road pixel nearest (200, 21)
    assert_on_road(m, res.path)
    # goal above the map: the top exit (row 0, cols 8..12) nearest x = 11
    res = plan_route(m, (6, 20), (11, -100), params=RouteParams(planner=planner), rng=0)
    assert res.status is PlanStatus.APPROXIMATE and res.goal == (11.0, 0.0)


def test_dead_end_spur_is_ignored():
    # Mapped area: cols 0..49 of a 40 x 70 canvas (cols 50.. unknown). Main road rows 5..8
    # from x = 2 to x = 40; a spur from it down to a dead end at (40, 30), close to the goal
    # (60, 32); the only road leaving the mapped area is the main road's branch at the top
    # (cols 20..23 up to row 0).
    m = np.zeros((40, 70), bool)
    _h(m, 5, 8, 2, 40)
    _h(m, 5, 30, 37, 40)   # spur, dead end at row 30
    _h(m, 0, 8, 20, 23)    # exit at the top edge
    known = np.zeros_like(m)
    known[:, :50] = True
    res = plan_route(m, (3, 6), (60, 32), known=known, rng=0)
    assert res.status is PlanStatus.APPROXIMATE
    # frontier pixels: the top exit only (row 0, cols 20..23); nearest to (60, 32) is (23, 0)
    assert res.goal == (23.0, 0.0)
    assert_on_road(m, res.path)


def test_road_leaving_the_known_area_is_a_frontier():
    m = np.zeros((20, 40), bool)
    _h(m, 8, 11, 0, 39)
    known = np.zeros_like(m)
    known[:, :25] = True
    t = choose_target(drivable_area(m, known, 0.0), (2, 9), (39, 10), known=known)
    assert t.status is PlanStatus.APPROXIMATE and t.xy == (24, 10)


def test_exact_when_connected_and_unreachable_when_enclosed():
    m = np.zeros((30, 30), bool)
    _h(m, 5, 8, 5, 24)
    _h(m, 5, 24, 21, 24)
    _h(m, 21, 24, 5, 24)   # a U, fully inside the raster (no exit)
    _h(m, 14, 15, 0, 10)   # a separate road to the west edge
    res = plan_route(m, (6, 6), (6, 22), rng=0)
    assert res.status is PlanStatus.EXACT and res.goal == (6.0, 22.0)
    assert_on_road(m, res.path)
    res = plan_route(m, (6, 6), (2, 14), rng=0)
    assert res.status is PlanStatus.UNREACHABLE
    assert "no road" in res.stats["reason"]
    res = plan_route(m, (15, 15), (2, 14), rng=0, params=RouteParams(snap_px=3))
    assert res.status is PlanStatus.UNREACHABLE and "start" in res.stats["reason"]


def test_vehicle_width_closes_a_narrow_gap():
    m = np.zeros((20, 40), bool)  # nothing touches the raster edge: no frontier
    _h(m, 5, 14, 1, 15)
    _h(m, 9, 10, 15, 25)   # 2 px wide neck
    _h(m, 5, 14, 25, 38)
    assert plan_route(m, (3, 9), (36, 9), params=RouteParams(planner="astar")).status is PlanStatus.EXACT
    res = plan_route(m, (3, 9), (36, 9), params=RouteParams(planner="astar", vehicle_width_px=4))
    assert res.status is PlanStatus.UNREACHABLE


def _loop_map():
    # a rectangular loop: start at the left, goal at the right; the top branch is shorter
    m = np.zeros((60, 100), bool)
    _h(m, 10, 14, 5, 94)    # top (short) branch
    _h(m, 10, 54, 5, 9)     # left side
    _h(m, 10, 54, 90, 94)   # right side
    _h(m, 50, 54, 5, 94)    # bottom (long) branch
    return m


def test_blockage_appearing_forces_the_other_branch_and_unchanged_map_is_reused():
    m = _loop_map()
    rp = Replanner((92, 30), params=RouteParams(planner="rrt"), rng=0)
    first, changed = rp.update(m, (7, 30))
    assert changed and first.status is PlanStatus.EXACT
    assert max(y for _, y in first.path) <= 30  # takes the top branch
    _again, changed = rp.update(m, (7, 25))
    assert not changed and rp.last_stats["reused"] and rp.last_stats["drivable_recomputed_frac"] == 0.0
    blocked = m.copy()
    blocked[8:17, 48:53] = False  # debris across the top branch
    new, changed = rp.update(blocked, (7, 25))
    assert changed and new.status is PlanStatus.EXACT
    assert_on_road(blocked, new.path)
    assert max(y for _, y in new.path) > 48  # goes round by the bottom branch
    assert rp.last_stats["drivable_recomputed_frac"] < 0.2


def test_map_growth_moves_the_target_then_goal_becomes_exact():
    m = _loop_map()
    known = np.zeros_like(m)
    known[:, :40] = True
    rp = Replanner((92, 30), params=RouteParams(planner="astar"), rng=0)
    r1, _ = rp.update(m & known, (7, 30), known=known)
    assert r1.status is PlanStatus.APPROXIMATE and r1.goal[0] == 39
    known[:, :70] = True
    r2, changed = rp.update(m & known, (20, 12), known=known)
    assert changed and r2.status is PlanStatus.APPROXIMATE and r2.goal[0] == 69
    known[:] = True
    r3, changed = rp.update(m, (50, 12), known=known)
    assert changed and r3.status is PlanStatus.EXACT and r3.goal == (92.0, 30.0)
    assert_on_road(m, r3.path)


@pytest.mark.parametrize("width", [0.0, 3.0, 6.0])
def test_incremental_clearance_equals_full_recompute(width):
    from gcs.routing.maps import organic

    rng = np.random.default_rng(1)
    road = organic(200, rng=3)
    known = np.zeros_like(road)
    known[:, :90] = True
    rp = Replanner((190, 100), params=RouteParams(planner="astar", vehicle_width_px=width), rng=0)
    ys, xs = np.nonzero(road & known)
    rp.update(road & known, (float(xs[0]), float(ys[0])), known=known)
    for step in range(3):
        known[:, : 90 + 40 * (step + 1)] = True      # the map grows
        cur = road & known
        y0, x0 = rng.integers(20, 180, 2)
        cur[y0 : y0 + 6, x0 : x0 + 6] = False         # and a blockage appears
        rp._update_drivable(cur, known)
        rp._road, rp._known = cur, known.copy()
        assert np.array_equal(rp._drivable, drivable_area(cur, known, width))


def test_cleared_blockage_switches_to_the_shorter_branch_but_far_growth_keeps_the_route():
    m = _loop_map()
    blocked = m.copy()
    blocked[8:17, 48:53] = False
    rp = Replanner((92, 16), params=RouteParams(planner="astar"), rng=0)  # top branch ~25 % shorter
    first, _ = rp.update(blocked, (7, 30))
    assert max(y for _, y in first.path) > 48  # bottom branch while the top is blocked
    grown = blocked.copy()
    grown[25:30, 30:40] = True  # a new, useless road patch inside the loop
    kept, changed = rp.update(grown, (7, 32))
    assert not changed and rp.last_stats["reused"] and rp.last_stats["fresh_length_px"] >= 0.95 * kept.length_px
    cleared, changed = rp.update(m | grown, (7, 32))
    assert changed and max(y for _, y in cleared.path) <= 32  # back to the (much shorter) top branch
    assert_on_road(m | grown, cleared.path)


def test_a_start_beside_a_sliver_that_leads_nowhere_starts_on_the_road_that_does():
    # A road (rows 10..14) leaving the known area at the right; 2 px above it a sliver of
    # detected road (row 7, cols 20..30) on no road: the rover at (25, 8) is nearest the sliver.
    m = np.zeros((30, 60), bool)
    _h(m, 10, 14, 0, 59)
    _h(m, 7, 7, 20, 30)
    known = np.zeros_like(m)
    known[:, :45] = True
    drv = drivable_area(m, known, 0.0)
    old = choose_target(drv, (25, 8), (80, 12), known=known)  # nearest pixel only: the sliver
    assert old.status is PlanStatus.UNREACHABLE and old.start == (25, 7)
    t = choose_target(drv, (25, 8), (80, 12), known=known, start_slack_px=3.0)
    assert t.status is PlanStatus.APPROXIMATE and t.start == (25, 10) and t.xy == (44, 12)
    # the goal on the road: exact from the road's pixel
    t = choose_target(drv, (25, 8), (5, 12), known=known, start_slack_px=3.0)
    assert t.status is PlanStatus.EXACT and t.start == (25, 10) and t.xy == (5, 12)
    # a road farther than the slack is not taken (it may lie beyond a blockage)
    t = choose_target(drv, (25, 5), (80, 12), known=known, start_slack_px=2.0)
    assert t.status is PlanStatus.UNREACHABLE and t.start == (25, 7)
    res = plan_route(m, (25, 8), (80, 12), known=known, params=RouteParams(start_slack_px=3.0), rng=0)
    assert res.status is PlanStatus.APPROXIMATE and res.path[0] == (25.0, 10.0)
    assert_on_road(m, res.path)
