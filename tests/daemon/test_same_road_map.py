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
