"""Road detection of placed frames, off the thread that places them: in order, the detector in a worker process.

:meth:`gcs.imagery.pipeline.MosaicPipeline.process` places a frame in the mosaic and, with a
:class:`RoadStage` attached, hands the frame here instead of detecting its roads itself. One thread
takes the frames in the order they were placed. For each it prepares the detector's job under the
frames' lock (:meth:`gcs.roads.roadmap.RoadMapper.prepare_frame`: the seeds from the map as it is,
the prior roads drawn in the frame), runs the detector outside the lock, in a worker process, and
commits the result under the lock (:meth:`~gcs.roads.roadmap.RoadMapper.commit_frame`). The road map
is the one the frames give one after the other, as without the stage; meanwhile the next frame is
registered. The detector is pure CPU work in Python and numpy: in the daemon's own threads it would
wait for the one interpreter lock that registration, MAVLink and the outputs hold too.

A worker that dies is replaced once; after a second death the detector runs in the stage's thread.
A detection or commit that raises is logged and reported to the frame's ``done`` callback; the
frame stays in the mosaic.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import logging
import multiprocessing
import queue
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["RoadItem", "RoadStage"]

logger = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class RoadItem:
    """A placed frame for the road map.

    ``prior_lines`` (global px, width m), when given, become the map's prior roads (at
    ``prior_gsd_m``) before this frame is prepared; ``done(error)`` is called once the frame is
    in the map (``error`` None) or its roads failed (the reason)."""

    name: str
    image: npt.NDArray[np.uint8]
    H_raw_to_global: npt.NDArray[np.float64]
    seeds_px: Sequence[tuple[float, float]]
    done: Callable[[str | None], None]
    prior_lines: Sequence[tuple[npt.NDArray[np.float64], float]] | None = None
    prior_gsd_m: float = 1.0


# -- the worker process ---------------------------------------------------------------------------
_WORKER: dict[str, Any] = {}


def _init_worker(params: Any, model: Any, unseeded_min_area_frac: float) -> None:
    from gcs.roads.detect import RoadDetector

    _WORKER["detector"] = RoadDetector(params, model=model)
    _WORKER["frac"] = unseeded_min_area_frac


def _detect_in_worker(image: npt.NDArray[np.uint8], seeds: list[tuple[float, float]],
                      prior: npt.NDArray[np.bool_] | None) -> Any:
    from gcs.roads.roadmap import detect_frame

    return detect_frame(_WORKER["detector"], image, seeds, prior, _WORKER["frac"])


class RoadStage:
    """Detects and fuses placed frames' roads in order, in a thread of its own.

    Parameters
    ----------
    mapper : RoadMapper
    lock : lock
        The frames' lock: held while a frame is prepared and committed (the caller of
        :meth:`submit` may hold it; :meth:`drain` must be called without it).
    workers : int
        1: the detector runs in a worker process; 0: in the stage's thread.
    """

    def __init__(self, mapper: Any, lock: Any, *, workers: int = 1) -> None:
        self.mapper = mapper
        self._lock = lock
        self._workers = workers
        self._q: queue.Queue[RoadItem | None] = queue.Queue()
        self._idle = threading.Condition()
        self._pending = 0
        self._handed = 0  # frames handed in, and done, since the start
        self._done = 0
        self._thread: threading.Thread | None = None
        self._pool: concurrent.futures.ProcessPoolExecutor | None = None
        self._pool_deaths = 0
        self._closed = False
        #: Seconds the detector took per frame (worker round trip included), last first out.
        self.detect_s: list[float] = []

    @property
    def pending(self) -> int:
        """Frames handed in and not in the map yet."""
        return self._pending

    def submit(self, item: RoadItem) -> None:
        """Queue a placed frame (never blocks)."""
        if self._closed:
            raise RuntimeError("road stage closed")
        with self._idle:
            self._pending += 1
            self._handed += 1
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="road-stage", daemon=True)
            self._thread.start()
        self._q.put(item)

    def drain(self, timeout: float | None = None, below: int = 0) -> bool:
        """Wait until the frames handed in so far are in the map, but for the last ``below`` of them
        (False on timeout); frames handed in meanwhile are not waited for (while cameras write, the
        queue is never empty). Not with the lock held."""
        with self._idle:
            target = self._handed - below
            return self._idle.wait_for(lambda: self._done >= target, timeout)

    def close(self) -> None:
        """Finish the queued frames, then stop the thread and the worker."""
        if self._closed:
            return
        self._closed = True
        if self._thread is not None:
            self._q.put(None)
            self._thread.join()
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    # -- the stage's thread ---------------------------------------------------------------------
    def _run(self) -> None:
        while (item := self._q.get()) is not None:
            error = None
            try:
                self._one(item)
            except Exception as exc:  # a road-detection defect must not stop the mosaic
                logger.exception("imagery: road mapper failed on %s", item.name)
                error = f"{item.name}: {type(exc).__name__}: {exc}"
            with self._idle:
                self._pending -= 1
                self._done += 1
                self._idle.notify_all()
            with contextlib.suppress(Exception):
                item.done(error)

    def _one(self, item: RoadItem) -> None:
        mapper = self.mapper
        with self._lock:
            if item.prior_lines is not None:
                mapper.set_prior_px(item.prior_lines, item.prior_gsd_m)
            job = mapper.prepare_frame(item.image, item.H_raw_to_global, seeds_px=item.seeds_px)
        t0 = time.perf_counter()
        res = self._detect(job)
        self.detect_s = (self.detect_s + [time.perf_counter() - t0])[-200:]
        with self._lock:
            mapper.commit_frame(job, res)

    def _detect(self, job: Any) -> Any:
        from gcs.roads.roadmap import detect_frame

        frac = self.mapper.params.unseeded_min_area_frac
        while self._workers > 0 and self._pool_deaths < 2:
            try:
                return self._worker_pool().submit(_detect_in_worker, job.image, job.seeds, job.prior).result()
            except concurrent.futures.process.BrokenProcessPool as exc:
                self._pool_deaths += 1
                logger.warning("road detection worker died (%s): %s", exc,
                               "replaced" if self._pool_deaths < 2 else "detecting in the daemon from now on")
                pool, self._pool = self._pool, None
                if pool is not None:
                    pool.shutdown(wait=False, cancel_futures=True)
        return detect_frame(self.mapper.detector, job.image, job.seeds, job.prior, frac)

    def _worker_pool(self) -> concurrent.futures.ProcessPoolExecutor:
        if self._pool is None:
            det = self.mapper.detector
            self._pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                initargs=(det.params, det.model, self.mapper.params.unseeded_min_area_frac))
        return self._pool
