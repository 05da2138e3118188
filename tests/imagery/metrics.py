"""Accuracy metrics of a mosaic against truth (test/bench helpers; not package code)."""

from __future__ import annotations

import numpy as np

from gcs.imagery.nadir import apply_h


def _similarity_fit(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares similarity src -> dst (Umeyama), as a 3x3 matrix."""
    ms, md = src.mean(0), dst.mean(0)
    s, d = src - ms, dst - md
    cov = d.T @ s / len(src)
    u, sig, vt = np.linalg.svd(cov)
    dd = np.eye(2)
    if np.linalg.det(u @ vt) < 0:
        dd[1, 1] = -1
    r = u @ dd @ vt
    scale = np.trace(np.diag(sig) @ dd) / (s ** 2).sum(1).mean()
    t = md - scale * r @ ms
    m = np.eye(3)
    m[:2, :2] = scale * r
    m[:2, 2] = t
    return m


def frame_errors_px(h_img_to_global: list[np.ndarray], h_ortho_to_image: list[np.ndarray], size, *,
                    ortho_px_per_global_px: float, fit_mask=None) -> np.ndarray:
    """Per-frame RMS corner+centre error (global px) after one best similarity over all (or ``fit_mask``) frames."""
    w, h = size
    pts = np.array([[0, 0], [w, 0], [w, h], [0, h], [w / 2, h / 2]], float)
    mine = [apply_h(H, pts) for H in h_img_to_global]
    truth = [apply_h(np.linalg.inv(T), pts) / ortho_px_per_global_px for T in h_ortho_to_image]
    use = np.ones(len(mine), bool) if fit_mask is None else np.asarray(fit_mask, bool)
    m = _similarity_fit(np.vstack([a for a, u in zip(mine, use) if u]), np.vstack([b for b, u in zip(truth, use) if u]))
    return np.array([np.sqrt(np.mean(np.sum((apply_h(m, a) - b) ** 2, 1))) for a, b in zip(mine, truth)])
