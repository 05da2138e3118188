"""Shared fixtures: paths to the shared real data, free ports, simulated vehicles."""

from __future__ import annotations

import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> pathlib.Path:
    """``../shared/data`` beside the repo, or skip with the reason."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"shared data not found at {SHARED_DATA} (it is not part of a fresh clone)")
    return SHARED_DATA


def shared_path(*parts: str) -> pathlib.Path:
    """Return a path under the shared data, skipping the test if it is absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"shared data not found: {p} (it is not part of a fresh clone)")
    return p
