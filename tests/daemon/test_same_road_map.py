"""The live daemon and ``gcs mosaic`` make the same mosaic and road map from the same images.

Issue 6: "the global road map of a whole survey comes out of ``gcs mosaic`` and of the live
daemon identically". The daemon's imagery stage (folder watcher -> pipeline -> outputs) runs
here on a rendered survey of a synthetic world, and its ``roads.png`` / ``mosaic.png`` are
compared pixel for pixel with what ``gcs mosaic`` writes for the same folder.
"""

from __future__ import annotations

import asyncio
import json
import pathlib

import cv2
import numpy as np
import pytest

from gcs.cli import main
from gcs.daemon import DefaultStages
from gcs.settings import Settings

pytest.importorskip("sitl.camera.sequence")


@pytest.fixture(scope="module")
def world_survey(tmp_path_factory) -> tuple[pathlib.Path, pathlib.Path]:
    from tests.roads.worldkit import make_survey

    s = make_survey(tmp_path_factory.mktemp("same_map"), seed=5, size_m=(200.0, 150.0), passes=2)
    return s.world_dir, s.world_dir.parent / "frames" / "images"


async def _daemon_outputs(settings: Settings, images: pathlib.Path) -> dict:
    stages = DefaultStages(settings)
    stop = asyncio.Event()
    n_files = len(list(images.glob("*.jpg")))
    seen = 0
    async for _outcome in stages.watch_images(images, stop):
        seen += 1
        if seen == n_files:
            stop.set()
    files, _km, snapshot = await asyncio.to_thread(stages.write_outputs, settings.out_dir)
    assert snapshot is not None and snapshot.road.any()
    return files


@pytest.mark.slow
def test_daemon_and_gcs_mosaic_make_the_same_road_map(world_survey, tmp_path) -> None:
    world, images = world_survey
    meta = json.loads((world / "world.json").read_text())
    rs = meta["rover_start"]
    cli_out = tmp_path / "cli"
    rc = main(["mosaic", str(images), "--out", str(cli_out), "--prior-roads", str(world / "prior_roads.geojson"),
               f"--seed-lonlat={rs['lon_deg']},{rs['lat_deg']}"])
    assert rc == 0
    settings = Settings.for_world(world, out_dir=tmp_path / "daemon", images_dir=images, copter_url=None,
                                  rover_url=None, poll_interval_s=0.05)
    asyncio.run(_daemon_outputs(settings, images))
    for name in ("roads.png", "mosaic.png"):
        a = cv2.imread(str(cli_out / name), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(settings.out_dir / name), cv2.IMREAD_UNCHANGED)
        assert a is not None and b is not None, name
        assert a.shape == b.shape, name
        assert np.array_equal(a, b), f"{name}: {np.count_nonzero(a != b)} pixels differ"
    assert (cv2.imread(str(cli_out / "roads.png"), cv2.IMREAD_GRAYSCALE) > 0).mean() > 0.01
    ga = json.loads((cli_out / "georef.json").read_text())
    gb = json.loads((settings.out_dir / "georef.json").read_text())
    assert np.allclose(ga["px_to_crs"], gb["px_to_crs"])


async def _ingest(settings: Settings, images: pathlib.Path) -> DefaultStages:
    stages = DefaultStages(settings)
    stop = asyncio.Event()
    n_files, seen = len(list(images.glob("*.jpg"))), 0
    async for _outcome in stages.watch_images(images, stop):
        seen += 1
        if seen == n_files:
            stop.set()
    return stages


def _features(path: pathlib.Path, kind: str) -> list[np.ndarray]:
    fc = json.loads(path.read_text())
    return [np.asarray(f["geometry"]["coordinates"], float) for f in fc["features"]
            if f["properties"].get("kind") == kind and f["geometry"]["type"] == "LineString"]


@pytest.mark.slow
def test_live_outputs_at_a_reduced_scale_put_the_roads_where_the_full_ones_do(world_survey, tmp_path) -> None:
    """The daemon's live outputs render a big map smaller (``write_live_outputs``); its roads (stretches,
    centrelines, roads.tif) must still be georeferenced where they are: they sat 100-400 m off before."""
    import shapely
    from pyproj import Transformer

    world, images = world_survey
    settings = Settings.for_world(world, out_dir=tmp_path / "full", images_dir=images, copter_url=None,
                                  rover_url=None, poll_interval_s=0.05)
    stages = asyncio.run(_ingest(settings, images))
    full, small = tmp_path / "full", tmp_path / "small"
    small.mkdir()
    stages.write_outputs(full)
    w, h = (cv2.imread(str(full / "mosaic.png"), cv2.IMREAD_GRAYSCALE).shape[::-1])
    stages.write_outputs(small, max_px=w * h / 6.0)
    ws, hs = cv2.imread(str(small / "mosaic.png"), cv2.IMREAD_GRAYSCALE).shape[::-1]
    assert ws < 0.5 * w and hs < 0.5 * h  # really written smaller
    epsg = json.loads((world / "world.json").read_text())["epsg"]
    tr = Transformer.from_crs(4326, epsg, always_xy=True)

    def xy(c: np.ndarray) -> np.ndarray:
        return np.column_stack(tr.transform(c[:, 0], c[:, 1]))

    a, b = _features(full / "roads.geojson", "stretch"), _features(small / "roads.geojson", "stretch")
    assert len(a) == len(b) > 20
    off = [np.hypot(*(xy(p) - xy(q)).T).max() for p, q in zip(a, b)]
    assert max(off) < 1.0, f"stretches up to {max(off):.1f} m apart"
    # the centrelines traced on the smaller raster lie on the full one's
    lines = shapely.union_all([shapely.LineString(xy(c)) for c in _features(full / "roads.geojson", "centreline")])
    pts = np.vstack([xy(c) for c in _features(small / "roads.geojson", "centreline")])
    d = shapely.distance(lines, shapely.points(pts))
    assert np.percentile(d, 90) < 2.0, np.percentile(d, [50, 90, 100])


@pytest.mark.slow
def test_a_stretch_named_to_the_operator_is_the_one_roads_geojson_shows_there(world_survey, tmp_path) -> None:
    """The deciding stretches are named by the ids ``POST /stretches/{id}`` takes: the id found at a
    stretch's middle is the one ``roads.geojson`` gives that stretch; none where no stretch lies."""
    world, images = world_survey
    settings = Settings.for_world(world, out_dir=tmp_path, images_dir=images, copter_url=None,
                                  rover_url=None, poll_interval_s=0.05)
    stages = asyncio.run(_ingest(settings, images))
    stages.write_outputs(tmp_path)
    fc = json.loads((tmp_path / "roads.geojson").read_text())
    feats = [f for f in fc["features"] if f["properties"].get("kind") == "stretch"][::7]
    assert len(feats) > 5
    mids = [tuple(np.asarray(f["geometry"]["coordinates"], float).mean(0)) for f in feats]
    ids = stages._stretch_ids_at(mids)
    assert list(ids) == [f["properties"]["stretch"] for f in feats]
    far = (mids[0][0] + 0.01, mids[0][1])  # 900 m east: no stretch of this 200 m world
    assert stages._stretch_ids_at([far]) == (None,)
