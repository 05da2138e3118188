"""The solver of the global adjustment (:mod:`gcs.imagery.adjust`): robust weights, the gauge step, LM.

:func:`levenberg_marquardt` runs Huber-IRLS Levenberg-Marquardt on the sparse normal
equations a :class:`Model` assembles (SuperLU); :func:`align_to_gps` is the exact step
along the map's similarity modes; :func:`huber` weights 2-D residuals by their length.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt
import scipy.sparse
import scipy.sparse.linalg

__all__ = ["Model", "align_to_gps", "huber", "levenberg_marquardt"]

Mat = npt.NDArray[np.float64]


class Model(Protocol):
    """What the solver needs of the adjustment's model."""

    n: int
    gps: Mat
    sig_gps: float
    s_idx: npt.NDArray[np.intp]

    @property
    def n_pairs(self) -> int: ...

    def residuals(self, x: Mat, *, with_jac: bool = False) -> tuple[Mat, tuple[Mat, Mat] | None]: ...

    def normal_equations(self, r: Mat, jac: tuple[Mat, Mat], w: Mat) -> tuple[scipy.sparse.csc_matrix, Mat]: ...


def huber(r: Mat, c: float, n_pairs: int = 0) -> tuple[float, Mat]:
    """Huber cost and IRLS weights of normalised residuals.

    The first ``n_pairs`` pairs of ``r`` are 2-D residuals (a correspondence, a GPS offset, a tilt): their
    loss is that of their length, so it does not depend on the map's orientation (a loss per component
    does, and a map turned against its GPS could lower it); the rest are scalars.
    """
    a = np.abs(r)
    k = 2 * n_pairs
    if k:
        a = a.copy()
        a[:k] = np.repeat(np.hypot(r[:k:2], r[1:k:2]), 2)
    inside = a <= c
    big = np.where(inside, a * a, 2.0 * c * a - c * c)
    if k:  # a pair's cost is counted once, from its length (the repeated entries share it)
        big[:k] = np.where(inside[:k], r[:k] ** 2, 0.5 * big[:k])
    return float(np.sum(big)), np.where(inside, 1.0, c / np.maximum(a, 1e-12))


def align_to_gps(model: Model, x: Mat, c: float) -> Mat:
    """Move the whole map by the robust similarity that best takes its nadir points onto their GPS targets.

    The feature links and the tilt priors do not change under a similarity of every frame, so this is
    the exact step along the map's weakest modes (rotation, scale, shift: pinned by GPS alone), where
    damped Levenberg-Marquardt steps crawl. With trusted heights the scale stays (a rigid motion).
    """
    P = x.reshape(model.n, 6).copy()
    zp = P[:, 0] + 1j * P[:, 1]
    zg = model.gps[:, 0] + 1j * model.gps[:, 1]
    w = np.ones(model.n)
    a, b = 1.0 + 0.0j, 0.0j
    for _ in range(3):  # IRLS with the GPS Huber weights
        mp, mg = np.sum(w * zp) / w.sum(), np.sum(w * zg) / w.sum()
        den = float(np.sum(w * np.abs(zp - mp) ** 2))
        a = complex(np.sum(w * np.conj(zp - mp) * (zg - mg)) / den) if den > 0 else 1.0 + 0.0j
        if len(model.s_idx) or abs(a) == 0.0:
            a = a / abs(a) if abs(a) > 0 else 1.0 + 0.0j
        b = mg - a * mp
        r = np.abs(a * zp + b - zg) / model.sig_gps
        w = np.where(r <= c, 1.0, c / np.maximum(r, 1e-12))
    z = a * zp + b
    P[:, 0], P[:, 1] = z.real, z.imag
    P[:, 2] += math.log(abs(a))
    P[:, 3] += math.atan2(a.imag, a.real)
    return P.ravel()


def levenberg_marquardt(model: Model, x: Mat, *, c: float, max_iter: int, tol: float = 1e-7) -> tuple[Mat, int]:
    """Huber-IRLS Levenberg-Marquardt on the sparse normal equations (SuperLU); returns ``(x, evaluations)``."""
    r, jac = model.residuals(x, with_jac=True)
    cost, w = huber(r, c, model.n_pairs)
    lam, n_ev = 1e-4, 1
    for _ in range(max_iter):
        assert jac is not None
        a, g = model.normal_equations(r, jac, w)
        diag = a.diagonal()
        try:
            step = scipy.sparse.linalg.spsolve(a + scipy.sparse.diags(lam * np.maximum(diag, 1e-9)), -g)
        except RuntimeError:  # singular: damp harder
            lam *= 10.0
            continue
        x_new = x + step
        r_new, jac_new = model.residuals(x_new, with_jac=True)
        cost_new, w_new = huber(r_new, c, model.n_pairs)
        n_ev += 1
        if cost_new <= cost:
            done = cost - cost_new <= tol * max(cost, 1.0)
            x, r, jac, cost, w = x_new, r_new, jac_new, cost_new, w_new
            lam = max(lam / 3.0, 1e-9)
            if done:
                break
        else:
            lam *= 4.0
            if lam > 1e6:
                break
    return x, n_ev
