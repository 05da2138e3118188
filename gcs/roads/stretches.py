"""The prior road network cut into short stretches, and the per-frame evidence of each stretch.

The question the rover's map has to answer is mostly not "where are roads?" but
"which stretches of the roads we knew are still passable?". This module holds the
geometry of that question and the measurement of one frame:

* :func:`cut_stretches`: every prior centreline (global mosaic pixels, width in
  metres) cut into pieces of about ``length_m`` (5-10 m);
* :class:`StretchGrid`: for every stretch a fixed sampling grid in global pixels,
  ``ALONG`` samples along the piece by ``ACROSS`` samples across it (the road's
  core, 80 % of its width, plus two samples of the verge on either side);
* :func:`frame_features`: sample one frame (Lab colour and the road detector's
  per-pixel probability) on the grids of the stretches it sees fully, and turn
  each into the feature vector (``FEATURE_NAMES``) that the stretch classifier of
  :mod:`gcs.roads.passability` scores. Training (``tools/train_passability.py``)
  and the live map call the same function.

Everything here is pure numpy/OpenCV over arrays; no I/O.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from gcs.roads.anomalies import SHADOW_RATIO, lane_features, shaded_anomalies
from gcs.roads.anomalies import longest_run as _longest_run
from gcs.roads.junctions import junction_samples

__all__ = ["ACROSS", "ALONG", "FEATURE_NAMES", "FrameEvidence", "Stretch", "StretchGrid", "cut_stretches",
           "frame_features"]

#: Samples along one stretch.
ALONG = 24
#: Core samples across (in [-0.4, 0.4] x width) and verge samples (1 m and 2 m outside each edge).
CORE_ACROSS = 7
ACROSS = CORE_ACROSS + 4
_CORE = slice(2, 2 + CORE_ACROSS)
_VERGE = np.r_[0, 1, ACROSS - 2, ACROSS - 1]
#: Below this core probability a column across the road counts as obstructed.
_OBSTRUCTED_P = 0.4
#: Weight of the road probability under the verges in the prior-to-frame shift score.
SHIFT_VERGE_WEIGHT = 0.5
#: Lab distance (OpenCV 8-bit Lab units) from the road's own colour that counts as different.
_COLOUR_DIFF = 18.0
FEATURE_NAMES: tuple[str, ...] = (
    "p_mean", "p_min", "p_q10", "p_obstructed_frac", "p_obstructed_run", "p_px_road_frac",
    "L_mean", "L_std", "a_std", "b_std", "col_L_lo", "col_L_hi",
    "green_mean", "green_col_max", "green_px_frac", "blue_mean", "blue_col_max",
    "ref_dist_mean", "ref_dist_max", "ref_dist_frac", "ref_dist_run",
    "verge_p", "verge_L_minus_core", "verge_green", "core_L_minus_frame_road_L",
    "width_m", "visible_frac", "centre_dist", "px_per_m", "grad_mean",
    "veg_L_std", "trunk_frac", "veg_full_run", "core_minus_verge_green", "dark_frac",
    "L_rel_ref", "green_rel_ref", "blue_rel_ref", "green_col_max_rel_ref",
    "shadow_frac",
    "anom_frac", "anom_row_max", "anom_full_run", "free_lane_frac",
    "panom_row_max", "panom_full_run", "panom_free_lane_frac", "road_vis_frac", "road_vis_row_min",
    "sanom_frac", "sanom_row_max", "sanom_full_run", "sanom_free_lane_frac",
)


@dataclasses.dataclass(frozen=True)
class Stretch:
    """One piece of a prior road.

    Attributes
    ----------
    id : int
        Index in the stretch list.
    road : int
        Index of the prior line it was cut from.
    seq : int
        Position along that line (0 = its first vertex).
    pts_px : ndarray (N, 2)
        Centreline in global mosaic pixels (N >= 2).
    width_m, length_m : float
    s0_m, s1_m : float
        Where the piece starts and ends along its prior line (metres of arc length).
    layer : int
        0: the pieces that tile the line; 1: the staggered pieces, offset by half a piece, so that
        a blockage on the border of two layer-0 pieces lies well inside a layer-1 piece.
    """

    id: int
    road: int
    seq: int
    pts_px: npt.NDArray[np.float64]
    width_m: float
    length_m: float
    layer: int = 0
    s0_m: float = 0.0
    s1_m: float = 0.0

    @property
    def centre_px(self) -> npt.NDArray[np.float64]:
        """Midpoint of the centreline (by arc length)."""
        return _point_at(self.pts_px, 0.5)


def _arclen(pts: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])


def _point_at(pts: npt.NDArray[np.float64], frac: float) -> npt.NDArray[np.float64]:
    s = _arclen(pts)
    t = frac * s[-1]
    return np.array([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])])


def _piece(pts: npt.NDArray[np.float64], s: npt.NDArray[np.float64], a: float, b: float) -> npt.NDArray[np.float64]:
    inner = (s > a) & (s < b)
    ts = np.concatenate([[a], s[inner], [b]])
    return np.column_stack([np.interp(ts, s, pts[:, 0]), np.interp(ts, s, pts[:, 1])])


def cut_stretches(lines_px: Sequence[tuple[npt.ArrayLike, float]], res_m_px: float, *,
                  length_m: float = 8.0, stagger: bool = False) -> list[Stretch]:
    """Cut prior centrelines into stretches of about ``length_m`` (each line into equal pieces).

    Parameters
    ----------
    lines_px : sequence of (xy (N, 2), width_m)
        Centrelines in global pixels with their widths.
    res_m_px : float
        Metres per global pixel.
    length_m : float
        Wanted stretch length; a line is cut into ``max(1, round(L / length_m))`` equal pieces.
    stagger : bool
        Also cut a second layer (``layer=1``) of pieces centred on the first layer's joints.

    Returns
    -------
    list of Stretch
    """
    out: list[Stretch] = []
    for road, (xy, width_m) in enumerate(lines_px):
        pts = np.asarray(xy, float).reshape(-1, 2)
        if len(pts) < 2:
            continue
        s = _arclen(pts)
        total_m = s[-1] * res_m_px
        if total_m <= 0.5:
            continue
        n = max(1, int(round(total_m / length_m)))
        cuts = np.linspace(0.0, s[-1], n + 1)
        for k in range(n):
            out.append(Stretch(len(out), road, k, _piece(pts, s, cuts[k], cuts[k + 1]), float(width_m),
                               float((cuts[k + 1] - cuts[k]) * res_m_px), 0, float(cuts[k] * res_m_px),
                               float(cuts[k + 1] * res_m_px)))
        if stagger and n >= 2:
            half = (cuts[1] - cuts[0]) / 2
            for k in range(n - 1):
                a, b = cuts[k] + half, cuts[k + 1] + half
                out.append(Stretch(len(out), road, k, _piece(pts, s, a, b), float(width_m),
                                   float((b - a) * res_m_px), 1, float(a * res_m_px), float(b * res_m_px)))
    return out


def _grids(stretches: Sequence[Stretch], res_m_px: float) -> npt.NDArray[np.float64]:
    """Every stretch's sampling grid (n, ALONG, ACROSS, 2): ALONG points evenly along its centreline,
    each with ACROSS samples on its normal (the core within 0.8 of the half width, and two verge
    samples 1 and 2 m past each edge). One interpolation over all centrelines laid end to end."""
    n = len(stretches)
    arcs = [_arclen(s.pts_px) for s in stretches]
    length = np.array([a[-1] for a in arcs])
    # each centreline's arc length shifted past the one before (a gap keeps them apart): a query
    # clipped to its own [0, length] reads only its own points, as np.interp on it alone would
    start = np.concatenate([[0.0], np.cumsum(length + 1.0)[:-1]])
    xp = np.concatenate([a + o for a, o in zip(arcs, start)])
    px = np.concatenate([s.pts_px[:, 0] for s in stretches])
    py = np.concatenate([s.pts_px[:, 1] for s in stretches])

    def at(t: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        q = np.clip(t, 0.0, length[:, None]) + start[:, None]
        return np.interp(q, xp, px), np.interp(q, xp, py)

    t = (np.arange(ALONG) + 0.5)[None, :] / ALONG * length[:, None]
    cx, cy = at(t)
    # tangent by finite differences on the resampled centreline (robust at vertices)
    eps = np.maximum(length / ALONG, 1e-6)[:, None]
    (ax, ay), (bx, by) = at(t + eps), at(t - eps)
    tx, ty = ax - bx, ay - by
    norm = np.maximum(np.hypot(tx, ty), 1e-9)
    nx, ny = -ty / norm, tx / norm
    half = np.array([s.width_m for s in stretches]) / 2 / res_m_px
    core = np.linspace(-0.8, 0.8, CORE_ACROSS)[None, :] * half[:, None]
    verge = np.array([1.0, 2.0]) / res_m_px
    offs = np.concatenate([-(half[:, None] + verge[None, ::-1]), core, half[:, None] + verge[None, :]], axis=1)
    gx = cx[:, :, None] + nx[:, :, None] * offs[:, None, :]
    gy = cy[:, :, None] + ny[:, :, None] * offs[:, None, :]
    return np.stack([gx, gy], -1).reshape(n, ALONG, ACROSS, 2)


class StretchGrid:
    """Sampling grids (global px) of every stretch: ``grid[i]`` is (ALONG, ACROSS, 2).

    Parameters
    ----------
    stretches : sequence of Stretch
    res_m_px : float
        Metres per global pixel.
    """

    def __init__(self, stretches: Sequence[Stretch], res_m_px: float):
        self.stretches = list(stretches)
        self.res_m_px = float(res_m_px)
        n = len(self.stretches)
        self.grid = np.zeros((n, ALONG, ACROSS, 2), np.float64)
        self.centre = np.zeros((n, 2), np.float64)
        self.radius_px = np.zeros(n, np.float64)
        self.road = np.array([s.road for s in self.stretches], np.int64)
        self.width_m = np.array([s.width_m for s in self.stretches], np.float64)
        if n:
            self.grid[:] = _grids(self.stretches, self.res_m_px)
            self.centre[:] = self.grid[:, ALONG // 2, ACROSS // 2]
            self.radius_px[:] = np.hypot(*(self.grid.reshape(n, -1, 2) - self.centre[:, None]).transpose(2, 0, 1)).max(1)
        #: per stretch, the other roads whose corridor covers some of its core samples (and which)
        self.junctions = junction_samples(self.stretches, self.grid[:, :, _CORE], self.res_m_px)

    def __len__(self) -> int:
        return len(self.stretches)


@dataclasses.dataclass(frozen=True)
class FrameEvidence:
    """What one frame measured: the stretches it saw fully and their features.

    Attributes
    ----------
    ids : ndarray (n,) int
        Stretch ids.
    features : ndarray (n, len(FEATURE_NAMES)) float32
    quality : ndarray (n,) float
        0..1 weight of each view (sharpness of the view, distance from the frame edge).
    shift_px : (float, float)
        The global-pixel shift that registered the prior network to this frame.
    """

    ids: npt.NDArray[np.int64]
    features: npt.NDArray[np.float32]
    quality: npt.NDArray[np.float64]
    shift_px: tuple[float, float] = (0.0, 0.0)


def _project(h: npt.NDArray[np.float64], xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    q = xy @ h[:, :2].T + h[:, 2]
    return q[..., :2] / q[..., 2:3]


def _visible(grid: StretchGrid, h_g2i: npt.NDArray[np.float64], w: int, h: int, border: float) -> npt.NDArray[np.int64]:
    """Stretches whose sampling grid (its four corners and its centre line) lies inside the frame."""
    c = _project(h_g2i, grid.centre)
    near = np.flatnonzero(np.all(np.isfinite(c), axis=1) & (c[:, 0] > -w) & (c[:, 0] < 2 * w)
                          & (c[:, 1] > -h) & (c[:, 1] < 2 * h))
    if not len(near):
        return near.astype(np.int64)
    g = grid.grid[near]
    pts = np.concatenate([g[:, [0, -1]][:, :, [0, -1]].reshape(len(near), 4, 2), g[:, :, ACROSS // 2]], axis=1)
    uv = _project(h_g2i, pts)
    ok = np.all((uv[..., 0] >= border) & (uv[..., 0] < w - border) & (uv[..., 1] >= border)
                & (uv[..., 1] < h - border), axis=1)
    return near[ok].astype(np.int64)


def _best_shift(prob: npt.NDArray[np.float32], h_g2i: npt.NDArray[np.float64], grid: StretchGrid,
                ids: npt.NDArray[np.int64], max_shift_px: float, step_px: float,
                centre: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """The global shift of the prior network that puts the most road probability under its centrelines.

    Coarse (``2 * step_px``) then fine (``step_px``) grid search within ``max_shift_px`` of
    ``centre`` (the shift earlier frames found); a shift is kept only when it is clearly better
    than ``centre``. Over a frame the homography is close to affine, so a global shift
    moves every projected sample by the same image offset (the Jacobian at the frame's centre).
    """
    c0 = np.asarray(centre, float)
    if max_shift_px <= 0 or len(ids) == 0:
        return (float(c0[0]), float(c0[1]))
    centre_pts = grid.grid[ids][:, :, [ACROSS // 2 - 1, ACROSS // 2, ACROSS // 2 + 1]].reshape(-1, 2)
    verge_pts = grid.grid[ids][:, :, _VERGE[[1, 2]]].reshape(-1, 2)  # 1 m outside each edge
    uv0 = _project(h_g2i, centre_pts)
    uvv = _project(h_g2i, verge_pts)
    c = centre_pts.mean(0)
    jac = np.column_stack([_project(h_g2i, c + (1.0, 0.0)) - _project(h_g2i, c),
                           _project(h_g2i, c + (0.0, 1.0)) - _project(h_g2i, c)])  # image px per global px
    hh, ww = prob.shape

    def mean_p(uv: npt.NDArray[np.float64], off: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        # the mean road probability under the points ``uv`` moved by each offset (K, 2): (K,)
        u = np.clip(np.round(uv[None, :, 0] + off[:, None, 0]).astype(np.int64), 0, ww - 1)
        v = np.clip(np.round(uv[None, :, 1] + off[:, None, 1]).astype(np.int64), 0, hh - 1)
        return prob[v, u].mean(axis=1).astype(np.float64)

    def scores(d: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        # road under the centrelines and not under the verges: a wide road's plateau of road
        # probability peaks where the prior is centred on it, not anywhere inside it. Every
        # candidate shift (K, 2) at once.
        off = np.column_stack([jac[0, 0] * d[:, 0] + jac[0, 1] * d[:, 1], jac[1, 0] * d[:, 0] + jac[1, 1] * d[:, 1]])
        return (mean_p(uv0, off) - SHIFT_VERGE_WEIGHT * mean_p(uvv, off)
                - 0.002 * np.hypot(d[:, 0] - c0[0], d[:, 1] - c0[1]) / step_px)

    def first_best(d: npt.NDArray[np.float64], best: npt.NDArray[np.float64], best_score: float):
        # the first candidate that beats ``best_score`` by the most (as a scan keeping strict gains)
        sc = scores(d)
        k = int(np.argmax(sc))
        return (d[k].copy(), float(sc[k])) if sc[k] > best_score else (best, best_score)

    zero = float(scores(c0[None, :])[0])
    coarse = np.arange(-max_shift_px, max_shift_px + 1e-9, 2 * step_px)
    cand = np.array([c0 + (dx, dy) for dx in coarse for dy in coarse], float).reshape(-1, 2)
    best, best_score = first_best(cand, c0.copy(), zero)
    centre_best = best.copy()
    fine = np.array([c0 + np.clip(centre_best - c0 + (dx, dy), -max_shift_px, max_shift_px)
                     for dx in (-step_px, 0.0, step_px) for dy in (-step_px, 0.0, step_px)], float)
    best, best_score = first_best(fine, best, best_score)
    if best_score < zero + 0.02:  # not clearly better: keep the registration
        return (float(c0[0]), float(c0[1]))
    return (float(best[0]), float(best[1]))


def frame_features(image_bgr: npt.NDArray[np.uint8], prob: npt.NDArray[np.float32], h_g2i: npt.ArrayLike,
                   grid: StretchGrid, *, max_shift_m: float = 2.5, border_px: int = 6,
                   shift0_px: tuple[float, float] = (0.0, 0.0)) -> FrameEvidence:
    """Features of every stretch the frame sees fully.

    Parameters
    ----------
    image_bgr : array (H, W, 3) uint8
        The frame (nadir-corrected), in the pixels that ``h_g2i`` maps to.
    prob : array (H, W) float32
        The road detector's per-pixel road probability for the frame.
    h_g2i : array (3, 3)
        Global mosaic pixels -> frame pixels.
    grid : StretchGrid
    max_shift_m : float
        Search radius of the prior-to-frame registration shift (0: none).
    border_px : int
        Frame border a stretch must stay inside.
    shift0_px : (float, float)
        Centre of the shift search (global px): the prior's offset earlier frames found.

    Returns
    -------
    FrameEvidence
    """
    hm = np.asarray(h_g2i, float)
    h, w = image_bgr.shape[:2]
    ids = _visible(grid, hm, w, h, border_px)
    nf = len(FEATURE_NAMES)
    if len(ids) == 0:
        return FrameEvidence(ids, np.zeros((0, nf), np.float32), np.zeros(0))
    step = 0.5 / grid.res_m_px
    shift = _best_shift(prob, hm, grid, ids, max_shift_m / grid.res_m_px, step, shift0_px)
    uv = _project(hm, grid.grid[ids] + shift).astype(np.float32)  # (n, A, C, 2)
    n = len(ids)
    mx = np.ascontiguousarray(uv[..., 0].reshape(n * ALONG, ACROSS))
    my = np.ascontiguousarray(uv[..., 1].reshape(n * ALONG, ACROSS))
    lab_img = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2LAB)
    lab = cv2.remap(lab_img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).astype(np.float32)
    p = cv2.remap(np.asarray(prob, np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    grey = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2GRAY)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    gmag = cv2.remap(cv2.magnitude(gx, gy), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lab = lab.reshape(n, ALONG, ACROSS, 3)
    p = p.reshape(n, ALONG, ACROSS)
    gmag = gmag.reshape(n, ALONG, ACROSS)
    scale = abs(np.linalg.det(hm[:2, :2])) ** 0.5
    feats = _features(lab, p, gmag, grid.road[ids], grid.width_m[ids], scale / grid.res_m_px,
                      _project(hm, grid.centre[ids]), (w, h), [grid.junctions[i] for i in ids])
    centre_dist = feats[:, FEATURE_NAMES.index("centre_dist")]
    sharp = np.clip(feats[:, FEATURE_NAMES.index("px_per_m")] / 4.0, 0.25, 1.0)
    quality = np.clip(1.2 - centre_dist, 0.2, 1.0) * sharp
    return FrameEvidence(ids.astype(np.int64), feats, quality, shift)


def _vegetation(L: npt.NDArray[np.float32], a: npt.NDArray[np.float32], b: npt.NDArray[np.float32],
                green: npt.NDArray[np.float32], verge_lab: npt.NDArray[np.float32]) -> list[npt.NDArray[np.float64]]:
    """Fallen trees vs a canopy over the road: lighting of the vegetation (canopies have a lit
    side), brown trunk pixels, vegetation across the whole width, vegetation on the road vs its
    verges, and very dark pixels (deep shadow)."""
    veg = green > 8.0
    nveg = np.maximum(veg.sum((1, 2)), 1)
    mean_veg_L = (L * veg).sum((1, 2)) / nveg
    veg_L_std = np.sqrt(np.maximum(((L - mean_veg_L[:, None, None]) ** 2 * veg).sum((1, 2)) / nveg, 0.0))
    veg_L_std = np.where(veg.sum((1, 2)) >= 4, veg_L_std, 0.0)
    trunk = (a > 131.0) & (b > 138.0) & (L < 110.0)
    full = veg.mean(2) >= 6.0 / 7.0
    return [veg_L_std, trunk.mean((1, 2)), _longest_run(full),
            green.mean((1, 2)) - (128.0 - verge_lab[..., 1]).mean((1, 2)), (L < 45.0).mean((1, 2))]


def _features(lab: npt.NDArray[np.float32], p: npt.NDArray[np.float32], gmag: npt.NDArray[np.float32],
              roads: npt.NDArray[np.int64], width_m: npt.NDArray[np.float64], px_per_m: float,
              centre_uv: npt.NDArray[np.float64], size_wh: tuple[int, int],
              junctions: Sequence[tuple]) -> npt.NDArray[np.float32]:
    n = lab.shape[0]
    core_lab, core_p = lab[:, :, _CORE], p[:, :, _CORE]
    col_p = core_p.mean(-1)  # (n, A)
    obstructed = col_p < _OBSTRUCTED_P
    L, a, b = core_lab[..., 0], core_lab[..., 1], core_lab[..., 2]
    col_L = L.mean(-1)
    green, blue = 128.0 - a, 128.0 - b
    col_lab = core_lab.mean(2)  # (n, A, 3)
    # the road's own colour in this frame: median over the core of every visible stretch of the same road
    ref = np.zeros((n, 3), np.float32)
    flat = core_lab.reshape(n, -1, 3)
    refs: dict[int, npt.NDArray[np.float32]] = {}
    for r in np.unique(roads):
        sel = roads == r
        ref[sel] = refs[int(r)] = np.median(flat[sel].reshape(-1, 3), axis=0)
    dist = np.linalg.norm(col_lab - ref[:, None, :], axis=-1)  # (n, A)
    differs = dist > _COLOUR_DIFF
    verge_lab, verge_p = lab[:, :, _VERGE], p[:, :, _VERGE]
    frame_road_L = float(np.median(L))
    # sunlit brightness of each road in this frame (75th percentile of its core): shadow is much darker
    lit = np.zeros(n, np.float32)
    for r in np.unique(roads):
        sel = roads == r
        lit[sel] = np.percentile(L[sel], 75) if sel.sum() >= 3 else np.percentile(L, 75)
    shadow_frac = (L < SHADOW_RATIO * lit[:, None, None]).mean((1, 2))
    w, h = size_wh
    half_diag = 0.5 * float(np.hypot(w, h))
    cdist = np.hypot(centre_uv[:, 0] - w / 2, centre_uv[:, 1] - h / 2) / half_diag
    cols = [
        col_p.mean(1), col_p.min(1), np.quantile(col_p, 0.1, axis=1), obstructed.mean(1), _longest_run(obstructed),
        (core_p > 0.5).mean((1, 2)),
        L.mean((1, 2)), L.std((1, 2)), a.std((1, 2)), b.std((1, 2)),
        col_L.min(1) - np.median(col_L, 1), col_L.max(1) - np.median(col_L, 1),
        green.mean((1, 2)), green.mean(2).max(1), (green > 8.0).mean((1, 2)),
        blue.mean((1, 2)), blue.mean(2).max(1),
        dist.mean(1), dist.max(1), differs.mean(1), _longest_run(differs),
        verge_p.mean((1, 2)), verge_lab[..., 0].mean((1, 2)) - L.mean((1, 2)), (128.0 - verge_lab[..., 1]).mean((1, 2)),
        L.mean((1, 2)) - frame_road_L,
        width_m, np.ones(n), cdist, np.full(n, px_per_m), gmag[:, :, _CORE].mean((1, 2)),
        *_vegetation(L, a, b, green, verge_lab),
        # against the road's own colour in this frame (a dirt track may be greenish, a road in shadow dark)
        L.mean((1, 2)) - ref[:, 0], green.mean((1, 2)) - (128.0 - ref[:, 1]), blue.mean((1, 2)) - (128.0 - ref[:, 2]),
        green.mean(2).max(1) - (128.0 - ref[:, 1]),
        shadow_frac,
        *lane_features(core_lab, core_p, ref, refs, junctions),
        *shaded_anomalies(core_lab, roads, lit, junctions),
    ]
    return np.column_stack(cols).astype(np.float32)
