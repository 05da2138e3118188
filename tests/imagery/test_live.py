"""Keeping up live: redundant frames are skipped (and counted) only when the watcher is behind."""

from __future__ import annotations

import asyncio
import pathlib

from gcs.daemon.context import Context
from gcs.daemon.imagery import ImageryPipeline
from gcs.daemon.types import FrameOutcome
from gcs.imagery.ingest import FolderWatcher, WatchParams
from gcs.imagery.pipeline import MosaicPipeline, Placed, Skipped
from gcs.settings import Settings
from gcs.store import StateStore
import pytest


@pytest.mark.slow
def test_a_covered_frame_is_skipped_only_when_the_caller_may_skip(sequence) -> None:
    pipe = MosaicPipeline()
    for s in sequence[:8]:
        pipe.process(s.path.name, s.path.read_bytes())
    dup = sequence[3].path.read_bytes()  # a second shot where the aircraft already was
    assert isinstance(pipe.process("IMG_00100.jpg", dup), Placed)  # not behind: every frame counts
    out = pipe.process("IMG_00101.jpg", dup, may_skip=True)
    assert isinstance(out, Skipped) and out.coverage >= 0.95 and out.result.status == "skipped_redundant"
    # the next frame along the line adds ground: placed even when the caller is behind
    new = pipe.process(sequence[8].path.name, sequence[8].path.read_bytes(), may_skip=True)
    assert isinstance(new, Placed) and new.result.status == "registered"
    assert pipe.skipped_redundant == 1 and [k.file for k in pipe.skipped] == ["IMG_00101.jpg"]


@pytest.mark.slow
async def test_watcher_behind_sheds_covered_frames_and_says_so(sequence, tmp_path: pathlib.Path) -> None:
    folder = tmp_path / "live"
    folder.mkdir()
    pipe, stop = MosaicPipeline(), asyncio.Event()
    watcher = FolderWatcher(folder, pipe, params=WatchParams(poll_s=0.05, settle_s=0.05, shed_backlog=3))
    seen: list = []

    async def consume() -> None:
        async for o in watcher.events(stop):
            seen.append(o)

    async def fly() -> None:
        for s in sequence[:6]:  # one at a time: the watcher keeps up, nothing is skipped
            (folder / s.path.name).write_bytes(s.path.read_bytes())
            while len(seen) < sequence.index(s) + 1:
                await asyncio.sleep(0.02)
        # then a burst: three repeats of covered positions and three new frames land at once
        burst = {f"IMG_{100 + k:05d}.jpg": sequence[2 + k].path.read_bytes() for k in range(3)}
        burst.update({f"IMG_{110 + k:05d}.jpg": sequence[6 + k].path.read_bytes() for k in range(3)})
        for name, data in burst.items():
            (folder / name).write_bytes(data)
        while len(seen) < 12:
            await asyncio.sleep(0.05)
        stop.set()

    async with asyncio.timeout(60), asyncio.TaskGroup() as tg:
        tg.create_task(consume(), name="consume")
        tg.create_task(fly(), name="fly")
    kinds = {o.file: type(o).__name__ for o in seen}
    assert [kinds[s.path.name] for s in sequence[:6]] == ["Placed"] * 6
    assert [kinds[f"IMG_{100 + k:05d}.jpg"] for k in range(3)] == ["Skipped"] * 3
    assert [kinds[f"IMG_{110 + k:05d}.jpg"] for k in range(3)] == ["Placed"] * 3
    assert watcher.skipped_redundant == 3 == pipe.skipped_redundant
    assert len(watcher.latencies_s) == 12 and all(t >= 0 for _, t in watcher.latencies_s)


def test_the_daemon_counts_skipped_frames_apart_from_ingested_ones() -> None:
    t = ImageryPipeline(Context(Settings(), StateStore()), stages=None)
    t.count_frame(FrameOutcome("a.jpg", "registered"))
    t.count_frame(FrameOutcome("b.jpg", "skipped_redundant", "footprint 97% covered by placed frames"))
    p = t.ctx.store.snapshot.pipeline
    assert (p.images_ingested, p.frames_registered, p.skipped_redundant) == (1, 1, 1)
