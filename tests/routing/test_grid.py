"""Road raster utilities on literal rasters."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.routing.grid import as_road_mask, components, drivable_mask, snap_to_road, touches_unknown


def test_drivable_width_on_a_7px_road():
    m = np.zeros((11, 20), bool)
    m[2:9, :] = True  # rows 2..8, 7 px wide
    rows = lambda d: np.flatnonzero(d.any(axis=1)).tolist()
    assert rows(drivable_mask(m, 0)) == list(range(2, 9))
    # a 3 px wide vehicle centre needs distance >= 2 to a non-road centre: rows 3..7
    assert rows(drivable_mask(m, 3)) == [3, 4, 5, 6, 7]
    # 5 px: distance >= 3 -> rows 4..6 ; 7 px: distance >= 4 -> row 5 ; 8 px: none
    assert rows(drivable_mask(m, 5)) == [4, 5, 6]
    assert rows(drivable_mask(m, 7)) == [5]
    assert rows(drivable_mask(m, 8)) == []


def test_raster_edge_is_not_an_obstacle():
    m = np.zeros((9, 10), bool)
    m[2:7, :] = True
    d = drivable_mask(m, 3)
    assert d[4, 0] and d[4, 9]


def test_components_8_connected():
    m = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 0], [1, 1, 0]], bool)
    lab = components(m)
    assert lab[0, 0] == lab[1, 1] != lab[3, 0]
    assert lab[3, 0] == lab[3, 1]


def test_snap_to_road_nearest_and_component():
    m = np.zeros((10, 10), bool)
    m[2, :] = True
    m[8, :] = True
    assert snap_to_road(m, (4.2, 4.0)) == (4, 2)
    lab = components(m)
    assert snap_to_road(m, (4.2, 4.0), labels=lab, label=int(lab[8, 0])) == (4, 8)
    assert snap_to_road(m, (4, 5), max_px=2) is None
    assert snap_to_road(m, (50, 50), max_px=5) is None


def test_touches_unknown_edges_and_known_boundary():
    road = np.zeros((5, 8), bool)
    road[2, :] = True
    known = np.ones((5, 8), bool)
    known[:, 6:] = False
    road &= known
    t = touches_unknown(road, known)
    assert np.flatnonzero(t[2]).tolist() == [0, 5]


def test_bad_raster_is_rejected():
    with pytest.raises(ValueError, match="2-D"):
        as_road_mask(np.zeros((3, 3, 3)))
