"""Test helper: which ground points the distance-triggered camera images along a flown path."""

from __future__ import annotations

import numpy as np


def shots_along(path_xy, trigger_m):
    """Shot positions and headings: one at the path's start, then every ``trigger_m`` of path."""
    p = np.asarray(path_xy, float)
    seg = np.diff(p, axis=0)
    seg_len = np.hypot(*seg.T)
    keep = seg_len > 1e-9
    p0, seg, seg_len = p[:-1][keep], seg[keep], seg_len[keep]
    cum = np.concatenate(([0.0], np.cumsum(seg_len)))
    s = np.arange(0.0, cum[-1] + 1e-9, trigger_m)
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg_len) - 1)
    t = (s - cum[k]) / seg_len[k]
    pos = p0[k] + t[:, None] * seg[k]
    heading = seg[k] / seg_len[k][:, None]
    return pos, heading


def covered(points_xy, path_xy, *, trigger_m, across_m, along_m):
    """Boolean per point: inside the footprint rectangle of some shot (image width across track)."""
    pos, u = shots_along(path_xy, trigger_m)
    v = np.stack((-u[:, 1], u[:, 0]), axis=1)
    d = np.asarray(points_xy, float)[:, None, :] - pos[None, :, :]
    along = np.abs(np.einsum("nsk,sk->ns", d, u))
    across = np.abs(np.einsum("nsk,sk->ns", d, v))
    return np.any((along <= along_m / 2) & (across <= across_m / 2), axis=1)
