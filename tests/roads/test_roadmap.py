"""RoadMapper: warping, log-odds fusion, map seeds, outputs with georeference and coverage."""

from __future__ import annotations

import json

import numpy as np
import pytest
import rasterio

from gcs.geo.georef import GeoReference
from gcs.roads.detect import DetectParams, RoadStatus
from gcs.roads.metrics import score_masks, seed_from_mask
from gcs.roads.morphology import MorphParams
from gcs.roads.roadmap import RoadMapParams, RoadMapper, canvas_box
from tests.roads.synth import road_scene

# the k-means chain without the thesis's final dilate x3 (which widens roads by 3 px a side)
KMEANS = RoadMapParams(detect=DetectParams(mode="kmeans", morph=MorphParams(dilate=0)))


def _shift(dx: float, dy: float) -> np.ndarray:
    return np.array([[1.0, 0, dx], [0, 1.0, dy], [0, 0, 1.0]])


def _frames(big: np.ndarray, step: int, w: int = 320, h: int = 240) -> list[tuple[np.ndarray, np.ndarray]]:
    out = []
    for x in range(0, big.shape[1] - w + 1, step):
        out.append((big[:h, x : x + w], _shift(x + 100, -50)))  # global frame offset (100, -50)
    return out


def test_fused_map_matches_truth_and_uses_map_seeds() -> None:
    big, truth = road_scene(640, 240, seed=11)
    rm = RoadMapper(KMEANS, rng=0)
    frames = _frames(big, 80)
    seed = seed_from_mask(truth[:, :320])
    results = [rm.add_frame(img, hm, seeds_px=[seed] if i == 0 else []) for i, (img, hm) in enumerate(frames)]
    assert all(r.status is RoadStatus.OK for r in results)
    assert results[0].seeds_from_map == 0 and all(r.seeds_from_map > 0 for r in results[1:])
    road = rm.raster((100, -50, 640, 240))
    assert score_masks(road, truth).iou > 0.85
    assert rm.seen((100, -50, 640, 240)).max() == 4  # a column inside four of the five frames


def test_evidence_is_fused_not_last_writer_wins() -> None:
    img, truth = road_scene(320, 240, seed=12)
    seed = seed_from_mask(truth)
    rm = RoadMapper(KMEANS, rng=0)
    rm.add_frame(img, np.eye(3), seeds_px=[seed])
    rm.add_frame(img, np.eye(3), seeds_px=[seed])
    before = rm.raster((0, 0, 320, 240))
    # a third frame that sees no road at all (e.g. the road under smoke): one vote against two
    grey = np.full_like(img, 128)
    last = rm.add_frame(grey, np.eye(3), seeds_px=[seed])
    assert last.status in (RoadStatus.OK, RoadStatus.NO_ROAD_AT_SEED)
    after = rm.raster((0, 0, 320, 240))
    assert before.sum() > 0 and (after & before).sum() >= 0.95 * before.sum()
    lo = rm.logodds((0, 0, 320, 240))
    assert lo.max() <= rm.params.l_max and lo.min() >= rm.params.l_min


def test_frame_outside_map_and_bad_transform() -> None:
    rm = RoadMapper(KMEANS)
    fr = rm.add_frame(np.zeros((20, 30, 3), np.uint8), _shift(-5000, 7000))
    assert fr.status is RoadStatus.NO_SEED and not rm.raster((-5000, 7000, 30, 20)).any()
    with pytest.raises(ValueError, match="3x3"):
        rm.add_frame(np.zeros((20, 30, 3), np.uint8), np.zeros((3, 3)))


def test_canvas_forms() -> None:
    assert canvas_box((np.zeros((5, 7, 3)), (2, -3))) == (2, -3, 7, 5)
    assert canvas_box((1, 2, 3, 4)) == (1, 2, 3, 4)
    assert canvas_box({"x0": 1, "y0": 2, "width": 3, "height": 4}) == (1, 2, 3, 4)
    with pytest.raises(ValueError, match="canvas"):
        canvas_box("nope")


def test_write_outputs_georeferenced_with_coverage(tmp_path) -> None:
    img, truth = road_scene(320, 240, seed=13)
    rm = RoadMapper(KMEANS, rng=0)
    rm.add_frame(img, np.eye(3), seeds_px=[seed_from_mask(truth)])
    georef = GeoReference.from_origin(epsg=32755, east_m=693000.0, north_m=6084000.0, gsd_m=0.5, width=320, height=240)
    # prior: the horizontal road (row 120 -> 130 over the width) plus a line far outside the frames
    lon, lat = georef.pixel_to_lonlat(np.array([0.0, 319.0]), np.array([120.0, 129.0]))
    lon2, lat2 = georef.pixel_to_lonlat(np.array([0.0, 300.0]), np.array([2000.0, 2000.0]))
    prior = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"width_m": 8.0}, "geometry": {"type": "LineString", "coordinates": [[float(a), float(b)] for a, b in zip(lon, lat)]}},
        {"type": "Feature", "properties": {"width_m": 8.0}, "geometry": {"type": "LineString", "coordinates": [[float(a), float(b)] for a, b in zip(lon2, lat2)]}},
    ]}
    stats = rm.write_outputs(tmp_path, (0, 0, 320, 240), georef, img, prior_geojson=prior)
    for name in ("roads.png", "roads.tif", "roads.geojson", "roads_overlay.png"):
        assert (tmp_path / name).is_file()
    with rasterio.open(tmp_path / "roads.tif") as ds:
        assert ds.crs.to_epsg() == 32755 and (ds.width, ds.height) == (320, 240)
        e, n = ds.xy(0, 0)  # pixel centre of (row 0, col 0)
        assert abs(e - 693000.0) < 1e-6 and abs(n - 6084000.0) < 1e-6
        band = ds.read(1)
    assert score_masks(band > 0, truth).iou > 0.8
    fc = json.loads((tmp_path / "roads.geojson").read_text())
    kinds = {f["properties"]["kind"] for f in fc["features"]}
    assert kinds == {"centreline", "road_area"}
    lons = [c[0] for f in fc["features"] if f["geometry"]["type"] == "LineString" for c in f["geometry"]["coordinates"]]
    assert min(lons) >= float(lon.min()) - 1e-4 and max(lons) <= float(lon.max()) + 1e-4
    # prior lengths: 0.5 m/px * ~319 px each; only the first is seen and it is all passable
    expect_km = 0.5 * np.hypot(319, 9) / 1000.0
    assert stats["prior_km"] == pytest.approx(expect_km + 0.15, rel=0.02)
    assert stats["seen_km"] == pytest.approx(expect_km, rel=0.05)
    assert stats["passable_km"] == pytest.approx(expect_km, rel=0.05)
    assert stats["blocked_km"] == pytest.approx(0.0, abs=0.01)
    assert stats["centreline_km"] > 0.3


def test_prior_mask_draws_only_the_lines_that_reach_the_frame_and_all_of_them() -> None:
    """The per-frame prior mask keeps to the prior lines whose widened box meets the frame's footprint:
    a line crossing the frame with both ends outside it, and one whose centreline runs just outside
    the frame but whose width reaches in, are drawn exactly as when every line is drawn; a line far
    away is left out."""
    rm = RoadMapper(KMEANS, rng=0)
    gsd = 0.5
    a = np.deg2rad(2.0)  # frame -> global: rotated, scaled x1.25, offset
    H = np.array([[1.25 * np.cos(a), -1.25 * np.sin(a), 260.0], [1.25 * np.sin(a), 1.25 * np.cos(a), 80.0], [0, 0, 1]])
    w, h = 320, 240
    c = H @ np.array([[0, 0, 1], [w, 0, 1], [w, h, 1], [0, h, 1]], float).T
    bbox = (int(np.floor(c[0].min())), int(np.floor(c[1].min())), int(np.ceil(c[0].max())) + 1, int(np.ceil(c[1].max())) + 1)
    crossing = np.array([[-400.0, -300.0], [1400.0, 900.0]])  # through the frame, both ends far out
    y = bbox[3] + 9.0  # centreline 9 px below the frame's box, 12 m (24 px) wide: its verge reaches in
    verge = np.array([[bbox[0] - 50.0, y], [bbox[2] + 50.0, y]])
    far = np.array([[5000.0, 5000.0], [5200.0, 5100.0]])
    rm.set_prior_px([(crossing, 7.0), (verge, 12.0), (far, 7.0)], gsd)
    g2i = np.linalg.inv(H)
    culled = rm._prior_mask(g2i, w, h, bbox)
    every = rm._prior_mask(g2i, w, h, None)
    assert culled is not None and every is not None
    assert np.array_equal(culled, every)
    only_verge = RoadMapper(KMEANS, rng=0)
    only_verge.set_prior_px([(verge, 12.0)], gsd)
    edge = only_verge._prior_mask(g2i, w, h, bbox)
    assert edge is not None and edge.sum() > 50  # the wide line's edge is in the frame
    only_far = RoadMapper(KMEANS, rng=0)
    only_far.set_prior_px([(far, 7.0)], gsd)
    assert only_far._prior_mask(g2i, w, h, bbox) is None


def test_a_frozen_copy_writes_the_map_as_it_was_when_copied(tmp_path) -> None:
    """``RoadMapper.frozen``: the outputs' copy of the map (taken under the daemon's lock, drawn
    outside it) writes the same files as the map itself, and frames added after the copy leave it
    as it was: its stretch verdicts and counts included."""
    img, truth = road_scene(320, 240, seed=13)
    seed = seed_from_mask(truth)
    rm = RoadMapper(RoadMapParams(), rng=0)
    rm.set_prior_px([(np.array([[0.0, 125.0], [319.0, 125.0]]), 8.0)], 0.5)
    rm.add_frame(img, np.eye(3), seeds_px=[seed])
    georef = GeoReference.from_origin(epsg=32755, east_m=693000.0, north_m=6084000.0, gsd_m=0.5, width=320, height=240)
    canvas = (0, 0, 320, 240)
    live, frozen = tmp_path / "live", tmp_path / "frozen"
    copy = rm.frozen(canvas)
    stats = rm.write_outputs(live, canvas, georef, img)
    for _ in range(3):  # more frames, over a wider canvas too
        rm.add_frame(img, _shift(40.0, 0.0), seeds_px=[seed])
    assert rm.passability.frames.sum() > copy.passability.frames.sum() > 0
    stats2 = copy.write_outputs(frozen, canvas, georef, img)
    for name in ("roads.png", "roads.tif", "roads_overlay.png", "roads.geojson"):
        assert (live / name).read_bytes() == (frozen / name).read_bytes(), name
    assert stats2["frames"] == stats["frames"] == 1 and stats2["stretches"] == stats["stretches"]
    with pytest.raises(ValueError, match="frozen road map"):
        copy.raster((0, 0, 100, 100))
