"""Fusion rules for the hard cases of demo worlds: the covered bridge (a lone undecided piece whose
two staggered halves are both passable) and the hidden veto outvoted by many clear views."""

from __future__ import annotations

import dataclasses

import numpy as np

from gcs.roads.passability import PASSABLE, UNKNOWN, PassabilityMap, PassabilityParams
from gcs.roads.stretches import FEATURE_NAMES, FrameEvidence

RES = 0.1  # m per global pixel


def _map(**params) -> PassabilityMap:
    lines = [(np.array([[20.0, 100.0], [420.0, 100.0]]), 6.0)]  # 40 m: five 8 m pieces, four staggered
    return PassabilityMap(lines, RES, dataclasses.replace(PassabilityParams(), **params), model=False)


def _staggered(pm: PassabilityMap, seq: int) -> int:
    return next(s.id for s in pm.stretches if s.layer == 1 and s.seq == seq)


def _view(pm: PassabilityMap, p_mid: float, p_halves: tuple[float, float], shaded: bool, green: float) -> None:
    """One frame: pieces 0, 1, 3, 4 clear, piece 2 at ``p_mid``, the staggered pieces over piece 2
    (seq 1 and 2, each holding one of its halves) at ``p_halves``."""
    ids = np.array([0, 1, 2, 3, 4, _staggered(pm, 1), _staggered(pm, 2)])
    feats = np.zeros((len(ids), len(FEATURE_NAMES)), np.float32)
    feats[:, FEATURE_NAMES.index("L_std")] = 12.0  # imagery: texture and sensor noise
    feats[:, FEATURE_NAMES.index("grad_mean")] = 20.0
    if shaded:
        feats[2, FEATURE_NAMES.index("shadow_frac")] = 0.9  # deep shade: no vote
        feats[2, FEATURE_NAMES.index("green_px_frac")] = green
    p = np.array([0.02, 0.02, p_mid, 0.02, 0.02, *p_halves])
    pm._fuse(FrameEvidence(ids, feats, np.ones(len(ids))), p)


def _mid(p_mids, halves=(0.02, 0.02), shaded=False, green=0.5, **params) -> str:
    pm = _map(**params)
    for p in p_mids:
        _view(pm, p, halves, shaded, green)
    return pm.states()[2].state


LIT = [0.45, 0.69, 0.4, 0.45, 0.5, 0.4]  # one view leans blocked (a driveway's paving), none votes
SHADE = [0.05, 0.1, 0.2, 0.08, 0.05, 0.06]  # under tree crowns: sure, but one view above bridge_sure_p


def test_a_lone_lit_piece_under_two_passable_halves_is_passable_despite_one_doubtful_view() -> None:
    assert _mid(LIT) == PASSABLE
    assert _mid(LIT, bridge_cover_frames=0) == UNKNOWN  # the older bridge alone: one view over 0.5
    assert _mid(LIT[:5]) == UNKNOWN  # five frames are too few
    assert _mid(LIT, halves=(0.02, 0.45)) == UNKNOWN  # one half undecided
    assert _mid(LIT[:-1] + [0.8]) == UNKNOWN  # one view voted blocked
    assert _mid([0.69, 0.69, 0.6, 0.6, 0.5, 0.5]) == UNKNOWN  # the evidence leans blocked


def test_a_lone_shaded_piece_under_two_passable_halves_is_passable_only_when_no_view_is_sure_of_a_blockage() -> None:
    assert _mid(SHADE, shaded=True) == PASSABLE
    assert _mid(SHADE, shaded=True, bridge_cover_frames=0) == UNKNOWN  # the older bridge: one view at 0.2
    # in shade a view casts no vote and its blocked evidence is dropped: a sure one still stops it,
    # over bare ground (under a canopy's green it is a hidden view called blocked: the veto's case)
    bare = [0.3, 0.4, 0.35, 0.3, 0.4]  # unsure views in the shade of a building: no votes
    assert _mid(bare + [0.6], shaded=True, green=0.0) == PASSABLE
    assert _mid(bare + [0.6], shaded=True, green=0.0, bridge_cover_frames=0) == UNKNOWN
    assert _mid(bare + [0.9], shaded=True, green=0.0) == UNKNOWN
    assert _mid(bare + [0.9], shaded=True, green=0.0, bridge_cover_max_p=1.0) == PASSABLE
    assert _mid(SHADE[:-1] + [0.9], shaded=True, bridge_cover_max_p=1.0) == UNKNOWN
    assert _mid(SHADE, halves=(0.02, 0.45), shaded=True) == UNKNOWN


def _hidden_then_clear(p_hidden: float, clear_views: int, **params) -> str:
    """One view of piece 2 as dark vegetation (``hidden``: deep shadow over green) at ``p_hidden``,
    then ``clear_views`` lit views of it at P 0.01."""
    pm = _map(**params)
    ids = np.array([2])
    feats = np.zeros((1, len(FEATURE_NAMES)), np.float32)
    feats[:, FEATURE_NAMES.index("L_std")] = 12.0
    feats[:, FEATURE_NAMES.index("grad_mean")] = 20.0
    hidden = feats.copy()
    hidden[0, FEATURE_NAMES.index("shadow_frac")] = 0.9
    hidden[0, FEATURE_NAMES.index("green_px_frac")] = 0.7
    pm._fuse(FrameEvidence(ids, hidden, np.ones(1)), np.array([p_hidden]))
    for _ in range(clear_views):
        pm._fuse(FrameEvidence(ids, feats, np.ones(1)), np.array([0.01]))
    return pm.states()[2].state


def test_a_hidden_view_called_blocked_is_outvoted_only_by_many_clear_views() -> None:
    """A misplaced frame showed the trees beside a clear road on it (P 0.79, hidden) and nineteen
    sharp views showed the road clear (seed 6011); a fallen tree's crown on a dirt track had one
    such view against four clear ones (seed 3702)."""
    assert PassabilityParams().hidden_outvote == 10
    assert _hidden_then_clear(0.79, 4) == UNKNOWN  # the crown on the track: vetoed
    assert _hidden_then_clear(0.79, 9) == UNKNOWN
    assert _hidden_then_clear(0.79, 10) == PASSABLE
    assert _hidden_then_clear(0.79, 19, hidden_outvote=0.0) == UNKNOWN  # never outvoted
    assert _hidden_then_clear(0.3, 4) == PASSABLE  # a hidden view the model calls clear vetoes nothing
