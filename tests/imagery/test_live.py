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
    t.count_frame(FrameOutcome("c.jpg", "registered", roads_skipped=True))  # placed, not road-detected
    p = t.ctx.store.snapshot.pipeline
    assert (p.images_ingested, p.frames_registered, p.skipped_redundant, p.roads_skipped_redundant) == (2, 2, 1, 1)


def _road_pipe(sequence, *, prior: bool) -> MosaicPipeline:
    """A pipeline with a k-means road mapper seeded at frame 3's position (and, with ``prior``, a prior
    road through the frames' ground), shedding whole frames never (only road detection)."""
    from gcs.imagery.exif import parse_geotag
    from gcs.imagery.pipeline import PipelineParams
    from gcs.roads.detect import DetectParams
    from gcs.roads.roadmap import RoadMapParams, RoadMapper

    tags = [parse_geotag(s.path.read_bytes(), source=s.path.name) for s in sequence[:9]]
    seed = (tags[3].lon_deg, tags[3].lat_deg)
    line = [[(t.lon_deg, t.lat_deg) for t in (tags[0], tags[8])], 6.0] if prior else None
    return MosaicPipeline(PipelineParams(redundant_coverage=1.01),
                          road_mapper=RoadMapper(RoadMapParams(detect=DetectParams(mode="kmeans"))),
                          seeds_lonlat=[seed], prior_lines_lonlat=[line] if prior else [])


@pytest.mark.slow
def test_behind_a_frame_over_ground_the_road_map_has_twice_is_placed_without_road_detection(sequence) -> None:
    """Doing less where frames are redundant: behind (``may_skip``), a frame whose ground the road
    map has from two frames already is placed in the mosaic but not road-detected (counted); not
    behind, or over new ground, it is; nor when a prior stretch under it still wants views."""
    pipe = _road_pipe(sequence, prior=False)
    for s in sequence[:8]:
        pipe.process(s.path.name, s.path.read_bytes())
    detected = len(pipe.road_mapper.frames)
    assert detected == 8
    dup = sequence[3].path.read_bytes()
    assert pipe.road_mapper.seen_share(pipe.placed[3].result.H_raw_to_global, *pipe.placed[3].size_px, 2) >= 0.9
    kept = pipe.process("IMG_00100.jpg", dup)  # not behind: every frame is road-detected
    assert isinstance(kept, Placed) and not kept.roads_skipped and len(pipe.road_mapper.frames) == detected + 1
    shed = pipe.process("IMG_00101.jpg", dup, may_skip=True)
    assert isinstance(shed, Placed) and shed.roads_skipped and shed.result.status == "registered"
    assert len(pipe.road_mapper.frames) == detected + 1 and pipe.roads_skipped == 1
    new = pipe.process(sequence[8].path.name, sequence[8].path.read_bytes(), may_skip=True)  # new ground
    assert isinstance(new, Placed) and not new.roads_skipped and len(pipe.road_mapper.frames) == detected + 2
    # a prior road under the frames whose stretches few frames have seen: the frame is worth a look
    pipe = _road_pipe(sequence, prior=True)
    for s in sequence[:8]:
        pipe.process(s.path.name, s.path.read_bytes())
    assert pipe.road_mapper.passability is not None
    out = pipe.process("IMG_00101.jpg", dup, may_skip=True)
    assert isinstance(out, Placed) and not out.roads_skipped
