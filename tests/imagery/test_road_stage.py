"""The road stage: placed frames' roads detected in a worker process and fused in order, off the placing thread."""

from __future__ import annotations

import asyncio
import pathlib
import threading

import numpy as np
import pytest

from gcs.imagery.exif import parse_geotag
from gcs.imagery.ingest import FolderWatcher, WatchParams
from gcs.imagery.pipeline import MosaicPipeline, Placed
from gcs.imagery.road_stage import RoadStage
from gcs.roads.roadmap import RoadMapper


def _pipe(sequence, n: int) -> MosaicPipeline:
    """The default detector seeded at frame 3, with a prior road through the frames' ground."""
    tags = [parse_geotag(s.path.read_bytes(), source=s.path.name) for s in sequence[:n]]
    seed = (tags[3].lon_deg, tags[3].lat_deg)
    line = [[(t.lon_deg, t.lat_deg) for t in (tags[0], tags[n - 1])], 6.0]
    return MosaicPipeline(road_mapper=RoadMapper(rng=0), seeds_lonlat=[seed], prior_lines_lonlat=[line])


def _map_state(pipe: MosaicPipeline):
    rm = pipe.road_mapper
    x0, y0, x1, y1 = rm.bounds()
    canvas = (x0, y0, x1 - x0, y1 - y0)
    frames = [(f.status, f.road_px, f.seeds_given, f.seeds_from_map, f.bbox_global) for f in rm.frames]
    pm = rm.passability
    return rm.logodds(canvas), rm.seen(canvas), frames, pm.frames.copy(), pm.state_codes().copy()


@pytest.mark.slow
def test_the_stage_builds_the_map_a_frame_by_frame_run_builds(sequence) -> None:
    """Frames through the stage (the detector in a real worker process, while the next frames are
    placed) give the same road map, view counts, per-frame seeds and stretch states as frames
    whose roads are detected in their own turn: each frame is prepared from the map the frames
    before it made, and the prior roads arrive with the first frame."""
    n = 12
    sync = _pipe(sequence, n)
    for s in sequence[:n]:
        assert not sync.process(s.path.name, s.path.read_bytes()).roads_pending
    staged = _pipe(sequence, n)
    lock = threading.Lock()
    staged.road_stage = RoadStage(staged.road_mapper, lock, workers=1)
    mapped: list[str] = []
    staged.mapped_listeners.append(mapped.append)
    try:
        for s in sequence[:n]:
            with lock:
                out = staged.process(s.path.name, s.path.read_bytes())
            assert isinstance(out, Placed) and out.roads_pending
        assert staged.drain_roads(timeout=120)
    finally:
        staged.road_stage.close()
    assert mapped == [s.path.name for s in sequence[:n]] and not staged.road_errors
    assert staged.road_stage.detect_s and len(staged.road_stage.detect_s) == n
    a, b = _map_state(sync), _map_state(staged)
    assert a[2] == b[2]
    assert sum(f[3] for f in b[2]) > 0  # later frames were seeded from the map the earlier ones made
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[3], b[3])
    np.testing.assert_array_equal(a[4], b[4])


@pytest.mark.slow
async def test_an_image_counts_as_mapped_when_its_roads_are_in(sequence, tmp_path: pathlib.Path) -> None:
    """The image-to-map latency ends when a frame's roads are in the map, not when it is placed:
    while the stage cannot commit (its lock held), placed frames have no latency yet; they get
    one once their roads are in, and the watcher holds new files back while too many wait."""
    folder = tmp_path / "live"
    folder.mkdir()
    pipe, stop, lock = _pipe(sequence, 6), asyncio.Event(), threading.Lock()
    pipe.road_stage = RoadStage(pipe.road_mapper, lock, workers=0)
    watcher = FolderWatcher(folder, pipe, params=WatchParams(poll_s=0.05, settle_s=0.05, shed=False,
                                                             max_roads_queue=3))
    seen: list = []

    async def consume() -> None:
        async for o in watcher.events(stop):
            seen.append(o)

    lock.acquire()
    try:
        async with asyncio.timeout(60), asyncio.TaskGroup() as tg:
            tg.create_task(consume())
            for s in sequence[:5]:
                (folder / s.path.name).write_bytes(s.path.read_bytes())
            while len(seen) < 3 or pipe.road_stage.pending < 3:
                await asyncio.sleep(0.05)
            await asyncio.sleep(0.5)
            assert len(seen) == 3 and watcher.latencies_s == []  # placed, roads waiting; the 4th file waits
            assert all(isinstance(o, Placed) and o.roads_pending for o in seen)
            lock.release()
            while len(watcher.latencies_s) < 5:
                await asyncio.sleep(0.05)
            stop.set()
    finally:
        if lock.locked():
            lock.release()
        pipe.road_stage.close()
    assert sorted(name for name, _ in watcher.latencies_s) == [s.path.name for s in sequence[:5]]
    assert len(pipe.road_mapper.frames) == 5


@pytest.mark.slow
def test_the_adjustment_in_a_worker_process_moves_the_frames_as_in_a_thread(sequence) -> None:
    """The daemon's global adjustment solves in a worker process (``background_process``): the live
    mosaic is the one the thread gives, transform for transform (a job is joined at a fixed frame,
    whatever its timing), and its CPU time is counted."""
    import dataclasses

    from gcs.imagery.pipeline import PipelineParams

    def run(process: bool):
        base = PipelineParams()
        adjust = dataclasses.replace(base.mosaic.adjust, every_frames=4, background_process=process)
        pipe = MosaicPipeline(dataclasses.replace(base, mosaic=dataclasses.replace(base.mosaic, adjust=adjust)))
        try:
            for s in sequence:
                pipe.process(s.path.name, s.path.read_bytes())
            a = pipe.mosaicker.adjuster
            return [p.result.H_raw_to_global for p in pipe.placed], a, type(a._pool).__name__
        finally:
            pipe.mosaicker.close()

    h_thread, a_thread, pool_thread = run(False)
    h_proc, a_proc, pool_proc = run(True)
    assert (pool_thread, pool_proc) == ("ThreadPoolExecutor", "ProcessPoolExecutor")
    assert a_proc.runs == a_thread.runs >= 3 and a_proc.failures == 0 and a_proc.cpu_s > 0
    for a, b in zip(h_thread, h_proc):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9)
