"""Passability of prior stretches: geometry, per-frame features, fusion rules, routing layers."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from gcs.roads.passability import BLOCKED, PASSABLE, UNKNOWN, PassabilityMap, PassabilityParams
from gcs.roads.routable import routing_layers
from gcs.roads.stretches import (
    FEATURE_NAMES,
    FrameEvidence,
    StretchGrid,
    cut_stretches,
    frame_features,
)

RES = 0.1  # m per global pixel


def _straight(length_m: float = 40.0, y: float = 100.0, x0: float = 20.0) -> list[tuple[np.ndarray, float]]:
    return [(np.array([[x0, y], [x0 + length_m / RES, y]]), 6.0)]


def test_cut_stretches_pieces_cover_the_line() -> None:
    st = cut_stretches(_straight(41.0), RES, length_m=8.0)
    assert len(st) == 5
    assert sum(s.length_m for s in st) == pytest.approx(41.0)
    assert all(7.0 < s.length_m < 9.0 for s in st)
    # consecutive pieces share their end points
    for a, b in zip(st, st[1:]):
        assert np.allclose(a.pts_px[-1], b.pts_px[0])
    assert cut_stretches([(np.array([[0.0, 0.0]]), 5.0)], RES) == []


def test_stretch_grids_sample_each_centreline_on_its_own() -> None:
    """Every stretch's grid: ALONG points evenly along its own centreline, each with the core
    (within 0.8 of its half width) and the verges 1 and 2 m past its edges on the normal. Two
    roads of other lengths, widths and directions, the second bent, so that one stretch's samples
    cannot be taken from its neighbour's line."""
    import shapely

    from gcs.roads.stretches import ACROSS, ALONG, CORE_ACROSS

    lines = [(np.array([[0.0, 0.0], [300.0, 0.0]]), 6.0), (np.array([[500.0, 0.0], [500.0, 50.0], [550.0, 50.0]]), 4.0)]
    st = cut_stretches(lines, RES, length_m=10.0)
    grid = StretchGrid(st, RES)
    assert grid.grid.shape == (len(st), ALONG, ACROSS, 2)
    for i, s in enumerate(st):
        g = grid.grid[i]
        half = s.width_m / 2 / RES
        offs = np.concatenate([[-half - 20.0, -half - 10.0], np.linspace(-0.8, 0.8, CORE_ACROSS) * half,
                               [half + 10.0, half + 20.0]])
        centre = g[:, ACROSS // 2]
        # the centre samples lie on the stretch's own centreline, evenly spaced along it
        line = shapely.LineString(s.pts_px)
        assert max(line.distance(shapely.Point(p)) for p in centre) < 1e-6
        # ... at (k + 0.5) / ALONG of its length
        assert np.allclose([line.project(shapely.Point(p)) for p in centre],
                           (np.arange(ALONG) + 0.5) / ALONG * line.length, atol=1e-6)
        # across: the offsets on the normal, both sides (normal to the piece the sample lies on)
        across = np.hypot(*(g - centre[:, None]).transpose(2, 0, 1))
        if len(s.pts_px) == 2:  # a straight piece (the bent one's normals turn at its vertex)
            assert np.allclose(across, np.abs(offs)[None, :], atol=1e-6)
            normal = np.array([-(s.pts_px[1, 1] - s.pts_px[0, 1]), s.pts_px[1, 0] - s.pts_px[0, 0]])
            assert np.allclose((g - centre[:, None]) @ normal / np.hypot(*normal), offs[None, :], atol=1e-6)
    assert np.allclose(grid.centre, grid.grid[:, ALONG // 2, ACROSS // 2])


def _scene(block: bool) -> tuple[np.ndarray, np.ndarray]:
    """A grey asphalt road (6 m) across green grass; optionally a fallen tree across it (x 200-260 px)."""
    img = np.zeros((200, 500, 3), np.uint8)
    img[:] = (60, 140, 70)  # BGR grass
    img[70:130, :] = (95, 100, 105)
    prob = np.zeros((200, 500), np.float32)
    prob[70:130, :] = 0.9
    if block:
        rng = np.random.default_rng(0)
        for _ in range(40):
            c = (int(rng.uniform(205, 255)), int(rng.uniform(55, 145)))
            cv2.circle(img, c, int(rng.uniform(8, 16)), (40, int(rng.uniform(70, 95)), 45), -1)
        prob[:, 200:260] = 0.1
    return img, prob


def test_frame_features_see_an_obstruction() -> None:
    grid = StretchGrid(cut_stretches(_straight(40.0), RES), RES)
    h_g2i = np.eye(3)
    clear = frame_features(*_scene(False), h_g2i, grid, max_shift_m=0)
    blocked = frame_features(*_scene(True), h_g2i, grid, max_shift_m=0)
    assert list(clear.ids) == list(blocked.ids) == list(range(len(grid)))
    i = FEATURE_NAMES.index
    # the stretch under the tree (centre x = 230 px, i.e. the 3rd 8 m piece from x = 20 px)
    k = int(np.argmin([abs(s.centre_px[0] - 230) for s in grid.stretches]))
    assert blocked.features[k, i("p_obstructed_run")] > 0.5 > clear.features[k, i("p_obstructed_run")]
    assert blocked.features[k, i("p_mean")] < clear.features[k, i("p_mean")] - 0.3
    assert blocked.features[k, i("green_mean")] > clear.features[k, i("green_mean")] + 5
    # a stretch not fully inside the frame is not measured
    grid2 = StretchGrid(cut_stretches(_straight(60.0, x0=-100.0), RES), RES)
    ev = frame_features(*_scene(False), h_g2i, grid2, max_shift_m=0)
    assert all(grid2.stretches[j].pts_px[:, 0].min() >= 0 for j in ev.ids)


def test_lane_features_tell_a_parked_car_from_an_obstruction_across_the_road() -> None:
    """A car parked at the kerb fills part of the width and leaves a lane free along the whole
    stretch; debris fills whole rows across the road."""
    grid = StretchGrid(cut_stretches(_straight(40.0), RES), RES)
    k = int(np.argmin([abs(s.centre_px[0] - 240) for s in grid.stretches]))
    car, _ = _scene(False)
    car[72:90, 220:265] = (235, 235, 235)  # a white car, 1.8 m by 4.5 m, at the kerb of the 6 m road
    debris, _ = _scene(False)
    debris[70:130, 225:255] = (60, 95, 135)  # brown rubble, 3 m along, across the whole width
    prob = np.zeros((200, 500), np.float32)
    prob[70:130, :] = 0.9
    i = FEATURE_NAMES.index
    f_car = frame_features(car, prob, np.eye(3), grid, max_shift_m=0).features[k]
    f_deb = frame_features(debris, prob, np.eye(3), grid, max_shift_m=0).features[k]
    f_clear = frame_features(_scene(False)[0], prob, np.eye(3), grid, max_shift_m=0).features[k]
    assert f_clear[i("anom_frac")] == 0.0 and f_clear[i("free_lane_frac")] == 1.0
    assert f_car[i("anom_frac")] > 0.05 and f_deb[i("anom_frac")] > 0.05  # both are something on the road
    assert f_car[i("free_lane_frac")] >= 0.5 > f_deb[i("free_lane_frac")]
    assert f_deb[i("anom_full_run")] > 0.2 and f_car[i("anom_full_run")] == 0.0
    assert f_car[i("anom_row_max")] < 0.6 < f_deb[i("anom_row_max")]
    assert f_clear[i("road_vis_frac")] == 1.0 > f_car[i("road_vis_frac")]
    assert f_deb[i("road_vis_row_min")] == 0.0 < f_car[i("road_vis_row_min")]


def test_shaded_anomaly_features_compare_a_shaded_road_with_its_own_shade() -> None:
    """Tree shadow makes asphalt darker and bluer: against the sunlit colour the shaded part of the
    road reads as something on it (``anom_``), against the road's own shade it does not (``sanom_``);
    a fallen tree in that shade still does."""
    grid = StretchGrid(cut_stretches(_straight(40.0), RES), RES)
    shaded = [k for k, s in enumerate(grid.stretches) if s.centre_px[0] < 180]
    lit = [k for k, s in enumerate(grid.stretches) if s.centre_px[0] > 260]
    assert shaded and lit
    img, prob = _scene(False)
    img[70:130, :200] = (80, 58, 50)  # BGR: the road in shade, 18 m of its 40
    tree = img.copy()
    tree[70:130, 100:130] = (40, 80, 45)  # a dark green trunk and crown across the shaded road
    i = FEATURE_NAMES.index
    f = frame_features(img, prob, np.eye(3), grid, max_shift_m=0).features
    f_tree = frame_features(tree, prob, np.eye(3), grid, max_shift_m=0).features
    assert all(f[k, i("anom_frac")] > 0.9 for k in shaded)  # the shade differs from the sunlit colour
    assert all(f[k, i("sanom_frac")] == 0.0 for k in shaded + lit)
    hit = [k for k in shaded if grid.stretches[k].pts_px[0][0] <= 115 <= grid.stretches[k].pts_px[-1][0]]
    assert hit and f_tree[hit[0], i("sanom_frac")] > 0.2 and f_tree[hit[0], i("sanom_full_run")] > 0.2
    assert f_tree[hit[0], i("sanom_free_lane_frac")] == 0.0 < f[hit[0], i("sanom_free_lane_frac")]


def test_registration_shift_finds_the_road() -> None:
    lines = _straight(40.0, y=85.0)  # prior 1.5 m north of the road centre (y = 100)
    grid = StretchGrid(cut_stretches(lines, RES), RES)
    img, _ = _scene(False)
    rows = np.arange(200, dtype=np.float32)[:, None]
    prob = np.repeat(np.clip(0.95 - np.abs(rows - 100) / 60.0, 0, 1), 500, axis=1)  # most road-like at the centre
    ev = frame_features(img, prob, np.eye(3), grid, max_shift_m=2.5)
    assert ev.shift_px[1] == pytest.approx(15.0, abs=5.0) and abs(ev.shift_px[0]) <= 5.0
    # a prior already on the road centre is not moved
    on = frame_features(img, prob, np.eye(3), StretchGrid(cut_stretches(_straight(40.0), RES), RES), max_shift_m=2.5)
    assert on.shift_px == (0.0, 0.0)


def _evidence(ids, p_block, quality=1.0):
    ids = np.asarray(ids)
    feats = np.zeros((len(ids), len(FEATURE_NAMES)), np.float32)
    feats[:, FEATURE_NAMES.index("L_std")] = 12.0  # imagery: texture and sensor noise
    feats[:, FEATURE_NAMES.index("grad_mean")] = 20.0
    return FrameEvidence(ids, feats, np.full(len(ids), quality)), np.asarray(p_block, float)


def test_a_view_of_flat_blank_pixels_is_no_evidence() -> None:
    """Outside the imaged world (or a blown-out patch) the core is flat: the model's P there means nothing."""
    pm = _map()
    ev, p = _evidence([0, 1], [0.01, 0.01])
    ev.features[0, FEATURE_NAMES.index("L_std")] = 1.0  # no texture, not even noise
    ev.features[0, FEATURE_NAMES.index("grad_mean")] = 5.0
    for _ in range(4):
        pm._fuse(ev, p)
    assert [s.state for s in pm.states()][:2] == [UNKNOWN, PASSABLE]
    assert pm.frames[0] == 0 and pm.frames[1] == 4


def _map(n_m: float = 40.0) -> PassabilityMap:
    return PassabilityMap(_straight(n_m), RES, PassabilityParams(), model=False)


def test_verdicts_need_evidence() -> None:
    pm = _map()
    assert {s.state for s in pm.states()} == {UNKNOWN}
    assert pm.counts()["unseen"] == len(pm.states()) == 5  # 40 m: five 8 m pieces (+ four staggered ones)
    assert len(pm) == 9
    # one view at the edge of its frame (low quality) is not enough for either verdict
    pm._fuse(*_evidence([0, 1], [0.02, 0.98], quality=0.5))
    assert [s.state for s in pm.states()][:2] == [UNKNOWN, UNKNOWN]
    # one sharp, confident view makes a stretch passable, never blocked (that needs two views)
    pm2 = _map()
    pm2._fuse(*_evidence([0, 1], [0.02, 0.98]))
    assert [s.state for s in pm2.states()][:2] == [PASSABLE, UNKNOWN]
    # three agreeing views
    for _ in range(2):
        pm._fuse(*_evidence([0, 1], [0.02, 0.98]))
    states = pm.states()
    assert (states[0].state, states[1].state) == (PASSABLE, BLOCKED)
    assert states[1].confidence > 0.9 and states[1].frames == 3


def test_blocked_needs_positive_votes_not_just_doubt() -> None:
    pm = _map()
    # many doubtful views (p = 0.7: leaning blocked, e.g. a road in deep shadow) never make it blocked
    for _ in range(10):
        pm._fuse(*_evidence([2], [0.7]))
    assert pm.states()[2].state == UNKNOWN
    # contradictory views stay unknown
    for p in (0.95, 0.05, 0.95, 0.05):
        pm._fuse(*_evidence([3], [p]))
    assert pm.states()[3].state == UNKNOWN


def test_routing_layers_follow_the_verdicts() -> None:
    lines = [(np.array([[20.0, 100.0], [420.0, 100.0]]), 6.0), (np.array([[100.0, 100.0], [100.0, 190.0]]), 6.0)]
    pm = PassabilityMap(lines, RES, model=False)
    box = (0, 0, 450, 400)
    detected = np.zeros((400, 450), bool)
    detected[95:105, 20:120] = True          # the detector found only pieces of the main road
    detected[330:340, 300:440] = True        # and a new track off the prior network, 23 m away
    detected[40:50, 300:440] = True          # and something 5 m beside the (unknown) main road
    known = np.ones((400, 450), bool)
    road, kn = routing_layers(pm, box, detected, known)
    assert not road[100, 150] and not kn[100, 150]  # everything unknown: not drivable, not known
    assert not road[100, 40]  # (an unknown piece stops 5 m short of its road's end: not drivable there either)
    assert not road[335, 350] and kn[335, 350]    # a strip joined to no road is no new track
    loose, _ = routing_layers(pm, box, detected, known, new_tracks=None)
    assert loose[335, 350]                        # (without the evidence rule it was routable)
    assert not road[45, 350]                      # no bypass right beside an unknown stretch
    codes = np.ones(len(pm), np.int8)
    mid = [s.id for s in pm.stretches if s.road == 0 and 250 < s.centre_px[0] < 340]
    blocked_id = mid[0]
    pm.state_codes = lambda: np.where(np.arange(len(pm)) == blocked_id, -1, codes).astype(np.int8)  # type: ignore[method-assign]
    road, kn = routing_layers(pm, box, detected, known)
    cx = int(pm.stretches[blocked_id].centre_px[0])
    assert road[100, 60] and road[100, 150] and road[150, 100]  # passable corridors are connected road
    assert not road[100, cx] and kn[100, cx]                    # the blocked stretch is a known obstacle
    assert not road[100 - 40, cx]                               # no detour through its buffer
    assert not road[100, cx - 70] and not road[100, cx + 60]    # it reaches 6 m along its road
    assert road[100, 405]                                       # but not into the junction area


def test_a_blockage_astride_two_pieces_is_caught_by_the_staggered_layer() -> None:
    pm = _map()
    layer1 = [s.id for s in pm.stretches if s.layer == 1]
    assert len(layer1) == 4
    mid = layer1[1]  # over first-layer pieces 1 and 2
    for _ in range(3):
        pm._fuse(*_evidence([0, 1, 2, 3, 4, mid], [0.02, 0.3, 0.3, 0.02, 0.02, 0.97]))
    assert [s.state for s in pm.states()] == [PASSABLE, BLOCKED, BLOCKED, PASSABLE, PASSABLE]
    assert pm.counts()["blocked"] == 2


def test_fused_states_are_reported_as_geojson() -> None:
    pm = _map()
    for _ in range(3):
        pm._fuse(*_evidence([0], [0.01]))
    feats = pm.geojson_features(lambda x, y: (np.asarray(x) * 1e-5, np.asarray(y) * -1e-5))
    assert len(feats) == len(pm.states()) == 5
    assert feats[0]["properties"]["state"] == PASSABLE and feats[1]["properties"]["state"] == UNKNOWN
    assert feats[0]["geometry"]["type"] == "LineString" and len(feats[0]["geometry"]["coordinates"]) >= 2
    km = pm.km()
    assert km["passable"] == pytest.approx(0.008, abs=1e-3) and km["blocked"] == 0.0


def test_views_in_deep_shadow_never_block_and_pass_only_when_confident() -> None:
    pm = _map()
    ev, p = _evidence([0, 1, 2], [0.99, 0.01, 0.4])
    ev.features[:, FEATURE_NAMES.index("shadow_frac")] = 0.9
    pm._fuse(ev, p)
    assert [s.state for s in pm.states()][:3] == [UNKNOWN, UNKNOWN, UNKNOWN]  # one shadowed view: too little
    for _ in range(3):
        pm._fuse(ev, p)
    assert [s.state for s in pm.states()][:3] == [UNKNOWN, PASSABLE, UNKNOWN]
    assert pm.logodds[0] == 0.0 and pm.block_votes[0] == 0 and pm.frames[0] == 4


def test_shadow_fraction_is_measured_against_the_roads_sunlit_colour() -> None:
    grid = StretchGrid(cut_stretches(_straight(40.0), RES), RES)
    img, prob = _scene(False)
    img[:, 200:280] = (img[:, 200:280] * 0.5).astype(np.uint8)  # a tree's shadow across the road
    ev = frame_features(img, prob, np.eye(3), grid, max_shift_m=0)
    sf = ev.features[:, FEATURE_NAMES.index("shadow_frac")]
    k = int(np.argmin([abs(s.centre_px[0] - 220) for s in grid.stretches]))
    assert sf[k] > 0.6 and sf[0] < 0.1


def _forest_views(p_first: float) -> tuple:
    ev, p = _evidence([0, 1], [p_first, 0.01])
    ev.features[:, FEATURE_NAMES.index("shadow_frac")] = 0.9
    ev.features[0, FEATURE_NAMES.index("green_px_frac")] = 0.6  # a forest road: canopy or fallen trees
    return ev, p


def test_dark_vegetation_on_the_road_gives_no_evidence_unless_every_view_is_sure() -> None:
    pm = _map()
    for _ in range(3):
        pm._fuse(*_forest_views(0.01))
    # a few sure views of dark vegetation on the road: no evidence (canopy or fallen trees?)
    assert [s.state for s in pm.states()][:2] == [UNKNOWN, PASSABLE]
    pm._fuse(*_forest_views(0.01))  # the fourth sure view in a row: a consensus, not a chance
    assert [s.state for s in pm.states()][:2] == [PASSABLE, PASSABLE]
    doubt = _map()
    for q in (0.01, 0.01, 0.35, 0.01, 0.01, 0.01):  # one view leaned blocked: no consensus
        doubt._fuse(*_forest_views(q))
    assert doubt.states()[0].state == UNKNOWN


def test_operator_verdicts_win_over_the_evidence() -> None:
    pm = _map()
    for _ in range(3):
        pm._fuse(*_evidence([1, 2], [0.01, 0.99]))
    mid = next(s.id for s in pm.stretches if s.layer == 1 and s.seq == 1)  # over pieces 1 and 2
    for _ in range(3):
        pm._fuse(*_evidence([mid], [0.99]))
    assert [s.state for s in pm.states()][1:3] == [BLOCKED, BLOCKED]
    pm.set_override(1, PASSABLE)  # the operator saw the road clear: the staggered piece over it is cleared too
    assert pm.states()[1].state == PASSABLE and pm.state_codes()[mid] == 0
    pm.set_override(1, None)
    assert pm.states()[1].state == BLOCKED
    with pytest.raises(KeyError):
        pm.set_override(mid, PASSABLE)  # staggered pieces are not addressed directly
    with pytest.raises(ValueError):
        pm.set_override(1, "open")


def test_a_lone_doubtful_piece_between_passable_ones_is_bridged_only_without_block_votes() -> None:
    pm = _map()
    for _ in range(3):
        pm._fuse(*_evidence([0, 1, 2, 3, 4], [0.02, 0.02, 0.45, 0.02, 0.02]))
    assert [s.state for s in pm.states()] == [PASSABLE, PASSABLE, PASSABLE, PASSABLE, PASSABLE]
    pm2 = _map()
    for p in ([0.02, 0.02, 0.45, 0.02, 0.02], [0.02, 0.02, 0.8, 0.02, 0.02], [0.02, 0.02, 0.3, 0.02, 0.02]):
        pm2._fuse(*_evidence([0, 1, 2, 3, 4], p))
    assert pm2.states()[2].state == UNKNOWN  # one view called it blocked: no bridging
    pm3 = _map()
    for _ in range(2):
        pm3._fuse(*_evidence([0, 1, 2, 3, 4], [0.02, 0.02, 0.45, 0.02, 0.02]))
    assert pm3.states()[2].state == UNKNOWN  # seen by too few frames


def test_a_frame_over_an_undecided_stretch_is_wanted_and_over_decided_ones_not() -> None:
    """The imagery stage keeps a frame it would shed as redundant when it can still settle a stretch."""
    from gcs.roads.passability import PassabilityMap

    lines = [(np.array([[0.0, 100.0], [400.0, 100.0]]), 6.0)]
    pm = PassabilityMap(lines, 0.1, model=False)  # 40 m of road at 0.1 m/px: five 8 m stretches
    assert pm.wants_views(200.0, 100.0, 150.0)  # nothing seen yet: all unknown
    assert not pm.wants_views(200.0, 1000.0, 150.0)  # no stretch under that frame
    near = [i for i, s in enumerate(pm.stretches) if abs(s.pts_px.mean(0)[0] - 200.0) <= 120.0]
    assert near
    for i in near:
        pm.overrides[i] = 1  # decided, whatever the layer
    assert not pm.wants_views(200.0, 100.0, 150.0)
    pm.overrides.pop(near[0])
    assert pm.wants_views(200.0, 100.0, 150.0)  # one undecided stretch left under the frame
    pm.frames[near[0]] = pm.WANTS_VIEWS_BELOW  # ... but seen often enough already
    assert not pm.wants_views(200.0, 100.0, 150.0)


def test_strong_passable_evidence_outweighs_a_few_block_votes_among_unsure_views() -> None:
    """Parked cars on a clear road: many unsure views, a few calling it blocked, more calling it
    passable, fused log-odds strongly passable -> passable; the same votes with weak evidence, or
    as many blocked votes as passable ones, stay unknown."""
    def fused(views):
        pm = _map()
        for p in views:
            pm._fuse(*_evidence([2], [p]))
        return pm.states()[2].state

    cars = [0.02] * 5 + [0.8] * 3 + [0.45] * 8  # 16 views: 5 pass, 3 block (log-odds about -10)
    assert fused(cars) == PASSABLE
    assert fused([0.2] * 3 + [0.8] + [0.55] * 8) == UNKNOWN  # 3 pass, 1 block, log-odds about -1.2: too weak
    assert fused([0.02] * 4 + [0.8] * 3 + [0.45] * 8) == UNKNOWN  # log-odds -7.4, but 4 pass votes < 1.5 x 3
    off = _map()
    off.params = dataclasses.replace(off.params, strong_pass_logodds=0.0)
    for p in cars:
        off._fuse(*_evidence([2], [p]))
    assert off.states()[2].state == UNKNOWN  # the vote share alone (5 of 16) does not do


def _in_dark_vegetation(evidence, row: int, green: float):
    """The same views with view ``row`` in deep shadow over vegetation (``hidden``)."""
    ev, p = evidence
    ev.features[row, FEATURE_NAMES.index("shadow_frac")] = 0.9
    ev.features[row, FEATURE_NAMES.index("green_px_frac")] = green
    return ev, p


def test_dark_vegetation_on_the_road_that_looks_blocked_vetoes_a_passable_verdict() -> None:
    """A fallen tree's crown on a dirt track: lit views of the round crown say passable, views where
    it is dark and green (hidden: no vote) say blocked. Without the veto the stretch is passable."""
    def run(veto: bool) -> str:
        pm = _map()
        pm.params = dataclasses.replace(pm.params, hidden_veto=veto)
        for _ in range(3):
            pm._fuse(*_evidence([2], [0.01]))
        pm._fuse(*_in_dark_vegetation(_evidence([2], [0.99]), 0, green=0.7))
        return pm.states()[2].state

    assert run(False) == PASSABLE
    assert run(True) == UNKNOWN
    # a dark, green view the model calls clear (a canopy's shadow) vetoes nothing
    pm = _map()
    for _ in range(3):
        pm._fuse(*_evidence([2], [0.01]))
    pm._fuse(*_in_dark_vegetation(_evidence([2], [0.3]), 0, green=0.7))
    assert pm.states()[2].state == PASSABLE


def test_a_passable_verdict_needs_more_passable_votes_than_blocked_ones() -> None:
    """A fallen tree's crown on a dirt track: two views call it passable, two blocked, and the fused
    log-odds lean passable. The vote share (2 of 4) would pass it; the vote ratio keeps it unknown."""
    def fused(views, ratio: float) -> str:
        pm = _map()
        pm.params = dataclasses.replace(pm.params, pass_block_ratio=ratio)
        for p in views:
            pm._fuse(*_evidence([2], [p]))
        return pm.states()[2].state

    crown = [0.001, 0.005, 0.82, 0.78]  # log-odds -2.5 -2.5 +1.5 +1.3: -2.2
    assert fused(crown, 0.0) == PASSABLE
    assert fused(crown, 1.5) == UNKNOWN
    assert fused(crown + [0.01], 1.5) == PASSABLE  # a third clear view: 3 votes >= 1.5 x 2
    assert PassabilityParams().pass_block_ratio == 1.5


def test_a_lone_piece_in_canopy_shade_is_bridged_only_when_no_view_doubts_it() -> None:
    """Three views of a piece in deep shade under a canopy (no votes, no evidence) between two clear
    pieces: bridged when every view is sure it is clear, not when one view leans blocked (a fallen
    tree in shadow), and never with the rule off."""
    def run(shaded_ps, sure_p: float) -> str:
        pm = _map()
        pm.params = dataclasses.replace(pm.params, bridge_sure_p=sure_p)
        for p2 in shaded_ps:
            pm._fuse(*_in_dark_vegetation(_evidence([0, 1, 2, 3, 4], [0.02, 0.02, p2, 0.02, 0.02]), 2, green=0.5))
        return pm.states()[2].state

    assert run([0.01, 0.03, 0.02], 0.15) == PASSABLE
    assert run([0.01, 0.03, 0.02], 0.0) == UNKNOWN
    assert run([0.01, 0.65, 0.02], 0.15) == UNKNOWN
    assert run([0.01, 0.03], 0.15) == UNKNOWN  # two frames are too few
    assert PassabilityParams().bridge_sure_p == 0.15


def _tiny_model(names: tuple[str, ...], seed: int):
    from gcs.roads.classifier import RoadModel

    rng = np.random.default_rng(seed)
    f = len(names)
    return RoadModel(mean=rng.normal(size=f).astype(np.float32), std=(1 + rng.random(f)).astype(np.float32),
                     w1=rng.normal(size=(f, 3)).astype(np.float32), b1=rng.normal(size=3).astype(np.float32),
                     w2=rng.normal(size=3).astype(np.float32), b2=0.3, feature_names=names)


def _mlp(m, x: np.ndarray) -> np.ndarray:
    h = np.maximum(((x - m.mean) / m.std) @ m.w1 + m.b1, 0.0)
    return h @ m.w2 + m.b2


def test_an_ensemble_averages_its_members_logits_each_on_its_own_features() -> None:
    from gcs.roads.passability import ModelEnsemble

    a = _tiny_model(("shadow_frac", "p_mean"), 1)  # a member's own column order, not the code's
    b = _tiny_model(("p_mean", "free_lane_frac", "anom_full_run"), 2)
    ens = ModelEnsemble((a, b))
    assert ens.feature_names == tuple(n for n in FEATURE_NAMES if n in {"shadow_frac", "p_mean", "free_lane_frac",
                                                                         "anom_full_run"})
    rng = np.random.default_rng(3)
    feats = rng.random((5, len(FEATURE_NAMES))).astype(np.float32)
    pm = PassabilityMap(_straight(), RES, PassabilityParams(), model=ens)
    got = pm.view_probability(feats)
    col = {n: feats[:, FEATURE_NAMES.index(n)] for n in FEATURE_NAMES}
    za = _mlp(a, np.column_stack([col[n] for n in a.feature_names]))
    zb = _mlp(b, np.column_stack([col[n] for n in b.feature_names]))
    assert np.allclose(got, 1 / (1 + np.exp(-(za + zb) / 2)), atol=1e-5)


def test_the_packaged_stretch_classifier_loads_and_scores_a_clear_road_and_debris_apart() -> None:
    from gcs.roads.passability import PASSABILITY_MODEL_PATHS, ModelEnsemble, load_passability_model

    model = load_passability_model()
    assert isinstance(model, ModelEnsemble) and len(model.members) == len(PASSABILITY_MODEL_PATHS) >= 2
    assert set(model.feature_names) <= set(FEATURE_NAMES)
    grid = StretchGrid(cut_stretches(_straight(40.0), RES), RES)
    k = int(np.argmin([abs(s.centre_px[0] - 230) for s in grid.stretches]))
    pm = PassabilityMap(_straight(40.0), RES, PassabilityParams(), model=model)
    p_clear = pm.view_probability(frame_features(*_scene(False), np.eye(3), grid, max_shift_m=0).features)
    p_tree = pm.view_probability(frame_features(*_scene(True), np.eye(3), grid, max_shift_m=0).features)
    # a toy scene (flat colours): the tree's stretch stands out; the world tests judge the verdicts
    assert p_clear.max() < 0.05 < 0.15 < p_tree[k]
    assert np.delete(p_tree, k).max() < 0.05


def test_a_piece_is_not_passable_under_a_staggered_piece_hidden_and_called_blocked() -> None:
    """The pieces either side of a fallen tree in shade had lit views of the road; the staggered piece
    over its middle was dark vegetation (a hidden view: no vote) that the model called blocked."""
    def views(p_mid: float) -> PassabilityMap:
        pm = _map()
        for _ in range(3):
            pm._fuse(*_evidence([1, 2], [0.02, 0.02]))
        mid = next(s.id for s in pm.stretches if s.layer == 1 and s.seq == 1)  # over pieces 1 and 2
        for _ in range(3):
            ev, p = _evidence([mid], [p_mid])
            ev.features[0, FEATURE_NAMES.index("shadow_frac")] = 0.9
            ev.features[0, FEATURE_NAMES.index("green_px_frac")] = 0.7
            pm._fuse(ev, p)
        assert pm.state_codes()[mid] == 0  # hidden views cast no vote
        return pm

    assert [s.state for s in views(0.95).states()][1:3] == [UNKNOWN, UNKNOWN]
    assert [s.state for s in views(0.1).states()][1:3] == [PASSABLE, PASSABLE]  # canopy shade over a clear road
    pm = views(0.95)
    pm.params = dataclasses.replace(pm.params, hidden_overlap_veto=False)
    assert [s.state for s in pm.states()][1:3] == [PASSABLE, PASSABLE]
