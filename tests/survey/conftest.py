"""Fixtures for the survey tests: a small simulator world (engineer C's generator)."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def world_roads(tmp_path_factory):
    """``(prior_roads.geojson path, world.json dict)`` of a 400 x 300 m world with one blockage."""
    world = pytest.importorskip("sitl.world.world")
    out = tmp_path_factory.mktemp("world")
    meta = world.generate_world(out, seed=3, size_m=(400.0, 300.0), gsd_m=0.5, blockages=1)
    return out / "prior_roads.geojson", meta
