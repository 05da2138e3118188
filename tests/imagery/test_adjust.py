"""The global adjustment on synthetic problems with known truth (cameras over a plane, links, GPS)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from gcs.imagery.adjust import AdjustFrame, AdjustLink, frame_homography, initial_params, solve
from gcs.imagery.nadir import apply_h, nadir_homography, nadir_to_global
from gcs.imagery.params import AdjustParams
from tests.imagery import metrics

K = (500.0, 500.0, 319.5, 239.5)
KM = np.array([[500.0, 0, 319.5], [0, 500.0, 239.5], [0, 0, 1]])
SIZE = (640, 480)


def test_camera_model_is_the_nadir_correction_and_the_geotag_placement() -> None:
    """``frame_homography`` against the placement of gcs.imagery.nadir (tilted, yawed, scaled)."""
    res, agl = 0.1, 60.0
    for roll, pitch, yaw in [(0.0, 0.0, 0.0), (3.0, -2.0, 37.0), (-6.0, 4.0, 200.0)]:
        h = nadir_to_global(KM, yaw_deg=yaw, alt_agl_m=agl, east_m=12.0, north_m=-7.0, origin_en_m=(0.0, 0.0),
                            res_m_px=res) @ nadir_homography(KM, roll, pitch)
        tagged = AdjustFrame(K, (roll, pitch), True, (0.0, 0.0), None, np.zeros(6))
        p = initial_params(h, tagged)
        assert math.exp(p[2]) == pytest.approx(agl / res / 500.0) and math.degrees(p[3]) % 360 == pytest.approx(yaw)
        np.testing.assert_allclose(frame_homography(p, tagged) / frame_homography(p, tagged)[2, 2], h / h[2, 2],
                                   atol=1e-9)
        # the same camera without an attitude tag: its tilt is in the parameters instead
        untagged = AdjustFrame(K, (0.0, 0.0), False, (0.0, 0.0), None, np.zeros(6))
        q = p.copy()
        q[4:] = np.radians([roll, pitch])
        np.testing.assert_allclose(apply_h(frame_homography(q, untagged), [[0, 0], [639, 479]]),
                                   apply_h(h, [[0, 0], [639, 479]]), atol=1e-6)


def _truth(rng: np.random.Generator, n_lines: int = 3, per_line: int = 6):
    """Params of a lawnmower of cameras (global px, res 0.1 m), tilts of a few degrees."""
    ps = []
    for li in range(n_lines):
        for k in range(per_line):
            x = 200.0 + 180.0 * (k if li % 2 == 0 else per_line - 1 - k)
            y = 200.0 + 330.0 * li
            yaw = math.radians(90.0 if li % 2 == 0 else 270.0) + rng.normal(0, 0.03)
            ps.append([x, y, math.log(1.2) + rng.normal(0, 0.02), yaw, rng.normal(0, 0.05), rng.normal(0, 0.05)])
    return np.array(ps)


def _problem(rng: np.random.Generator, *, match_noise_px: float, gps_noise_px: float, outlier: bool = False):
    truth = _truth(rng)
    frames_t = [AdjustFrame(K, (0.0, 0.0), False, (0.0, 0.0), None, np.zeros(6)) for _ in truth]
    hs = [frame_homography(p, f) for p, f in zip(truth, frames_t)]
    links = []
    corners = np.array([[0, 0], [SIZE[0], 0], [SIZE[0], SIZE[1]], [0, SIZE[1]]], float)
    for i in range(len(hs)):
        for j in range(i):
            # ground points seen by both frames
            g = apply_h(hs[i], rng.uniform([0, 0], SIZE, (400, 2)))
            uj = apply_h(np.linalg.inv(hs[j]), g)
            inside = (uj[:, 0] > 5) & (uj[:, 0] < SIZE[0] - 5) & (uj[:, 1] > 5) & (uj[:, 1] < SIZE[1] - 5)
            if inside.sum() < 30:
                continue
            ui = apply_h(np.linalg.inv(hs[i]), g[inside])[:24]
            uj = uj[inside][:24]
            links.append(AdjustLink(i, j, ui + rng.normal(0, match_noise_px, ui.shape),
                                    uj + rng.normal(0, match_noise_px, uj.shape)))
    if outlier:  # a false registration: frame 0 "matched" far from where it overlaps frame 7
        links.append(AdjustLink(7, 0, links[0].u_i, links[0].u_j + 40.0))
    frames = []
    for p, h in zip(truth, hs):
        gps = p[:2] + rng.normal(0, gps_noise_px, 2)
        f = AdjustFrame(K, (0.0, 0.0), False, (float(gps[0]), float(gps[1])), None, np.zeros(6))
        start = initial_params(h, f) + np.array([rng.normal(0, 8), rng.normal(0, 8), 0.05, 0.02, 0.0, 0.0])
        frames.append(AdjustFrame(f.K, f.att0_deg, False, f.gps_px, None, start))
    return truth, frames_t, hs, frames, links, corners


@pytest.mark.parametrize("outlier", [False, True])
def test_adjustment_recovers_the_cameras_and_measures_the_noise(outlier: bool) -> None:
    rng = np.random.default_rng(11)
    truth, _, hs, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=20.0, outlier=outlier)
    res = solve(frames, links, AdjustParams(), res_m_px=0.1)
    est = [frame_homography(p, f) for p, f in zip(res.params, frames)]
    err = metrics.frame_errors_px(est, [np.linalg.inv(h) for h in hs], SIZE, ortho_px_per_global_px=1.0)
    assert err.max() < 1.0, err.round(2)  # the shape of the block, far below the 2 m (20 px) GPS noise
    # absolute placement: the mean of 18 GPS fixes, about 20 / sqrt(18) px
    c_est, c_true = np.array([p[:2] for p in res.params]), truth[:, :2]
    assert np.linalg.norm((c_est - c_true).mean(0)) < 15.0
    assert np.degrees(np.abs(res.params[:, 4:] - truth[:, 4:])).max() < 0.5  # the tilts of untagged cameras
    # the noise levels are measured, not assumed: 0.5 px per point -> 0.71 px per difference; 2 m GPS
    assert res.sigmas[0] == pytest.approx(0.5 * math.sqrt(2), rel=0.25)
    assert res.sigmas[1] == pytest.approx(2.0, rel=0.35)
    assert res.kept[:-1].all() and (not res.kept[-1]) == outlier
    assert res.gps_residual_px.shape == (len(frames),) and np.isfinite(res.pair_rms_px).all()


def test_shrinking_the_map_does_not_pay() -> None:
    """Residuals in global px would shrink with the map; in frame px they do not: the scale stays metric."""
    rng = np.random.default_rng(3)
    truth, _, _, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=20.0)
    res = solve(frames, links, AdjustParams(), res_m_px=0.1)
    assert np.exp(np.median(res.params[:, 2] - truth[:, 2])) == pytest.approx(1.0, abs=0.01)


def _rotated(frames: list[AdjustFrame], ang: float) -> list[AdjustFrame]:
    """The same starting map turned by ``ang`` (rad) about its centre."""
    c = np.mean([f.p0[:2] for f in frames], axis=0)
    out = []
    for f in frames:
        p = f.p0.copy()
        z = np.exp(1j * ang) * complex(*(p[:2] - c))
        p[0], p[1], p[3] = c[0] + z.real, c[1] + z.imag, p[3] + ang
        out.append(dataclasses.replace(f, p0=p))
    return out


def test_the_map_orientation_does_not_depend_on_the_start_or_the_loss() -> None:
    """Robust weights of a 2-D residual come from its length: a loss per component is not rotation invariant,
    and under a weak GPS (10 m) it held a map turned by its start (-11 deg here; Caliterra's by 18 deg)."""
    rng = np.random.default_rng(5)
    _, _, _, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=100.0)
    # gross errors on a quarter of the correspondences (parallax of trees, moving cars): the Huber loss bites
    links = [dataclasses.replace(lk, u_j=lk.u_j + np.where(rng.random((len(lk.u_j), 1)) < 0.25,
                                                            rng.normal(0, 8, lk.u_j.shape), 0.0)) for lk in links]
    sols = [solve(_rotated(frames, math.radians(a)), links, AdjustParams(), res_m_px=0.1).params for a in (0, 25, -25)]
    for s in sols[1:]:
        np.testing.assert_allclose(s[:, :2], sols[0][:, :2], atol=0.05)


def _lagged(truth: np.ndarray, lag_s: float, speed_px_s: float, rng: np.random.Generator, noise_px: float):
    """Times along the lawnmower path and the GPS of each frame: the position ``lag_s`` earlier, plus noise.

    The path runs straight between the frames, and on before the first and after the last one.
    """
    xy = truth[:, :2]
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(steps)]) / speed_px_s
    far = 100.0  # s: the approach to the first frame and the way out after the last
    path = np.vstack([xy[0] - (xy[1] - xy[0]) * far / t[1], xy, xy[-1] + (xy[-1] - xy[-2]) * far / (t[-1] - t[-2])])
    tp = np.concatenate([[-far], t, [t[-1] + far]])
    back = np.column_stack([np.interp(t - lag_s, tp, path[:, 0]), np.interp(t - lag_s, tp, path[:, 1])])
    return t, back + rng.normal(0, noise_px, back.shape)


@pytest.mark.parametrize("lag_s", [0.0, 2.0, -1.5])
def test_a_gps_lag_is_found_and_the_gps_compared_at_the_exposure(lag_s: float) -> None:
    """A camera GPS that reports where the camera was 2 s before the exposure (10 m at 5 m/s, flipping sign
    from line to line): found to 0.2 s, and the residuals come down to the GPS noise (1 m = 10 px per axis)."""
    rng = np.random.default_rng(21)
    truth, _, hs, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=0.0)
    t, gps = _lagged(truth, lag_s, 50.0, rng, 10.0)
    frames = [dataclasses.replace(f, gps_px=(float(g[0]), float(g[1])), time_s=float(tk))
              for f, g, tk in zip(frames, gps, t)]
    res = solve(frames, links, AdjustParams(), res_m_px=0.1)
    assert res.gps_lag_s == pytest.approx(lag_s, abs=0.2)
    rms = float(np.sqrt(np.mean(res.gps_residual_px**2)))
    assert rms < 18.0  # the RMS length of a 10 px per axis noise: 14 px
    est = [frame_homography(p, f) for p, f in zip(res.params, frames)]
    err = metrics.frame_errors_px(est, [np.linalg.inv(h) for h in hs], SIZE, ortho_px_per_global_px=1.0)
    assert err.max() < 1.0, err.round(2)
    # the absolute placement is the GPS's, at the exposures: within the mean of 18 fixes (10 / sqrt(18) px)
    assert np.linalg.norm((res.params[:, :2] - truth[:, :2]).mean(0)) < 8.0
    if lag_s:  # without the lag the same GPS leaves its 100 px along-track shift in the residuals
        plain = solve(frames, links, dataclasses.replace(AdjustParams(), gps_lag=False), res_m_px=0.1)
        assert np.sqrt(np.mean(plain.gps_residual_px**2)) > 3.0 * rms


def test_untimed_frames_or_a_straight_line_find_no_lag() -> None:
    rng = np.random.default_rng(4)
    truth, _, _, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=0.0)
    t, gps = _lagged(truth, 2.0, 50.0, rng, 10.0)
    line = list(range(6))  # the first flight line only: a lag there is a shift along track
    sub = [dataclasses.replace(frames[k], gps_px=(float(gps[k, 0]), float(gps[k, 1])), time_s=float(t[k]))
           for k in line]
    sub_links = [lk for lk in links if lk.i in line and lk.j in line]
    assert solve(sub, sub_links, AdjustParams(), res_m_px=0.1).gps_lag_s == 0.0
    untimed = [dataclasses.replace(f, gps_px=(float(g[0]), float(g[1]))) for f, g in zip(frames, gps)]
    assert solve(untimed, links, AdjustParams(), res_m_px=0.1).gps_lag_s == 0.0


def test_an_untagged_flight_tilt_is_learnt_for_the_frame_few_links_hold() -> None:
    """A copter pitched 6 deg forward on every line (no gimbal, no attitude tag): the last frame, linked to one
    neighbour by a few points, gets the flight's tilt, not nadir (prior 0 +- 10 deg)."""
    rng = np.random.default_rng(8)
    truth, _, hs, frames, links, _ = _problem(rng, match_noise_px=0.5, gps_noise_px=20.0)
    n = len(frames)
    truth[:, 5] = math.radians(-6.0) + rng.normal(0, math.radians(0.3), n)
    hs = [frame_homography(p, f) for p, f in zip(truth, frames)]
    links = []
    for i in range(n):
        for j in range(i):
            g = apply_h(hs[i], rng.uniform([0, 0], SIZE, (400, 2)))
            uj = apply_h(np.linalg.inv(hs[j]), g)
            inside = (uj[:, 0] > 5) & (uj[:, 0] < SIZE[0] - 5) & (uj[:, 1] > 5) & (uj[:, 1] < SIZE[1] - 5)
            k = 6 if i == n - 1 else 24  # the last frame: one weak link
            if inside.sum() < 30 or (i == n - 1 and j != n - 2):
                continue
            ui = apply_h(np.linalg.inv(hs[i]), g[inside])[:k]
            links.append(AdjustLink(i, j, ui + rng.normal(0, 0.5, ui.shape), uj[inside][:k] + rng.normal(0, 0.5, (k, 2))))
    frames = [dataclasses.replace(f, p0=initial_params(h, f) + np.array([rng.normal(0, 8), rng.normal(0, 8), 0, 0, 0, 0]))
              for f, h in zip(frames, hs)]
    res = solve(frames, links, AdjustParams(), res_m_px=0.1)
    assert np.degrees(abs(res.params[-1, 5] - truth[-1, 5])) < 0.7  # 1.04 deg with the prior left at 0 +- 10 deg
    assert np.degrees(np.abs(res.params[:-1, 4:] - truth[:-1, 4:])).max() < 0.2
