"""Image ingest: a folder in batch, or watched while the aircraft flies.

* :func:`image_files` lists a folder's JPEGs in capture order (image index,
  then name).
* :class:`FeedbackBook` holds CAMERA_FEEDBACK events and finds the one of a
  file by image index (EXIF ``ImageDescription = "img_idx=N"`` or the name
  ``IMG_%05d.jpg``), else by time.
* :func:`run_batch` runs every file of a folder through a
  :class:`gcs.imagery.pipeline.MosaicPipeline`.
* :class:`FolderWatcher` polls a folder from asyncio and yields each new file's
  outcome once the file is complete (its size stable and the JPEG ends with
  EOI); CPU work goes through ``asyncio.to_thread``. A file rejected for having no
  position is tried again when a CAMERA_FEEDBACK event with its index arrives.

Bad files are kept aside: copied to ``quarantine_dir`` with a ``.reason.txt``
beside them (the source folder is never modified).
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import pathlib
import re
import shutil
from collections.abc import AsyncIterator, Callable, Iterable

from gcs.imagery.exif import GeoTag
from gcs.imagery.pipeline import CameraFeedback, MosaicPipeline, Placed, Rejected

__all__ = ["FeedbackBook", "FolderWatcher", "WatchParams", "image_files", "img_idx_from_name", "quarantine", "run_batch"]

logger = logging.getLogger(__name__)

_NAME_IDX = re.compile(r"(\d+)\D*$")
_EXTS = {".jpg", ".jpeg"}


def img_idx_from_name(name: str) -> int | None:
    """The trailing number of a file stem (``IMG_00012.jpg`` -> 12).

    Examples
    --------
    >>> img_idx_from_name("IMG_00012.jpg"), img_idx_from_name("photo.jpg")
    (12, None)
    """
    m = _NAME_IDX.search(pathlib.Path(name).stem)
    return int(m.group(1)) if m else None


def image_files(folder: pathlib.Path) -> list[pathlib.Path]:
    """JPEG files directly in ``folder`` in capture order."""
    files = [p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in _EXTS]
    return sorted(files, key=lambda p: (img_idx_from_name(p.name) is None, img_idx_from_name(p.name) or 0, p.name))


class FeedbackBook:
    """CAMERA_FEEDBACK events, matched to files by image index or, failing that, time.

    Parameters
    ----------
    max_dt_s : float
        Largest time difference accepted for a time match.
    """

    def __init__(self, *, max_dt_s: float = 0.5) -> None:
        self.max_dt_s = max_dt_s
        self._by_idx: dict[int, CameraFeedback] = {}

    def add(self, ev: CameraFeedback) -> None:
        """Record one event (a later one with the same index replaces it)."""
        self._by_idx[int(ev.img_idx)] = ev

    def __len__(self) -> int:
        return len(self._by_idx)

    def match(self, name: str, tag: GeoTag | None = None) -> CameraFeedback | None:
        """Return the event of file ``name`` (its EXIF index, else name index, else nearest time)."""
        for idx in (tag.img_idx if tag else None, img_idx_from_name(name)):
            if idx is not None and idx in self._by_idx:
                return self._by_idx[idx]
        if tag is not None and tag.time_s is not None and self._by_idx:
            ev = min(self._by_idx.values(), key=lambda e: abs(e.time_usec * 1e-6 - tag.time_s))  # type: ignore[operator]
            if abs(ev.time_usec * 1e-6 - tag.time_s) <= self.max_dt_s:
                return ev
        return None


def quarantine(path: pathlib.Path, rej: Rejected, folder: pathlib.Path | None) -> None:
    """Copy a rejected file to ``folder`` with ``<name>.reason.txt`` (no-op without a folder)."""
    if folder is None:
        return
    try:
        folder.mkdir(parents=True, exist_ok=True)
        if path.exists():
            shutil.copy2(path, folder / path.name)
        (folder / f"{path.name}.reason.txt").write_text(f"{rej.file}: {rej.field}: {rej.reason}\n")
    except OSError as exc:
        logger.warning("ingest: could not keep %s aside in %s: %s", path, folder, exc)


def _peek_tag(data: bytes, name: str) -> GeoTag | None:
    from gcs.imagery.exif import GeotagError, parse_geotag

    try:
        return parse_geotag(data, source=name, require_position=False)
    except GeotagError:
        return None


def process_file(pipe: MosaicPipeline, path: pathlib.Path, *, feedback: FeedbackBook | None = None,
                 quarantine_dir: pathlib.Path | None = None) -> Placed | Rejected:
    """Read one file and run it through the pipeline; keep it aside if rejected."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        rej = Rejected(path.name, "file", f"unreadable: {exc}")
        pipe.rejected.append(rej)
        quarantine(path, rej, quarantine_dir)
        return rej
    fb = feedback.match(path.name, _peek_tag(data, path.name)) if feedback is not None and len(feedback) else None
    out = pipe.process(path.name, data, feedback=fb)
    if isinstance(out, Rejected):
        quarantine(path, out, quarantine_dir)
    elif any(r.file == path.name for r in pipe.rejected):  # an earlier, incomplete copy was rejected
        pipe.rejected[:] = [r for r in pipe.rejected if r.file != path.name]
    return out


def run_batch(
    pipe: MosaicPipeline,
    files: Iterable[pathlib.Path],
    *,
    feedback: FeedbackBook | None = None,
    quarantine_dir: pathlib.Path | None = None,
    progress: Callable[[int, int, Placed | Rejected], None] | None = None,
) -> list[Placed | Rejected]:
    """Run files through the pipeline in order; ``progress(i, n, outcome)`` after each."""
    todo = list(files)
    out = []
    for i, path in enumerate(todo, start=1):
        res = process_file(pipe, path, feedback=feedback, quarantine_dir=quarantine_dir)
        out.append(res)
        if progress is not None:
            progress(i, len(todo), res)
    return out


@dataclasses.dataclass(frozen=True)
class WatchParams:
    """Folder-watch knobs (seconds)."""

    poll_s: float = 0.25
    settle_s: float = 0.2


class FolderWatcher:
    """Watch a folder for new JPEGs and place each once it is completely written.

    Parameters
    ----------
    folder : path
    pipe : MosaicPipeline
    feedback : FeedbackBook, optional
    quarantine_dir : path, optional
    params : WatchParams

    Examples
    --------
    Run until ``stop`` is set::

        async for outcome in FolderWatcher(folder, pipe).events(stop):
            ...
    """

    def __init__(self, folder: pathlib.Path, pipe: MosaicPipeline, *, feedback: FeedbackBook | None = None,
                 quarantine_dir: pathlib.Path | None = None, params: WatchParams = WatchParams()) -> None:
        self.folder = folder
        self.pipe = pipe
        self.feedback = feedback
        self.quarantine_dir = quarantine_dir
        self.params = params
        self._seen: dict[str, tuple[int, int]] = {}
        self._sizes: dict[str, int] = {}
        self._placed: set[str] = set()
        self._waiting: dict[str, pathlib.Path] = {}  # rejected for no position: retried when its feedback comes

    def _ready(self) -> list[pathlib.Path]:
        ready = []
        if self.feedback is not None:
            for name, path in list(self._waiting.items()):
                if self.feedback.match(name) is not None:
                    ready.append(path)
                    del self._waiting[name]
        for p in image_files(self.folder) if self.folder.is_dir() else []:
            try:
                st = p.stat()
            except OSError:
                continue
            key = (st.st_size, st.st_mtime_ns)
            if p.name in self._placed or self._seen.get(p.name) == key:  # a rejected file is retried if it changes
                continue
            if self._sizes.get(p.name) != st.st_size:  # still growing (or new): look again next poll
                self._sizes[p.name] = st.st_size
                continue
            ready.append(p)
            self._seen[p.name] = key
        return ready

    async def events(self, stop: asyncio.Event) -> AsyncIterator[Placed | Rejected]:
        """Yield each new file's outcome until ``stop`` is set (then drain what is ready)."""
        while True:
            stopping = stop.is_set()
            for _ in range(2 if stopping else 1):
                for p in self._ready():
                    outcome = await asyncio.to_thread(process_file, self.pipe, p, feedback=self.feedback,
                                                      quarantine_dir=self.quarantine_dir)
                    if isinstance(outcome, Placed):
                        self._placed.add(p.name)
                    elif outcome.field.startswith("GPSLatitude") and self.feedback is not None:
                        self._waiting[p.name] = p
                    yield outcome
                if stopping:
                    await asyncio.sleep(self.params.settle_s)
            if stopping:
                return
            try:
                await asyncio.wait_for(stop.wait(), timeout=self.params.poll_s)
            except TimeoutError:
                pass
            if stop.is_set():
                await asyncio.sleep(self.params.settle_s)
