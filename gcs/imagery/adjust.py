"""Global least-squares adjustment of every frame's transform over all feature links plus GPS priors.

Each frame is a pinhole camera over flat ground with six parameters
``(x, y, log s, theta, d_roll, d_pitch)``: its raw pixel ``u`` lands at the
global pixel

    g(u) = (x, y) + s · R(theta) · D · (N(roll0 + d_roll, pitch0 + d_pitch)(u) - c),

where ``N`` is the nadir correction of :func:`gcs.imagery.nadir.nadir_homography`
(``roll0/pitch0`` the tagged attitude, zero without one), ``c`` the principal
point, ``D = diag(f/fx, f/fy)`` with ``f = sqrt(fx fy)``, ``theta`` the grid yaw and
``s`` global px per nadir px (height / (f · resolution)). So a frame without a
gimbal is not assumed nadir: its tilt is two of its unknowns, as much as the
homography of a tilted camera over a plane allows.

Residuals (each divided by its sigma, Huber loss):

* every link (a pair of frames registered by features, along a line or across
  flight lines) contributes ``link_points`` correspondences spread over the
  overlap: ``(g_i(u_i) - g_j(u_j)) / sqrt(s_i s_j)``, in the frames' own pixels
  (in global pixels, shrinking the whole map would shrink them);
* every frame's GPS position: ``(x, y) - gps_px``;
* its tilt: ``d_roll, d_pitch`` (tight with an attitude tag, loose without);
* its scale when the height is trusted (relative altitude or known ground).

A frame's GPS fix is compared with its nadir point or, when the flight shows a
time offset between the GPS and the exposures (:mod:`gcs.imagery.gps_lag`,
estimated between rounds), with the image track (the nadir points in time) that
lag before the frame; a round holds the image-track displacement over the lag
fixed, so the GPS residual stays one frame's.

Solved by Levenberg-Marquardt with Huber weights (IRLS) on the sparse normal
equations of the analytic Jacobian (:mod:`scipy.sparse`, SuperLU): exact steps
converge in a few iterations where an iterative trust-region solver
(``scipy.optimize.least_squares`` with LSMR) crawled on the long, weakly
GPS-pinned strips. Links whose RMS stays above ``max_link_rms_px`` are dropped
and the problem solved again; per-frame GPS and link residuals are reported.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np
import numpy.typing as npt
import scipy.sparse

from gcs.imagery.gps_lag import estimate_lag, track_at
from gcs.imagery.lm import align_to_gps, huber, levenberg_marquardt
from gcs.imagery.nadir import R_BODY_CAM, apply_h
from gcs.imagery.params import AdjustParams

__all__ = ["AdjustFrame", "AdjustLink", "AdjustResult", "frame_homography", "initial_params", "solve"]

logger = logging.getLogger(__name__)

Mat = npt.NDArray[np.float64]
_EPS = 1e-4  # rad, finite-difference step of the tilt derivatives


@dataclasses.dataclass(frozen=True)
class AdjustFrame:
    """One frame of the problem.

    ``K = (fx, fy, cx, cy)`` of the processed image, ``att0_deg = (roll, pitch)``
    the tagged attitude (zeros without one), ``gps_px`` the GPS position in
    nominal global px, ``log_s_prior`` the log scale a trusted height gives
    (``None``: free), ``p0`` the starting parameters, ``time_s`` the tag's time
    (``None``: untimed, compared with its fix as tagged).
    """

    K: tuple[float, float, float, float]
    att0_deg: tuple[float, float]
    tagged: bool
    gps_px: tuple[float, float]
    log_s_prior: float | None
    p0: npt.NDArray[np.float64]
    time_s: float | None = None


@dataclasses.dataclass(frozen=True)
class AdjustLink:
    """Correspondences between frames ``i`` and ``j`` (raw pixels of each)."""

    i: int
    j: int
    u_i: Mat
    u_j: Mat


@dataclasses.dataclass(frozen=True)
class AdjustResult:
    """Solved parameters (n, 6), residuals and solver figures.

    ``gps_residual_px`` per frame (global px, against the GPS position at the
    exposure), ``pair_rms_px`` per frame (``nan`` without kept links),
    ``link_rms_px`` per input link, ``kept`` which links survived,
    ``links_per_frame``; ``sigmas`` the match (frame px) and GPS (m) noise used
    in the last round; ``gps_lag_s`` the GPS time offset found (0: none).
    """

    params: npt.NDArray[np.float64]
    gps_residual_px: npt.NDArray[np.float64]
    pair_rms_px: npt.NDArray[np.float64]
    link_rms_px: npt.NDArray[np.float64]
    kept: npt.NDArray[np.bool_]
    links_per_frame: npt.NDArray[np.int64]
    nfev: int
    seconds: float
    sigmas: tuple[float, float] = (1.0, 2.0)
    gps_lag_s: float = 0.0


def _nadir_mats(K: Mat, roll_rad: Mat, pitch_rad: Mat) -> Mat:
    """Per-frame nadir homographies (n, 3, 3), vectorised :func:`gcs.imagery.nadir.nadir_homography`."""
    n = len(K)
    cr, sr, cp, sp = np.cos(roll_rad), np.sin(roll_rad), np.cos(pitch_rad), np.sin(pitch_rad)
    rx = np.zeros((n, 3, 3))
    rx[:, 0, 0] = 1.0
    rx[:, 1, 1], rx[:, 1, 2], rx[:, 2, 1], rx[:, 2, 2] = cr, -sr, sr, cr
    ry = np.zeros((n, 3, 3))
    ry[:, 1, 1] = 1.0
    ry[:, 0, 0], ry[:, 0, 2], ry[:, 2, 0], ry[:, 2, 2] = cp, sp, -sp, cp
    km = np.zeros((n, 3, 3))
    km[:, 0, 0], km[:, 1, 1], km[:, 0, 2], km[:, 1, 2], km[:, 2, 2] = K[:, 0], K[:, 1], K[:, 2], K[:, 3], 1.0
    kinv = np.linalg.inv(km)
    return km @ R_BODY_CAM.T @ ry @ rx @ R_BODY_CAM @ kinv


def _apply_each(H: Mat, u: Mat) -> Mat:
    q = np.einsum("nij,nj->ni", H[:, :2, :2], u) + H[:, :2, 2]
    w = np.einsum("nj,nj->n", H[:, 2, :2], u) + H[:, 2, 2]
    return q / w[:, None]


class _Model:
    """The frames' camera model over observation arrays; residuals and the sparse Jacobian."""

    def __init__(self, frames: list[AdjustFrame], links: list[AdjustLink], params: AdjustParams, res_m_px: float) -> None:
        self.n = len(frames)
        self.K = np.array([f.K for f in frames], float)
        f = np.sqrt(self.K[:, 0] * self.K[:, 1])
        self.D = np.column_stack([f / self.K[:, 0], f / self.K[:, 1]])
        self.att0 = np.radians(np.array([f.att0_deg for f in frames], float).reshape(-1, 2))
        self.gps_raw = np.array([f.gps_px for f in frames], float).reshape(-1, 2)
        self.gps = self.gps_raw.copy()
        self.timed = np.array([f.time_s is not None for f in frames], bool)
        self.times = np.array([f.time_s if f.time_s is not None else np.nan for f in frames], float)
        self.sig_gps = params.gps_sigma_m / res_m_px
        self.sig_px = params.match_sigma_px
        self.sig_tilt = np.radians(np.where([fr.tagged for fr in frames], params.tagged_tilt_sigma_deg,
                                            params.tilt_sigma_deg))
        self.untagged = ~np.array([fr.tagged for fr in frames], bool)
        self.tilt_mu = np.zeros((self.n, 2))  # the flight's usual tilt (untagged frames), learnt between rounds
        self._tilt_max = math.radians(params.tilt_sigma_deg)
        self.s_idx = np.array([k for k, fr in enumerate(frames) if fr.log_s_prior is not None], np.intp)
        self.s_prior = np.array([frames[k].log_s_prior for k in self.s_idx], float)
        self.sig_s = params.agl_sigma
        self.set_links(links)

    def set_links(self, links: list[AdjustLink]) -> None:
        self.links = links  # every link has correspondences (the caller drops empty ones)
        self._li = np.array([lk.i for lk in links], np.intp)
        self._lj = np.array([lk.j for lk in links], np.intp)
        self._starts = np.cumsum([0] + [len(lk.u_i) for lk in links[:-1]]).astype(np.intp) if links else np.zeros(0, np.intp)
        self.fi = np.concatenate([np.full(len(lk.u_i), lk.i, np.intp) for lk in links]) if links else np.zeros(0, np.intp)
        self.fj = np.concatenate([np.full(len(lk.u_j), lk.j, np.intp) for lk in links]) if links else np.zeros(0, np.intp)
        self.ui = np.vstack([lk.u_i for lk in links]) if links else np.zeros((0, 2))
        self.uj = np.vstack([lk.u_j for lk in links]) if links else np.zeros((0, 2))
        self.lid = np.concatenate([np.full(len(lk.u_i), k, np.intp) for k, lk in enumerate(links)]) if links else np.zeros(0, np.intp)

    @property
    def n_pairs(self) -> int:
        """2-D residuals at the head of :meth:`residuals`: correspondences, GPS offsets, tilts."""
        return len(self.fi) + 2 * self.n

    def _project(self, P: Mat, fidx: npt.NDArray[np.intp], u: Mat) -> tuple[Mat, Mat]:
        """Global positions (m, 2) and their derivatives (m, 2, 6) w.r.t. the frame's parameters."""
        roll, pitch = self.att0[:, 0] + P[:, 4], self.att0[:, 1] + P[:, 5]
        N = _nadir_mats(self.K, roll, pitch)
        Nr = _nadir_mats(self.K, roll + _EPS, pitch)
        Np = _nadir_mats(self.K, roll, pitch + _EPS)
        v = _apply_each(N[fidx], u)
        dv_r = (_apply_each(Nr[fidx], u) - v) / _EPS
        dv_p = (_apply_each(Np[fidx], u) - v) / _EPS
        d = self.D[fidx]
        c = self.K[fidx, 2:4]
        w = d * (v - c)
        th, s = P[fidx, 3], np.exp(P[fidx, 2])
        ct, st = np.cos(th), np.sin(th)

        def rot(a: Mat) -> Mat:
            return np.column_stack([ct * a[:, 0] - st * a[:, 1], st * a[:, 0] + ct * a[:, 1]])

        rw = rot(w)
        g = P[fidx, :2] + s[:, None] * rw
        jac = np.zeros((len(fidx), 2, 6))
        jac[:, 0, 0] = 1.0
        jac[:, 1, 1] = 1.0
        jac[:, :, 2] = s[:, None] * rw
        jac[:, :, 3] = s[:, None] * np.column_stack([-rw[:, 1], rw[:, 0]])
        jac[:, :, 4] = s[:, None] * rot(d * dv_r)
        jac[:, :, 5] = s[:, None] * rot(d * dv_p)
        return g, jac

    def residuals(self, x: Mat, *, with_jac: bool = False) -> tuple[Mat, tuple[Mat, Mat] | None]:
        """Normalised residuals ``[links (2 m), GPS (2 n), tilt (2 n), scale]``; with ``with_jac`` also the
        per-observation derivatives of the link residuals w.r.t. frame i's and frame j's parameters (m, 2, 6)."""
        P = x.reshape(self.n, 6)
        gi, ji = self._project(P, self.fi, self.ui)
        gj, jj = self._project(P, self.fj, self.uj)
        # in the frames' own pixels (divided by their mean scale): shrinking the map must not shrink residuals
        e = np.exp(-0.5 * (P[self.fi, 2] + P[self.fj, 2])) / self.sig_px
        d = (gi - gj) * e[:, None]
        r_gps = ((P[:, :2] - self.gps) / self.sig_gps).ravel()
        r_tilt = ((P[:, 4:6] - self.tilt_mu) / self.sig_tilt[:, None]).ravel()
        r_s = (P[self.s_idx, 2] - self.s_prior) / self.sig_s
        r = np.concatenate([d.ravel(), r_gps, r_tilt, r_s])
        if not with_jac:
            return r, None
        ji = ji * e[:, None, None]
        jj = -jj * e[:, None, None]
        ji[:, :, 2] -= 0.5 * d
        jj[:, :, 2] -= 0.5 * d
        return r, (ji, jj)

    def normal_equations(self, r: Mat, jac: tuple[Mat, Mat], w: Mat) -> tuple[scipy.sparse.csc_matrix, Mat]:
        """``J^T W J`` (assembled block by block: each link row touches two frames) and ``J^T W r``."""
        ji, jj = jac
        n, nl = self.n, len(self.links)
        m = len(self.fi)
        wp = w[: 2 * m].reshape(m, 2, 1)
        rp = r[: 2 * m].reshape(m, 2, 1)
        wji, wjj = ji * wp, jj * wp
        # per observation 6x6 products, summed per link (its observations are contiguous), then per frame
        st = self._starts
        hii = np.add.reduceat((wji[:, :, :, None] * ji[:, :, None, :]).sum(1), st, axis=0)
        hjj = np.add.reduceat((wjj[:, :, :, None] * jj[:, :, None, :]).sum(1), st, axis=0)
        off = np.add.reduceat((wji[:, :, :, None] * jj[:, :, None, :]).sum(1), st, axis=0) if nl else np.zeros((0, 6, 6))
        gi = np.add.reduceat((wji * rp).sum(1), st, axis=0)
        gj = np.add.reduceat((wjj * rp).sum(1), st, axis=0)
        li, lj = self._li, self._lj
        diag = np.zeros((n, 6, 6))
        np.add.at(diag, li, hii)
        np.add.at(diag, lj, hjj)
        g = np.zeros((n, 6))
        np.add.at(g, li, gi)
        np.add.at(g, lj, gj)
        g = g.ravel()
        # priors: each residual depends on one parameter with derivative 1 / sigma
        o = 2 * m
        wg, rg = w[o : o + 2 * n].reshape(n, 2), r[o : o + 2 * n].reshape(n, 2)
        diag[:, 0, 0] += wg[:, 0] / self.sig_gps**2
        diag[:, 1, 1] += wg[:, 1] / self.sig_gps**2
        g = g.reshape(n, 6)
        g[:, :2] += wg * rg / self.sig_gps
        o += 2 * n
        wt, rt = w[o : o + 2 * n].reshape(n, 2), r[o : o + 2 * n].reshape(n, 2)
        diag[:, 4, 4] += wt[:, 0] / self.sig_tilt**2
        diag[:, 5, 5] += wt[:, 1] / self.sig_tilt**2
        g[:, 4:6] += wt * rt / self.sig_tilt[:, None]
        o += 2 * n
        ws, rs = w[o:], r[o:]
        diag[self.s_idx, 2, 2] += ws / self.sig_s**2
        g[self.s_idx, 2] += ws * rs / self.sig_s
        a6 = np.arange(6)
        rr, cc = np.meshgrid(a6, a6, indexing="ij")
        rows = np.concatenate([(6 * np.arange(n)[:, None, None] + rr).ravel(), (6 * li[:, None, None] + rr).ravel(),
                               (6 * lj[:, None, None] + rr).ravel()])
        cols = np.concatenate([(6 * np.arange(n)[:, None, None] + cc).ravel(), (6 * lj[:, None, None] + cc).ravel(),
                               (6 * li[:, None, None] + cc).ravel()])
        vals = np.concatenate([diag.ravel(), off.ravel(), off.transpose(0, 2, 1).ravel()])
        a = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(6 * n, 6 * n))
        return a, g.ravel()

    def reestimate_sigmas(self, x: Mat, res_m_px: float) -> bool:
        """Robust (MAD) match and GPS noise from the residuals; ``True`` when either moved by > 20 %."""
        P = x.reshape(self.n, 6)
        d = self._project(P, self.fi, self.ui)[0] - self._project(P, self.fj, self.uj)[0]
        d = d * np.exp(-0.5 * (P[self.fi, 2] + P[self.fj, 2]))[:, None]
        changed = False
        if d.size >= 20:
            sp = float(np.clip(1.4826 * np.median(np.abs(d)), 0.2, 10.0))
            changed |= abs(math.log(sp / self.sig_px)) > math.log(1.2)
            self.sig_px = sp
        if self.n >= 10:  # too few frames say nothing about the GPS
            g = np.abs(P[:, :2] - self.gps).ravel()  # against this round's targets
            sg = float(np.clip(1.4826 * np.median(g), 0.25 / res_m_px, 50.0 / res_m_px))
            changed |= abs(math.log(sg / self.sig_gps)) > math.log(1.2)
            self.sig_gps = sg
        return self._reestimate_tilt_prior(P) or changed

    def _reestimate_tilt_prior(self, P: Mat) -> bool:
        """Centre the untagged frames' tilt prior on their median tilt, its spread their MAD (within the prior).

        A camera without a gimbal tilts alike on every line (the cruise pitch, the mounting), so a frame
        that few links hold (the last of a flight) is pulled towards the flight's tilt, not towards nadir.
        """
        u = self.untagged
        if u.sum() < 10:
            return False
        mu = np.median(P[u, 4:6], axis=0)
        spread = float(np.clip(1.4826 * np.median(np.abs(P[u, 4:6] - mu)), math.radians(0.5), self._tilt_max))
        old = float(self.sig_tilt[u][0])
        changed = abs(math.log(spread / old)) > math.log(1.2) or float(np.max(np.abs(mu - self.tilt_mu[u][0]))) > 0.5 * spread
        self.tilt_mu[u] = mu
        self.sig_tilt[u] = spread
        return bool(changed)

    def _track_shift(self, P: Mat, lag_s: float) -> Mat:
        """Per frame, its nadir point minus the image track ``lag_s`` earlier (zero for untimed frames)."""
        d = np.zeros((self.n, 2))
        if lag_s and self.timed.sum() >= 2:
            t = self.times[self.timed]
            d[self.timed] = P[self.timed, :2] - track_at(t, P[self.timed, :2], t - lag_s)
        return d

    def set_gps_lag(self, lag_s: float, x: Mat) -> None:
        """Targets of the GPS priors for the next solve: each fix plus the track's displacement over the lag."""
        self.gps = self.gps_raw + self._track_shift(x.reshape(self.n, 6), lag_s)

    def gps_offsets(self, x: Mat, lag_s: float) -> Mat:
        """Image track at each fix's time minus the fix (global px): the GPS residual of the model."""
        P = x.reshape(self.n, 6)
        return P[:, :2] - self._track_shift(P, lag_s) - self.gps_raw

    def fit_gps_lag(self, x: Mat, params: AdjustParams) -> float:
        """The GPS lag the adjusted nadir points show (:func:`gcs.imagery.gps_lag.estimate_lag`; 0: none)."""
        P = x.reshape(self.n, 6)
        fit = estimate_lag(P[self.timed, :2], self.times[self.timed], self.gps_raw[self.timed], sigma=self.sig_gps,
                           max_lag_s=params.max_gps_lag_s, min_gain=params.gps_lag_min_gain, loss_scale=params.loss_scale)
        logger.debug("adjust: GPS lag %s", fit)
        return fit.lag_s

    def link_rms(self, x: Mat) -> tuple[Mat, Mat]:
        """Per-link and per-frame RMS of the correspondence residuals (frame px)."""
        P = x.reshape(self.n, 6)
        e2 = np.sum((self._project(P, self.fi, self.ui)[0] - self._project(P, self.fj, self.uj)[0]) ** 2, axis=1)
        e2 = e2 * np.exp(-(P[self.fi, 2] + P[self.fj, 2]))
        nl = len(self.links)
        cnt = np.bincount(self.lid, minlength=nl)
        link = np.sqrt(np.bincount(self.lid, e2, minlength=nl) / np.maximum(cnt, 1))
        fcnt = np.bincount(self.fi, minlength=self.n) + np.bincount(self.fj, minlength=self.n)
        fsum = np.bincount(self.fi, e2, minlength=self.n) + np.bincount(self.fj, e2, minlength=self.n)
        frame = np.where(fcnt > 0, np.sqrt(fsum / np.maximum(fcnt, 1)), np.nan)
        return link, frame


def frame_homography(p: npt.ArrayLike, frame: AdjustFrame) -> Mat:
    """Raw file pixels -> global px of a frame with parameters ``p``."""
    x, y, ls, th, dr, dp = (float(v) for v in np.asarray(p, float))
    fx, fy, cx, cy = frame.K
    f = math.sqrt(fx * fy)
    n = _nadir_mats(np.array([frame.K]), np.radians([frame.att0_deg[0]]) + dr, np.radians([frame.att0_deg[1]]) + dp)[0]
    s, ct, st = math.exp(ls), math.cos(th), math.sin(th)
    a = s * np.array([[ct, -st], [st, ct]]) @ np.diag([f / fx, f / fy])
    g = np.eye(3)
    g[:2, :2] = a
    g[:2, 2] = np.array([x, y]) - a @ np.array([cx, cy])
    h = g @ n
    return h / h[2, 2]


def initial_params(H_raw_to_global: Mat, frame: AdjustFrame) -> npt.NDArray[np.float64]:
    """Parameters of a frame from its current transform (tilt deltas start at zero)."""
    cx, cy = frame.K[2], frame.K[3]
    n0 = _nadir_mats(np.array([frame.K]), np.radians([frame.att0_deg[0]]), np.radians([frame.att0_deg[1]]))[0]
    h_img = np.asarray(H_raw_to_global, float) @ np.linalg.inv(n0)
    c, ex, ey = apply_h(h_img, [[cx, cy], [cx + 1.0, cy], [cx, cy + 1.0]])
    jx, jy = ex - c, ey - c
    s = math.sqrt(abs(jx[0] * jy[1] - jx[1] * jy[0]))
    th = math.atan2(jx[1] - jy[0], jx[0] + jy[1])  # rotation of the best similarity to the Jacobian
    return np.array([c[0], c[1], math.log(max(s, 1e-9)), th, 0.0, 0.0])


def solve(frames: list[AdjustFrame], links: list[AdjustLink], params: AdjustParams, *, res_m_px: float,
          sigmas: tuple[float, float] | None = None, gps_lag_s: float = 0.0, max_rounds: int = 4) -> AdjustResult:
    """Solve the adjustment (see the module docstring).

    Parameters
    ----------
    frames : list of AdjustFrame
        Every frame must appear in at least one link (isolated frames have nothing to adjust).
    links : list of AdjustLink
    params : AdjustParams
    res_m_px : float
        Metres per global px (converts the GPS sigma).
    sigmas : (match px, GPS m), optional
        Starting noise levels (default from ``params``; a previous result's estimates when warm).
    gps_lag_s : float
        Starting GPS lag (a previous result's when warm).
    max_rounds : int
        Solves; between them links worse than ``params.max_link_rms_px`` are dropped and, with
        ``params.estimate_sigmas``, the match and GPS noise re-estimated from the residuals
        (robust variance components), so the weights fit the camera and the GPS at hand; with
        ``params.gps_lag`` the GPS lag is re-estimated from the adjusted nadir points.

    Returns
    -------
    AdjustResult
    """
    t0 = time.perf_counter()
    model = _Model(frames, links, params, res_m_px)
    if sigmas is not None:
        model.sig_px, model.sig_gps = float(sigmas[0]), float(sigmas[1]) / res_m_px
    lag = float(gps_lag_s) if params.gps_lag else 0.0
    x = np.concatenate([f.p0 for f in frames]).astype(float)
    model.set_gps_lag(lag, x)
    kept = np.ones(len(links), bool)
    nfev = 0
    link_rms = np.zeros(len(links))
    for rnd in range(max_rounds):
        x_al = align_to_gps(model, x, params.loss_scale)
        if (huber(model.residuals(x_al)[0], params.loss_scale, model.n_pairs)[0]
                < huber(model.residuals(x)[0], params.loss_scale, model.n_pairs)[0]):
            x = x_al
            model.set_gps_lag(lag, x)  # the track's displacements turned with the map
        x, n_ev = levenberg_marquardt(model, x, c=params.loss_scale, max_iter=params.max_nfev)
        nfev += n_ev
        lr, _ = model.link_rms(x)
        link_rms[np.flatnonzero(kept)] = lr
        bad = lr > params.max_link_rms_px
        changed = bool(bad.any())
        if changed:
            idx = np.flatnonzero(kept)
            kept[idx[bad]] = False
            model.set_links([links[k] for k in np.flatnonzero(kept)])
        if params.estimate_sigmas:
            changed |= model.reestimate_sigmas(x, res_m_px)
        if params.gps_lag and model.timed.sum() >= 2 and rnd < max_rounds - 1:  # a new lag needs another solve
            new = model.fit_gps_lag(x, params)
            changed |= abs(new - lag) > 0.05
            lag = new
            model.set_gps_lag(lag, x)
        if not changed:
            break
    lr, frame_rms = model.link_rms(x)
    link_rms[np.flatnonzero(kept)] = lr
    P = x.reshape(len(frames), 6)
    per_frame = np.zeros(len(frames), np.int64)
    for k in np.flatnonzero(kept):
        per_frame[links[k].i] += 1
        per_frame[links[k].j] += 1
    gps_res = np.linalg.norm(model.gps_offsets(x, lag), axis=1)
    dt = time.perf_counter() - t0
    logger.info("adjust: %d frames, %d/%d links, %d evaluations, sigma %.2f px / %.2f m, GPS lag %.2f s, %.2f s",
                len(frames), int(kept.sum()), len(links), nfev, model.sig_px, model.sig_gps * res_m_px, lag, dt)
    return AdjustResult(P, gps_res, frame_rms, link_rms, kept, per_frame, nfev, dt,
                        (model.sig_px, model.sig_gps * res_m_px), lag)
