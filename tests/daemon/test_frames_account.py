"""The daemon's frames.json accounts for every image of the folder, also after a resume (issue 23).

A real daemon over real geotagged JPEGs (tests/imagery/synth renders them from aerial tiles), with
a repeat of a placed picture that lands while the daemon is behind (skipped as redundant), a
corrupt JPEG and a PNG (both rejected); then the daemon is started again on the same output
folder, which restores the placed frames from its journal and must still list the others.
"""

from __future__ import annotations

import asyncio
import contextlib
import json

import numpy as np
import pytest

from gcs.daemon import Daemon
from gcs.daemon.restore import restore_unplaced
from gcs.imagery.outputs import image_entries
from gcs.imagery.pipeline import MosaicPipeline, Rejected, Skipped
from gcs.journal import FrameRow
from gcs.settings import Settings
from tests.conftest import shared_path

pytestmark = pytest.mark.timeout(300)


def _folder(tmp_path):
    from tests.imagery import synth

    ortho = synth.make_ortho(shared_path("roads_eth_cil", "images"))
    shots = synth.render_sequence(ortho, tmp_path / "images", synth.lawnmower(ortho, n_lines=1, per_line=8),
                                  rng=np.random.default_rng(0))
    images = tmp_path / "images"
    # the third picture again, landing after the fifth (its ground all covered by then) with three
    # more behind it: the daemon is behind, and sheds it
    dup = images / f"{shots[4].path.stem}_again.jpg"
    dup.write_bytes(shots[2].path.read_bytes())
    (images / "IMG_00099.jpg").write_bytes(b"not a jpeg at all")
    (images / "IMG_00098.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))
    expected = {s.path.name: "placed" for s in shots}
    expected.update({dup.name: "skipped_redundant", "IMG_00099.jpg": "rejected", "IMG_00098.png": "rejected"})
    return images, expected


async def _run_until_written(settings: Settings, n_images: int) -> tuple[dict, str | None]:
    """Run the daemon until frames.json lists ``n_images`` images; return it and the last error."""
    frames_json = settings.out_dir / "frames.json"
    frames_json.unlink(missing_ok=True)
    daemon = Daemon(settings)
    task = asyncio.create_task(daemon.run())
    doc: dict = {}
    try:
        await daemon.wait_started()
        for _ in range(900):
            with contextlib.suppress(OSError, ValueError):  # not there yet, or mid-write
                doc = json.loads(frames_json.read_text())
                if len(doc["images"]) == n_images:
                    break
            if daemon.store.snapshot.pipeline.last_error is not None:
                break
            await asyncio.sleep(0.1)
    finally:
        daemon.stop()
        await asyncio.wait_for(task, 30)
    return doc, daemon.store.snapshot.pipeline.last_error


def _check(doc: dict, expected: dict[str, str]) -> None:
    entries = {e["file"]: e for e in doc["images"]}
    assert len(doc["images"]) == len(entries) == len(expected) == doc["summary"]["images"]
    assert set(entries) == set(expected)
    for name, want in expected.items():
        got = entries[name]["status"]
        assert got in ("registered", "geotag") if want == "placed" else got == want, (name, got)
    assert "jpeg" in entries["IMG_00099.jpg"]["reason"] and "unsupported" in entries["IMG_00098.png"]["reason"]
    assert "covered" in next(e["reason"] for e in doc["images"] if e["status"] == "skipped_redundant")
    # the detailed lists say the same, each entry with its status
    assert {f["file"] for f in doc["frames"]} == {n for n, w in expected.items() if w == "placed"}
    assert sorted((r["file"], r["status"]) for r in doc["rejected"]) == sorted(
        (n, "rejected") for n, w in expected.items() if w == "rejected")  # each once
    assert [(k["file"], k["status"]) for k in doc["skipped"]] == [
        (n, "skipped_redundant") for n, w in expected.items() if w == "skipped_redundant"]
    assert doc["skipped"][0]["coverage"] >= 0.95


@pytest.mark.slow
async def test_frames_json_lists_every_image_with_its_status_and_keeps_them_on_resume(tmp_path):
    images, expected = _folder(tmp_path)
    assert sorted(p.name for p in images.iterdir()) == sorted(expected)
    settings = Settings(out_dir=tmp_path / "out", images_dir=images, copter_url=None, rover_url=None,
                        api_port=0, outputs_every_frames=4, outputs_min_interval_s=0.5, poll_interval_s=0.1)
    doc, error = await _run_until_written(settings, len(expected))
    assert error is None, error
    _check(doc, expected)
    statuses = {e["file"]: e["status"] for e in doc["images"]}
    # again on the same output folder: placed frames come back from the journal, and so do the others
    doc2, error = await _run_until_written(settings, len(expected))
    assert error is None, error
    _check(doc2, expected)
    assert {e["file"]: e["status"] for e in doc2["images"]} == statuses


def test_journal_rows_of_unplaced_files_go_back_into_the_pipeline_lists():
    pipe = MosaicPipeline()
    rows = [FrameRow(1, "IMG_00001.jpg", "registered", None, {"tag": {}}, None),
            FrameRow(2, "IMG_00002.jpg", "rejected", "jpeg: not a JPEG file (no SOI marker)", None, None),
            FrameRow(3, "IMG_00003.jpg", "skipped_redundant", "footprint 97% covered by placed frames", None, None),
            FrameRow(4, "IMG_00004.jpg", "skipped_redundant", "covered", None, None)]
    restore_unplaced(pipe, rows, lost=["IMG_00005.jpg: FileNotFoundError: gone"])
    assert pipe.rejected == [Rejected("IMG_00002.jpg", "jpeg", "not a JPEG file (no SOI marker)"),
                             Rejected("IMG_00005.jpg", "resume",
                                      "placed by the earlier run, not restored: FileNotFoundError: gone")]
    assert pipe.skipped == [Skipped("IMG_00003.jpg", 0.97), Skipped("IMG_00004.jpg", 0.95)]
    assert not pipe.placed  # a placed row is restore_frames' (it re-places the frame from its file)


def test_image_entries_give_each_file_once_by_its_last_word_in_capture_order():
    pipe = MosaicPipeline()
    pipe.rejected += [Rejected("IMG_10.jpg", "jpeg", "truncated"), Rejected("IMG_2.jpg", "file", "unreadable"),
                      Rejected("IMG_10.jpg", "jpeg", "truncated again"), Rejected("b.png", "file", "unsupported")]
    pipe.skipped.append(Skipped("IMG_2.jpg", 0.99))
    assert image_entries(pipe) == [
        {"file": "IMG_2.jpg", "status": "skipped_redundant", "reason": "footprint 99% covered by placed frames"},
        {"file": "IMG_10.jpg", "status": "rejected", "reason": "jpeg: truncated again"},
        {"file": "b.png", "status": "rejected", "reason": "file: unsupported"}]


@pytest.mark.slow
async def test_the_event_loop_never_waits_for_the_frames_lock(tmp_path, monkeypatch):
    """A placed frame's journal record reads the pipeline under the frames' lock, which the outputs
    and snapshots hold for seconds on a big map: it is taken in a worker thread, and the event loop
    (every vehicle's MAVLink) runs on meanwhile. Here a thread takes the lock for a second right
    after each frame is placed."""
    import threading

    from gcs.daemon import DefaultStages
    from gcs.daemon import stages as stages_mod

    images, _ = _folder(tmp_path)
    settings = Settings(out_dir=tmp_path / "out", images_dir=images, copter_url=None, rover_url=None, api_port=0)
    st = DefaultStages(settings)
    held = threading.Event()
    placed = stages_mod._LockedPipe.process

    def process_then_hold(self, *args, **kwargs):
        out = placed(self, *args, **kwargs)
        ready = threading.Event()

        def hold():
            with self._lock:
                ready.set()
                held.set()
                threading.Event().wait(1.0)

        threading.Thread(target=hold, daemon=True).start()
        ready.wait()
        return out

    monkeypatch.setattr(stages_mod._LockedPipe, "process", process_then_hold)
    stop, ticks, outcomes = asyncio.Event(), [], []

    async def beat():
        while not stop.is_set():
            ticks.append(asyncio.get_running_loop().time())
            await asyncio.sleep(0.01)

    async def watch():
        async for o in st.watch_images(images, stop):
            outcomes.append(o)
            if sum(x.record is not None for x in outcomes) >= 3:
                stop.set()

    async with asyncio.timeout(120):
        await asyncio.gather(beat(), watch())
    assert held.is_set() and sum(o.record is not None for o in outcomes) >= 3
    # the loop went on while the lock was held after every frame: no gap near the 1 s holds
    assert max(b - a for a, b in zip(ticks, ticks[1:])) < 0.5
