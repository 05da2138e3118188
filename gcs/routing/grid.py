"""Road raster utilities: validation, clearance for a vehicle width, components, snapping."""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt
from scipy import ndimage

__all__ = [
    "as_road_mask",
    "clearance_px",
    "components",
    "drivable_mask",
    "in_bounds",
    "snap_to_road",
    "touches_unknown",
]


def as_road_mask(mask: npt.ArrayLike, *, name: str = "mask") -> npt.NDArray[np.bool_]:
    """Validate a road raster and return it as a C-contiguous bool array (nonzero = road).

    Raises
    ------
    ValueError
        If it is not 2-D or is empty.
    """
    m = np.asarray(mask)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"{name} must be a non-empty 2-D raster, got shape {m.shape}")
    return np.ascontiguousarray(m != 0)


def in_bounds(mask: npt.NDArray[np.bool_], xy: tuple[float, float]) -> bool:
    """Whether pixel ``(x, y)`` (rounded) lies inside the raster."""
    h, w = mask.shape
    x, y = round(xy[0]), round(xy[1])
    return 0 <= x < w and 0 <= y < h


def clearance_px(mask: npt.NDArray[np.bool_], *, border_is_road: bool = True) -> npt.NDArray[np.float32]:
    """Distance from each road pixel centre to the nearest non-road pixel centre (0 off road).

    With ``border_is_road`` the raster edge is not an obstacle (roads leaving an
    incomplete map stay wide where they cross its edge).
    """
    m = as_road_mask(mask).astype(np.uint8)
    if border_is_road:
        pad = 1
        m = np.pad(m, pad, mode="edge")
        d = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[pad:-pad, pad:-pad]
    else:
        m = np.pad(m, 1, mode="constant")
        d = cv2.distanceTransform(m, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)[1:-1, 1:-1]
    return d.astype(np.float32)


def drivable_mask(
    mask: npt.NDArray[np.bool_], vehicle_width_px: float = 0.0, *, border_is_road: bool = True
) -> npt.NDArray[np.bool_]:
    """Road pixels where a vehicle of the given width fits (its centre's admissible set).

    A centre is admissible when every non-road pixel's *cell* is farther than half the
    width: the distance to the nearest non-road pixel centre is at least ``w / 2 + 0.5``.
    ``vehicle_width_px <= 0`` returns the road mask itself.

    Examples
    --------
    >>> m = np.zeros((7, 9), bool); m[1:6, :] = True     # a road 5 px wide
    >>> drivable_mask(m, 3.0, border_is_road=True).any(axis=1).astype(int).tolist()
    [0, 0, 1, 1, 1, 0, 0]
    """
    m = as_road_mask(mask)
    if vehicle_width_px <= 0:
        return m
    return clearance_px(m, border_is_road=border_is_road) >= 0.5 * vehicle_width_px + 0.5 - 1e-6


def components(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int32]:
    """8-connected component labels of road pixels (0 = non-road, 1.. = components)."""
    m = as_road_mask(mask).astype(np.uint8)
    _, labels = cv2.connectedComponents(m, connectivity=8, ltype=cv2.CV_32S)
    return labels


def snap_to_road(
    mask: npt.NDArray[np.bool_],
    xy: tuple[float, float],
    *,
    max_px: float = 50.0,
    labels: npt.NDArray[np.int32] | None = None,
    label: int | None = None,
) -> tuple[int, int] | None:
    """Nearest road pixel to ``xy`` within ``max_px`` (optionally of component ``label``).

    Returns ``None`` when there is none. ``xy`` may lie outside the raster.
    """
    xs, ys, d2 = pixels_within(mask, xy, max_px, labels=labels, label=label)
    if len(xs) == 0:
        return None
    i = int(np.argmin(d2))
    return int(xs[i]), int(ys[i])


def pixels_within(mask: npt.NDArray[np.bool_], xy: tuple[float, float], max_px: float, *,
                  labels: npt.NDArray[np.int32] | None = None, label: int | None = None
                  ) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64]]:
    """The set pixels of ``mask`` (optionally of component ``label``) within ``max_px`` of ``xy``:
    ``(xs, ys, squared distances)``; only the window around ``xy`` is read."""
    h, w = mask.shape
    x, y = float(xy[0]), float(xy[1])
    r = int(np.ceil(max_px)) + 1
    x0, x1 = max(0, int(np.floor(x)) - r), min(w, int(np.ceil(x)) + r + 1)
    y0, y1 = max(0, int(np.floor(y)) - r), min(h, int(np.ceil(y)) + r + 1)
    if x0 >= x1 or y0 >= y1:
        empty = np.zeros(0, np.intp)
        return empty, empty, np.zeros(0)
    win = mask[y0:y1, x0:x1]
    if labels is not None and label is not None:
        win = win & (labels[y0:y1, x0:x1] == label)
    ys, xs = np.nonzero(win)
    xs, ys = xs + x0, ys + y0
    d2 = (xs - x) ** 2 + (ys - y) ** 2
    near = d2 <= max_px**2
    return xs[near], ys[near], d2[near]


def touches_unknown(road: npt.NDArray[np.bool_], known: npt.NDArray[np.bool_] | None) -> npt.NDArray[np.bool_]:
    """Road pixels 8-adjacent to an unknown pixel (``~known``) or to the raster edge.

    Examples
    --------
    >>> r = np.zeros((3, 4), bool); r[1, :] = True
    >>> touches_unknown(r, None).astype(int).tolist()[1]
    [1, 0, 0, 1]
    """
    unknown = np.zeros(road.shape, bool) if known is None else ~as_road_mask(known, name="known")
    unknown = np.pad(unknown, 1, mode="constant", constant_values=True)
    near = ndimage.binary_dilation(unknown, structure=np.ones((3, 3), bool))[1:-1, 1:-1]
    return road & near
