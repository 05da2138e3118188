"""Where a mosaic raster sits in the road map's global pixels: :func:`canvas_box`.

``canvas`` may be given as ``(raster, (x0, y0))`` (what ``Mosaicker.canvas`` returns), a tuple
``(x0, y0, width, height)``, a dict with those keys, or any object with
``x0``/``y0``/``width``/``height`` attributes, or ``offset`` (x0, y0) plus ``shape``
(h, w[, c]) or ``size`` (w, h). :mod:`gcs.roads.roadmap` and :mod:`gcs.roads.outputs` both read
it (and ``gcs.roads.roadmap.canvas_box`` is this function).
"""

from __future__ import annotations

from typing import Any

__all__ = ["canvas_box"]


def canvas_box(canvas: Any) -> tuple[int, int, int, int]:
    """``(x0, y0, width, height)`` in global pixels from the accepted canvas forms."""
    if isinstance(canvas, (tuple, list)) and len(canvas) == 2 and hasattr(canvas[0], "shape"):
        h, w = canvas[0].shape[:2]
        x0, y0 = canvas[1][:2]
    elif isinstance(canvas, (tuple, list)) and len(canvas) == 4:
        x0, y0, w, h = canvas
    elif isinstance(canvas, dict):
        x0, y0, w, h = canvas["x0"], canvas["y0"], canvas["width"], canvas["height"]
    elif all(hasattr(canvas, a) for a in ("x0", "y0", "width", "height")):
        x0, y0, w, h = canvas.x0, canvas.y0, canvas.width, canvas.height
    elif hasattr(canvas, "offset"):
        x0, y0 = canvas.offset[:2]
        if hasattr(canvas, "shape"):
            h, w = canvas.shape[:2]
        elif hasattr(canvas, "size"):
            w, h = canvas.size[:2]
        elif hasattr(canvas, "image"):
            h, w = canvas.image.shape[:2]
        else:
            raise ValueError(f"canvas {canvas!r}: has offset but no shape/size/image")
    else:
        raise ValueError(f"canvas {canvas!r}: expected (x0, y0, width, height) or an object with them")
    return int(round(float(x0))), int(round(float(y0))), int(w), int(h)
