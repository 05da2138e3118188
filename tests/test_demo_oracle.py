"""The oracle's shortest way may leave the world's picture on the world's own roads (gcs.commands.demo_oracle)."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from gcs.commands.demo_oracle import oracle_shortest_m, true_shortest_m
from gcs.geo.georef import GeoReference

GSD = 0.5


def _world(tmp_path, *, blocked_beyond: bool):
    """A 100 x 100 m picture: two north-south roads (x 10 and 90 m) joined along its south edge (y 90 m);
    past its north edge the world's roads join them too, 20 m north of the picture."""
    g = GeoReference.from_origin(epsg=32755, east_m=696000.0, north_m=6085000.0, gsd_m=GSD, width=200, height=200)
    truth = np.zeros((200, 200), np.uint8)
    truth[:, 14:26] = truth[:, 174:186] = 255   # 6 m wide, centred on x 10 m and 90 m
    truth[174:186, 14:186] = 255                 # the south road, y 90 m

    def ll(x_m, y_m):  # picture metres (x east, y south) -> [lon, lat]
        lon, lat = g.pixel_to_lonlat(x_m / GSD - 0.5, y_m / GSD - 0.5)
        return [float(lon), float(lat)]

    north = {"type": "Feature", "properties": {"width_m": 6.0},
             "geometry": {"type": "LineString", "coordinates": [ll(10, 5), ll(10, -20), ll(90, -20), ll(90, 5)]}}
    feats = [north]
    blocks = []
    if blocked_beyond:
        blocks.append({"type": "Feature", "properties": {"id": 1},
                       "geometry": {"type": "Polygon", "coordinates": [[ll(45, -26), ll(55, -26), ll(55, -14),
                                                                        ll(45, -14), ll(45, -26)]]}})
    (tmp_path / "world.json").write_text(json.dumps({"epsg": 32755, "gsd_m": GSD,
                                                     "ortho_px_to_crs": [list(r) for r in g.px_to_crs]}))
    cv2.imwrite(str(tmp_path / "roads_truth.png"), truth)
    (tmp_path / "prior_roads.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    (tmp_path / "blockages.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": blocks}))
    return ll(10, 10), ll(90, 10)


def test_the_shortest_way_round_the_north_past_the_picture_counts(tmp_path):
    start, goal = _world(tmp_path, blocked_beyond=False)
    inside = true_shortest_m(tmp_path, tuple(start), tuple(goal), pad_m=0.0)
    past = true_shortest_m(tmp_path, tuple(start), tuple(goal))
    # the shortest way on a 6 m road hugs the inside of its corners (x 13 m, y 87 m / -17 m)
    hug = 2 * float(np.hypot(3.0, 77.0)) + 74.0
    assert inside == pytest.approx(hug, abs=3.0)                                   # south, in the picture
    assert past == pytest.approx(2 * float(np.hypot(3.0, 27.0)) + 74.0, abs=4.0)  # north, past it
    s = {"lon_deg": start[0], "lat_deg": start[1]}
    g = {"lon_deg": goal[0], "lat_deg": goal[1]}
    assert oracle_shortest_m(tmp_path, s, g, {"grid_truth_m": inside}) == pytest.approx(past, abs=0.1)


def test_a_blockage_past_the_picture_closes_that_way(tmp_path):
    start, goal = _world(tmp_path, blocked_beyond=True)
    assert true_shortest_m(tmp_path, tuple(start), tuple(goal)) == pytest.approx(
        2 * float(np.hypot(3.0, 77.0)) + 74.0, abs=3.0)


def test_without_a_readable_world_the_world_s_own_figure_stands(tmp_path):
    s, g = {"lon_deg": 149.0, "lat_deg": -35.0}, {"lon_deg": 149.001, "lat_deg": -35.0}
    assert oracle_shortest_m(tmp_path / "missing", s, g, {"grid_truth_m": 512.0}) == 512.0
