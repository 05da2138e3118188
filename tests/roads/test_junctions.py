"""At a junction the crossing road's paving is road surface, not an anomaly on the stretch."""

from __future__ import annotations

import numpy as np

from gcs.roads.stretches import FEATURE_NAMES, StretchGrid, cut_stretches, frame_features

RES = 0.1  # m per global pixel
GREY, PINK, BROWN = (120, 122, 125), (120, 125, 190), (40, 90, 140)  # BGR


def _junction(debris: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """A grey 6 m track (rows 120-180) ending in a pink 8 m road (cols 400-480), painted over it."""
    img = np.zeros((300, 600, 3), np.uint8)
    img[:] = (60, 140, 70)  # grass
    img[120:180, :440] = GREY
    img[:, 400:480] = PINK
    if debris:
        img[122:178, 405:440] = BROWN  # rubble on the junction, across the track's end
    prob = np.zeros((300, 600), np.float32)
    prob[120:180, :440] = 0.9
    prob[:, 400:480] = 0.9
    return img, prob


def _track_end(with_crossing_road: bool):
    lines = [(np.array([[20.0, 150.0], [440.0, 150.0]]), 6.0)]
    if with_crossing_road:
        lines.append((np.array([[440.0, 0.0], [440.0, 300.0]]), 8.0))
    grid = StretchGrid(cut_stretches(lines, RES), RES)
    end = max((k for k, s in enumerate(grid.stretches) if s.road == 0), key=lambda k: grid.stretches[k].pts_px[-1][0])
    return grid, end


def test_the_crossing_roads_paving_is_no_anomaly_but_rubble_on_it_is() -> None:
    i = FEATURE_NAMES.index
    img, prob = _junction()
    grid, end = _track_end(True)
    assert grid.junctions[end] and grid.junctions[end][0][0] == 1  # the pink road covers its end
    assert not any(grid.junctions[k] for k, s in enumerate(grid.stretches) if s.road == 0 and s.pts_px[-1][0] < 300)
    f = frame_features(img, prob, np.eye(3), grid, max_shift_m=0).features
    ev = frame_features(img, prob, np.eye(3), grid, max_shift_m=0)
    row = int(np.flatnonzero(ev.ids == grid.stretches[end].id)[0])
    # without the pink road in the prior, its paving reads as something lying on the track
    alone, end0 = _track_end(False)
    ev0 = frame_features(img, prob, np.eye(3), alone, max_shift_m=0)
    f0 = ev0.features[int(np.flatnonzero(ev0.ids == alone.stretches[end0].id)[0])]
    assert f0[i("anom_frac")] > 0.3 and f0[i("sanom_frac")] > 0.3
    assert f[row, i("anom_frac")] == 0.0 and f[row, i("sanom_frac")] == 0.0
    assert f[row, i("road_vis_frac")] > f0[i("road_vis_frac")]
    # rubble on the junction differs from both roads' colours
    deb = frame_features(_junction(debris=True)[0], prob, np.eye(3), grid, max_shift_m=0).features
    assert deb[row, i("anom_frac")] > 0.3 and deb[row, i("anom_full_run")] > 0.2 and deb[row, i("sanom_frac")] > 0.3
