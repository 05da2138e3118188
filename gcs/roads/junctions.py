"""Where a stretch meets another road, that road's paving is road surface too.

A world paints the wider road last, so a junction takes the crossing road's surface (a grey track
ends in the red-brown paving of the road it joins, a dirt track in asphalt, a lane in the
concrete of a main road's pavement). Against its own road's colour the end of such a stretch
reads as something lying on it, and two demo worlds had the only route false-blocked at a
junction. :func:`junction_samples` finds, once per prior network, the core samples of each
stretch that lie in another road's corridor; :func:`relax` then counts a sample there as an
anomaly only if it also differs from that road's own colour in the frame.

Pure numpy/shapely; global pixels.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = ["JUNCTION_MARGIN_M", "junction_samples", "relax"]

#: Beyond a road's half width, this much more is its junction paving (kerbs, pavements, and the
#: prior's misregistration).
JUNCTION_MARGIN_M = 3.0

#: Per stretch: ((other road id, core-sample mask (ALONG, CORE_ACROSS)), ...).
Junctions = list[tuple[tuple[int, npt.NDArray[np.bool_]], ...]]


def junction_samples(stretches: Sequence[Any], core_px: npt.NDArray[np.float64], res_m_px: float,
                     margin_m: float = JUNCTION_MARGIN_M) -> Junctions:
    """For each stretch, the other roads whose corridor (half width + ``margin_m``) covers some of
    its core samples ``core_px`` (n, ALONG, CORE_ACROSS, 2), with the mask of those samples."""
    import shapely

    out: Junctions = [()] * len(stretches)
    roads: dict[int, list[int]] = {}
    for i, s in enumerate(stretches):
        if s.layer == 0:
            roads.setdefault(int(s.road), []).append(i)
    if len(roads) < 2:
        return out
    lines = np.array([shapely.LineString(s.pts_px) for s in stretches], dtype=object)
    width = {r: max(stretches[i].width_m for i in idx) for r, idx in roads.items()}
    reach_px = {r: (w / 2 + margin_m) / res_m_px for r, w in width.items()}
    reach_max = max(reach_px.values())
    # a road's corridor is the union of its first-layer pieces: the distance to it is the least over
    # them, and only pieces within reach of a core sample can bring that under the reach
    layer0 = np.array([i for idx in roads.values() for i in idx], np.int64)
    road_of = np.array([int(stretches[i].road) for i in layer0], np.int64)
    own = np.array([int(s.road) for s in stretches], np.int64)
    tree = shapely.STRtree(lines[layer0])
    # the roads to test: those near the centreline (as before); their pieces that can matter: near
    # a core sample, which lies at most 0.8 of the half width off the centreline
    near_i, near_k = tree.query(lines, predicate="dwithin", distance=reach_max)
    spread = np.array([0.8 * s.width_m / 2 / res_m_px for s in stretches])
    pieces_i, pieces_k = tree.query(lines, predicate="dwithin", distance=reach_max + spread + 1.0)
    other = road_of[near_k] != own[near_i]
    near_roads: dict[int, set[int]] = {}
    for i, r in zip(near_i[other].tolist(), road_of[near_k[other]].tolist()):
        near_roads.setdefault(i, set()).add(r)
    order = np.argsort(pieces_i, kind="stable")
    pieces_i, pieces_k = pieces_i[order], pieces_k[order]
    bounds = np.searchsorted(pieces_i, np.arange(len(stretches) + 1))
    flat = core_px.reshape(len(stretches), -1, 2)
    for i, near_line in sorted(near_roads.items()):
        pts = shapely.points(flat[i])
        pieces = pieces_k[bounds[i]:bounds[i + 1]]
        found = []
        for r in sorted(near_line):
            mine = layer0[pieces[road_of[pieces] == r]]
            d = shapely.distance(lines[mine][:, None], pts[None, :]).min(axis=0)
            near = (d <= reach_px[r]).reshape(core_px.shape[1:3])
            if near.any():
                found.append((r, near))
        out[i] = tuple(found)
    return out


def relax(anom: npt.NDArray[np.bool_], core_lab: npt.NDArray[np.float32], junctions: Sequence[tuple],
          refs: Mapping[int, Any], differs: Callable[[npt.NDArray[np.float32], Any], npt.NDArray[np.bool_]]
          ) -> npt.NDArray[np.bool_]:
    """``anom`` (n, ALONG, CORE_ACROSS) with the samples in another road's corridor cleared where
    they match that road's reference ``refs[road]`` (``differs(lab, ref)`` is the anomaly test;
    roads this frame shows no reference of are skipped)."""
    out = anom
    for j, entries in enumerate(junctions):
        for road, mask in entries:
            ref = refs.get(road)
            if ref is None:
                continue
            if out is anom:
                out = anom.copy()
            out[j] &= ~(mask & ~differs(core_lab[j], ref))
    return out

