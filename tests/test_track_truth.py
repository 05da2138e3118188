"""The track-vs-true-roads metric (gcs/geo/track_truth.py) on synthetic rasters, checked against geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs.geo.track_truth import distance_to_road_m, resample_polyline, road_adherence

GSD = 0.25                       # m per pixel
CX = CY = 60.0                   # curve centre (m)
R_CENTRE, HALF_W = 40.0, 3.0     # a 6 m wide road curving round (CX, CY)
R_IN, R_OUT = R_CENTRE - HALF_W, R_CENTRE + HALF_W


def _annulus() -> np.ndarray:
    """The road surface: pixel centres between R_IN and R_OUT from the centre."""
    n = int(120 / GSD)
    rows, cols = np.mgrid[0:n, 0:n] * GSD
    r = np.hypot(cols - CX, rows - CY)
    return (r >= R_IN) & (r <= R_OUT)


def _arc_px(r_m: float, a0: float, a1: float, n: int = 200) -> np.ndarray:
    a = np.linspace(a0, a1, n)
    return np.column_stack([CX + r_m * np.cos(a), CY + r_m * np.sin(a)]) / GSD


@pytest.fixture(scope="module")
def curve_dist() -> np.ndarray:
    return distance_to_road_m(_annulus(), GSD)


def test_a_chord_through_the_inside_of_the_curve_is_off_road_by_the_geometry(curve_dist) -> None:
    # on the centreline from 0 to 45 deg, a straight chord to 135 deg, on the centreline to 180 deg
    q = math.pi / 4
    track = np.vstack([_arc_px(R_CENTRE, 0.0, q), _arc_px(R_CENTRE, 3 * q, 4 * q)])
    tol = 3.0
    a = road_adherence(track, curve_dist, GSD, tol_m=tol)

    # the chord's nearest point to the centre is d = Rc cos(45 deg); it is inside the inner edge
    d = R_CENTRE * math.cos(q)
    excursion = R_IN - d                                   # 8.72 m
    off_len = 2 * math.sqrt((R_IN - tol) ** 2 - d ** 2)    # where R_IN - r > tol along the chord
    chord = 2 * R_CENTRE * math.sin(q)
    total = chord + 2 * R_CENTRE * q
    assert a.max_excursion_m == pytest.approx(excursion, abs=GSD)
    assert a.off_road_share == pytest.approx(off_len / total, abs=2.5 / total)   # a sample or two either end
    assert a.driven_m == pytest.approx(total, rel=1e-3)
    # the worst point is near the chord's middle, at 90 deg (the distance is flat there: 3 m along the
    # chord it is 0.16 m less, under a pixel)
    mid = np.array([CX + d * math.cos(2 * q), CY + d * math.sin(2 * q)]) / GSD
    assert np.hypot(*(np.array(a.max_excursion_px) - mid)) * GSD < 3.0
    assert a.left_road()


def test_driving_anywhere_within_the_road_width_is_on_the_road(curve_dist) -> None:
    for r in (R_IN + 0.3, R_CENTRE, R_OUT - 0.3):           # inner edge, centre, outer edge
        a = road_adherence(_arc_px(r, 0.0, math.pi), curve_dist, GSD)
        assert a.off_road_share == 0.0 and a.max_excursion_m == 0.0, r
        assert not a.left_road()


def test_cutting_across_a_junction_is_on_the_road() -> None:
    # a crossroads of two 8 m roads; the track turns the corner diagonally across the junction square
    road = np.zeros((400, 400), bool)
    road[184:216, :] = True
    road[:, 184:216] = True
    dist = distance_to_road_m(road, GSD)
    track = [[0.0, 200.0], [186.0, 200.0], [214.0, 186.0], [214.0, 0.0]]
    a = road_adherence(track, dist, GSD)
    assert a.off_road_share == 0.0 and a.max_excursion_m == 0.0


def test_the_tolerance_counts_the_share_and_the_limits_decide() -> None:
    road = np.zeros((100, 400), bool)
    road[40:60, :] = True                                   # 5 m wide at 0.25 m/px; edge at row 59
    dist = distance_to_road_m(road, GSD)
    # 100 m along the road, then 2 m (8 px) beyond the edge for 10 m, then back
    track = [[0.0, 50.0], [200.0, 50.0], [200.0, 67.0], [240.0, 67.0], [240.0, 50.0], [399.0, 50.0]]
    loose = road_adherence(track, dist, GSD, tol_m=3.0)
    tight = road_adherence(track, dist, GSD, tol_m=1.0)
    assert loose.max_excursion_m == pytest.approx(2.0, abs=GSD)
    assert loose.off_road_share == 0.0 and not loose.left_road()
    assert tight.off_road_share == pytest.approx(11 / tight.samples, abs=1.5 / tight.samples)
    assert tight.left_road()                                # ~10 % > 1 %
    assert not tight.left_road(max_share=0.2)
    assert loose.left_road(max_excursion_m=1.5)


def test_points_outside_the_raster_are_as_far_as_the_way_back() -> None:
    road = np.zeros((40, 40), bool)
    road[:, 30:] = True
    dist = distance_to_road_m(road, 1.0)
    a = road_adherence([[35.0, 10.0], [35.0, -20.0]], dist, 1.0, tol_m=3.0)
    assert a.max_excursion_m == pytest.approx(20.0)         # 20 px above the raster, on a road column
    assert a.max_excursion_px == (35.0, -20.0)


def test_no_track_and_a_standing_rover() -> None:
    road = np.ones((10, 10), bool)
    dist = distance_to_road_m(road, 1.0)
    empty = road_adherence([], dist, 1.0)
    assert empty.samples == 0 and empty.off_road_share is None and not empty.left_road()
    still = road_adherence([[5.0, 5.0]] * 4, dist, 1.0)
    assert still.samples == 1 and still.off_road_share == 0.0 and still.driven_m == 0.0


def test_resampling_is_by_length_not_by_recorded_point() -> None:
    pts = resample_polyline([[0, 0], [0.2, 0], [0.4, 0], [10, 0]], 1.0)
    assert len(pts) == 11
    assert np.allclose(np.diff(pts[:, 0]), 1.0)


def test_past_the_edge_of_the_picture_the_track_is_judged_on_the_roads_that_run_on():
    import shapely

    from gcs.geo.track_truth import distance_to_road_m, road_adherence

    road = np.zeros((20, 60), bool)
    road[8:12, :] = True  # a 4 px road running off the east edge at 1 m/px
    dist = distance_to_road_m(road, 1.0)
    on_past_edge = np.array([[40.0, 10.0], [75.0, 10.0]])
    beyond = shapely.LineString([(0, 10), (200, 10)]).buffer(2.0, cap_style="flat")
    assert road_adherence(on_past_edge, dist, 1.0, beyond=beyond).max_excursion_m == 0.0
    # without the roads beyond, the way back into the raster counts (15 m past its edge)
    assert road_adherence(on_past_edge, dist, 1.0).max_excursion_m > 14.0
    off_past_edge = np.array([[40.0, 10.0], [75.0, 10.0], [75.0, 30.0]])  # then 18 m off that road
    a = road_adherence(off_past_edge, dist, 1.0, beyond=beyond)
    assert a.max_excursion_m == pytest.approx(18.0, abs=0.6)
