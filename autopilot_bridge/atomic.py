"""Replace output files atomically: a reader sees the old file or the new one, never half of one.

Every file a reader may open while the daemon runs (PNG, GeoTIFF, GeoJSON, JSON, mission
files) is written to a temporary file in the same folder, flushed to disk (``fsync``) and
renamed over the target (``os.replace``, atomic on POSIX within one file system); the folder
is fsynced too, so the rename survives a power cut. A failed write leaves the old file as it
was and no temporary file behind, and raises :class:`OutputWriteError` naming the target.

The one implementation of the product's atomic writes: it lives here, at the bottom, so that
the bridge's mission files use it without importing ``gcs``; :mod:`gcs.atomic` re-exports it
and adds the OpenCV image writer.

>>> import pathlib, tempfile
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> atomic_write_text(d / "a.json", '{"ok": true}').read_text()
'{"ok": true}'
>>> with atomic_path(d / "b.txt") as tmp:          # for writers that need a file name
...     _ = tmp.write_text("from a library")
>>> (d / "b.txt").read_text(), sorted(p.name for p in d.iterdir())
('from a library', ['a.json', 'b.txt'])
"""

from __future__ import annotations

import contextlib
import errno
import os
import pathlib
import secrets
from collections.abc import Iterator

__all__ = ["OutputWriteError", "atomic_path", "atomic_write_bytes", "atomic_write_text"]

_WHY = {
    errno.ENOSPC: "no space left on the output device",
    errno.EDQUOT: "disk quota exceeded",
    errno.EROFS: "the output folder is on a read-only file system",
    errno.EACCES: "permission denied (is the output folder read-only?)",
    errno.EPERM: "operation not permitted",
    errno.ENOENT: "the output folder does not exist",
}


class OutputWriteError(OSError):
    """An output could not be written; ``filename`` is the target, the old file is intact."""

    def __init__(self, path: os.PathLike[str] | str, cause: BaseException):
        code = getattr(cause, "errno", None) or errno.EIO
        why = _WHY.get(code) or getattr(cause, "strerror", None) or str(cause)
        super().__init__(code, f"cannot write {path}: {why}", str(path))

    def __str__(self) -> str:
        return str(self.strerror)


def _temp_name(path: pathlib.Path) -> pathlib.Path:
    # same folder (same file system) and same extension (writers such as GDAL pick formats by it)
    return path.with_name(f".{path.stem}.{secrets.token_hex(4)}.tmp{path.suffix}")


def _fsync_path(path: pathlib.Path, *, directory: bool = False) -> None:
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    except OSError:
        if not directory:       # some file systems cannot fsync a folder; the file must be
            raise
    finally:
        os.close(fd)


def _discard(tmp: pathlib.Path) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)


def _commit(tmp: pathlib.Path, path: pathlib.Path) -> None:
    _fsync_path(tmp)
    os.replace(tmp, path)
    with contextlib.suppress(OSError):
        _fsync_path(path.parent, directory=True)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[pathlib.Path]:
    """Yield a temporary path beside ``path``; on success it replaces ``path`` atomically.

    For writers that need a file name. The temporary file keeps ``path``'s extension. If
    the block raises, the temporary file is removed and ``path`` is untouched; an
    ``OSError`` becomes :class:`OutputWriteError`. The writer must raise when it fails:
    GDAL and ``cv2.imwrite`` only warn on a full disk, so encode those in memory
    (``rasterio.io.MemoryFile``, :func:`gcs.atomic.atomic_write_image`) and use :func:`atomic_write_bytes`.

    Raises
    ------
    OutputWriteError
        The block or the commit failed with an OSError (read-only folder, disk full ...).
    """
    target = pathlib.Path(path)
    tmp = _temp_name(target)
    try:
        yield tmp
        if not tmp.is_file():
            raise OutputWriteError(target, OSError(errno.EIO, "the writer produced no file"))
        _commit(tmp, target)
    except OutputWriteError:
        _discard(tmp)
        raise
    except OSError as exc:
        _discard(tmp)
        raise OutputWriteError(target, exc) from exc
    except BaseException:
        _discard(tmp)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically (mode 0666 less the umask, as ``open`` would).

    Raises
    ------
    OutputWriteError
        Read-only folder, disk full, missing folder ... (the old file is kept).
    """
    target = pathlib.Path(path)
    tmp = _temp_name(target)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, target)
        with contextlib.suppress(OSError):
            _fsync_path(target.parent, directory=True)
    except OSError as exc:
        _discard(tmp)
        raise OutputWriteError(target, exc) from exc
    return target


def atomic_write_text(path: str | os.PathLike[str], text: str, *, encoding: str = "utf-8") -> pathlib.Path:
    """:func:`atomic_write_bytes` of ``text`` encoded (``\\n`` line ends kept as they are)."""
    return atomic_write_bytes(path, text.encode(encoding))
