"""Detected road off the prior network is routable only on evidence (gcs.roads.new_tracks)."""

from __future__ import annotations

import cv2
import numpy as np

from gcs.roads.new_tracks import NewTrackParams, accept_new_tracks, join_tracks

RES = 0.2  # m/px
H, W = 400, 600


def _roads() -> np.ndarray:
    """Two passable east-west roads, 50 m apart."""
    road = np.zeros((H, W), np.uint8)
    cv2.line(road, (0, 60), (W - 1, 60), 1, 25)
    cv2.line(road, (0, 310), (W - 1, 310), 1, 25)
    return road.astype(bool)


def _strip(x: int, y0: int, y1: int, width_m: float) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    cv2.line(m, (x, y0), (x, y1), 1, int(round(width_m / RES)))
    return m.astype(bool)


def _seen(n: int) -> np.ndarray:
    return np.full((H, W), n, np.uint16)


def test_a_track_of_road_width_joined_at_both_ends_seen_by_enough_frames_is_accepted():
    road = _roads()
    track = _strip(300, 80, 290, 4.0) & ~road  # stops 1 m short of both corridors' edges
    got = accept_new_tracks(track, road, _seen(5), RES)
    assert got[185, 300] and got.sum() == track.sum()
    joins = join_tracks(got, road, np.ones((H, W), bool), RES)
    assert joins.any() and not joins[185, 290]  # joined at its ends, not widened along its sides


def test_a_track_seen_by_too_few_frames_is_not_accepted():
    road = _roads()
    track = _strip(300, 80, 290, 4.0) & ~road
    assert not accept_new_tracks(track, road, _seen(2), RES).any()
    assert accept_new_tracks(track, road, _seen(2), RES, NewTrackParams(min_frames=2)).any()


def test_a_track_joined_at_one_end_only_is_a_dead_end_not_a_track():
    road = _roads()
    spur = _strip(300, 80, 200, 4.0) & ~road
    assert not accept_new_tracks(spur, road, _seen(9), RES).any()


def test_a_blob_or_a_widening_patch_is_not_a_track():
    road = _roads()
    lawn = np.zeros((H, W), np.uint8)
    cv2.fillPoly(lawn, [np.array([[280, 80], [300, 80], [420, 290], [280, 290]], np.int32)], 1)  # 4 m to 28 m
    assert not accept_new_tracks(lawn.astype(bool) & ~road, road, _seen(9), RES).any()
    yard = np.zeros((H, W), bool)
    yard[80:290, 200:400] = True  # a paved court 40 m across
    assert not accept_new_tracks(yard, road, _seen(9), RES).any()
    thin = _strip(300, 80, 290, 1.0) & ~road  # a 1 m line: a fence or a kerb, not a road
    assert not accept_new_tracks(thin, road, _seen(9), RES).any()
