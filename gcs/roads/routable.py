"""The rover's road raster from the evidence: prior stretches by state, plus new roads off the network.

:func:`routing_layers` turns the passability of the prior stretches
(:class:`gcs.roads.passability.PassabilityMap`) and the detector's fused road raster
into the two rasters the router takes (``road``, ``known``):

* a **passable** stretch is painted as road along its centreline (80 % of its width,
  at least ``min_corridor_m``), so a road in tree shadow that the pixel detector
  found in pieces is one connected corridor;
* a **blocked** stretch is an obstacle (known, not road) over its width plus
  ``block_buffer_m`` a side and ``extend_m`` along its road beyond its ends;
* an **unknown** stretch (with the same extension along its road) is *not known*: the
  router may only drive up to ``extend_m`` short of it (a frontier goal), and the daemon
  sends the aircraft to look again;
* both stop ``junction_clear_m`` short of their road's ends, so that a crossing road is
  judged by its own stretches;
* off the prior network, the detector's road pixels are routable only as *new tracks* accepted
  on evidence (frames, a road's consistent width, joined to passable road at both ends:
  :mod:`gcs.roads.new_tracks`), never inside a prior corridor (the stretch's verdict wins) nor
  within ``new_road_clear_m`` of a blocked or unknown stretch (no bypass beside it).

Pure numpy/OpenCV; global pixels are shifted by the canvas origin.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from gcs.roads.new_tracks import NewTrackParams, accept_new_tracks, join_tracks
from gcs.roads.passability import PassabilityMap

__all__ = ["RoutableInputs", "RoutableParams", "StretchStates", "routable_layers", "routing_layers",
           "state_masks"]


@dataclasses.dataclass(frozen=True)
class RoutableInputs:
    """The road map's state for routing at one moment (:meth:`RoadMapper.routable_inputs`)."""

    detected: npt.NDArray[np.bool_]  # the detector's fused road raster over the canvas
    seen: npt.NDArray[np.uint16]  # how many frames saw each canvas pixel
    box: tuple[int, int, int, int]  # the canvas in global px
    states: Any  # gcs.roads.routable.StretchStates, or None without a prior network / stretch model


def routable_layers(inp: RoutableInputs) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """``(road, known)`` from :class:`RoutableInputs` (see :meth:`RoadMapper.routable`)."""
    known = inp.seen > 0
    if inp.states is None:
        return inp.detected, known
    return routing_layers(inp.states, inp.box, inp.detected, known, seen=inp.seen)


@dataclasses.dataclass(frozen=True, kw_only=True)
class RoutableParams:
    """Corridor geometry (metres).

    Attributes
    ----------
    corridor_frac, min_corridor_m : float
        A passable stretch is road over this share of its width (at least ``min_corridor_m``).
    block_buffer_m : float
        A blocked stretch is an obstacle this far beyond its edges.
    extend_m : float
        Blocked and unknown stretches reach this far along their road beyond their ends (a
        blockage may stick out of the piece that saw it; the rover stops short of it).
    doubt_extend_m : float
        ... and an unknown stretch that frames did see (looked at, still undecided) this far: it
        may be the middle of something larger whose edge read as road (a flood's muddy rim was
        called passable up to the water in a demo world, and the rover drove to a frontier goal
        inside the flood's outline).
    junction_clear_m : float
        ... but not into the last metres of their road before a junction (the crossing road
        is judged by its own stretches).
    new_road_clear_m : float
        Detected road off the prior network counts only this far from blocked or unknown stretches.
    """

    corridor_frac: float = 0.8
    min_corridor_m: float = 2.5
    block_buffer_m: float = 4.0
    extend_m: float = 6.0
    doubt_extend_m: float = 12.0
    junction_clear_m: float = 5.0
    new_road_clear_m: float = 6.0


@dataclasses.dataclass(frozen=True)
class StretchStates:
    """The prior stretches' verdicts at one moment: what :func:`state_masks` reads of a
    :class:`PassabilityMap`, copied, so that the layers can be drawn while frames go on changing the
    map (the daemon copies this under its frames' lock and draws outside it)."""

    stretches: list
    lines: list
    res_m_px: float
    codes: npt.NDArray[np.int8]
    frames: npt.NDArray[np.int64]

    @classmethod
    def of(cls, pmap: PassabilityMap) -> StretchStates:
        """The map's verdicts now (its stretches and lines are fixed when it is made)."""
        return cls(pmap.stretches, pmap.lines, pmap.res_m_px, pmap.state_codes().copy(), pmap.frames.copy())

    def state_codes(self) -> npt.NDArray[np.int8]:
        return self.codes


def _draw(mask: npt.NDArray[np.uint8], pts_px: npt.NDArray[np.float64], origin: tuple[int, int],
          thickness_px: float) -> None:
    q = np.round((pts_px - np.asarray(origin, float)) * 4).astype(np.int32).reshape(-1, 1, 2)  # 2 fractional bits
    cv2.polylines(mask, [q], False, 1, thickness=max(1, int(round(thickness_px))), lineType=cv2.LINE_8, shift=2)


#: The band polygons already built, in global px x 4 (2 fractional bits), per network (its ``lines``
#: list, by identity): a stretch's band depends only on its road, its ends and its half-width, and
#: every snapshot draws most of them again (shapely's substring and buffer were 40 % of a snapshot of a
#: 1400x1000 m map). One dict per network, so threads drawing two networks never share one.
_BANDS: dict[int, tuple[object, dict]] = {}


def _band_rings(lines: list, road: int, s0: float, s1: float, half_px: float) -> list[npt.NDArray[np.int32]]:
    import shapely
    import shapely.ops

    entry = _BANDS.get(id(lines))
    if entry is None or entry[0] is not lines:
        if len(_BANDS) >= 4:
            _BANDS.clear()
        entry = _BANDS[id(lines)] = (lines, {})
    rings = entry[1]
    key = (road, s0, s1, half_px)
    got = rings.get(key)
    if got is None:
        got = []
        piece = shapely.ops.substring(shapely.LineString(lines[road]), s0, s1)
        if not piece.is_empty and piece.length > 0:
            poly = piece.buffer(half_px, cap_style="flat", join_style="round")
            got = [np.round(np.asarray(g.exterior.coords) * 4).astype(np.int32).reshape(-1, 1, 2)
                   for g in getattr(poly, "geoms", [poly])]
        rings[key] = got
    return got


def _band(mask: npt.NDArray[np.uint8], lines: list, road: int, s0: float, s1: float, half_px: float,
          origin: tuple[int, int]) -> None:
    """Fill the band of half-width ``half_px`` along road ``road`` of ``lines`` between arc positions
    s0..s1 (px), flat ends; ``origin`` (integer global px) is the mask's corner."""
    if s1 <= s0:
        return
    shift = np.array([4 * int(origin[0]), 4 * int(origin[1])], np.int32)
    rings = _band_rings(lines, road, s0, s1, half_px)
    if rings:
        cv2.fillPoly(mask, [r - shift for r in rings], 1, cv2.LINE_8, shift=2)


def state_masks(pmap: PassabilityMap | StretchStates, box: tuple[int, int, int, int], params: RoutableParams = RoutableParams()
                ) -> dict[str, npt.NDArray[np.bool_]]:
    """Masks over ``box = (x0, y0, w, h)`` (global px): ``passable`` corridors, ``blocked`` (the blocked
    stretches with their buffer and extension), ``blocked_core`` (their own width + 1 m a side),
    ``unknown`` (with the extension; ``unknown_seen``: those some frame saw, without it), ``corridor``
    (every prior stretch at its width), ``doubt``
    (blocked or unknown grown by ``new_road_clear_m``: no detected new road there)."""
    x0, y0, w, h = box
    res = pmap.res_m_px
    masks = {k: np.zeros((h, w), np.uint8)
             for k in ("passable", "blocked", "blocked_core", "unknown", "unknown_seen", "corridor", "doubt")}
    codes = pmap.state_codes()
    ext, clear = params.extend_m / res, params.junction_clear_m / res
    for s, c, f in zip(pmap.stretches, codes, pmap.frames):
        width_px = s.width_m / res
        if s.layer == 0:
            _draw(masks["corridor"], s.pts_px, (x0, y0), width_px)
        elif c != -1:
            continue  # the staggered layer only adds blocked verdicts (the first layer covers the rest)
        if c == 1:
            _draw(masks["passable"], s.pts_px, (x0, y0),
                  max(params.corridor_frac * width_px, params.min_corridor_m / res))
            continue
        line = pmap.lines[s.road]
        total = float(np.hypot(*np.diff(line, axis=0).T).sum())
        lines, r = pmap.lines, s.road
        a, b = s.s0_m / res, s.s1_m / res
        if c == -1:  # a blocked piece is an obstacle over all of itself, junction or not
            lo, hi = min(a, max(a - ext, clear)), max(b, min(b + ext, total - clear))
        else:  # an unknown piece never reaches into a junction (it would cut the crossing road)
            e = params.doubt_extend_m / res if f > 0 else ext
            lo, hi = max(a - e, clear), min(b + e, total - clear)
        if c == -1:
            half = width_px / 2 + params.block_buffer_m / res
            _band(masks["blocked"], lines, r, lo, hi, half, (x0, y0))
            _band(masks["blocked_core"], lines, r, a, b, width_px / 2 + 1.0 / res, (x0, y0))
        else:
            half = width_px / 2 + 1.0 / res
            _band(masks["unknown"], lines, r, lo, hi, half, (x0, y0))
            if f > 0:
                _band(masks["unknown_seen"], lines, r, a, b, half, (x0, y0))
        _band(masks["doubt"], lines, r, max(lo - ext, 0.0), hi + ext, half + params.new_road_clear_m / res, (x0, y0))
    return {k: v.view(bool) for k, v in masks.items()}  # 0/1 bytes: the same masks, without a copy


def routing_layers(pmap: PassabilityMap | StretchStates, box: tuple[int, int, int, int], detected: npt.NDArray[np.bool_],
                   known: npt.NDArray[np.bool_], params: RoutableParams = RoutableParams(), *,
                   seen: npt.NDArray[np.integer] | None = None,
                   new_tracks: NewTrackParams | None = NewTrackParams(),
                   ) -> tuple[npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """``(road, known)`` for the router over the canvas ``box`` (see the module docstring).

    Parameters
    ----------
    pmap : PassabilityMap or StretchStates
    box : (x0, y0, w, h)
        The canvas in global pixels (the shape of ``detected`` is ``(h, w)``).
    detected, known : ndarray (h, w) bool
        The detector's fused road raster and the pixels some frame has seen.
    seen : ndarray (h, w) int, optional
        How many frames saw each pixel (the evidence a new track needs).
    new_tracks : NewTrackParams or None
        Detected road off the network is routable only as an accepted new track
        (:func:`gcs.roads.new_tracks.accept_new_tracks`); None: all of it (the old behaviour).
    """
    m = state_masks(pmap, box, params)
    # priorities: blocked and unknown (with their extensions) > passable corridors > detection off the network
    new_roads = np.asarray(detected, bool) & ~m["corridor"] & ~m["doubt"]
    if new_tracks is not None:
        passable = m["passable"] & ~m["blocked"] & ~m["unknown"]
        new_roads = accept_new_tracks(new_roads, passable, seen, pmap.res_m_px, new_tracks)
        new_roads |= join_tracks(new_roads, passable, m["corridor"],
                                 pmap.res_m_px, new_tracks)
    road = (new_roads | m["passable"]) & ~m["blocked"] & ~m["unknown"]
    known_out = (np.asarray(known, bool) | m["blocked"] | m["passable"]) & ~m["unknown"]
    return road, known_out
