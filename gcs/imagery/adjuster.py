"""Run the global adjustment of :mod:`gcs.imagery.adjust` on a live mosaic, incrementally, in the background.

:class:`LiveAdjuster` snapshots the mosaic's frames and links into an
adjustment problem, solves it (in the caller's thread while the mosaic is
small, later in a worker thread or process) and applies the result: every frame of the
snapshot gets its adjusted transform and residuals; frames placed while the
worker ran move with the frame they were registered to. A job started after
frame ``n`` is applied when frame ``n + max(lag_frames, n // 16)`` is added
(waiting for it if needed), so the live mosaic depends on the frame sequence only, never on
timing: a batch run and a live run of the same images give the same map.
"""

from __future__ import annotations

import concurrent.futures
import concurrent.futures.process
import dataclasses
import logging
import math
import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
import numpy.typing as npt

from gcs.imagery.adjust import (
    AdjustFrame,
    AdjustLink,
    AdjustResult,
    frame_homography,
    initial_params,
    solve,
)
from gcs.imagery.framestore import PlacedFrame
from gcs.imagery.params import AdjustParams

__all__ = ["AdjustJob", "LiveAdjuster"]

logger = logging.getLogger(__name__)

Mat = npt.NDArray[np.float64]


class _Grid(Protocol):
    res_m_px: float
    frames: list[PlacedFrame]

    def gps_px(self, f: PlacedFrame) -> tuple[float, float]: ...


@dataclasses.dataclass
class AdjustJob:
    """One adjustment: the frames it covers (indices into the mosaic), its problem and its (future) result."""

    index: list[int]
    frames: list[AdjustFrame]
    links: list[AdjustLink]
    n_at_start: int
    H_before: list[Mat]
    future: concurrent.futures.Future[AdjustResult] | None = None
    result: AdjustResult | None = None


def _solve_timed(frames: list[AdjustFrame], links: list[AdjustLink], params: AdjustParams, res_m_px: float,
                 sigmas: tuple[float, float] | None, gps_lag_s: float) -> tuple[AdjustResult | None, float, str]:
    """:func:`solve`, never raising: ``(result or None, CPU s of the calling thread, the error if it
    failed)``. Runs in the caller's thread, the worker thread or the worker process alike."""
    import traceback

    c0 = time.thread_time()
    try:
        res = solve(frames, links, params, res_m_px=res_m_px, sigmas=sigmas, gps_lag_s=gps_lag_s)
        return res, time.thread_time() - c0, ""
    except Exception:
        return None, time.thread_time() - c0, traceback.format_exc()


def _spread(u: Mat, k: int) -> npt.NDArray[np.intp]:
    """Indices of at most ``k`` points spread over their bounding box (one per grid cell, first come first)."""
    if len(u) <= k:
        return np.arange(len(u))
    g = max(2, math.ceil(math.sqrt(k)))
    lo, hi = u.min(0), u.max(0)
    cell = np.floor((u - lo) / np.maximum(hi - lo, 1e-9) * (g - 0.001)).astype(int)
    key = cell[:, 0] * g + cell[:, 1]
    _, first = np.unique(key, return_index=True)
    pick = np.sort(first)
    if len(pick) < k:  # fill with evenly spaced others
        rest = np.setdiff1d(np.arange(len(u)), pick)
        pick = np.sort(np.concatenate([pick, rest[np.linspace(0, len(rest) - 1, k - len(pick)).astype(int)]]))
    return pick[:k]


class LiveAdjuster:
    """Schedules, runs and applies global adjustments of a mosaic.

    Parameters
    ----------
    params : AdjustParams
    """

    def __init__(self, params: AdjustParams) -> None:
        self.params = params
        self.next_at = 2
        self.job: AdjustJob | None = None
        self.runs = 0
        self.failures = 0
        self.last: AdjustResult | None = None
        self.cpu_s = 0.0
        self._pool: concurrent.futures.Executor | None = None
        self._picks: dict[tuple[int, int], tuple[Mat, Mat]] = {}  # (frame, link) -> spread correspondences

    # -- problem ----------------------------------------------------------------------
    def build(self, grid: _Grid) -> AdjustJob | None:
        """Snapshot the linked frames of ``grid`` into a problem (``None`` when nothing is linked)."""
        frames = grid.frames
        linked = set()
        for k, f in enumerate(frames):
            for lk in f.links:
                linked.update((k, lk.other))
        if not linked:
            return None
        index = sorted(linked)
        pos = {k: i for i, k in enumerate(index)}
        afs, hs = [], []
        for k in index:
            f = frames[k]
            cam = f.camera
            att = f.tag.camera_attitude_deg
            agl = f.result.agl_m
            log_s = (math.log(agl / (math.sqrt(cam.fx_px * cam.fy_px) * grid.res_m_px))
                     if f.agl_trusted and agl else None)
            af = AdjustFrame((cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px), (att[0], att[1]) if att else (0.0, 0.0),
                             att is not None, grid.gps_px(f), log_s, np.zeros(6), f.tag.time_s)
            h_raw = f.result.H_raw_to_global
            p0 = f.params if f.params is not None else initial_params(h_raw, af)
            afs.append(dataclasses.replace(af, p0=np.asarray(p0, float)))
            hs.append(h_raw)
        links = []
        n_pts = self.params.link_points
        for k, f in enumerate(frames):
            for li, lk in enumerate(f.links):
                if (k, li) not in self._picks:  # links never change: pick their correspondences once
                    o = frames[lk.other]
                    u_i, u_j = f.raw_pts[lk.q_idx], o.raw_pts[lk.t_idx]
                    pick = _spread(u_i, n_pts)
                    self._picks[(k, li)] = (u_i[pick], u_j[pick])
                u_i, u_j = self._picks[(k, li)]
                if len(u_i) >= 4:
                    links.append(AdjustLink(pos[k], pos[lk.other], u_i, u_j))
        return AdjustJob(index, afs, links, len(frames), hs)

    def _args(self, job: AdjustJob, res_m_px: float) -> tuple:
        """The job's :func:`_solve_timed` arguments, warm from the last result."""
        last = self.last
        return (job.frames, job.links, self.params, res_m_px, last.sigmas if last is not None else None,
                last.gps_lag_s if last is not None else 0.0)

    # -- schedule ---------------------------------------------------------------------
    def after_add(self, grid: _Grid, apply: Callable[[AdjustJob], None]) -> None:
        """Call after each frame: apply a due job, start the next one when scheduled."""
        if not self.params.enabled:
            return
        n = len(grid.frames)
        if self.params.background_process and self.params.background and self._pool is None and self.failures < 2:
            self._process_pool()  # spawned now (seconds of imports), ready for the first background job
        # the lag grows with the map (so does the solve): the frame that joins the job should find it done
        if self.job is not None and n >= self.job.n_at_start + max(self.params.lag_frames, self.job.n_at_start // 16):
            self._finish(apply)
        if self.job is None and n >= self.next_at:
            job = self.build(grid)
            if n < self.params.sync_until:  # small: often (the heights and headings are learnt here), 2, 3, 5, 7, 10
                self.next_at = max(n + 1, math.ceil(1.4 * n))
            else:
                self.next_at = n + max(self.params.every_frames, int(self.params.growth * n))
            if job is None:
                return
            if n < self.params.sync_until or not self.params.background:
                job.result = self._timed(job, grid.res_m_px)
                self.job = job
                self._finish(apply)
            else:
                job.future = self._submit(job, grid.res_m_px)
                self.job = job

    def _submit(self, job: AdjustJob, res_m_px: float) -> concurrent.futures.Future:
        """Start the job's solve in the background: a worker process (``background_process``), else a thread."""
        if self.params.background_process and self.failures < 2:
            try:
                return self._process_pool().submit(_solve_timed, *self._args(job, res_m_px))
            except concurrent.futures.process.BrokenProcessPool:  # the worker died between jobs
                logger.warning("adjust: the adjustment's worker process died; %s",
                               "started again" if self.failures == 0 else "solving in a thread from now on")
                self.failures += 1
                self._drop_pool()
                return self._submit(job, res_m_px)
        if not isinstance(self._pool, concurrent.futures.ThreadPoolExecutor):
            self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="mosaic-adjust")
        return self._pool.submit(_solve_timed, *self._args(job, res_m_px))

    def _process_pool(self) -> concurrent.futures.Executor:
        if self._pool is None:
            import multiprocessing

            self._pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            self._pool.submit(int)  # the worker starts (imports) while the first frames come in
        return self._pool

    def _drop_pool(self) -> None:
        if isinstance(self._pool, concurrent.futures.ProcessPoolExecutor):
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def _joined(self, job: AdjustJob) -> AdjustResult | None:
        """The background solve's result (waiting for it); a dead worker is logged and gives None (the
        mosaic keeps its transforms)."""
        assert job.future is not None
        try:
            out = job.future.result()
        except Exception:  # the worker process died (BrokenProcessPool) or could not take the job
            logger.exception("adjust: the background adjustment failed; transforms kept")
            self.failures += 1
            self._drop_pool()
            return None
        return self._taken(out)

    def _taken(self, out: tuple[AdjustResult | None, float, str]) -> AdjustResult | None:
        """A :func:`_solve_timed` outcome: its CPU time counted, a failed solve logged (transforms kept)."""
        res, cpu_s, error = out
        self.cpu_s += cpu_s
        if res is None:
            logger.error("adjust: the global adjustment failed; transforms kept\n%s", error)
            self.failures += 1
        return res

    def _timed(self, job: AdjustJob, res_m_px: float) -> AdjustResult | None:
        """Solve in the caller's thread; a solver failure is logged and gives ``None``."""
        return self._taken(_solve_timed(*self._args(job, res_m_px)))

    def _finish(self, apply: Callable[[AdjustJob], None]) -> None:
        job, self.job = self.job, None
        if job is None:
            return
        if job.result is None and job.future is not None:
            job.result = self._joined(job)
        if job.result is None:  # the solve failed (logged): keep the transforms as they are
            return
        self.runs += 1
        self.last = job.result
        try:
            apply(job)
        except Exception:  # a defect in applying: logged, the mosaic goes on with what it has
            logger.exception("adjust: applying the adjustment failed")
            self.failures += 1

    def run_now(self, grid: _Grid, apply: Callable[[AdjustJob], None]) -> AdjustResult | None:
        """Finish a running job, then adjust every linked frame now (the end of a batch, or before outputs)."""
        if not self.params.enabled:
            return None
        self._finish(apply)
        job = self.build(grid)
        if job is None:
            return None
        job.result = self._timed(job, grid.res_m_px)
        self.job = job
        self._finish(apply)
        return job.result

    def close(self) -> None:
        """Stop the worker (thread or process; a running job is finished first)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None


def adjusted_homographies(job: AdjustJob) -> list[Mat]:
    """Raw -> global homographies of the job's frames after its solve."""
    assert job.result is not None
    return [frame_homography(p, f) for p, f in zip(job.result.params, job.frames)]
