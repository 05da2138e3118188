"""Hand camera events to engineer C's ``sitl.camera.TriggeredCamera`` in a worker process.

Rendering an image is CPU work; it runs in a separate process so the
simulation loop's timing is not affected. ``sitl.camera`` is imported
lazily, inside the worker.
"""

from __future__ import annotations

import concurrent.futures
import logging
import multiprocessing
from typing import Any

logger = logging.getLogger(__name__)

_CAMERA: Any = None


def _init_worker(world_dir: str, images_dir: str, seed: int) -> None:
    global _CAMERA
    from sitl.camera.camera import TriggeredCamera  # engineer C's module, imported lazily

    _CAMERA = TriggeredCamera(world_dir, images_dir, seed=seed)


def _capture(fields: dict[str, Any]) -> str:
    from sitl.camera.camera import CaptureEvent

    assert _CAMERA is not None
    return str(_CAMERA.capture(CaptureEvent(**fields)))


class CaptureSink:
    """Submit captures to a single worker process; log failures, never raise."""

    def __init__(self, world_dir: str, images_dir: str, seed: int) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._pool = concurrent.futures.ProcessPoolExecutor(
            max_workers=1, mp_context=ctx, initializer=_init_worker,
            initargs=(world_dir, images_dir, seed))
        self.submitted = 0
        self.failed = 0

    def __call__(self, event: Any) -> None:
        """Queue one capture (a :class:`sitl.autopilot.CameraEvent`)."""
        fields = {k: getattr(event, k) for k in (
            "img_idx", "time_usec", "lat_deg", "lon_deg", "alt_msl_m", "alt_rel_m", "roll_deg",
            "pitch_deg", "yaw_deg")}
        try:
            fut = self._pool.submit(_capture, fields)
        except RuntimeError as exc:  # pool broken or shut down
            self.failed += 1
            logger.error("camera: cannot queue image %d: %s", event.img_idx, exc)
            return
        self.submitted += 1
        fut.add_done_callback(self._done)

    def _done(self, fut: concurrent.futures.Future[str]) -> None:
        exc = fut.exception()
        if exc is not None:
            self.failed += 1
            logger.error("camera: capture failed: %s", exc)
        else:
            logger.debug("camera: wrote %s", fut.result())

    def close(self, timeout_s: float = 60.0) -> None:
        """Wait for queued captures (at most ``timeout_s``), then stop the worker."""
        waiter = concurrent.futures.ThreadPoolExecutor(1)
        fut = waiter.submit(self._pool.shutdown, True)
        try:
            fut.result(timeout=timeout_s)
        except concurrent.futures.TimeoutError:
            logger.error("camera: captures still pending after %.0f s; abandoning them", timeout_s)
            self._pool.shutdown(wait=False, cancel_futures=True)
        waiter.shutdown(wait=False)
