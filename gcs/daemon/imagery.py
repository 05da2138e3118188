"""The imagery and outputs tasks: place frames, count them, write outputs, snapshot roads."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time

from gcs.daemon.types import FrameOutcome
from gcs.imagery.ingest import WATCHED_EXTS

logger = logging.getLogger(__name__)


#: File endings the images folder is counted by (what the folder watcher ingests or reports).
IMAGE_SUFFIXES = WATCHED_EXTS


#: A CAMERA_FEEDBACK announces a picture whose file may arrive this much later.
FEEDBACK_GRACE_S = 20.0


class ImageryTasks:
    """Mixin of :class:`gcs.daemon.core.Daemon`: the imagery and outputs tasks: place frames, count them, write outputs, snapshot roads."""

    async def _imagery_task(self) -> None:
        s = self.settings
        s.images_dir.mkdir(parents=True, exist_ok=True)
        road_error_seen = None
        async for outcome in self.stages.watch_images(s.images_dir, self._stop):
            road_error = getattr(self.stages, "road_error", None)
            if road_error and road_error != road_error_seen:
                road_error_seen = road_error
                self._error(road_error)
            if outcome.status == "duplicate":  # a second file under a placed name: told, not placed
                self.store.note(f"image {outcome.name}: {outcome.reason}")
                continue
            self._count_frame(outcome)
            await self._journal_frame(outcome)
            if outcome.status != "rejected":
                self._unwritten += 1
                if self._unwritten >= s.outputs_every_frames:
                    self._outputs_due.set()

    def _images_pending(self) -> int:
        """Images not in the road map yet: written (or, for ``FEEDBACK_GRACE_S`` after the last
        CAMERA_FEEDBACK, announced) but not processed, plus processed frames the last road snapshot
        does not hold yet."""
        p = self.store.snapshot.pipeline
        processed = p.images_ingested + p.images_rejected_total + int(getattr(p, "skipped_redundant", 0) or 0)
        files = 0
        folder = self.settings.images_dir
        if folder is not None:
            with contextlib.suppress(OSError):
                files = sum(1 for e in os.scandir(folder) if os.path.splitext(e.name)[1].lower() in IMAGE_SUFFIXES)
        announced = files
        if folder is not None and time.monotonic() - self._last_feedback_at < FEEDBACK_GRACE_S:
            announced = max(files, p.camera_feedback)  # pictures taken whose files are still on their way
        pending = max(0, announced - processed) + max(0, self._unwritten)
        if pending != p.images_pending:
            self.store.update_pipeline(images_pending=pending)
        return pending

    async def _pending_task(self) -> None:
        """Publish ``images_pending`` every second (the status API and the demo read it)."""
        while not await self._sleep(1.0):
            await asyncio.to_thread(self._images_pending)

    async def _outputs_task(self) -> None:
        """Every ``outputs_every_frames`` new frames (at most every ``outputs_min_interval_s``) take
        a road snapshot for routing; write the files (mosaic/roads PNG, GeoTIFF, GeoJSON: a full
        re-render that grows with the map) at most every ``outputs_files_interval_s``, and once
        frames stop arriving; a clean stop writes them once more if frames came in since."""
        s = self.settings
        loop = asyncio.get_running_loop()
        last = last_files = -math.inf
        files_stale = False
        cheap = hasattr(self.stages, "road_snapshot")
        while not self._stop.is_set():
            due = asyncio.ensure_future(self._outputs_due.wait())
            stop = asyncio.ensure_future(self._stop.wait())
            done, _ = await asyncio.wait({due, stop}, timeout=s.outputs_min_interval_s,
                                         return_when=asyncio.FIRST_COMPLETED)
            due.cancel()
            stop.cancel()
            if self._stop.is_set():
                if self._unwritten or files_stale:  # a clean stop leaves the files as the journal is
                    await self._write_outputs()
                return
            idle = not done  # no new frames for outputs_min_interval_s
            if self._unwritten == 0 and not (files_stale and idle):
                self._outputs_due.clear()
                continue
            wait = last + s.outputs_min_interval_s - loop.time()
            if wait > 0 and await self._sleep(wait):
                await self._write_outputs()
                return
            self._outputs_due.clear()
            n = self._unwritten
            if not cheap or idle or loop.time() - last_files >= s.outputs_files_interval_s:
                await self._write_outputs()
                last_files, files_stale = loop.time(), False
            else:
                await self._take_snapshot()
                files_stale = True
            self._unwritten -= n
            last = loop.time()

    async def _take_snapshot(self) -> None:
        try:
            snapshot = await asyncio.to_thread(self.stages.road_snapshot)
        except Exception as exc:
            logger.exception("road snapshot failed")
            self._error(f"road snapshot: {type(exc).__name__}: {exc}")
            return
        if snapshot is not None:
            if snapshot.stretches:
                self.store.update_pipeline(stretches=snapshot.stretches, stretch_km=snapshot.stretch_km)
            self.set_road_snapshot(snapshot)

    def _count_frame(self, outcome: FrameOutcome) -> None:
        if outcome.status == "rejected":
            reason = (outcome.reason or "rejected")[:80]  # "field: why", e.g. "jpeg: truncated JPEG ..."
            self.store.count_rejected(reason)
            self.store.note(f"image {outcome.name} rejected: {outcome.reason}")
            return
        p = self.store.snapshot.pipeline
        if outcome.status == "skipped_redundant":  # shed under load: counted, never a silent backlog
            self.store.update_pipeline(skipped_redundant=p.skipped_redundant + 1)
            return
        changes = {"images_ingested": p.images_ingested + 1}
        if outcome.status == "registered":
            changes["frames_registered"] = p.frames_registered + 1
        else:
            changes["frames_geotag"] = p.frames_geotag + 1
        self.store.update_pipeline(**changes)

    async def _write_outputs(self) -> None:
        try:
            files, road_km, snapshot = await asyncio.to_thread(self.stages.write_outputs, self.settings.out_dir)
        except Exception as exc:
            logger.exception("outputs failed")
            self._error(f"outputs: {type(exc).__name__}: {exc}")
            return
        for name, path in files.items():
            self.store.set_artifact(name, path)
        self.store.update_pipeline(road_km=road_km)
        await self._journal_placements()
        if snapshot is not None:
            if snapshot.stretches:
                self.store.update_pipeline(stretches=snapshot.stretches, stretch_km=snapshot.stretch_km)
            self.set_road_snapshot(snapshot)
