"""Telling a stuck rover from one that waits, and the way back out (gcs.routing.stuck)."""

from __future__ import annotations

import math

import numpy as np

from gcs.geo.georef import GeoReference
from gcs.routing.push import distance_m
from gcs.routing.stuck import StuckParams, StuckWatch, TrackMemory, back_out_points, close_discs, contact_point

HERE = (149.165, -35.363)
R = 6371008.8


def _at(north_m: float, east_m: float) -> tuple[float, float]:
    return (HERE[0] + math.degrees(east_m / (R * math.cos(math.radians(HERE[1])))),
            HERE[1] + math.degrees(north_m / R))


def _feed(watch: StuckWatch, samples) -> list[bool]:
    return [watch.sample(t, p, hdg, driving, target) for t, p, hdg, driving, target in samples]


def test_a_rover_standing_short_of_its_item_is_stuck_after_the_window_and_not_before():
    w = StuckWatch(StuckParams(window_s=5.0))
    got = _feed(w, [(t * 0.5, _at(0.01 * (t % 2), 0.0), 90.0, True, 40.0) for t in range(12)])
    assert got.index(True) == 10  # 5 s after the first sample
    assert not any(got[:10])


def test_waiting_on_the_last_item_moving_pivoting_or_not_driving_is_not_stuck():
    cases = {
        "on its last item": [(t * 0.5, HERE, 90.0, True, 2.0) for t in range(30)],
        "creeping on": [(t * 0.5, _at(0.2 * t, 0.0), 90.0, True, 40.0) for t in range(30)],
        "pivoting on the spot": [(t * 0.5, HERE, 90.0 + 6.0 * t, True, 40.0) for t in range(30)],
        "held (traffic, refused route)": [(t * 0.5, HERE, 90.0, False, 40.0) for t in range(30)],
    }
    for why, samples in cases.items():
        assert not any(_feed(StuckWatch(StuckParams(window_s=5.0)), samples)), why


def test_backing_out_follows_its_own_track_round_a_bend():
    # it came 10 m east along a street, turned north and drove 2 m into a hedge
    track = [_at(0.0, -10.0 + k) for k in range(11)] + [_at(k * 0.5, 0.0) for k in range(1, 5)]
    here = _at(2.0, 0.0)
    pts = back_out_points(track, here, 0.0, 4.0)
    # back to the corner (2 m), then 2 m west along the street: ends 2 m west of the corner
    assert distance_m(pts[-1], _at(0.0, -2.0)) < 0.05
    assert any(distance_m(p, _at(0.0, 0.0)) < 0.6 for p in pts)  # the bend is an item
    walked = sum(distance_m(a, b) for a, b in zip([here, *pts], pts))
    assert 3.9 < walked < 4.1


def test_without_a_track_it_backs_straight_behind_its_heading():
    pts = back_out_points([], HERE, 90.0, 4.0)  # facing east
    assert distance_m(pts[-1], _at(0.0, -4.0)) < 0.05
    assert len(pts) == 1  # a straight line is one item


def test_track_memory_keeps_a_point_every_step_and_only_the_last_stretch():
    m = TrackMemory(step_m=0.5, keep_m=5.0)
    for k in range(200):
        m.add(_at(0.0, 0.1 * k))
    pts = m.points
    assert 10 <= len(pts) <= 11
    gaps = [distance_m(a, b) for a, b in zip(pts, pts[1:])]
    assert min(gaps) >= 0.5 - 1e-6 and max(gaps) < 0.65
    assert distance_m(pts[-1], _at(0.0, 19.9)) < 0.6


def test_the_place_touched_is_ahead_of_it_and_closed_on_the_map():
    c = contact_point(HERE, 0.0, 1.2)
    assert distance_m(c, _at(1.2, 0.0)) < 0.01
    g = GeoReference.from_origin(epsg=32755, east_m=696000.0, north_m=6085000.0, gsd_m=0.25, width=80, height=80)
    road = np.ones((80, 80), bool)
    lon, lat = g.pixel_to_lonlat(40, 40)
    out = close_discs(road, g, [((float(lon), float(lat)), 1.5)])
    assert road.all()  # a copy
    closed = ~out
    assert closed[40, 40] and closed[40, 45] and not closed[40, 47]  # 1.5 m = 6 px
    assert abs(closed.sum() - math.pi * 36) < 15
