"""Fixtures of the imagery tests: a synthetic ortho from real tiles and rendered sequences with truth."""

from __future__ import annotations

import pathlib

import numpy as np
import pytest

from tests.conftest import shared_path
from tests.imagery import synth


@pytest.fixture(scope="session")
def ortho() -> synth.Ortho:
    """A 3200x1600 px, 0.1 m/px north-up ortho made of real aerial tiles."""
    return synth.make_ortho(shared_path("roads_eth_cil", "images"))


@pytest.fixture(scope="session")
def sequence(ortho: synth.Ortho, tmp_path_factory: pytest.TempPathFactory) -> list[synth.Shot]:
    """Two lawnmower lines of 14 frames (640x480, 60 m AGL, 2 m GPS noise, 2 deg wobble)."""
    out = tmp_path_factory.mktemp("seq")
    poses = synth.lawnmower(ortho, n_lines=2, per_line=14)
    return synth.render_sequence(ortho, out, poses, rng=np.random.default_rng(7), gps_noise_m=2.0)


@pytest.fixture(scope="session")
def brighton_dir() -> pathlib.Path:
    """The 18 real DJI frames."""
    return shared_path("aerial_brighton_beach", "images")
