"""New tracks: detected road off the prior network is routable only on evidence.

The detector marks road-like pixels wherever the ground looks like a road: driveways, yards,
paved courts, roofs. Left in the routing raster as they are, they give the planner shortcuts
that are not roads (across a lawn between two streets, over a yard inside a curve). A
connected piece of detected road off the network becomes a *new track* only when it looks like
a road and joins the roads at both ends:

* **seen** by at least ``min_frames`` frames (the median over its pixels);
* **a road's width**, and a consistent one: the width along its ridge (twice the distance to
  its edge) has a median in ``[min_width_m, max_width_m]``, and its 90th percentile is at most
  ``max_width_ratio`` times its 10th (a lawn or a car park is a blob, not a strip);
* **long**: its area over its width is at least ``min_length_m``;
* **connected at both ends**: it comes within ``join_m`` of passable road in at least two places
  at least ``min_end_gap_m`` apart (:func:`join_tracks` then bridges that gap).

Pure numpy/OpenCV.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import numpy.typing as npt

__all__ = ["NewTrackParams", "accept_new_tracks", "join_tracks"]


@dataclasses.dataclass(frozen=True, kw_only=True)
class NewTrackParams:
    """Evidence a new track needs (see the module docstring)."""

    min_frames: int = 3
    min_width_m: float = 2.5
    max_width_m: float = 12.0
    max_width_ratio: float = 1.8
    min_length_m: float = 15.0
    min_end_gap_m: float = 10.0
    #: How far from passable road a track's end may stop and still join it (the routing raster leaves
    #: a margin between a passable corridor and the detected pixels beside it).
    join_m: float = 1.5


def _ridge_widths(comp: npt.NDArray[np.bool_]) -> npt.NDArray[np.float32]:
    """Twice the distance to the edge at the component's ridge pixels (its local maxima), px."""
    dist = cv2.distanceTransform(np.pad(comp, 1).astype(np.uint8), cv2.DIST_L2, 5)[1:-1, 1:-1]
    peak = cv2.dilate(dist, np.ones((3, 3), np.uint8))
    ridge = comp & (dist >= peak - 1e-3) & (dist > 0)
    return 2.0 * dist[ridge]


def _ends_apart(contact: npt.NDArray[np.bool_], min_gap_px: float) -> bool:
    """Whether the contact pixels form two groups at least ``min_gap_px`` apart."""
    n, _, _, cent = cv2.connectedComponentsWithStats(contact.astype(np.uint8), connectivity=8)
    if n < 3:  # background + fewer than two contact groups
        return False
    c = cent[1:]
    d = np.hypot(c[:, None, 0] - c[None, :, 0], c[:, None, 1] - c[None, :, 1])
    return bool(d.max() >= min_gap_px)


def accept_new_tracks(candidates: npt.NDArray[np.bool_], road: npt.NDArray[np.bool_],
                      seen: npt.NDArray[np.integer] | None, res_m_px: float,
                      params: NewTrackParams = NewTrackParams()) -> npt.NDArray[np.bool_]:
    """The pixels of ``candidates`` (detected road off the network) that form accepted new tracks.

    Parameters
    ----------
    candidates : ndarray (H, W) bool
    road : ndarray (H, W) bool
        Passable road the tracks must join at both ends.
    seen : ndarray (H, W) int, optional
        How many frames saw each pixel (None: the frame count is not checked).
    res_m_px : float
        Metres per pixel.
    """
    cand = np.asarray(candidates, bool)
    out = np.zeros_like(cand)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(cand.astype(np.uint8), connectivity=8)
    if n <= 1:
        return out
    road = np.asarray(road, bool)
    join = max(1, int(round(params.join_m / res_m_px)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * join + 1, 2 * join + 1))
    pad = join + 1
    h, w = cand.shape
    min_len_px, gap_px = params.min_length_m / res_m_px, params.min_end_gap_m / res_m_px
    for k in range(1, n):
        x, y, bw, bh, area = (int(v) for v in stats[k])
        if max(bw, bh) < min_len_px:
            continue
        x0, y0, x1, y1 = max(0, x - pad), max(0, y - pad), min(w, x + bw + pad), min(h, y + bh + pad)
        comp = labels[y0:y1, x0:x1] == k
        if seen is not None and np.median(seen[y0:y1, x0:x1][comp]) < params.min_frames:
            continue
        widths = _ridge_widths(comp) * res_m_px
        if len(widths) == 0:
            continue
        med = float(np.median(widths))
        if not params.min_width_m <= med <= params.max_width_m:
            continue
        p10, p90 = np.percentile(widths, [10, 90])
        if p90 > params.max_width_ratio * p10 or area * res_m_px ** 2 / med < params.min_length_m:
            continue
        grown = cv2.dilate(comp.astype(np.uint8), kernel) > 0
        if not _ends_apart(grown & road[y0:y1, x0:x1], gap_px):
            continue
        out[y0:y1, x0:x1] |= comp
    return out


def join_tracks(tracks: npt.NDArray[np.bool_], road: npt.NDArray[np.bool_], allowed: npt.NDArray[np.bool_],
                res_m_px: float, params: NewTrackParams = NewTrackParams()) -> npt.NDArray[np.bool_]:
    """The pixels that join accepted ``tracks`` to ``road``: within ``join_m`` of both a track and the
    road (only where they meet, never along the track's sides), on ``allowed`` ground."""
    if not tracks.any():
        return np.zeros_like(tracks)
    join = max(1, int(round(params.join_m / res_m_px)))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * join + 1, 2 * join + 1))
    near_track = cv2.dilate(tracks.astype(np.uint8), kernel) > 0
    near_road = cv2.dilate(np.asarray(road, np.uint8), kernel) > 0
    return near_track & near_road & allowed & ~road & ~tracks
