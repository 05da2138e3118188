"""Anomalies on a stretch's core: samples that are not the road's own surface, and where they lie.

A core sample is an anomaly when its chroma is more than ``ANOM_CHROMA`` Lab units from the
road's own colour in the frame, or it is ``ANOM_BRIGHTER`` lighter (shadow only darkens). Where
across the road they lie tells a car at the kerb (a lane stays free along the whole stretch)
from debris, water or a fallen tree (whole rows). The ``sanom_`` variants compare each sample
with its road's colour in the same light. At a junction the crossing road's paving is road too
(:mod:`gcs.roads.junctions`).

Pure numpy; the arrays are (n stretches, ALONG, CORE_ACROSS[, 3]).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from gcs.roads.junctions import relax

__all__ = ["ANOM_BRIGHTER", "ANOM_CHROMA", "ANOM_P", "FULL_ROW", "SHADOW_RATIO", "lane_features",
           "longest_run", "shaded_anomalies"]

#: A core sample darker than this share of its road's sunlit brightness (in the frame) is in shadow.
SHADOW_RATIO = 0.72
#: Chroma this far from the road's own (a, b), or lightness this much above the road's: an anomaly.
ANOM_CHROMA = 10.0
ANOM_BRIGHTER = 30.0
#: ... or (the ``panom_`` features) road probability below this.
ANOM_P = 0.35
#: A row across the road is obstructed over its full width when at least this share of its core
#: samples is anomalous.
FULL_ROW = 6.0 / 7.0
#: Shadowed samples of a road this many or more in a frame: their own colour is the reference of
#: shadowed samples (the ``sanom_`` features); fewer, the sunlit colour is.
MIN_SHADOW_REF = 40


def longest_run(flags: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
    """Longest run of True along the last axis, as a share of its length."""
    n = flags.shape[-1]
    run = np.zeros(flags.shape[:-1], np.int64)
    best = np.zeros(flags.shape[:-1], np.int64)
    for k in range(n):
        run = np.where(flags[..., k], run + 1, 0)
        best = np.maximum(best, run)
    return best / n


def _free_columns(anom: npt.NDArray[np.bool_]) -> npt.NDArray[np.float64]:
    """Widest band of adjacent core columns (share of the core) with at most one anomalous row."""
    return longest_run(anom.sum(1) <= 1)


def _differs(lab: npt.NDArray[np.float32], ref: npt.ArrayLike) -> npt.NDArray[np.bool_]:
    """The anomaly test of samples ``lab`` (..., 3) against the colour ``ref`` (broadcast)."""
    ref = np.asarray(ref, np.float32)
    chroma = np.hypot(lab[..., 1] - ref[..., 1], lab[..., 2] - ref[..., 2])
    return (chroma > ANOM_CHROMA) | (lab[..., 0] > ref[..., 0] + ANOM_BRIGHTER)


def lane_features(core_lab: npt.NDArray[np.float32], core_p: npt.NDArray[np.float32],
                  ref: npt.NDArray[np.float32], refs: Mapping[int, npt.NDArray[np.float32]],
                  junctions: Sequence[tuple]) -> list[npt.NDArray[np.float64]]:
    """Where across the road the anomalies lie, and how much of the road's own surface shows at all
    (under a canopy, in the gaps between crowns). ``ref`` (n, 3): each stretch's road colour;
    ``refs``: by road id, for the junctions."""
    anom = relax(_differs(core_lab, ref[:, None, None, :]), core_lab, junctions, refs, _differs)
    panom = anom | (core_p < ANOM_P)
    row, prow = anom.mean(2), panom.mean(2)  # (n, A)
    road = ~anom & (core_lab[..., 0] >= SHADOW_RATIO * ref[:, None, None, 0])  # the road's surface, lit
    return [anom.mean((1, 2)), row.max(1), longest_run(row >= FULL_ROW), _free_columns(anom),
            prow.max(1), longest_run(prow >= FULL_ROW), _free_columns(panom),
            road.mean((1, 2)), road.mean(2).min(1)]


def shaded_anomalies(core_lab: npt.NDArray[np.float32], roads: npt.NDArray[np.int64],
                     lit: npt.NDArray[np.float32], junctions: Sequence[tuple]) -> list[npt.NDArray[np.float64]]:
    """The anomaly features against the road's colour *in the same light*: shadow shifts a road's
    chroma (skylight is blue), so against the sunlit colour a shaded road reads as anomalous. A
    sample in shadow is compared with the median of the road's shadowed samples in this frame,
    a sunlit one with the median of its sunlit ones. ``lit`` (n,): each road's sunlit lightness."""
    n = core_lab.shape[0]
    L = core_lab[..., 0]
    shaded = L < SHADOW_RATIO * lit[:, None, None]
    ref_lit = np.zeros((n, 3), np.float32)
    ref_sh = np.zeros((n, 3), np.float32)
    by_road: dict[int, tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], float]] = {}
    for r in np.unique(roads):
        sel = roads == r
        flat, sh = core_lab[sel].reshape(-1, 3), shaded[sel].reshape(-1)
        rl = np.median(flat[~sh], axis=0) if (~sh).any() else np.median(flat, axis=0)
        rs = np.median(flat[sh], axis=0) if sh.sum() >= MIN_SHADOW_REF else rl
        ref_lit[sel], ref_sh[sel] = rl, rs
        by_road[int(r)] = (rl, rs, float(lit[sel][0]))

    def differs_in_light(lab: npt.NDArray[np.float32], ref: tuple) -> npt.NDArray[np.bool_]:
        rl, rs, lit_l = ref
        return _differs(lab, np.where((lab[..., 0] < SHADOW_RATIO * lit_l)[..., None], rs, rl))

    ref = np.where(shaded[..., None], ref_sh[:, None, None, :], ref_lit[:, None, None, :])  # (n, A, C, 3)
    anom = relax(_differs(core_lab, ref), core_lab, junctions, by_road, differs_in_light)
    row = anom.mean(2)
    return [anom.mean((1, 2)), row.max(1), longest_run(row >= FULL_ROW), _free_columns(anom)]
