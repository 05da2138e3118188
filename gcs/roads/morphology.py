"""The thesis's binary morphology chain, on OpenCV (thesis §3.2.1, Figure 18).

MATLAB's ``bwmorph`` sequence ``clean, erode x2, spur, open, thicken x2, dilate x3``
is rebuilt from cv2 primitives. Each step's count is a keyword in
:class:`MorphParams`; 0 skips a step. All functions take and return ``bool``
(H, W) arrays and never modify their input.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["MorphParams", "apply_chain", "clean", "fill_holes", "neighbour_count", "spur", "thicken"]

_K3 = np.ones((3, 3), np.uint8)
_RING = np.array([[1, 1, 1], [1, 0, 1], [1, 1, 1]], np.float32)

Mask = npt.NDArray[np.bool_]


@dataclasses.dataclass(frozen=True, kw_only=True)
class MorphParams:
    """Step counts of the chain (thesis defaults); ``kernel_px`` is the square structuring element.

    ``fill_holes_px`` (not in the thesis; 0 = off) finally fills enclosed holes up to that area
    (cars, road markings).
    """

    clean: int = 1
    erode: int = 2
    spur: int = 1
    open: int = 1
    thicken: int = 2
    dilate: int = 3
    kernel_px: int = 3
    fill_holes_px: int = 0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if getattr(self, f.name) < 0:
                raise ValueError(f"MorphParams.{f.name} must be >= 0, got {getattr(self, f.name)}")
        if self.kernel_px < 1:
            raise ValueError(f"MorphParams.kernel_px must be >= 1, got {self.kernel_px}")


def neighbour_count(mask: Mask) -> npt.NDArray[np.float32]:
    """Number of set 8-neighbours of each pixel."""
    return cv2.filter2D(mask.astype(np.float32), -1, _RING, borderType=cv2.BORDER_CONSTANT)


def clean(mask: Mask) -> Mask:
    """Remove isolated pixels (set pixels with no set 8-neighbour), like ``bwmorph 'clean'``."""
    return mask & (neighbour_count(mask) > 0)


def spur(mask: Mask, n: int = 1) -> Mask:
    """Remove end points (set pixels with exactly one set 8-neighbour) ``n`` times."""
    out = mask.copy()
    for _ in range(n):
        out &= neighbour_count(out) != 1
    return out


def thicken(mask: Mask, n: int = 1) -> Mask:
    """Grow objects by one pixel ``n`` times without joining two 8-connected objects.

    A background pixel is added when every labelled pixel in its 3x3 neighbourhood
    belongs to the same object (an approximation of ``bwmorph 'thicken'``).
    """
    out = mask.copy()
    for _ in range(n):
        if not out.any():
            break
        nlab, lab = cv2.connectedComponents(out.astype(np.uint8), connectivity=8, ltype=cv2.CV_32S)
        labf = lab.astype(np.uint16 if nlab < 65535 else np.float32)
        hi = cv2.dilate(labf, _K3)
        lo_src = labf.copy()
        lo_src[~out] = nlab + 1
        lo = cv2.erode(lo_src, _K3, borderValue=float(nlab + 1))
        out = out | ((hi > 0) & (lo == hi))
    return out


def fill_holes(mask: Mask, max_area_px: int) -> Mask:
    """Fill background regions (4-connected) up to ``max_area_px`` that do not touch the border."""
    if max_area_px <= 0 or not mask.any():
        return mask.copy()
    n, lab, stats, _ = cv2.connectedComponentsWithStats((~mask).astype(np.uint8), connectivity=4)
    h, w = mask.shape
    x, y, bw, bh, area = (stats[:, i] for i in range(5))
    inner = (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h) & (area <= max_area_px)
    inner[0] = False
    return mask | inner[lab]


def apply_chain(mask: Mask, params: MorphParams | None = None) -> Mask:
    """Run ``clean, erode, spur, open, thicken, dilate`` with the counts in ``params``.

    Examples
    --------
    >>> m = np.zeros((20, 20), bool); m[5:15, 5:15] = True; m[1, 1] = True
    >>> out = apply_chain(m, MorphParams(erode=1, spur=0, open=0, thicken=0, dilate=1))
    >>> bool(out[1, 1]), bool(out[10, 10])
    (False, True)
    """
    p = params or MorphParams()
    k = np.ones((p.kernel_px, p.kernel_px), np.uint8)
    out = np.asarray(mask, bool)
    if out.size == 0:
        return out.copy()
    if p.clean:
        out = clean(out)
    if p.erode:
        out = cv2.erode(out.astype(np.uint8), k, iterations=p.erode).astype(bool)
    if p.spur:
        out = spur(out, p.spur)
    for _ in range(p.open):
        out = cv2.morphologyEx(out.astype(np.uint8), cv2.MORPH_OPEN, k).astype(bool)
    if p.thicken:
        out = thicken(out, p.thicken)
    if p.dilate:
        out = cv2.dilate(out.astype(np.uint8), k, iterations=p.dilate).astype(bool)
    if p.fill_holes_px:
        out = fill_holes(out, p.fill_holes_px)
    return out
