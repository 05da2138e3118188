"""Passability of the known road network: every prior stretch is passable, blocked or unknown.

Each frame that sees a stretch fully scores it with a small classifier over the
features of :func:`gcs.roads.stretches.frame_features` (road probability across
the road's width, colour against the road's own colour, vegetation, water,
texture, verge, shadow, view quality). The per-frame probabilities are fused as
log-odds weighted by the view's quality, and a stretch's state follows from the
evidence:

* **blocked** only on positive evidence: fused log-odds above ``block_logodds``
  and at least ``min_block_votes`` frames that each called it blocked;
* **passable**: fused log-odds below ``-pass_logodds`` with at least
  ``min_frames`` views, most of them calling it passable;
* **unknown** otherwise: unseen, seen by too few frames, or contradictory (a
  stretch in deep shadow whose views disagree stays unknown rather than either).

The classifier is the ensemble (:class:`ModelEnsemble`, the mean logit) of the MLPs beside this
module (``passability_v3.npz``, ``passability_v4.npz``, ``passability_v5.npz``), trained by
``tools/train_passability.py`` on generated worlds (never the evaluation seeds); inference is the numpy MLP of
:class:`gcs.roads.classifier.RoadModel`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.roads.classifier import RoadModel
from gcs.roads.passability_models import (
    PASSABILITY_MODEL_PATH,
    PASSABILITY_MODEL_PATHS,
    ModelEnsemble,
    _default_model,
    load_passability_model,
)
from gcs.roads.stretches import (
    FEATURE_NAMES,
    FrameEvidence,
    Stretch,
    StretchGrid,
    cut_stretches,
    frame_features,
)

logger = logging.getLogger(__name__)

__all__ = ["BLOCKED", "PASSABILITY_MODEL_PATH", "PASSABILITY_MODEL_PATHS", "PASSABLE", "UNKNOWN", "ModelEnsemble",
           "PassabilityMap", "PassabilityParams", "StretchState", "load_passability_model"]

PASSABLE, BLOCKED, UNKNOWN = "passable", "blocked", "unknown"
_GREEN_FRAC = FEATURE_NAMES.index("green_px_frac")
_SHADOW_FRAC = FEATURE_NAMES.index("shadow_frac")
_L_STD = FEATURE_NAMES.index("L_std")
_GRAD = FEATURE_NAMES.index("grad_mean")


@dataclasses.dataclass(frozen=True, kw_only=True)
class PassabilityParams:
    """Evidence rules.

    Attributes
    ----------
    stretch_m : float
        Length of the pieces the prior centrelines are cut into.
    stagger : bool
        Also judge a second layer of pieces offset by half a piece (a blockage astride two
        pieces is then well inside one); reports and GeoJSON show the first layer, each piece
        blocked when it or a staggered piece over it is blocked.
    max_shift_m : float
        Search radius of the per-frame registration of the prior network to the frame.
    view_logit_clip : float
        One view's log-odds are clipped to +-this (views are not independent).
    block_logodds, pass_logodds : float
        Fused log-odds beyond which a stretch is blocked / passable.
    min_frames : int
        Views needed before a stretch can be passable.
    min_block_votes : int
        Views that must each call a stretch blocked (p >= ``vote_p``) for a blocked verdict.
    vote_p : float
        A view votes "blocked" at p >= vote_p and "passable" at p <= 1 - vote_p.
    min_vote_share : float
        The verdict's votes must be at least this share of the views.
    occluded_green_frac : float
        A view in which more than this share of the road's core is vegetation (a canopy over
        the road, or fallen trees: from above the two often look alike) cannot vote passable: it
        counts as a view, adds no passable evidence and may still vote blocked ...
    occluded_pass_p : float
        ... unless the classifier is sure (P(blocked) <= this) that it sees a canopy over an
        open road (round crowns with their lit side, no trunk across, the road's colour between
        them): such a view counts as any other. Held-out worlds: 35 of 51 canopy stretches
        resolved, no blockage more crossable (docs/passability.md).
    shadow_frac : float
        A view in which more than this share of the road's core lies in deep shadow never votes
        blocked (a shadow is not an obstruction) and adds passable evidence at half weight only
        when the classifier is confident: a stretch seen only in doubtful shadow stays unknown.
    bridge_min_frames : int
        A single unknown piece between two passable pieces of its road becomes passable when at
        least this many frames (not in deep shadow) saw it, none voted blocked and the fused
        evidence leans passable (0: never) ...
    bridge_max_p : float
        ... and no view of it reached this P(blocked) (a fallen tree in shadow may lean blocked
        in a view or two without ever voting).
    shaded_green_frac : float
        ... and none at all when, in that shadow, more than this share of the core is vegetation
        (a forest road: fallen trees there look like the forest floor under the canopy).
    blank_L_std, blank_grad : float
        A view whose road core is flat (lightness std below ``blank_L_std`` and mean gradient below
        ``blank_grad``: no texture, not even sensor noise) shows no imagery there (outside the
        rendered world, a blown-out or blank patch): it is no evidence and does not count as a view.
        The model called such views passable (P 0.01) and a demo rover drove where no frame had
        shown a road.
    consensus_views, consensus_p, consensus_max_p : int, float, float
        A stretch seen only in shadow or under a canopy is still passable when at least
        ``consensus_views`` such views each put P(blocked) <= ``consensus_p``, no view of it at
        all reached ``consensus_max_p`` and none voted blocked: one doubtful view is no evidence,
        a unanimous series of sure ones is (0 views: never).
    strong_pass_logodds, strong_pass_votes, strong_vote_ratio : float, int, float
        A stretch whose fused evidence is strongly passable (log-odds below ``-strong_pass_logodds``)
        is passable without the vote share when at least ``strong_pass_votes`` views called it
        passable and ``strong_vote_ratio`` times more than called it blocked (0: never). Parked cars
        on a clear road draw a few blocked votes and many unsure views (P 0.3-0.7) that keep the
        passable votes under half: demo worlds had single such stretches cutting the only route
        (16 views, log-odds -6.2, 5 passable votes against 3). On 14 demo worlds replayed with and
        without it: 3 truly passable stretches more resolved, no blocked one changed.
    hidden_veto : bool
        A stretch that any view showed as dark vegetation on the road (``hidden``: deep shadow over
        green) with P(blocked) >= ``vote_p`` is never passable by the vote rules: such views cast
        no vote (a canopy's shadow is no obstruction), but a fallen tree's crown lying on a dirt
        track is dark and green too, and a demo rover drove through one that three lit views of
        its round crown had called passable (seed 3702). Replayed on 15 demo worlds: those two
        stretches unknown, one truly passable stretch less resolved.
    hidden_outvote : float
        ... unless at least this many times more views called it passable than there were such
        hidden views (0: never): one misplaced frame put the trees beside a clear road on it
        (P 0.79) against nineteen sharp passable views, and the piece cut the only route (seed
        6011). The most among truly blocked pieces of 147 replayed demo worlds: 4 against 1
        (seed 3702's crown).
    pass_block_ratio : float
        A passable verdict (by any vote rule but the shadow consensus) needs at least this many
        times more passable votes than blocked ones (0: no such check). The vote share alone let a
        fallen tree's crown on a dirt track through with two views calling it blocked and two
        passable (log-odds -1.8), and a demo rover drove through it (seed 3702, again). Replayed on
        81 demo worlds: that stretch unknown, 5 truly passable stretches less resolved.
    bridge_sure_p : float
        A single unknown piece between two passable pieces of its road is also passable, lit or in
        shadow, when at least ``bridge_min_frames`` frames saw it and no view at all put P(blocked)
        at this or more (0: never): a short stretch of canopy shade on a clear road. On 81 replayed
        demo worlds the lone pieces so seen were all truly passable; the fallen trees in shadow
        among the lone pieces had a view at P 0.6 or more.
    hidden_overlap_veto : bool
        A first-layer piece is not passable while a staggered piece over it had a hidden view the
        model called blocked (``hidden_veto`` across the layers: a fallen tree's dark middle).
    bridge_cover_frames, bridge_cover_max_p : int, float
        A single unknown piece between two passable pieces of its road is also passable when both
        staggered pieces over it (each holding one of its halves) are passable, at least
        ``bridge_cover_frames`` frames saw it, no view of it, lit or in shadow, reached
        ``bridge_cover_max_p``, none of it or of them was a hidden view called blocked, and the
        fused evidence leans passable (0 frames: never). A blockage in the piece lies in one of its
        halves; one piece each cut the only route of three sweep worlds: grey driveways touching a
        track (one view of fourteen at P 0.69, seed 5407), a track under tree crowns (twenty views
        at P 0.03-0.16, seed 5206), a junction in tree shadow (P 0.01-0.75, seed 5501).
    """

    stretch_m: float = 8.0
    stagger: bool = True
    max_shift_m: float = 2.5
    view_logit_clip: float = 2.5
    block_logodds: float = 3.0
    pass_logodds: float = 1.5
    min_frames: int = 1
    min_block_votes: int = 2
    vote_p: float = 0.75
    min_vote_share: float = 0.5
    occluded_green_frac: float = 0.9
    occluded_pass_p: float = 0.05
    shadow_frac: float = 0.6
    shaded_green_frac: float = 0.4
    bridge_min_frames: int = 3
    bridge_max_p: float = 0.5
    blank_L_std: float = 2.0
    blank_grad: float = 8.0
    consensus_views: int = 4
    consensus_p: float = 0.02
    consensus_max_p: float = 0.3
    strong_pass_logodds: float = 4.0
    strong_pass_votes: int = 3
    strong_vote_ratio: float = 1.5
    hidden_veto: bool = True
    pass_block_ratio: float = 1.5
    bridge_sure_p: float = 0.15
    hidden_overlap_veto: bool = True
    bridge_cover_frames: int = 6
    bridge_cover_max_p: float = 0.75
    hidden_outvote: float = 10.0


@dataclasses.dataclass(frozen=True)
class StretchState:
    """The verdict on one stretch."""

    id: int
    road: int
    state: str
    confidence: float
    frames: int
    p_blocked: float


class PassabilityMap:
    """Evidence per prior stretch, fused over frames.

    Parameters
    ----------
    lines_px : sequence of (xy (N, 2), width_m)
        Prior centrelines in global mosaic pixels.
    res_m_px : float
        Metres per global pixel.
    params : PassabilityParams
    model : RoadModel or ModelEnsemble, optional
        Stretch classifier; default the packaged ensemble. ``False``: collect features only
        (training), every stretch stays unknown.
    """

    def __init__(self, lines_px: Sequence[tuple[npt.ArrayLike, float]], res_m_px: float,
                 params: PassabilityParams | None = None, *, model: RoadModel | ModelEnsemble | None | bool = None):
        self.params = params or PassabilityParams()
        self.res_m_px = float(res_m_px)
        #: The prior centrelines (global px) the stretches were cut from, by ``Stretch.road``.
        self.lines: list[npt.NDArray[np.float64]] = [np.asarray(xy, float).reshape(-1, 2) for xy, _ in lines_px]
        self.stretches: list[Stretch] = cut_stretches(lines_px, self.res_m_px, length_m=self.params.stretch_m,
                                                      stagger=self.params.stagger)
        self._overlaps = _layer_overlaps(self.stretches)
        self._neighbours = _layer0_neighbours(self.stretches)
        self.grid = StretchGrid(self.stretches, self.res_m_px)
        self.model: RoadModel | ModelEnsemble | None = (
            None if model is False else (model or _default_model()))  # type: ignore[assignment]
        n = len(self.stretches)
        self.logodds = np.zeros(n)
        self.frames = np.zeros(n, np.int64)
        self.block_votes = np.zeros(n, np.int64)
        self.pass_votes = np.zeros(n, np.int64)
        self.shaded = np.zeros(n, np.int64)  # views with the core in deep shadow (no evidence)
        self.sure_hidden = np.zeros(n, np.int64)  # shaded or canopy views with P(blocked) <= consensus_p
        self.p_max = np.zeros(n)  # the highest P(blocked) of any view
        self.hidden_block = np.zeros(n, np.int64)  # views of dark vegetation on the road that look blocked
        self.last_evidence: FrameEvidence | None = None
        #: Operator verdicts (stretch id -> 1/-1/0) that win over the evidence.
        self.overrides: dict[int, int] = {}
        #: Running estimate of the prior network's offset from the imaged roads (global px).
        self.shift_px: tuple[float, float] = (0.0, 0.0)
        self.version = 0
        self._centres: npt.NDArray[np.float64] | None = None  # stretch centres (global px), on first use

    def __len__(self) -> int:
        return len(self.stretches)

    def copy(self) -> PassabilityMap:
        """The map's evidence and verdicts now, in a copy that later frames do not change (its
        stretches, lines and model are shared: they are fixed)."""
        import copy

        out = copy.copy(self)
        for name, value in vars(self).items():
            if isinstance(value, np.ndarray):
                setattr(out, name, value.copy())
        out.overrides = dict(self.overrides)
        return out

    #: An unknown stretch seen by this many frames is not worth keeping a redundant frame for.
    WANTS_VIEWS_BELOW = 8

    def wants_views(self, cx_px: float, cy_px: float, half_px: float) -> bool:
        """Whether any unknown stretch seen by fewer than :attr:`WANTS_VIEWS_BELOW` frames lies
        well inside the square of half side ``half_px`` around (cx, cy) (global px)."""
        if not self.stretches:
            return False
        if self._centres is None:
            self._centres = np.array([s.pts_px.mean(0) for s in self.stretches])
        inner = 0.8 * half_px
        near = (np.abs(self._centres[:, 0] - cx_px) <= inner) & (np.abs(self._centres[:, 1] - cy_px) <= inner)
        if not near.any():
            return False
        idx = np.flatnonzero(near & (self.frames < self.WANTS_VIEWS_BELOW))
        return bool(idx.size) and bool((self.state_codes()[idx] == 0).any())

    def add_frame(self, image_bgr: npt.NDArray[np.uint8], prob: npt.NDArray[np.float32] | None,
                  h_g2i: npt.ArrayLike) -> FrameEvidence:
        """Measure and fuse one frame (``h_g2i``: global px -> frame px)."""
        if prob is None:
            raise ValueError("passability needs the road detector's per-pixel probability (default detector)")
        ev = frame_features(image_bgr, prob, h_g2i, self.grid, max_shift_m=self.params.max_shift_m,
                            shift0_px=self.shift_px)
        self.last_evidence = ev
        if len(ev.ids) >= 3:  # the prior's offset drifts slowly (GPS of the mosaic's origin, drift)
            lim = 2.0 * self.params.max_shift_m / self.res_m_px  # never wander onto a parallel road
            self.shift_px = tuple(float(np.clip(0.7 * a + 0.3 * b, -lim, lim)) for a, b in zip(self.shift_px, ev.shift_px))
        if self.model is not None and len(ev.ids):
            self._fuse(ev, self.view_probability(ev.features))
        return ev

    def view_probability(self, features: npt.NDArray[np.float32]) -> npt.NDArray[np.float64]:
        """P(blocked) of each view from its features."""
        if self.model is None:
            return np.full(len(features), 0.5)
        cols = [FEATURE_NAMES.index(n) for n in self.model.feature_names]
        z = self.model.logits(np.ascontiguousarray(np.asarray(features, np.float32)[:, cols]))
        return 1.0 / (1.0 + np.exp(-np.clip(z.astype(np.float64), -30, 30)))

    def _fuse(self, ev: FrameEvidence, p_block: npt.NDArray[np.float64]) -> None:
        p = self.params
        shown = ~((ev.features[:, _L_STD] < p.blank_L_std) & (ev.features[:, _GRAD] < p.blank_grad))
        if not shown.all():
            ev = dataclasses.replace(ev, ids=ev.ids[shown], features=ev.features[shown], quality=ev.quality[shown])
            p_block = p_block[shown]
        z = np.clip(np.log(np.clip(p_block, 1e-6, 1 - 1e-6) / np.clip(1 - p_block, 1e-6, 1)), -p.view_logit_clip,
                    p.view_logit_clip)
        occluded = (ev.features[:, _GREEN_FRAC] > p.occluded_green_frac) & (p_block > p.occluded_pass_p)
        shaded = ev.features[:, _SHADOW_FRAC] > p.shadow_frac
        z = np.where(occluded, np.maximum(z, 0.0), z)
        hidden = shaded & (ev.features[:, _GREEN_FRAC] > p.shaded_green_frac)  # dark vegetation on the road
        z = np.where(shaded, 0.5 * np.minimum(z, 0.0), z)  # in shadow: half-weight passable evidence only
        z = np.where(hidden, 0.0, z)
        np.add.at(self.logodds, ev.ids, z * ev.quality)
        np.add.at(self.frames, ev.ids, 1)
        np.add.at(self.shaded, ev.ids, shaded.astype(np.int64))
        np.add.at(self.sure_hidden, ev.ids, ((shaded | occluded | hidden) & (p_block <= p.consensus_p)).astype(np.int64))
        np.maximum.at(self.p_max, ev.ids, p_block)
        np.add.at(self.hidden_block, ev.ids, (hidden & (p_block >= p.vote_p)).astype(np.int64))
        np.add.at(self.block_votes, ev.ids, ((p_block >= p.vote_p) & ~shaded).astype(np.int64))
        np.add.at(self.pass_votes, ev.ids, ((p_block <= 1 - p.vote_p) & ~occluded & ~hidden).astype(np.int64))
        self.version += 1

    # -- verdicts -------------------------------------------------------------------------
    def state_codes(self) -> npt.NDArray[np.int8]:
        """Per stretch: 1 passable, -1 blocked, 0 unknown."""
        p = self.params
        n = np.maximum(self.frames, 1)
        blocked = ((self.logodds > p.block_logodds) & (self.block_votes >= p.min_block_votes)
                   & (self.block_votes >= p.min_vote_share * n))
        passable = ((self.logodds < -p.pass_logodds) & (self.frames >= p.min_frames)
                    & (self.pass_votes >= p.min_vote_share * n) & ~blocked)
        if p.strong_pass_logodds > 0:
            passable |= ((self.logodds < -p.strong_pass_logodds) & (self.pass_votes >= p.strong_pass_votes)
                         & (self.pass_votes > p.strong_vote_ratio * self.block_votes) & ~blocked)
        if p.hidden_veto:
            outvoted = (p.hidden_outvote > 0) & (self.pass_votes >= p.hidden_outvote * self.hidden_block)
            passable &= (self.hidden_block == 0) | outvoted
        if p.pass_block_ratio > 0:
            passable &= self.pass_votes >= p.pass_block_ratio * self.block_votes
        if p.consensus_views:
            passable |= ((self.sure_hidden >= p.consensus_views) & (self.p_max < p.consensus_max_p)
                         & (self.block_votes == 0) & ~blocked)
        codes = np.where(blocked, -1, np.where(passable, 1, 0)).astype(np.int8)
        if p.bridge_min_frames:
            codes = self._bridge(codes)
        if p.hidden_overlap_veto:
            codes = self._hidden_overlap_veto(codes)
        for i, c in self.overrides.items():
            codes[i] = c
        return codes

    def _hidden_overlap_veto(self, codes: npt.NDArray[np.int8]) -> npt.NDArray[np.int8]:
        """A first-layer piece is not passable while a staggered piece over it had a hidden view (dark
        vegetation on the road, which casts no vote) that the model called blocked: the middle of a
        fallen tree in shade. The pieces either side of it had lit views of the road and were
        passable, and a demo rover drove through it (seed 5004); the piece over the tree's middle
        had four hidden views, each at P(blocked) 1.0 (``hidden_veto`` for the piece itself)."""
        out = codes.copy()
        for i, js in self._overlaps.items():
            if codes[i] == 1 and any(self.hidden_block[j] > 0 for j in js):
                out[i] = 0
        return out

    def _bridge(self, codes: npt.NDArray[np.int8]) -> npt.NDArray[np.int8]:
        """A single unknown piece between two passable pieces of its road, seen by enough frames and
        never called blocked by any of them, is passable (a car or a patch of shade on a clear road)."""
        out = codes.copy()
        need, sure = self.params.bridge_min_frames, self.params.bridge_sure_p
        for i, (a, b) in self._neighbours.items():
            if not (codes[i] == 0 and codes[a] == 1 and codes[b] == 1 and self.block_votes[i] == 0):
                continue
            lit = (self.frames[i] - self.shaded[i] >= need and self.logodds[i] <= 0
                   and self.p_max[i] < self.params.bridge_max_p)
            if lit or (self.frames[i] >= need and self.p_max[i] < sure) or self._covered(codes, i):
                out[i] = 1
        return out

    def _covered(self, codes: npt.NDArray[np.int8], i: int) -> bool:
        """Both staggered pieces over first-layer piece ``i`` are passable and its own views lean
        passable, none of them sure of a blockage (``bridge_cover_frames``, ``bridge_cover_max_p``).
        A half with a hidden view called blocked is left to :meth:`_hidden_overlap_veto`, which
        runs after the bridge."""
        p, js = self.params, self._overlaps.get(i, [])
        return bool(p.bridge_cover_frames and len(js) == 2 and all(codes[j] == 1 for j in js)
                    and self.frames[i] >= p.bridge_cover_frames and self.p_max[i] < p.bridge_cover_max_p
                    and self.logodds[i] <= 0 and self.hidden_block[i] == 0)

    def set_override(self, stretch_id: int, state: str | None) -> None:
        """An operator's verdict on a (first-layer) stretch: "passable", "blocked", "unknown", or
        ``None`` to go back to the evidence. "passable" and "unknown" also clear a blocked verdict
        of the staggered pieces over it (which would otherwise still report it blocked).

        Raises
        ------
        KeyError
            No first-layer stretch with that id.
        ValueError
            Unknown state.
        """
        codes = {PASSABLE: 1, BLOCKED: -1, UNKNOWN: 0}
        if state is not None and state not in codes:
            raise ValueError(f"state must be one of {sorted(codes)} or None, got {state!r}")
        if stretch_id not in self._overlaps:
            raise KeyError(f"no road stretch {stretch_id}")
        for i in [stretch_id, *self._overlaps[stretch_id]]:
            if state is None:
                self.overrides.pop(i, None)
            elif i == stretch_id:
                self.overrides[i] = codes[state]
            elif state != BLOCKED:  # a staggered piece over it only blocks: passable/unknown clear it
                self.overrides[i] = 0
        self.version += 1

    def reported_codes(self) -> npt.NDArray[np.int8]:
        """The first layer's verdicts (1/-1/0), a piece blocked when a staggered piece over it is."""
        codes = self.state_codes()
        out = codes.copy()
        for i, js in self._overlaps.items():
            if any(codes[j] == -1 for j in js):
                out[i] = -1
        layer0 = np.array([s.layer == 0 for s in self.stretches], bool)
        return out[layer0] if len(out) else out

    def _layer0(self) -> list[Stretch]:
        return [s for s in self.stretches if s.layer == 0]

    def states(self) -> list[StretchState]:
        """The verdict on every first-layer stretch (see :meth:`reported_codes`)."""
        codes = self.reported_codes()
        names = {1: PASSABLE, -1: BLOCKED, 0: UNKNOWN}
        idx = [s.id for s in self._layer0()]
        pb = 1.0 / (1.0 + np.exp(-self.logodds[idx]))
        out = []
        for s, c, lo, f, q in zip(self._layer0(), codes, self.logodds[idx], self.frames[idx], pb):
            conf = float(1.0 - np.exp(-abs(lo))) if f else 0.0
            out.append(StretchState(s.id, s.road, names[int(c)], round(conf, 3), int(f), round(float(q), 3)))
        return out

    def counts(self) -> dict[str, int]:
        """How many (first-layer) stretches are passable / blocked / unknown (``unseen``: no view)."""
        codes = self.reported_codes()
        frames = self.frames[[s.id for s in self._layer0()]]
        return {PASSABLE: int((codes == 1).sum()), BLOCKED: int((codes == -1).sum()),
                UNKNOWN: int((codes == 0).sum()), "unseen": int((frames == 0).sum())}

    def km(self) -> dict[str, float]:
        """Kilometres of prior road per state."""
        codes = self.reported_codes()
        lengths = np.array([s.length_m for s in self._layer0()])
        return {name: round(float(lengths[codes == c].sum()) / 1000.0, 3)
                for name, c in ((PASSABLE, 1), (BLOCKED, -1), (UNKNOWN, 0))}

    def geojson_features(self, px_to_lonlat: Callable[[Any, Any], tuple[Any, Any]]) -> list[dict[str, Any]]:
        """One GeoJSON LineString per stretch with ``state``, ``confidence``, ``frames``, ``road``.

        ``px_to_lonlat(x, y)`` maps global pixels to (lon, lat) arrays.
        """
        feats = []
        for s, st in zip(self._layer0(), self.states()):
            lon, lat = px_to_lonlat(s.pts_px[:, 0], s.pts_px[:, 1])
            coords = [[round(float(a), 8), round(float(b), 8)] for a, b in zip(np.atleast_1d(lon), np.atleast_1d(lat))]
            feats.append({"type": "Feature", "geometry": {"type": "LineString", "coordinates": coords},
                          "properties": {"kind": "stretch", "stretch": s.id, "road": s.road, "seq": s.seq,
                                         "state": st.state, "confidence": st.confidence, "frames": st.frames,
                                         "p_blocked": st.p_blocked, "width_m": s.width_m,
                                         "source": "operator" if s.id in self.overrides else "evidence",
                                         "length_m": round(s.length_m, 2)}})
        return feats


def _layer0_neighbours(stretches: Sequence[Stretch]) -> dict[int, tuple[int, int]]:
    """First-layer stretch id -> (previous, next) first-layer stretch of the same road, where both exist."""
    by_key = {(s.road, s.seq): s.id for s in stretches if s.layer == 0}
    out = {}
    for s in stretches:
        if s.layer == 0 and (s.road, s.seq - 1) in by_key and (s.road, s.seq + 1) in by_key:
            out[s.id] = (by_key[(s.road, s.seq - 1)], by_key[(s.road, s.seq + 1)])
    return out


def _layer_overlaps(stretches: Sequence[Stretch]) -> dict[int, list[int]]:
    """First-layer stretch id -> the staggered stretches over it (same road, seq k - 1 and k)."""
    by_key = {(s.road, s.seq): s.id for s in stretches if s.layer == 1}
    return {s.id: [by_key[k] for k in ((s.road, s.seq - 1), (s.road, s.seq)) if k in by_key]
            for s in stretches if s.layer == 0}


def feature_index(name: str) -> int:
    """Column of a feature in :data:`gcs.roads.stretches.FEATURE_NAMES`."""
    return FEATURE_NAMES.index(name)
