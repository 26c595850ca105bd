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


def assert_pngs(folder: Path, names: list[str] | tuple[str, ...]) -> None:
    """Each of ``names`` in ``folder`` is a PNG of a real plot (over 20 kB)."""
    for name in names:
        data = (folder / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name


def assert_bad_output_folders_refused(tmp_path: Path, capsys, monkeypatch, command: list[str]) -> None:
    """``command -o DIR`` exits 2 naming the fault for a DIR that is not empty, is a file, has no
    parent, or cannot be written, and leaves everything as it was."""
    from talkinghead import files
    from talkinghead.cli import main

    full = tmp_path / "full"
    full.mkdir()
    (full / "x.txt").write_text("keep")
    afile = tmp_path / "afile"
    afile.write_text("")
    for out, words in (
        (full, "is not empty"),
        (afile, "is a file"),
        (tmp_path / "no" / "dir", "does not exist"),
    ):
        assert main([*command, "-o", str(out)]) == 2
        assert words in capsys.readouterr().err
    assert (full / "x.txt").read_text() == "keep" and not (tmp_path / "no").exists()
    monkeypatch.setattr(files.os, "access", lambda *_: False)
    assert main([*command, "-o", str(tmp_path / "new")]) == 2
    assert "not writable" in capsys.readouterr().err and not (tmp_path / "new").exists()
