"""Live ingest: the async folder watcher and CAMERA_FEEDBACK matching."""

from __future__ import annotations

import asyncio
import pathlib

import piexif

from gcs.imagery.ingest import (
    FeedbackBook,
    FolderWatcher,
    WatchParams,
    img_idx_from_name,
    process_file,
)
from gcs.imagery.pipeline import CameraFeedback, MosaicPipeline, Placed, Rejected
from tests.imagery import synth
import pytest


def _append(path: pathlib.Path, data: bytes) -> None:
    with open(path, "ab") as fh:
        fh.write(data)


@pytest.mark.slow
async def test_watcher_picks_up_files_written_while_it_runs(sequence, tmp_path: pathlib.Path) -> None:
    folder = tmp_path / "live"
    folder.mkdir()
    pipe = MosaicPipeline()
    stop = asyncio.Event()
    seen: list[Placed | Rejected] = []

    async def consume() -> None:
        async for outcome in FolderWatcher(folder, pipe, params=WatchParams(poll_s=0.05, settle_s=0.1)).events(stop):
            seen.append(outcome)

    async def fly() -> None:
        for s in sequence[:4]:
            data = s.path.read_bytes()
            target = folder / s.path.name
            # written in two parts, like a slow transfer
            await asyncio.to_thread(target.write_bytes, data[: len(data) // 2])
            await asyncio.sleep(0.2)
            await asyncio.to_thread(_append, target, data[len(data) // 2 :])
            await asyncio.sleep(0.15)
        stop.set()

    async with asyncio.timeout(30):
        async with asyncio.TaskGroup() as tg:
            tg.create_task(consume(), name="consume")
            tg.create_task(fly(), name="fly")
    placed = [o.file for o in seen if isinstance(o, Placed)]
    assert placed == [s.path.name for s in sequence[:4]]
    assert not pipe.rejected  # a half-written file that was looked at early is not left as rejected
    # the first frame is linked by features to the next ones (the global adjustment counts it registered)
    assert [p.result.status for p in pipe.placed] == ["registered"] * 4


def _without_gps(data: bytes) -> bytes:
    ex = piexif.load(data)
    ex["GPS"] = {}
    ex.pop("thumbnail", None)
    return synth._with_exif(synth.strip_xmp(data), piexif.dump(ex))


def _feedback(shot: synth.Shot, ortho: synth.Ortho, idx: int, t_s: float) -> CameraFeedback:
    lon, lat = ortho.frame.to_lonlat(*shot.exif_en_m)
    return CameraFeedback(idx, int(t_s * 1e6), float(lat), float(lon), 260.0, 60.0, 0.0, 0.0, 90.0)


def test_camera_feedback_fills_a_file_without_gps(sequence, ortho, tmp_path: pathlib.Path) -> None:
    pipe = MosaicPipeline()
    book = FeedbackBook()
    paths = []
    for i, s in enumerate(sequence[:3], start=1):
        p = tmp_path / s.path.name
        p.write_bytes(_without_gps(s.path.read_bytes()) if i == 2 else s.path.read_bytes())
        paths.append(p)
    assert isinstance(process_file(pipe, paths[0], feedback=book), Placed)
    # no event yet for image 2: rejected with the reason, kept aside
    rej = process_file(pipe, paths[1], feedback=book, quarantine_dir=tmp_path / "rejected")
    assert isinstance(rej, Rejected) and "CAMERA_FEEDBACK" in rej.reason
    assert (tmp_path / "rejected" / paths[1].name).exists()
    book.add(_feedback(sequence[1], ortho, 2, 1_700_000_002.0))
    out = process_file(pipe, paths[1], feedback=book)
    assert isinstance(out, Placed) and out.tag.lat_deg is not None and out.result.status == "registered"
    assert not pipe.rejected


def test_feedback_matches_by_index_then_time() -> None:
    from gcs.imagery.exif import GeoTag

    book = FeedbackBook(max_dt_s=0.5)
    ev = CameraFeedback(12, int(1_700_000_100.2e6), 46.8, -92.0, 260.0, 60.0, 0.0, 0.0, 0.0)
    book.add(ev)
    assert book.match("IMG_00012.jpg") is ev
    assert book.match("x.jpg", GeoTag(None, None, img_idx=12)) is ev
    assert book.match("photo.jpg", GeoTag(None, None, time_s=1_700_000_100.0)) is ev
    assert book.match("photo.jpg", GeoTag(None, None, time_s=1_700_000_105.0)) is None
    assert img_idx_from_name("DJI_0031.JPG") == 31


def test_unreadable_file_is_reported_not_raised(tmp_path: pathlib.Path) -> None:
    pipe = MosaicPipeline()
    out = process_file(pipe, tmp_path / "IMG_00001.jpg")
    assert isinstance(out, Rejected) and out.field == "file"


async def test_watcher_retries_a_file_without_gps_when_its_feedback_arrives(sequence, ortho, tmp_path) -> None:
    folder = tmp_path / "live"
    folder.mkdir()
    pipe, book, stop = MosaicPipeline(), FeedbackBook(), asyncio.Event()
    (folder / sequence[0].path.name).write_bytes(sequence[0].path.read_bytes())
    (folder / sequence[1].path.name).write_bytes(_without_gps(sequence[1].path.read_bytes()))
    seen: list[Placed | Rejected] = []

    async def consume() -> None:
        async for o in FolderWatcher(folder, pipe, feedback=book, params=WatchParams(poll_s=0.05, settle_s=0.05)).events(stop):
            seen.append(o)

    async def feedback_later() -> None:
        while len(seen) < 2:
            await asyncio.sleep(0.05)
        book.add(_feedback(sequence[1], ortho, 2, 1_700_000_002.0))  # the event comes after the image
        while len(seen) < 3:
            await asyncio.sleep(0.05)
        stop.set()

    async with asyncio.timeout(30), asyncio.TaskGroup() as tg:
        tg.create_task(consume(), name="consume")
        tg.create_task(feedback_later(), name="feedback")
    assert [type(o).__name__ for o in seen] == ["Placed", "Rejected", "Placed"]
    assert not pipe.rejected and pipe.placed[1].result.status == "registered"
