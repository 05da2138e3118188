"""The live global adjustment in a worker process (the daemon's ``adjust_workers``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gcs.imagery.pipeline import MosaicPipeline, PipelineParams


@pytest.mark.slow
def test_the_adjustment_in_a_worker_process_moves_the_frames_as_in_a_thread(sequence) -> None:
    """The daemon's global adjustment solves in a worker process (``background_process``): the live
    mosaic is the one the thread gives, transform for transform (a job is joined at a fixed frame,
    whatever its timing), and its CPU time is counted."""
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


@pytest.mark.slow
def test_a_dead_adjustment_worker_loses_no_frame(sequence) -> None:
    """The adjustment's worker process is killed twice while the frames come in: every frame is
    still placed, the deaths are counted, and the adjustment goes on in a thread."""
    import os
    import signal

    base = PipelineParams()
    adjust = dataclasses.replace(base.mosaic.adjust, every_frames=2, background_process=True)
    pipe = MosaicPipeline(dataclasses.replace(base, mosaic=dataclasses.replace(base.mosaic, adjust=adjust)))
    a = pipe.mosaicker.adjuster
    try:
        for k, s in enumerate(sequence):
            pipe.process(s.path.name, s.path.read_bytes())
            if k in (13, 19) and a._pool is not None and getattr(a._pool, "_processes", None):
                for proc in list(a._pool._processes.values()):
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.join(5)
        pipe.adjust()
    finally:
        pipe.mosaicker.close()
    assert len(pipe.placed) == len(sequence) and not pipe.rejected
    assert a.failures >= 2 and type(a._pool).__name__ in ("ThreadPoolExecutor", "NoneType")
    assert a.runs >= 3 and all(p.result.adjusted for p in pipe.placed[-5:])
