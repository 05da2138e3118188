"""The time offset between a camera's GPS positions and its exposures, found from the images.

A camera's own GPS (a Canon or Sony with a GPS receiver, a logger merged by time)
often reports where the camera *was* a moment before the exposure: a filtered fix,
a fix one or two seconds stale, a clock offset between the GPS and the shutter.
Along a flight line that is a shift along track by ``lag x speed``; on a lawnmower
it flips sign from one line to the next, so no similarity of the map can absorb it,
and it biases the map's scale (GPS baselines against image displacements) too.

Model: the GPS fix tagged on frame ``k`` (time ``t_k``) is the camera's position at
``t_k - lag``, and is compared with the image track there: the adjusted nadir
points, which the feature links make rigid to a decimetre, interpolated in time
(:func:`track_at`; between frames ``k - 1`` and ``k`` for a positive lag). The
fix's noise is not smoothed away (a resampled GPS track would average two fixes).
:func:`estimate_lag` profiles the lag: for each candidate, the best similarity of
the image track at the fix times onto the fixes and its robust (Huber) cost; the
lag is taken only when it beats "no lag" by a clear margin and lies inside the
search range, else it is zero. A straight line flown at constant speed cannot tell
a lag from a shift along track; the lag is then not found (zero), and nothing is lost.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["LagFit", "estimate_lag", "exposure_positions", "track_at"]

Mat = npt.NDArray[np.float64]


def track_at(t: npt.ArrayLike, xy: npt.ArrayLike, tq: npt.ArrayLike, *, min_span_s: float = 2.0) -> Mat:
    """Positions of a timed track at query times: linear between samples, linear extrapolation past the ends.

    Samples with equal times are averaged (a stale fix repeated on two frames). Past
    either end the track is extended along the chord to the first sample at least
    ``min_span_s`` away from the end (a longer chord: less GPS noise in the slope).

    Parameters
    ----------
    t : (n,) array
        Sample times (s), any order.
    xy : (n, 2) array
        Sample positions.
    tq : (m,) array
        Query times (s).

    Returns
    -------
    (m, 2) array

    Examples
    --------
    >>> track_at([0.0, 2.0, 4.0], [[0, 0], [2, 0], [4, 2]], [1.0, 5.0]).round(2).tolist()
    [[1.0, 0.0], [5.0, 3.0]]
    """
    t = np.asarray(t, float)
    xy = np.asarray(xy, float).reshape(-1, 2)
    tq = np.asarray(tq, float)
    u, inv = np.unique(t, return_inverse=True)
    pu = np.zeros((len(u), 2))
    np.add.at(pu, inv, xy)
    pu /= np.bincount(inv, minlength=len(u))[:, None]
    if len(u) == 1:
        return np.repeat(pu, len(tq), axis=0)
    out = np.column_stack([np.interp(tq, u, pu[:, 0]), np.interp(tq, u, pu[:, 1])])
    for end, inner in ((0, 1), (len(u) - 1, len(u) - 2)):
        past = tq < u[0] if end == 0 else tq > u[-1]
        if not past.any():
            continue
        far = np.flatnonzero(np.abs(u - u[end]) >= min_span_s)
        j = (far[-1] if end else far[0]) if far.size else inner  # the nearest sample >= min_span_s away
        slope = (pu[end] - pu[j]) / (u[end] - u[j])
        out[past] = pu[end] + (tq[past] - u[end])[:, None] * slope
    return out


def _similarity_residuals(p: Mat, g: Mat, w: Mat) -> Mat:
    """Residuals ``S(p) - g`` of the weighted least-squares similarity ``S`` taking ``p`` onto ``g``."""
    sw = w.sum()
    mp, mg = (w[:, None] * p).sum(0) / sw, (w[:, None] * g).sum(0) / sw
    zp = (p[:, 0] - mp[0]) + 1j * (p[:, 1] - mp[1])
    zg = (g[:, 0] - mg[0]) + 1j * (g[:, 1] - mg[1])
    den = float(np.sum(w * np.abs(zp) ** 2))
    c = complex(np.sum(w * np.conj(zp) * zg) / den) if den > 0 else 1.0 + 0.0j
    z = c * zp - zg
    return np.column_stack([z.real, z.imag])


def _huber_cost(r: Mat, c: float) -> tuple[float, Mat]:
    """Huber cost of 2-D normalised residuals (by their length: rotation invariant) and their IRLS weights."""
    a = np.hypot(r[:, 0], r[:, 1])
    cost = float(np.sum(np.where(a <= c, a * a, 2.0 * c * a - c * c)))
    return cost, np.where(a <= c, 1.0, c / np.maximum(a, 1e-12))


def _profile_cost(p: Mat, t: Mat, gps: Mat, lag: float, sigma: float, c: float) -> float:
    """Robust cost of the best similarity of the image track ``lag`` before the frames onto their fixes."""
    q = track_at(t, p, t - lag)
    w = np.ones(len(p))
    cost = 0.0
    for _ in range(3):  # IRLS: GPS outliers must not steer the similarity
        cost, w = _huber_cost(_similarity_residuals(q, gps, w) / sigma, c)
    return cost


class LagFit:
    """Result of :func:`estimate_lag`: ``lag_s`` (0 when not found), ``gain`` (cost units), ``reason``."""

    __slots__ = ("gain", "lag_s", "reason")

    def __init__(self, lag_s: float, gain: float, reason: str) -> None:
        self.lag_s, self.gain, self.reason = lag_s, gain, reason

    def __repr__(self) -> str:
        return f"LagFit(lag_s={self.lag_s:.2f}, gain={self.gain:.1f}, reason={self.reason!r})"


def estimate_lag(p: npt.ArrayLike, t: npt.ArrayLike, gps: npt.ArrayLike, *, sigma: float, max_lag_s: float = 8.0,
                 step_s: float = 0.25, min_gain: float = 9.0, loss_scale: float = 2.0, min_frames: int = 10) -> LagFit:
    """GPS lag (s) of a flight from its adjusted nadir points.

    Parameters
    ----------
    p : (n, 2) array
        Adjusted nadir points (any metric-proportional frame, e.g. global px).
    t : (n,) array
        Frame times (s).
    gps : (n, 2) array
        Tagged GPS positions in the frame of ``p``.
    sigma : float
        GPS noise per axis in the units of ``p`` (normalises the cost).
    max_lag_s, step_s : float
        Search range ``[-max_lag_s, max_lag_s]`` and grid step; the minimum is refined by a parabola.
    min_gain : float
        Cost decrease (sum of squared normalised residuals) over "no lag" needed to accept a lag:
        9 is three standard deviations for one parameter.
    loss_scale : float
        Huber threshold in sigmas.
    min_frames : int

    Returns
    -------
    LagFit
        ``lag_s > 0``: the GPS reports where the camera was ``lag_s`` before the exposure.
    """
    p, gps, t = np.asarray(p, float).reshape(-1, 2), np.asarray(gps, float).reshape(-1, 2), np.asarray(t, float)
    if len(p) < min_frames or len(np.unique(t)) < min_frames:
        return LagFit(0.0, 0.0, f"fewer than {min_frames} timed frames")
    grid = np.arange(-max_lag_s, max_lag_s + 0.5 * step_s, step_s)
    costs = np.array([_profile_cost(p, t, gps, float(lag), sigma, loss_scale) for lag in grid])
    k = int(np.argmin(costs))
    if k in (0, len(grid) - 1):
        return LagFit(0.0, 0.0, f"no minimum within +-{max_lag_s:g} s")
    c0 = _profile_cost(p, t, gps, 0.0, sigma, loss_scale)
    den = costs[k - 1] - 2.0 * costs[k] + costs[k + 1]
    lag = float(grid[k] + (0.5 * step_s * (costs[k - 1] - costs[k + 1]) / den if den > 0 else 0.0))
    gain = c0 - min(costs[k], _profile_cost(p, t, gps, lag, sigma, loss_scale))
    if gain < min_gain:
        return LagFit(0.0, float(gain), f"not significant (cost gain {gain:.1f} < {min_gain:g})")
    return LagFit(lag, float(gain), "found")


def exposure_positions(t: npt.ArrayLike, en_m: npt.ArrayLike, nadir_px: npt.ArrayLike, res_m_px: float,
                       lag_s: float) -> Mat:
    """Each frame's GPS position (E, N) at its exposure: its fix plus the image track's motion over the lag.

    Parameters
    ----------
    t : (n,) array
        Frame times (s); ``nan`` for an untimed frame (its fix is kept).
    en_m : (n, 2) array
        The fixes (easting, northing).
    nadir_px : (n, 2) array
        The adjusted nadir points in the north-up global grid (x east, y south).
    res_m_px : float
        Metres per global px.
    lag_s : float
        The GPS lag (0: the fixes as they are).
    """
    t = np.asarray(t, float)
    en = np.array(en_m, float).reshape(-1, 2)
    timed = np.isfinite(t)
    if lag_s and timed.sum() >= 2:
        c = np.asarray(nadir_px, float).reshape(-1, 2)[timed]
        d = (c - track_at(t[timed], c, t[timed] - lag_s)) * res_m_px
        en[timed] += np.column_stack([d[:, 0], -d[:, 1]])  # global px run east and south
    return en
