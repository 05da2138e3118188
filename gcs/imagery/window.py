"""Rasters of the mosaic: the travelling working window and the full re-render.

Both paste a frame by inverse-warping only its bounding box (``cv2.warpPerspective``
of the frame into a tile the size of its footprint) and feather-blend it over
what is there: the weight rises from 0 at the frame's edge to 1 at
``feather_px`` inside, so the newest frame stays sharp and seams fade.

:class:`TravellingWindow` is the thesis's dynamic cropping (§3.1.3): a raster of
bounded size placed at an integer offset in the global mosaic grid; when a new
frame falls outside it the window shifts (by a little more than the least amount,
so the newest frames stay in, the oldest fall out, and the next frames along
the line fit without another shift). Frames keep their global transform, so
:func:`render_frames` can re-render any extent at the end.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable

import cv2
import numpy as np
import numpy.typing as npt

from gcs.imagery.nadir import apply_h

__all__ = ["TravellingWindow", "footprint_bbox", "paste", "render_frames"]


def footprint_bbox(H: npt.ArrayLike, width_px: int, height_px: int) -> tuple[float, float, float, float]:
    """Return ``(x0, y0, x1, y1)`` of an image's corners mapped by ``H``."""
    c = apply_h(H, [[-0.5, -0.5], [width_px - 0.5, -0.5], [width_px - 0.5, height_px - 0.5], [-0.5, height_px - 0.5]])
    return float(c[:, 0].min()), float(c[:, 1].min()), float(c[:, 0].max()), float(c[:, 1].max())


@functools.lru_cache(maxsize=8)
def _feather(width_px: int, height_px: int, feather_px: int) -> npt.NDArray[np.uint8]:
    x = np.minimum(np.arange(width_px) + 1, width_px - np.arange(width_px)).astype(np.float32)
    y = np.minimum(np.arange(height_px) + 1, height_px - np.arange(height_px)).astype(np.float32)
    d = np.minimum(x[None, :], y[:, None])
    w = np.clip(d / max(1, feather_px), 0.0, 1.0) * 254.0 + 1.0  # 1..255: 0 stays 'outside'
    return w.astype(np.uint8)


def paste(
    canvas: npt.NDArray[np.uint8],
    filled: npt.NDArray[np.bool_],
    image_bgr: npt.NDArray[np.uint8],
    H_img_to_canvas: npt.ArrayLike,
    *,
    feather_px: int = 24,
) -> tuple[int, int, int, int] | None:
    """Warp ``image_bgr`` into ``canvas`` (in place) over its bounding box only.

    Returns the ``(x0, y0, x1, y1)`` canvas rectangle written, or ``None`` when
    the frame falls outside the canvas.
    """
    h_img, w_img = image_bgr.shape[:2]
    bx0, by0, bx1, by1 = footprint_bbox(H_img_to_canvas, w_img, h_img)
    x0, y0 = max(0, math.floor(bx0)), max(0, math.floor(by0))
    x1, y1 = min(canvas.shape[1], math.ceil(bx1) + 1), min(canvas.shape[0], math.ceil(by1) + 1)
    if x1 <= x0 or y1 <= y0:
        return None
    t = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ np.asarray(H_img_to_canvas, float)
    size = (x1 - x0, y1 - y0)
    tile = cv2.warpPerspective(image_bgr, t, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    wt = cv2.warpPerspective(_feather(w_img, h_img, feather_px), t, size, flags=cv2.INTER_LINEAR)
    region = canvas[y0:y1, x0:x1]
    fill = filled[y0:y1, x0:x1].view(np.uint8)  # 0/1, written through
    # OpenCV mask arithmetic (0/1 uint8) is several times faster than numpy booleans here
    cover = cv2.threshold(wt, 0, 1, cv2.THRESH_BINARY)[1]
    full = cv2.threshold(wt, 254, 1, cv2.THRESH_BINARY)[1]
    # interior of the frame, or pixels nothing covered yet: plain copy; the feather band over old pixels: blend
    copy = cv2.max(full, cv2.subtract(cover, fill))
    cv2.copyTo(tile, copy, region)
    band = cv2.subtract(cover, copy)
    if cv2.countNonZero(band):
        w_new = cv2.multiply(wt, band, dtype=cv2.CV_32F, scale=1.0 / 255.0)
        cv2.copyTo(cv2.blendLinear(tile, region, w_new, 1.0 - w_new), band, region)
    cv2.max(fill, cover, dst=fill)
    return x0, y0, x1, y1


class TravellingWindow:
    """A bounded raster that follows the newest frames (dynamic cropping).

    Parameters
    ----------
    size_px : (W, H)
        Window size in global mosaic pixels.
    feather_px : int
        Width of the blending ramp at frame edges.
    """

    def __init__(self, size_px: tuple[int, int], *, feather_px: int = 24) -> None:
        w, h = int(size_px[0]), int(size_px[1])
        if w < 16 or h < 16:
            raise ValueError(f"window size must be at least 16x16, got {size_px}")
        self.size_px = (w, h)
        self.feather_px = feather_px
        self.offset_px: tuple[int, int] | None = None
        self.canvas = np.zeros((h, w, 3), np.uint8)
        self.filled = np.zeros((h, w), bool)
        self.shifts = 0

    def _fit(self, bbox: tuple[float, float, float, float]) -> None:
        w, h = self.size_px
        bx0, by0, bx1, by1 = (math.floor(bbox[0]), math.floor(bbox[1]), math.ceil(bbox[2]) + 1, math.ceil(bbox[3]) + 1)
        if self.offset_px is None:
            cx, cy = (bx0 + bx1) // 2, (by0 + by1) // 2
            self.offset_px = (cx - w // 2, cy - h // 2)
            return
        ox, oy = self.offset_px
        # shift a little further than needed (an eighth of the window, never past the frame), so the
        # next frames along the same line fit without another copy of the whole raster
        mx, my = w // 8, h // 8
        nx = min(bx1 - w + mx, bx0) if bx1 > ox + w else (max(bx0 - mx, bx1 - w) if bx0 < ox else ox)
        ny = min(by1 - h + my, by0) if by1 > oy + h else (max(by0 - my, by1 - h) if by0 < oy else oy)
        if (nx, ny) != (ox, oy):
            self._shift(nx - ox, ny - oy)
            self.offset_px = (nx, ny)

    def _shift(self, dx: int, dy: int) -> None:
        w, h = self.size_px
        new_c = np.zeros_like(self.canvas)
        new_f = np.zeros_like(self.filled)
        sx0, sy0 = max(0, dx), max(0, dy)
        sx1, sy1 = min(w, w + dx), min(h, h + dy)
        if sx1 > sx0 and sy1 > sy0:
            new_c[sy0 - dy : sy1 - dy, sx0 - dx : sx1 - dx] = self.canvas[sy0:sy1, sx0:sx1]
            new_f[sy0 - dy : sy1 - dy, sx0 - dx : sx1 - dx] = self.filled[sy0:sy1, sx0:sx1]
        self.canvas, self.filled = new_c, new_f
        self.shifts += 1

    def add(self, image_bgr: npt.NDArray[np.uint8], H_img_to_global: npt.ArrayLike) -> None:
        """Shift the window if needed so the frame fits, then paste it."""
        h_img, w_img = image_bgr.shape[:2]
        self._fit(footprint_bbox(H_img_to_global, w_img, h_img))
        assert self.offset_px is not None
        ox, oy = self.offset_px
        t = np.array([[1.0, 0.0, -ox], [0.0, 1.0, -oy], [0.0, 0.0, 1.0]]) @ np.asarray(H_img_to_global, float)
        paste(self.canvas, self.filled, image_bgr, t, feather_px=self.feather_px)


def render_frames(
    frames: Iterable[tuple[npt.NDArray[np.uint8], npt.NDArray[np.float64]]],
    bbox_px: tuple[int, int, int, int],
    *,
    scale: float = 1.0,
    feather_px: int = 24,
) -> npt.NDArray[np.uint8]:
    """Render frames ``(image_bgr, H_img_to_global)`` over a global-px box at ``scale``.

    Parameters
    ----------
    frames : iterable of (image, H)
        In paint order (later on top).
    bbox_px : (x0, y0, x1, y1)
        Global-pixel extent; output pixel ``(0, 0)`` is global ``(x0, y0)``.
    scale : float
        Output pixels per global pixel.

    Returns
    -------
    (H, W, 3) uint8 array
    """
    x0, y0, x1, y1 = bbox_px
    w, h = max(1, round((x1 - x0) * scale)), max(1, round((y1 - y0) * scale))
    canvas = np.zeros((h, w, 3), np.uint8)
    filled = np.zeros((h, w), bool)
    to_out = np.array([[scale, 0.0, -x0 * scale], [0.0, scale, -y0 * scale], [0.0, 0.0, 1.0]])
    for image, H in frames:
        paste(canvas, filled, image, to_out @ H, feather_px=max(2, round(feather_px * scale)))
    return canvas
