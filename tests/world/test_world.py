"""The synthetic world: files, georeference, determinism, truth vs prior roads, rover start/goal."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import rasterio
from pyproj import Transformer

from sitl.tools import main
from sitl.world import WorldError, generate_world, load_world

pytestmark = pytest.mark.timeout(120)


def _to_px(meta, lon, lat):
    """Lon/lat -> ortho pixel, computed here from world.json with our own pyproj transformer."""
    tr = Transformer.from_crs("EPSG:4326", f"EPSG:{meta['epsg']}", always_xy=True)
    e, n = tr.transform(np.asarray(lon, float), np.asarray(lat, float))
    inv = np.linalg.inv(np.asarray(meta["ortho_px_to_crs"], float))
    w = inv[2, 0] * e + inv[2, 1] * n + inv[2, 2]
    return (inv[0, 0] * e + inv[0, 1] * n + inv[0, 2]) / w, (inv[1, 0] * e + inv[1, 1] * n + inv[1, 2]) / w


def _prior_mask(d, meta, extra_m=0.0):
    w, h = meta["size_px"]
    mask = np.zeros((h, w), np.uint8)
    for f in json.loads((d / "prior_roads.geojson").read_text())["features"]:
        ll = np.asarray(f["geometry"]["coordinates"], float)
        c, r = _to_px(meta, ll[:, 0], ll[:, 1])
        pts = np.round(np.stack([c, r], 1)).astype(np.int32)
        th = max(1, int(round((f["properties"]["width_m"] + extra_m) / meta["gsd_m"])))
        cv2.polylines(mask, [pts], False, 255, th)
    return mask > 0


def test_world_folder_has_the_contract_files_and_fields(small_world_dir, small_world):
    meta = json.loads((small_world_dir / "world.json").read_text())
    for name in ("ortho.tif", "ortho.png", "roads_truth.png", "prior_roads.geojson", "blockages.geojson"):
        assert (small_world_dir / name).is_file(), name
    for key in ("seed", "origin_lat_deg", "origin_lon_deg", "epsg", "gsd_m", "size_m", "size_px",
                "ortho_px_to_crs", "ground_alt_m", "rover_start", "rover_goal", "home"):
        assert key in meta, key
    assert meta["size_px"] == [1500, 1000] and meta["epsg"] == 32755  # CMAC is in UTM 55S
    assert small_world.ortho.shape == (1000, 1500, 3) and small_world.ortho.dtype == np.uint8
    png = cv2.imread(str(small_world_dir / "ortho.png"))
    assert np.array_equal(png[..., ::-1], small_world.ortho)
    truth = cv2.imread(str(small_world_dir / "roads_truth.png"), cv2.IMREAD_UNCHANGED)
    assert truth.dtype == np.uint8 and set(np.unique(truth)) <= {0, 255}


def test_geotiff_georeference_reads_back_and_matches_world_json(small_world_dir):
    meta = json.loads((small_world_dir / "world.json").read_text())
    with rasterio.open(small_world_dir / "ortho.tif") as src:
        assert src.crs.to_epsg() == meta["epsg"]
        assert (src.width, src.height, src.count) == (1500, 1000, 3)
        # the centre of pixel (col, row) per rasterio == world.json's px_to_crs
        for col, row in ((0, 0), (1499, 999), (700, 300)):
            e, n = src.xy(row, col)  # rasterio gives pixel centres
            m = np.asarray(meta["ortho_px_to_crs"])
            assert (e, n) == pytest.approx(tuple(m[:2] @ [col, row, 1]), abs=1e-6)
    # the origin is the world centre
    c, r = _to_px(meta, meta["origin_lon_deg"], meta["origin_lat_deg"])
    assert (float(c), float(r)) == pytest.approx((749.5, 499.5), abs=0.05)


def test_same_seed_gives_the_same_world_and_another_seed_does_not(tmp_path):
    kw = dict(size_m=(200.0, 150.0), gsd_m=0.5, blockages=2)
    a = generate_world(tmp_path / "a", seed=11, **kw)
    b = generate_world(tmp_path / "b", seed=11, **kw)
    generate_world(tmp_path / "c", seed=12, **kw)
    assert a == b
    wa, wb, wc = (load_world(tmp_path / k) for k in "abc")
    assert np.array_equal(wa.ortho, wb.ortho) and np.array_equal(wa.roads_truth, wb.roads_truth)
    assert (tmp_path / "a" / "prior_roads.geojson").read_text() == (tmp_path / "b" / "prior_roads.geojson").read_text()
    assert not np.array_equal(wa.roads_truth, wc.roads_truth)
    assert np.abs(wa.ortho.astype(int) - wc.ortho.astype(int)).mean() > 10


def test_truth_lies_on_prior_roads_and_blockages_cut_them(small_world_dir, small_world):
    meta = small_world.meta
    truth = small_world.roads_truth
    prior = _prior_mask(small_world_dir, meta)
    prior_buf = _prior_mask(small_world_dir, meta, extra_m=1.0)
    assert truth.sum() > 0.05 * truth.size  # a real network, not a few pixels
    assert (truth & ~prior_buf).sum() <= 0.002 * truth.sum()  # truth within the prior (+0.5 m)
    assert (truth & prior).sum() >= 0.9 * prior.sum() * 0.95  # most of the prior is still passable
    blocks = json.loads((small_world_dir / "blockages.geojson").read_text())["features"]
    assert len(blocks) == meta["blockages"] >= 2
    for f in blocks:
        assert f["properties"]["kind"] in {"debris", "flood", "trees"}
        ring = np.asarray(f["geometry"]["coordinates"][0], float)
        assert np.allclose(ring[0], ring[-1])  # closed (RFC 7946)
        x, y = ring[:, 0], ring[:, 1]
        assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0  # counter-clockwise exterior
        c, r = _to_px(meta, x, y)
        poly = np.zeros(truth.shape, np.uint8)
        cv2.fillPoly(poly, [np.round(np.stack([c, r], 1)).astype(np.int32)], 255)
        inside = poly > 0
        erode = cv2.erode(poly, np.ones((5, 5), np.uint8)) > 0
        assert (prior & inside).sum() > 50, "blockage must sit on a road"
        assert not (truth & erode).any(), "no passable road inside a blockage"


def _bfs_len_m(mask, start, goal, cell_m):
    """Independent 8-connected shortest path (Dijkstra with a deque-free heap) in metres."""
    import heapq

    h, w = mask.shape
    dist = np.full(mask.shape, np.inf)
    dist[start[1], start[0]] = 0.0
    heap = [(0.0, start)]
    steps = [(dx, dy, math.hypot(dx, dy)) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]
    while heap:
        d, (x, y) = heapq.heappop(heap)
        if (x, y) == goal:
            return d * cell_m
        if d > dist[y, x]:
            continue
        for dx, dy, c in steps:
            nx, ny = x + dx, y + dy
            if 0 <= nx < w and 0 <= ny < h and mask[ny, nx] and d + c < dist[ny, nx]:
                dist[ny, nx] = d + c
                heapq.heappush(heap, (d + c, (nx, ny)))
    return math.inf


def _nearest_on(mask, x, y, r=4):
    ys, xs = np.nonzero(mask[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1])
    assert len(xs), f"no road within {r} cells of ({x}, {y})"
    k = int(np.argmin((xs + max(0, x - r) - x) ** 2 + (ys + max(0, y - r) - y) ** 2))
    return int(xs[k] + max(0, x - r)), int(ys[k] + max(0, y - r))


def test_rover_start_and_goal_are_on_roads_and_must_detour(small_world_dir, small_world):
    meta = small_world.meta
    cell = 1.0
    k = int(round(cell / meta["gsd_m"]))
    lo = (meta["size_px"][0] // k, meta["size_px"][1] // k)
    truth_lo = cv2.resize(small_world.roads_truth.astype(np.uint8) * 255, lo, interpolation=cv2.INTER_AREA) > 127
    prior_lo = cv2.resize(_prior_mask(small_world_dir, meta).astype(np.uint8) * 255, lo,
                          interpolation=cv2.INTER_AREA) > 127
    ends = []
    for key in ("rover_start", "rover_goal"):
        c, r = _to_px(meta, meta[key]["lon_deg"], meta[key]["lat_deg"])
        assert small_world.roads_truth[int(round(float(r))), int(round(float(c)))], f"{key} is not on a road"
        ends.append((int(float(c) / k), int(float(r) / k)))
    s_t, g_t = (_nearest_on(truth_lo, *p) for p in ends)
    s_p, g_p = (_nearest_on(prior_lo, *p) for p in ends)
    prior_len = _bfs_len_m(prior_lo, s_p, g_p, cell)
    truth_len = _bfs_len_m(truth_lo, s_t, g_t, cell)
    assert math.isfinite(truth_len), "the goal must stay reachable on passable roads"
    assert truth_len > 1.15 * prior_len, (prior_len, truth_len)
    assert meta["rover_route"]["detour"] is True


def test_picture_is_not_trivially_separable_by_colour(small_world):
    """Grey, unsaturated pixels (what a naive detector calls asphalt) are far from the truth mask."""
    hsv = cv2.cvtColor(small_world.ortho, cv2.COLOR_RGB2HSV)
    greyish = (hsv[..., 1] < 40) & (hsv[..., 2] > 45) & (hsv[..., 2] < 150)
    truth = small_world.roads_truth
    iou = (greyish & truth).sum() / max(1, (greyish | truth).sum())
    assert iou < 0.75
    assert (greyish & ~truth).sum() > 0.1 * greyish.sum()  # grey roofs, sidewalks, debris, driveways


def test_bad_parameters_name_the_field(tmp_path):
    with pytest.raises(WorldError, match="size_m"):
        generate_world(tmp_path, size_m=(10.0, 10.0))
    with pytest.raises(WorldError, match="gsd_m"):
        generate_world(tmp_path, size_m=(200.0, 200.0), gsd_m=0.0)
    with pytest.raises(WorldError, match="origin"):
        generate_world(tmp_path, size_m=(200.0, 200.0), gsd_m=0.5, origin=(95.0, 0.0))


def test_load_world_reports_missing_and_inconsistent_files(tmp_path, small_world_dir):
    with pytest.raises(WorldError, match="world.json"):
        load_world(tmp_path / "nope")
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "world.json").write_text('{"epsg": 32755,\n "gsd_m": }')
    with pytest.raises(WorldError, match="line 2"):
        load_world(bad)
    moved = tmp_path / "moved"
    moved.mkdir()
    for f in small_world_dir.iterdir():
        (moved / f.name).symlink_to(f)
    meta = json.loads((small_world_dir / "world.json").read_text())
    meta["ortho_px_to_crs"][0][2] += 3.0
    (moved / "world.json").unlink()
    (moved / "world.json").write_text(json.dumps(meta))
    with pytest.raises(WorldError, match="ortho.tif.*does not match"):
        load_world(moved)


def test_world_cli_writes_a_world_and_prints_a_summary(tmp_path, capsys):
    out = tmp_path / "w"
    assert main(["world", "--out", str(out), "--size-m", "200x150", "--gsd-m", "0.5", "--seed", "3",
                 "--origin", "46.8426,-91.994", "--blockages", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["epsg"] == 32615 and summary["size_px"] == [400, 300]
    assert load_world(out).meta["origin_lon_deg"] == -91.994
    assert main(["world", "--out", str(out), "--size-m", "20x20"]) == 1
    assert "size_m" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["world", "--out", str(out), "--size-m", "200"])
