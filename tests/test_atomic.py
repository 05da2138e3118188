"""Outputs are replaced atomically: readers never see half a file; failures keep the old file.

Faults are real: a read-only folder and a full tmpfs (tests/helpers/fsfaults.py), and a
reader thread that polls a PNG while another thread rewrites it.
"""

from __future__ import annotations

import json
import os
import threading
import time

import cv2
import numpy as np
import pytest

from autopilot_bridge.missionfile import MissionFileError, load_mission, save_mission
from autopilot_bridge.types import MissionItem
from gcs.atomic import (
    OutputWriteError,
    atomic_path,
    atomic_write_bytes,
    atomic_write_image,
    atomic_write_text,
)
from gcs.geo.georef import GeoReference
from gcs.imagery.outputs import write_geotiff as write_mosaic_tif
from gcs.roads.outputs import write_geotiff as write_roads_tif
from tests.helpers.fsfaults import full_dir, read_only_dir

OLD = b"old content\n"
ITEMS = [MissionItem(seq=0, command=16, frame=0, x=-35.36, y=149.16, z=584.0),
         MissionItem(seq=1, command=16, frame=3, x=-35.361, y=149.161, z=50.0)]


def _leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _georef() -> GeoReference:
    return GeoReference.from_origin(epsg=32755, east_m=692000.0, north_m=6085000.0, gsd_m=0.5, width=64, height=48)


def test_write_replace_and_umask_mode(tmp_path):
    p = tmp_path / "a.json"
    atomic_write_text(p, "1")
    atomic_write_bytes(p, b"22")
    assert p.read_bytes() == b"22" and _leftovers(tmp_path) == []
    old = os.umask(0o027)
    try:
        atomic_write_bytes(tmp_path / "b.bin", b"x")
    finally:
        os.umask(old)
    assert (tmp_path / "b.bin").stat().st_mode & 0o777 == 0o640  # as open() would make it


def test_a_failing_writer_keeps_the_old_file_and_leaves_no_temp(tmp_path):
    p = tmp_path / "roads.tif"
    p.write_bytes(OLD)
    with pytest.raises(RuntimeError, match="boom"), atomic_path(p) as tmp:
        tmp.write_bytes(b"half")
        raise RuntimeError("boom")
    assert p.read_bytes() == OLD and _leftovers(tmp_path) == []
    with pytest.raises(OutputWriteError, match=rf"cannot write {p}: the writer produced no file"), atomic_path(p):
        pass
    assert p.read_bytes() == OLD and _leftovers(tmp_path) == []
    with atomic_path(p) as tmp:
        assert tmp.parent == p.parent and tmp.suffix == ".tif" and tmp.name.startswith(".")
        tmp.write_bytes(b"new")
    assert p.read_bytes() == b"new"


def test_read_only_folder_is_a_clear_error_naming_the_file(tmp_path):
    with read_only_dir(tmp_path, {"mosaic.png": OLD, "survey.plan": OLD}) as ro:
        if ro is None:
            pytest.skip("cannot make a read-only folder here (root without mount)")
        img = np.zeros((48, 64, 3), np.uint8)
        with pytest.raises(OutputWriteError, match=rf"cannot write {ro / 'mosaic.png'}: .*read-only") as e:
            atomic_write_image(ro / "mosaic.png", img)
        assert e.value.filename == str(ro / "mosaic.png")
        with pytest.raises(OutputWriteError, match=rf"cannot write {ro / 'mosaic.tif'}"):
            write_mosaic_tif(ro / "mosaic.tif", img, _georef())
        with pytest.raises(OutputWriteError, match=rf"cannot write {ro / 'roads.tif'}"):
            write_roads_tif(ro / "roads.tif", img[:, :, 0], _georef())
        with pytest.raises(MissionFileError, match=rf"{ro / 'survey.plan'}.*read-only"):
            save_mission(ro / "survey.plan", ITEMS)
        assert (ro / "mosaic.png").read_bytes() == OLD and (ro / "survey.plan").read_bytes() == OLD
        assert _leftovers(ro) == []


def test_full_folder_is_a_clear_error_and_keeps_the_old_file(tmp_path):
    with full_dir(tmp_path, size_kb=64, files={"roads_overlay.png": OLD, "frames.json": OLD}) as full:
        if full is None:
            pytest.skip("a full file system needs a tiny tmpfs mount (root); not available here")
        noise = np.random.default_rng(0).integers(0, 255, (200, 200, 3), dtype=np.uint8)  # ~120 kB PNG
        with pytest.raises(OutputWriteError, match=rf"cannot write {full / 'roads_overlay.png'}: no space left"):
            atomic_write_image(full / "roads_overlay.png", noise)
        with pytest.raises(OutputWriteError, match=rf"cannot write {full / 'frames.json'}: no space left"):
            atomic_write_text(full / "frames.json", json.dumps({"x": "y" * 100_000}))
        with pytest.raises(OutputWriteError, match=rf"cannot write {full / 'mosaic.tif'}"):
            write_mosaic_tif(full / "mosaic.tif", noise, _georef())
        assert (full / "roads_overlay.png").read_bytes() == OLD
        assert (full / "frames.json").read_bytes() == OLD
        assert _leftovers(full) == []
        atomic_write_text(full / "frames.json", "{}")  # space is back: a small write succeeds
        assert (full / "frames.json").read_text() == "{}"


@pytest.mark.slow
def test_a_polling_reader_never_sees_a_truncated_png(tmp_path):
    p = tmp_path / "roads_overlay.png"
    rng = np.random.default_rng(1)
    frames = [rng.integers(0, 255, (400, 500, 3), dtype=np.uint8) for _ in range(4)]  # ~600 kB each
    atomic_write_image(p, frames[0])
    stop = threading.Event()
    reads, bad = [0], []

    def reader():
        while not stop.is_set():
            try:
                data = p.read_bytes()
                img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
            except (OSError, cv2.error) as exc:  # a missing file counts as a failure too
                data, img = repr(exc), None
            reads[0] += 1
            if img is None or img.shape != (400, 500, 3):
                bad.append(len(data))

    t = threading.Thread(target=reader)
    t.start()
    writes = 0
    t0 = time.monotonic()
    while writes < 40 or time.monotonic() - t0 < 1.0:
        atomic_write_image(p, frames[writes % len(frames)])
        writes += 1
    stop.set()
    t.join(10)
    assert bad == [], f"{len(bad)} of {reads[0]} reads were undecodable"
    assert reads[0] > 20 and writes >= 40
    assert _leftovers(tmp_path) == []


def test_save_mission_goes_through_the_atomic_writer(tmp_path):
    p = tmp_path / "survey.waypoints"
    save_mission(p, ITEMS)
    assert len(load_mission(p).items) == 2 and _leftovers(tmp_path) == []
