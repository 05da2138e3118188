"""Image ingest: a folder in batch, or watched while the aircraft flies.

* :func:`image_files` lists a folder's JPEGs in capture order (image index,
  then name).
* :class:`FeedbackBook` holds CAMERA_FEEDBACK events and finds the one of a
  file by image index (EXIF ``ImageDescription = "img_idx=N"`` or the name
  ``IMG_%05d.jpg``), else by time.
* :func:`run_batch` runs every file of a folder through a
  :class:`gcs.imagery.pipeline.MosaicPipeline`.
* :class:`FolderWatcher` polls a folder from asyncio and yields each new file's
  outcome once the file is complete (it ends with the JPEG EOI marker, or its
  size stayed the same over a poll); CPU work goes through ``asyncio.to_thread``.
  A file rejected for having no position is tried again when a CAMERA_FEEDBACK
  event with its index arrives. When it falls behind it sheds load: files
  whose footprint is already covered are skipped and counted
  (``skipped_redundant``), never left in a silent backlog; ``latencies_s``
  records each file's time from first sight to outcome.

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
import time
from collections.abc import AsyncIterator, Callable, Iterable

from gcs.imagery.exif import GeoTag
from gcs.imagery.pipeline import CameraFeedback, MosaicPipeline, Placed, Rejected, Skipped

__all__ = ["UNSUPPORTED_EXTS", "WATCHED_EXTS", "Duplicate", "FeedbackBook", "FolderWatcher", "WatchParams", "image_files", "img_idx_from_name", "quarantine", "run_batch"]

logger = logging.getLogger(__name__)

_NAME_IDX = re.compile(r"(\d+)\D*$")
_EXTS = {".jpg", ".jpeg"}
#: Image types a camera or another tool may drop in the folder that carry no geotag we read: each is
#: reported (rejected, with the reason), never left waiting without a word.
UNSUPPORTED_EXTS = frozenset({".png", ".tif", ".tiff", ".bmp", ".webp", ".heic", ".heif", ".dng", ".raw",
                              ".cr2", ".cr3", ".nef", ".arw", ".orf", ".rw2"})
#: Every suffix the watcher reports on (what the daemon counts as images written).
WATCHED_EXTS = frozenset(_EXTS | UNSUPPORTED_EXTS)


@dataclasses.dataclass(frozen=True)
class Duplicate:
    """A file written again under the name of a frame already placed (e.g. a camera whose counter
    restarted): not placed a second time, and reported."""

    file: str
    reason: str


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


def _ends_with_eoi(path: pathlib.Path, size: int) -> bool:
    """Whether a file ends with the JPEG end-of-image marker (written completely), without reading it all."""
    if size < 4:
        return False
    try:
        with path.open("rb") as fh:
            fh.seek(-2, 2)
            return fh.read(2) == b"\xff\xd9"
    except OSError:
        return False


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
                 quarantine_dir: pathlib.Path | None = None, may_skip: bool = False,
                 name: str | None = None) -> Placed | Rejected | Skipped:
    """Read one file and run it through the pipeline under ``name`` (default its file name); keep it
    aside if rejected (``may_skip``: see :meth:`MosaicPipeline.process`)."""
    name = name or path.name
    try:
        data = path.read_bytes()
    except OSError as exc:
        rej = Rejected(name, "file", f"unreadable: {exc}")
        pipe.rejected.append(rej)
        quarantine(path, rej, quarantine_dir)
        return rej
    fb = feedback.match(path.name, _peek_tag(data, path.name)) if feedback is not None and len(feedback) else None
    out = pipe.process(name, data, feedback=fb, may_skip=True) if may_skip else \
        pipe.process(name, data, feedback=fb)
    if isinstance(out, Rejected):
        quarantine(path, out, quarantine_dir)
    elif any(r.file == name for r in pipe.rejected):  # an earlier, incomplete copy was rejected
        pipe.rejected[:] = [r for r in pipe.rejected if r.file != name]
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
    """Folder-watch knobs (seconds).

    ``shed``: when the watcher falls behind (``shed_backlog`` files ready after
    the current one, or the current one waited more than ``shed_age_s``), a file
    whose footprint placed frames already cover is skipped (counted as
    ``skipped_redundant``, listed in ``frames.json``) instead of letting a
    backlog grow.
    """

    poll_s: float = 0.25
    settle_s: float = 0.2
    shed: bool = True
    shed_backlog: int = 3
    shed_age_s: float = 1.0


class FolderWatcher:
    """Watch a folder for new JPEGs and place each once it is completely written.

    Parameters
    ----------
    folder : path
    pipe : MosaicPipeline
    feedback : FeedbackBook, optional
    quarantine_dir : path, optional
    params : WatchParams
    done : iterable of str, optional
        Frame names processed already (by the run this one resumes): skipped.
    name_prefix : str
        Frames are named ``name_prefix + file name`` (e.g. ``"copter2/"``: several aircraft's folders
        feed one pipeline, and their cameras may well use the same file names).

    Examples
    --------
    Run until ``stop`` is set::

        async for outcome in FolderWatcher(folder, pipe).events(stop):
            ...
    """

    def __init__(self, folder: pathlib.Path, pipe: MosaicPipeline, *, feedback: FeedbackBook | None = None,
                 quarantine_dir: pathlib.Path | None = None, params: WatchParams = WatchParams(),
                 done: Iterable[str] = (), name_prefix: str = "") -> None:
        self.folder = folder
        self.name_prefix = name_prefix
        self.pipe = pipe
        self.feedback = feedback
        self.quarantine_dir = quarantine_dir
        self.params = params
        self._seen: dict[str, tuple[int, int]] = {}
        self._sizes: dict[str, int] = {}
        # file names an earlier run processed (resume): never again
        self._placed: set[str] = {n[len(name_prefix):] for n in done if n.startswith(name_prefix)
                                  and "/" not in n[len(name_prefix):]}
        self._waiting: dict[str, pathlib.Path] = {}  # rejected for no position: retried when its feedback comes
        self._arrived: dict[str, float] = {}  # monotonic time the file was first seen
        self._size_t: dict[str, tuple[int, float]] = {}  # size and when it was first seen at that size
        self._placed_key: dict[str, tuple[int, int]] = {}  # (size, mtime) of each placed file
        self._notes: list[Rejected | Duplicate] = []  # reports found by the last scan
        self._reported_dups: set[tuple[str, tuple[int, int]]] = set()
        #: ``(file, seconds)`` from first sight of each file to its outcome (placed and road-mapped, rejected, skipped).
        self.latencies_s: list[tuple[str, float]] = []

    @property
    def skipped_redundant(self) -> int:
        """Files skipped because already-placed frames covered them (the watcher was behind)."""
        return self.pipe.skipped_redundant

    def _ready(self) -> list[pathlib.Path]:
        ready = []
        if self.feedback is not None:
            for name, path in list(self._waiting.items()):
                if self.feedback.match(name) is not None:
                    ready.append(path)
                    del self._waiting[name]
        self._scan_unsupported()
        for p in image_files(self.folder) if self.folder.is_dir() else []:
            try:
                st = p.stat()
            except OSError:
                continue
            key = (st.st_size, st.st_mtime_ns)
            if p.name in self._placed:
                self._check_rewritten(p, key)
                continue
            if self._seen.get(p.name) == key:  # a rejected file is retried if it changes
                continue
            now = time.monotonic()
            self._arrived.setdefault(p.name, now)
            # still growing (or new, or looked at too recently to tell): look again later, unless it
            # already ends like a complete JPEG
            size_t = self._size_t.get(p.name)
            stable = self._sizes.get(p.name) == st.st_size and size_t is not None and now - size_t[1] >= self.params.poll_s
            if not stable and not _ends_with_eoi(p, st.st_size):
                if self._sizes.get(p.name) != st.st_size:
                    self._sizes[p.name] = st.st_size
                    self._size_t[p.name] = (st.st_size, now)
                continue
            self._sizes[p.name] = st.st_size
            ready.append(p)
            self._seen[p.name] = key
        return ready

    def _scan_unsupported(self) -> None:
        """Report each file of an image type we cannot geotag (PNG, TIFF, raw...) once."""
        if not self.folder.is_dir():
            return
        for p in self.folder.iterdir():
            if (p.suffix.lower() in UNSUPPORTED_EXTS and p.name not in self._seen and p.name not in self._placed
                    and p.is_file()):  # a resumed run's done names were reported by the earlier run
                self._seen[p.name] = (0, 0)
                rej = Rejected(self.name_prefix + p.name, "file", f"unsupported image type {p.suffix!r}: only JPEG (.jpg/.jpeg) with GPS "
                                              "EXIF is ingested; convert it (keeping its EXIF) to add it")
                self.pipe.rejected.append(rej)
                self._notes.append(rej)

    def _check_rewritten(self, p: pathlib.Path, key: tuple[int, int]) -> None:
        """A placed name whose file changed afterwards: another picture under the same name."""
        before = self._placed_key.setdefault(p.name, key)  # a resumed run's frames: their key from now on
        if before != key and (p.name, key) not in self._reported_dups:
            if not _ends_with_eoi(p, key[0]):
                return  # still being written: report the complete file
            self._reported_dups.add((p.name, key))
            self._notes.append(Duplicate(self.name_prefix + p.name, f"duplicate name: a second file named {p.name} ({key[0]} bytes, the placed one "
                                                 f"{before[0]} bytes) is not placed: a frame of that name is in the "
                                                 "map already; give it another name to add it"))

    async def events(self, stop: asyncio.Event) -> AsyncIterator[Placed | Rejected | Skipped | Duplicate]:
        """Yield each new file's outcome until ``stop`` is set (then drain what is ready); a file of an
        unsupported type is yielded as :class:`Rejected`, a second file under a placed name as
        :class:`Duplicate`."""
        while True:
            stopping = stop.is_set()
            busy = False
            for _ in range(2 if stopping else 1):
                ready = self._ready()
                notes, self._notes = self._notes, []
                for note in notes:
                    yield note
                busy = busy or bool(ready)
                for i, p in enumerate(ready):
                    arrived = self._arrived.get(p.name, time.monotonic())
                    behind = self.params.shed and (len(ready) - i - 1 >= self.params.shed_backlog
                                                   or time.monotonic() - arrived > self.params.shed_age_s)
                    outcome = await asyncio.to_thread(process_file, self.pipe, p, feedback=self.feedback,
                                                      quarantine_dir=self.quarantine_dir, may_skip=behind,
                                                      name=self.name_prefix + p.name)
                    self.latencies_s.append((p.name, time.monotonic() - arrived))
                    if isinstance(outcome, (Placed, Skipped)):
                        self._placed.add(p.name)
                        self._placed_key[p.name] = self._seen[p.name]
                    elif outcome.field.startswith("GPSLatitude") and self.feedback is not None:
                        self._waiting[p.name] = p
                    yield outcome
                if stopping:
                    await asyncio.sleep(self.params.settle_s)
            if stopping:
                return
            if busy:  # files may have landed while these were processed: look again at once
                await asyncio.sleep(0)
                continue
            try:
                await asyncio.wait_for(stop.wait(), timeout=self.params.poll_s)
            except TimeoutError:
                pass
            if stop.is_set():
                await asyncio.sleep(self.params.settle_s)
