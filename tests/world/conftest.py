"""Small worlds shared by the world/camera tests (generated once per session, in tmp dirs)."""

from __future__ import annotations

import pytest

from sitl.world import generate_world, load_world

SMALL = dict(seed=7, size_m=(300.0, 200.0), gsd_m=0.2, blockages=3)


@pytest.fixture(scope="session")
def small_world_dir(tmp_path_factory):
    """A 300 x 200 m world at 0.2 m/px (seed 7, 3 blockages requested)."""
    d = tmp_path_factory.mktemp("world_small")
    generate_world(d, **SMALL)
    return d


@pytest.fixture(scope="session")
def small_world(small_world_dir):
    """The loaded small world."""
    return load_world(small_world_dir)
