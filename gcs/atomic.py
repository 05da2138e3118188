"""Replace output files atomically: a reader sees the old file or the new one, never half of one.

The writer and its guarantees (temporary file in the same folder, ``fsync``, ``os.replace``, the
folder fsynced, :class:`OutputWriteError` naming the target) are :mod:`autopilot_bridge.atomic`'s
(the bridge's mission files use it too, and the bridge never imports ``gcs``); this module
re-exports it and adds :func:`atomic_write_image` (OpenCV).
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
