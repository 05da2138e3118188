"""The imagery pipeline: watch the images folder, place and count frames, write outputs, snapshot roads.

:class:`ImageryPipeline` runs three tasks (:meth:`~ImageryPipeline.run_watch`,
:meth:`~ImageryPipeline.run_outputs`, :meth:`~ImageryPipeline.run_pending`) over the daemon's
:class:`~gcs.daemon.types.Stages`. It journals every frame through a :class:`FrameJournal` and hands
every road snapshot it takes to ``on_snapshot`` (the router's).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time
from collections.abc import Callable
from typing import Any, Protocol

from gcs.daemon.context import Context
from gcs.daemon.types import FrameOutcome, RoadSnapshot, Stages
from gcs.fleet import image_sources
from gcs.imagery.ingest import WATCHED_EXTS

__all__ = ["FEEDBACK_GRACE_S", "IMAGE_SUFFIXES", "FrameJournal", "ImageryPipeline"]

logger = logging.getLogger(__name__)


#: File endings the images folder is counted by (what the folder watcher ingests or reports).
IMAGE_SUFFIXES = WATCHED_EXTS


#: The output files (a full re-render) are written at most every FILES_BUDGET times their last
#: rendering time (and at most every ``outputs_files_interval_s``).
FILES_BUDGET = 10.0

#: Road snapshots (routing) are taken at most every SNAPSHOT_BUDGET times their last duration.
SNAPSHOT_BUDGET = 4.0

#: A CAMERA_FEEDBACK announces a picture whose file may arrive this much later.
FEEDBACK_GRACE_S = 20.0


class FrameJournal(Protocol):
    """Where the pipeline journals its frames (:class:`gcs.daemon.resume.RunJournal`)."""

    async def record_frame(self, outcome: FrameOutcome) -> None: ...

    async def record_placements(self, placements: Callable[[], Any]) -> None: ...


class ImageryPipeline:
    """The imagery part of the daemon.

    Parameters
    ----------
    ctx : Context
    stages : Stages
    journal : FrameJournal, optional
    on_snapshot : callable, optional
        ``on_snapshot(snapshot)`` for every road snapshot taken (routing).

    Attributes
    ----------
    folders : dict of str to pathlib.Path
        The images folder of each copter by its frames' name prefix ("" for the first copter,
        "copter2/" ...; :func:`image_sources`): all of them feed the one mosaic and road map.
    """

    def __init__(self, ctx: Context, stages: Stages, *, journal: FrameJournal | None = None,
                 on_snapshot: Callable[[RoadSnapshot], None] | None = None):
        self.ctx = ctx
        self.stages = stages
        self.journal = journal
        self.on_snapshot = on_snapshot
        self._unwritten = 0  # frames placed since the last snapshot
        self._outputs_due = asyncio.Event()
        self._last_feedback_at = -math.inf
        self.folders = image_sources(ctx.settings)

    # -- inputs from elsewhere -------------------------------------------------------------------
    def camera_feedback(self, msg: Any, source: str = "") -> None:
        """A CAMERA_FEEDBACK of a survey copter (``source``: its frames' name prefix), for geotagging
        (its images are matched by img_idx)."""
        if source:
            self.stages.add_camera_feedback(msg, source)
        else:
            self.stages.add_camera_feedback(msg)
        self._last_feedback_at = time.monotonic()
        p = self.ctx.store.snapshot.pipeline
        self.ctx.store.update_pipeline(camera_feedback=p.camera_feedback + 1)

    def feedback_for(self, source: str) -> Callable[[Any], None]:
        """The CAMERA_FEEDBACK callback of the copter whose frames are named ``source + file``."""
        return lambda msg: self.camera_feedback(msg, source)

    async def restore_frames(self, rows: list[Any]) -> tuple[list[str], list[str]]:
        """Put the journal's frames back into the stages (on resume): ``(restored, lost)`` names."""
        if rows and self.folders and hasattr(self.stages, "restore_frames"):
            folders = self.folders if set(self.folders) != {""} else self.folders[""]
            return await asyncio.to_thread(self.stages.restore_frames, rows, folders)
        return [], []

    async def restored(self, n: int) -> None:
        """``n`` frames were restored: they wait for the outputs (they are not settled yet)."""
        if n:
            self._unwritten += n
            self._outputs_due.set()
        await asyncio.to_thread(self.images_pending)

    # -- the tasks -------------------------------------------------------------------------------
    async def run_watch(self, source: str = "") -> None:
        """The imagery task of one copter's folder (``source``: its frames' name prefix): every new
        image through the stages, counted and journaled."""
        s = self.ctx.settings
        folder = self.folders[source]
        folder.mkdir(parents=True, exist_ok=True)
        road_error_seen = None
        watch = (self.stages.watch_images(folder, self.ctx.stop, source) if source
                 else self.stages.watch_images(folder, self.ctx.stop))
        async for outcome in watch:
            road_error = getattr(self.stages, "road_error", None)
            if road_error and road_error != road_error_seen:
                road_error_seen = road_error
                self.ctx.error(road_error)
            if outcome.status == "duplicate":  # a second file under a placed name: told, not placed
                self.ctx.store.note(f"image {outcome.name}: {outcome.reason}")
                continue
            self.count_frame(outcome)
            if self.journal is not None:
                await self.journal.record_frame(outcome)
            if outcome.status != "rejected":
                self._unwritten += 1
                if self._unwritten >= s.outputs_every_frames:
                    self._outputs_due.set()

    def images_pending(self) -> int:
        """Images not in the road map yet: written (or, for ``FEEDBACK_GRACE_S`` after the last
        CAMERA_FEEDBACK, announced) but not processed, plus processed frames the last road snapshot
        does not hold yet. Published as ``images_pending``; reads the folder (a worker thread)."""
        store = self.ctx.store
        p = store.snapshot.pipeline
        processed = p.images_ingested + p.images_rejected_total + int(getattr(p, "skipped_redundant", 0) or 0)
        files = 0
        for folder in self.folders.values():
            with contextlib.suppress(OSError):
                files += sum(1 for e in os.scandir(folder) if os.path.splitext(e.name)[1].lower() in IMAGE_SUFFIXES)
        announced = files
        if self.folders and time.monotonic() - self._last_feedback_at < FEEDBACK_GRACE_S:
            announced = max(files, p.camera_feedback)  # pictures taken whose files are still on their way
        pending = max(0, announced - processed) + max(0, self._unwritten)
        if pending != p.images_pending:
            store.update_pipeline(images_pending=pending)
        return pending

    async def run_pending(self) -> None:
        """Publish ``images_pending`` and the image-to-map latency every second (the status API and the
        demo read them)."""
        while not await self.ctx.sleep(1.0):
            await asyncio.to_thread(self.images_pending)
            self.publish_latency()

    def publish_latency(self) -> None:
        """``image_latency_p50_s`` / ``p95_s`` from the stages' per-image latencies (when they keep them)."""
        fn = getattr(self.stages, "image_latencies_s", None)
        lat = fn() if fn is not None else []
        if not lat:
            return
        import numpy as np

        p50, p95 = (round(float(v), 3) for v in np.percentile(lat, [50, 95]))
        p = self.ctx.store.snapshot.pipeline
        if (p.image_latency_p50_s, p.image_latency_p95_s) != (p50, p95):
            self.ctx.store.update_pipeline(image_latency_p50_s=p50, image_latency_p95_s=p95)

    async def run_outputs(self) -> None:
        """Every ``outputs_every_frames`` new frames (at most every ``outputs_min_interval_s``) take
        a road snapshot for routing; write the files (mosaic/roads PNG, GeoTIFF, GeoJSON: a full
        re-render that grows with the map) at most every ``outputs_files_interval_s``, and once
        frames stop arriving; a clean stop writes them once more if frames came in since."""
        s, stopping = self.ctx.settings, self.ctx.stop
        loop = asyncio.get_running_loop()
        last = last_files = -math.inf
        files_stale = False
        files_every = s.outputs_files_interval_s
        last_snap, snap_every = -math.inf, 0.0
        cheap = hasattr(self.stages, "road_snapshot")
        while not stopping.is_set():
            due = asyncio.ensure_future(self._outputs_due.wait())
            stop = asyncio.ensure_future(stopping.wait())
            done, _ = await asyncio.wait({due, stop}, timeout=s.outputs_min_interval_s,
                                         return_when=asyncio.FIRST_COMPLETED)
            due.cancel()
            stop.cancel()
            if stopping.is_set():
                if self._unwritten or files_stale:  # a clean stop leaves the files as the journal is
                    await self.write_outputs()
                return
            idle = not done  # no new frames for outputs_min_interval_s
            if self._unwritten == 0 and not (files_stale and idle):
                self._outputs_due.clear()
                continue
            wait = last + s.outputs_min_interval_s - loop.time()
            if wait > 0 and await self.ctx.sleep(wait):
                await self.write_outputs()
                return
            self._outputs_due.clear()
            n = self._unwritten
            if not cheap or idle or loop.time() - last_files >= files_every:
                t0 = loop.time()
                await self.write_outputs(live=True)
                last_files, files_stale = loop.time(), False
                # a full re-render grows with the map: it takes at most 1 / FILES_BUDGET of the time
                # (it holds the frames back while it runs)
                files_every = max(s.outputs_files_interval_s, FILES_BUDGET * (last_files - t0))
            elif loop.time() - last_snap >= snap_every:
                t0 = loop.time()
                await self.take_snapshot()
                last_snap, files_stale = loop.time(), True
                # a snapshot of a big map takes seconds under the frames' lock: at most 1 / SNAPSHOT_BUDGET
                snap_every = SNAPSHOT_BUDGET * (last_snap - t0)
            else:  # not yet: wait for it (the frames placed meanwhile go into that snapshot)
                if await self.ctx.sleep(last_snap + snap_every - loop.time()):
                    await self.write_outputs()
                    return
                self._outputs_due.set()
                continue
            self._unwritten -= n
            last = loop.time()

    # -- steps -----------------------------------------------------------------------------------
    async def take_snapshot(self) -> None:
        """A road snapshot now, without writing files (handed to ``on_snapshot``)."""
        try:
            snapshot = await asyncio.to_thread(self.stages.road_snapshot)
        except Exception as exc:
            logger.exception("road snapshot failed")
            self.ctx.error(f"road snapshot: {type(exc).__name__}: {exc}")
            return
        if snapshot is not None:
            self._publish_snapshot(snapshot)

    def _publish_snapshot(self, snapshot: RoadSnapshot) -> None:
        if snapshot.stretches:
            self.ctx.store.update_pipeline(stretches=snapshot.stretches, stretch_km=snapshot.stretch_km)
        if self.on_snapshot is not None:
            self.on_snapshot(snapshot)

    def count_frame(self, outcome: FrameOutcome) -> None:
        """Count one processed image in the pipeline's counters (rejections by reason)."""
        store = self.ctx.store
        if outcome.status == "rejected":
            reason = (outcome.reason or "rejected")[:80]  # "field: why", e.g. "jpeg: truncated JPEG ..."
            store.count_rejected(reason)
            store.note(f"image {outcome.name} rejected: {outcome.reason}")
            return
        p = store.snapshot.pipeline
        if outcome.status == "skipped_redundant":  # shed under load: counted, never a silent backlog
            store.update_pipeline(skipped_redundant=p.skipped_redundant + 1)
            return
        changes = {"images_ingested": p.images_ingested + 1}
        if outcome.roads_skipped:
            changes["roads_skipped_redundant"] = p.roads_skipped_redundant + 1
        if outcome.status == "registered":
            changes["frames_registered"] = p.frames_registered + 1
        else:
            changes["frames_geotag"] = p.frames_geotag + 1
        store.update_pipeline(**changes)

    async def write_outputs(self, live: bool = False) -> None:
        """Write ``mosaic.png`` / ``roads.*`` (published as artifacts), journal the placements,
        and hand on the road snapshot. ``live``: while the mission goes on, at the stages' live
        resolution (``write_live_outputs``: a big map at full resolution takes minutes, and holds the
        frames back meanwhile); the last write, at the stop, is at full resolution."""
        fn = getattr(self.stages, "write_live_outputs", None) if live else None
        try:
            files, road_km, snapshot = await asyncio.to_thread(fn or self.stages.write_outputs,
                                                               self.ctx.settings.out_dir)
        except Exception as exc:
            logger.exception("outputs failed")
            self.ctx.error(f"outputs: {type(exc).__name__}: {exc}")
            return
        for name, path in files.items():
            self.ctx.store.set_artifact(name, path)
        self.ctx.store.update_pipeline(road_km=road_km)
        if self.journal is not None and hasattr(self.stages, "placements"):
            await self.journal.record_placements(self.stages.placements)
        if snapshot is not None:
            self._publish_snapshot(snapshot)
