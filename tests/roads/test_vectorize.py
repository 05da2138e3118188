"""Skeleton, polylines, polygons and prior coverage on hand-built rasters."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.geo.georef import GeoReference
from gcs.roads.vectorize import (
    mask_polygons,
    polyline_length_m,
    prior_coverage,
    roads_geojson,
    skeletonize,
    trace_polylines,
)

GEO = GeoReference.from_origin(epsg=32633, east_m=400000.0, north_m=5000000.0, gsd_m=0.5, width=300, height=200)


def _cross() -> np.ndarray:
    m = np.zeros((200, 300), bool)
    m[90:110, 10:290] = True
    m[10:190, 140:160] = True
    return m


def test_skeleton_of_a_cross_is_thin_and_centred() -> None:
    sk = skeletonize(_cross())
    assert sk.sum() < 600  # ~ 280 + 180 centreline pixels
    ys, xs = np.nonzero(sk[:, 50:100])
    assert np.all(np.abs(ys - 99.5) <= 1.5)  # on the horizontal road's centre
    two_wide = sk[:-1, :-1] & sk[1:, :-1] & sk[:-1, 1:] & sk[1:, 1:]
    assert not two_wide.any()


def test_polylines_of_a_cross() -> None:
    lines = trace_polylines(skeletonize(_cross()), min_len_px=10)
    assert len(lines) == 4
    total_m = sum(polyline_length_m(ln, GEO) for ln in lines)
    assert total_m == pytest.approx(0.5 * (280 + 180 - 40), rel=0.1)


def test_polygon_with_hole() -> None:
    m = np.zeros((100, 100), bool)
    m[10:90, 10:90] = True
    m[40:60, 40:60] = False
    polys = mask_polygons(m)
    assert len(polys) == 1 and len(polys[0]) == 2


def test_geojson_is_lonlat() -> None:
    fc = roads_geojson(trace_polylines(skeletonize(_cross()), 10), mask_polygons(_cross()), GEO)
    lon0, lat0 = GEO.pixel_to_lonlat(0, 0)
    for f in fc["features"]:
        coords = f["geometry"]["coordinates"]
        pts = np.asarray(coords if f["geometry"]["type"] == "LineString" else coords[0])
        assert np.all(np.abs(pts[:, 0] - lon0) < 0.01) and np.all(np.abs(pts[:, 1] - lat0) < 0.01)
    ring = next(f for f in fc["features"] if f["geometry"]["type"] == "Polygon")["geometry"]["coordinates"][0]
    assert ring[0] == ring[-1]


def test_prior_coverage_counts_a_gap_as_blocked() -> None:
    road = np.zeros((200, 300), bool)
    road[95:105, 0:300] = True
    road[:, 100:140] = False  # 40 px = 20 m gap (blocked)
    seen = np.zeros_like(road)
    seen[:, :250] = True  # the last 50 px were never photographed
    prior = [(np.array([[0.0, 100.0], [299.0, 100.0]]), 6.0)]
    cov = prior_coverage(prior, road, seen, GEO, tolerance_m=1.0)
    assert cov.prior_km == pytest.approx(299 * 0.5 / 1000, rel=0.01)
    assert cov.seen_km == pytest.approx(250 * 0.5 / 1000, rel=0.02)
    assert cov.blocked_km == pytest.approx((40 - 2 * 2) * 0.5 / 1000, abs=0.003)  # minus the 1 m tolerance a side
    assert cov.passable_km == pytest.approx(cov.seen_km - cov.blocked_km, abs=1e-9)
