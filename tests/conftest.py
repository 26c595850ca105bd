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


def grid_clip_folder(root: Path, names: list[str], split: str = "train") -> Path:
    """A folder of symlinks to GRID clips and their .align transcripts (skips without the data)."""
    src = data_path("grid_s1", split)
    rec = root / "rec"
    rec.mkdir(exist_ok=True)
    for n in names:
        for suffix in (".mpg", ".align"):
            (rec / f"{n}{suffix}").symlink_to(src / f"{n}{suffix}")
    return rec


GRID4 = ["bbaf2n", "bbaf5a", "bbal8p", "bbas3a"]
"""Four GRID s1 train clips: the small real database most tests read."""


@pytest.fixture(scope="session")
def grid4_speaker(tmp_path_factory) -> Path:
    """The speaker database of :data:`GRID4`, built once per test session (read it, never change it)."""
    return build_tiny_speaker(tmp_path_factory.mktemp("grid4"), GRID4)


def build_tiny_speaker(root: Path, names: list[str]) -> Path:
    """A small real speaker database from a few GRID train clips (light AAM and PCA settings)."""
    from talkinghead.analysis.build import build_speaker
    from talkinghead.analysis.settings import BuildSettings

    settings = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)
    out = root / "spk"
    build_speaker([grid_clip_folder(root, names)], out, settings=settings, workers=1, progress=False)
    return out
