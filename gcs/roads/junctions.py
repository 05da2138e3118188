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
    roads: dict[int, list[Any]] = {}
    for s in stretches:
        if s.layer == 0:
            roads.setdefault(int(s.road), []).append(s)
    if len(roads) < 2:
        return out
    ids = sorted(roads)
    geoms = [shapely.MultiLineString([s.pts_px for s in roads[r]]) for r in ids]
    reach_px = np.array([(max(s.width_m for s in roads[r]) / 2 + margin_m) / res_m_px for r in ids])
    tree = shapely.STRtree(geoms)
    lines = [shapely.LineString(s.pts_px) for s in stretches]
    for i, s in enumerate(stretches):
        cand = [k for k in tree.query(lines[i], predicate="dwithin", distance=float(reach_px.max()))
                if ids[k] != int(s.road)]
        pts = shapely.points(core_px[i].reshape(-1, 2)) if cand else None
        found = []
        for k in cand:
            near = (shapely.distance(geoms[k], pts) <= reach_px[k]).reshape(core_px.shape[1:3])
            if near.any():
                found.append((ids[k], near))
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

