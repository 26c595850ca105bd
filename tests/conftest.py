"""Shared fixtures: the real recordings in ../shared/data (skipped with a reason when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

DATA = Path(os.environ.get("TALKINGHEAD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def data_path(*parts: str) -> Path:
    """A file under the shared data folder; skips the test when it is not there."""
    p = DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"needs the shared recordings: {p} is absent (set TALKINGHEAD_DATA to their folder)")
    return p


@pytest.fixture
def grid_dev() -> Path:
    return data_path("grid_s1", "dev")


@pytest.fixture
def vidtimit() -> Path:
    return data_path("vidtimit_fadg0")


@pytest.fixture
def hdtf() -> Path:
    return data_path("hdtf")
