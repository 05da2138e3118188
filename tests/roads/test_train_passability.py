"""tools/train_passability.py: the views of a training world do not depend on what ``--work`` already holds."""

from __future__ import annotations

import pathlib
import sys

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "tools"))

import train_passability as tp  # noqa: E402
import pytest


@pytest.mark.slow
def test_a_world_gives_the_same_views_whether_its_flight_is_rendered_or_reused(tmp_path: pathlib.Path) -> None:
    kw = {"size_m": (240.0, 180.0), "blockages": 3, "block_min_m": 1.0}
    x1, y1 = tp.collect_world(9901, tmp_path, rng=np.random.default_rng(9901), **kw)  # renders world and flight
    assert (tmp_path / "flight_9901" / "truth").is_dir()
    x2, y2 = tp.collect_world(9901, tmp_path, rng=np.random.default_rng(9901), **kw)  # re-uses both
    assert len(y1) > 50 and (y1 == 1).any() and (y1 == 0).any()
    assert np.array_equal(y1, y2) and np.allclose(x1, x2, rtol=0, atol=1e-4)  # up to float rounding (threads)


@pytest.mark.slow
def test_views_are_cached_per_world_and_feature_set(tmp_path: pathlib.Path) -> None:
    x1, y1 = tp._cached_world(9902, tmp_path, 3, 1.0)
    cache = list(tmp_path.glob("views_9902_500x400_b3_m1.npz"))
    assert len(cache) == 1
    stamp = cache[0].stat().st_mtime_ns
    x2, y2 = tp._cached_world(9902, tmp_path, 3, 1.0)
    assert cache[0].stat().st_mtime_ns == stamp and np.array_equal(x1, x2) and np.array_equal(y1, y2)
    assert tp.world_size_m(9902) == (500.0, 400.0) and tp.world_size_m(9901) == (700.0, 500.0)
