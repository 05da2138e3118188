"""Independent on-road check for the routing tests: dense sampling, not the supercover code."""

from __future__ import annotations

import itertools

import numpy as np


def offroad_samples(mask: np.ndarray, path, samples_per_px: int = 20) -> list[tuple[float, float]]:
    """Points along ``path`` whose nearest pixel is not road (or outside the raster)."""
    p = np.asarray(path, float).reshape(-1, 2)
    h, w = mask.shape
    bad: list[tuple[float, float]] = []
    for a, b in itertools.pairwise(p):
        n = max(2, int(np.ceil(np.hypot(*(b - a)) * samples_per_px)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        q = a + t * (b - a)
        ij = np.rint(q).astype(int)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        ok = inside.copy()
        ok[inside] = mask[ij[inside, 1], ij[inside, 0]]
        bad.extend(map(tuple, q[~ok]))
    return bad


def assert_on_road(mask: np.ndarray, path) -> None:
    """Fail with the first off-road points if any sample of ``path`` leaves the road."""
    p = np.asarray(path, float).reshape(-1, 2)
    assert len(p) >= 1, "empty path"
    bad = offroad_samples(mask, p) if len(p) > 1 else offroad_samples(mask, np.vstack([p, p]))
    assert not bad, f"{len(bad)} off-road samples, first {bad[:3]}"


def euclid_length(path) -> float:
    p = np.asarray(path, float).reshape(-1, 2)
    return float(sum(np.hypot(*(b - a)) for a, b in itertools.pairwise(p)))
