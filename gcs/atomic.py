"""Replace output files atomically: a reader sees the old file or the new one, never half of one.

Every file a reader may open while the daemon runs (PNG, GeoTIFF, GeoJSON, JSON, mission
files) is written to a temporary file in the same folder, flushed to disk (``fsync``) and
renamed over the target (``os.replace``, atomic on POSIX within one file system); the folder
is fsynced too, so the rename survives a power cut. A failed write leaves the old file as it
was and no temporary file behind, and raises :class:`OutputWriteError` naming the target.

The writer itself is :mod:`autopilot_bridge.atomic` (the bridge's mission files use it too,
and the bridge never imports ``gcs``); this module re-exports it and adds
:func:`atomic_write_image` (OpenCV).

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

import errno
import os
import pathlib
from typing import Any

from autopilot_bridge.atomic import (
    OutputWriteError,
    atomic_path,
    atomic_write_bytes,
    atomic_write_text,
)

__all__ = ["OutputWriteError", "atomic_path", "atomic_write_bytes", "atomic_write_image", "atomic_write_text"]


def atomic_write_image(path: str | os.PathLike[str], image: Any) -> pathlib.Path:
    """Encode an OpenCV image by ``path``'s extension (``.png``, ``.jpg`` ...) and write it atomically.

    Encoding in memory first means a full disk is seen by ``os.write`` (``cv2.imwrite``
    does not always report it).

    Raises
    ------
    OutputWriteError
        The image cannot be encoded for that extension, or the write failed.
    """
    import cv2

    target = pathlib.Path(path)
    ok, buf = cv2.imencode(target.suffix or ".png", image)
    if not ok:
        raise OutputWriteError(target, OSError(errno.EINVAL, f"OpenCV cannot encode a {target.suffix} image"))
    return atomic_write_bytes(target, buf.tobytes())
