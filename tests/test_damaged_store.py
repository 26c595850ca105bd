"""The damaged-store part of the bad-input corpus (issue 19 items 1, 8, 9, 10).

Every file of a small database's layout is deleted or truncated in a copy, and ``say`` and
``info --check`` must refuse it: exit 2, a message naming the database and the file, no traceback,
no output left. Then what a build leaves when it dies (a damaged work-folder entry, a writer's
temporary folder), two builds of one output, and a rebuild of the default speaker that is cut short.
"""

from __future__ import annotations

import gc
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from numpy.lib import format as npy_format

import talkinghead
from conftest import GRID4, grid_clip_folder
from talkinghead.cli import main
from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.npz import write_npz

SRC = Path(talkinghead.__file__).resolve().parents[1]
"""The source tree under test, for the processes the tests start."""
PARTS = [
    "speaker.json",
    "frames.parquet",
    "timings.parquet",
    "backgrounds/poses.parquet",
    "patterns.parquet",
    "mouths.zarr/zarr.json",
    "mouths.zarr/images/zarr.json",
    "mouths.zarr/alpha/zarr.json",
    "mouths.zarr/images/c",
    "mouths.zarr/alpha/c",
    "models/pca.npz",
    "models/phone_distance.npz",
    "models/shading.npz",
    "models/aam.npz",
    "models/lips_mediapipe.npz",
    "models/mask3d.npz",
]
"""The layout of the GRID4 database: every file, or (a folder) every file in it."""
TINY = "from talkinghead.analysis.settings import BuildSettings; S = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)"  # fmt: skip


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC)}


def _cli(*argv: str, env: dict[str, str] | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """``talkinghead ARGV`` as a real process."""
    return subprocess.run([sys.executable, "-m", "talkinghead.cli", *argv], capture_output=True, text=True,
                          env=env or _env(), timeout=timeout)  # fmt: skip


@pytest.fixture
def db(tmp_path: Path, grid4_speaker: Path) -> Path:
    """A copy of the GRID4 database to damage."""
    return Path(shutil.copytree(grid4_speaker, tmp_path / "spk"))


@pytest.fixture
def linked(tmp_path: Path, grid4_speaker: Path) -> Path:
    """A copy of the GRID4 database made of hard links (fast): damage it only by :func:`damage`,
    which replaces a file rather than writing into the one it shares with the fixture."""
    return Path(shutil.copytree(grid4_speaker, tmp_path / "spk", copy_function=os.link))


def _files(path: Path) -> list[Path]:
    return sorted(f for f in path.rglob("*") if f.is_file()) if path.is_dir() else [path]


def damage(db: Path, part: str, mode: str) -> None:
    """Delete (``missing``) or cut to half (``truncated``, a new file in its place) every file of ``part``."""
    for f in _files(db / part):
        if mode == "truncated":
            cut = f.with_name(f.name + ".cut")
            cut.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
            os.replace(cut, f)
        else:
            f.unlink()


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``talkinghead ARGV`` in this process (an exception other than the CLI's own fails the test)."""
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_corpus_covers_every_file_of_the_layout(grid4_speaker: Path) -> None:
    covered = {f for part in PARTS for f in _files(grid4_speaker / part)}
    assert all((grid4_speaker / part).exists() for part in PARTS)
    assert set(_files(grid4_speaker)) == covered


@pytest.mark.parametrize("mode", ["missing", "truncated"])
@pytest.mark.parametrize("part", PARTS)
def test_say_and_check_refuse_a_damaged_database(
    linked: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], part: str, mode: str
) -> None:
    db = linked
    damage(db, part, mode)
    out = tmp_path / "out"
    out.mkdir()
    rc, _, err = run(capsys, "say", "Hello there", "--speaker", str(db), "-o", str(out / "hello.mp4"))
    assert rc == 2, err
    assert str(db) in err and part.split("/c")[0] in err and "Traceback" not in err
    assert "restore it" in err
    assert list(out.iterdir()) == []
    rc, stdout, err = run(capsys, "info", "--check", str(db))
    assert rc == 2, err
    assert str(db) in err and part.split("/c")[0] in stdout + err and "Traceback" not in err


def test_a_database_without_its_mouth_images_fails_as_a_process(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The issue's case: every image chunk deleted; ``say`` drew a black mouth and exited 0."""
    for chunk in _files(db / "mouths.zarr/images/c"):
        chunk.unlink()
    r = _cli("say", "Hello there", "--speaker", str(db), "-o", str(tmp_path / "out.mp4"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"{db}: the speaker database is damaged: mouths.zarr/images/c/" in r.stderr
    assert not (tmp_path / "out.mp4").exists() and not list(tmp_path.glob(".out.mp4*"))
    assert main(["info", str(db)]) == 0  # plain info reads no image: it stays fast
    rc, out, err = run(capsys, "info", "--check", str(db))
    assert rc == 2
    assert "damaged: mouths.zarr/images/c/0/0/0/0 (mouth image 0) is missing" in out
    assert "checked mouths.zarr/alpha: 300 chunks" in out and "(300 damaged parts)" in err


def test_check_passes_a_sound_database(grid4_speaker: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(capsys, "info", "--check", str(grid4_speaker))
    assert rc == 0
    assert "checked mouths.zarr/images: 300 chunks" in out and "every part was read whole and is sound" in out
    rc, out, _ = run(capsys, "info", "--check", "--json", str(grid4_speaker))
    report = json.loads(out[: out.index("\n}") + 2])
    assert rc == 0 and report["ok"] and report["damaged"] == []


def _set_frame_invalid(db: Path, row: int) -> None:
    t = pq.read_table(db / "frames.parquet")
    valid = t.column("valid").to_numpy(zero_copy_only=False).copy()
    valid[row] = False
    t = t.set_column(t.schema.get_field_index("valid"), "valid", pa.array(valid))
    pq.write_table(t, db / "frames.parquet")


def test_only_older_databases_may_lack_the_chunks_of_frames_without_a_face(db: Path) -> None:
    """Before ``mouths.every_chunk`` zarr left out the (empty) images of frames without a face."""
    meta = json.loads((db / "speaker.json").read_text())
    assert meta["mouths"]["every_chunk"] is True
    assert len(_files(db / "mouths.zarr/images/c")) == meta["frames"]  # even an empty one is written
    _set_frame_invalid(db, 5)
    (db / "mouths.zarr/images/c/5/0/0/0").unlink()
    with pytest.raises(InputError, match=r"mouths.zarr/images/c/5/0/0/0 \(mouth image 5\) is missing"):
        open_speaker(db).mouths(5)
    del meta["mouths"]["every_chunk"]
    (db / "speaker.json").write_text(json.dumps(meta))
    images, _ = open_speaker(db).mouths(5)
    assert not images.any()  # a frame without a face: its empty image was never written
    (db / "mouths.zarr/images/c/6/0/0/0").unlink()
    with pytest.raises(InputError, match=r"mouth image 6\) is missing"):
        open_speaker(db).mouths(6)


def test_a_chunk_of_another_size_is_damage(db: Path) -> None:
    from numcodecs import Zstd

    (db / "mouths.zarr/images/c/3/0/0/0").write_bytes(Zstd().encode(np.zeros(100, np.uint8).tobytes()))
    with pytest.raises(InputError, match=r"c/3/0/0/0 \(mouth image 3\) holds 100 bytes, not 36864"):
        open_speaker(db).mouths([2, 3])


def _corrupt_middle(path: Path) -> None:
    """Zero a stretch in the middle: the zip directory at the end stays, the CRC of a member breaks."""
    data = bytearray(path.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 512] = bytes(512)
    path.write_bytes(bytes(data))


def test_a_corrupted_model_is_named_when_read(
    db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Item 9: ``evaluate`` broke with a traceback on a damaged ``models/aam.npz``."""
    _corrupt_middle(db / "models/aam.npz")
    speaker = open_speaker(db)  # the cheap check of opening cannot see it
    with pytest.raises(
        InputError, match=rf"{db}: the speaker database is damaged: models/aam.npz is unreadable"
    ):
        speaker.aam()
    rec = grid_clip_folder(tmp_path, ["bbaz4n"], split="dev")
    rc, _, err = run(capsys, "evaluate", "--speaker", str(db), str(rec), "--no-composite")
    assert rc == 2 and "models/aam.npz is unreadable" in err and "restore it" in err
    rc, out, _ = run(capsys, "info", "--check", str(db))
    assert rc == 2 and "models/aam.npz (the aam model) is missing or unreadable" in out


def _killed_build(rec: Path, out: Path) -> None:
    """Start a build of ``rec`` into ``out`` and kill it once a track is in its work folder."""
    code = f"{TINY}; from talkinghead.analysis.build import build_speaker; build_speaker([{str(rec)!r}], {str(out)!r}, settings=S, workers=1, progress=False)"  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", code], env=_env(), start_new_session=True)
    tracks = out.parent / f".{out.name}.work" / "tracks"
    deadline = time.monotonic() + 90
    while not [p for p in tracks.glob("*.npz") if not p.name.startswith(".")]:
        assert proc.poll() is None and time.monotonic() < deadline, "the build ended before it was killed"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()


def _killed_writer(out: Path) -> list[Path]:
    """What a store stage killed while writing leaves: the writer's ``.NAME.building-*`` folder."""
    code = f"import os; from talkinghead.database.writer import SpeakerWriter; SpeakerWriter({str(out)!r}, fps=25); os._exit(9)"  # fmt: skip
    assert subprocess.run([sys.executable, "-c", code], env=_env()).returncode == 9
    return sorted(out.parent.glob(f".{out.name}.building-*"))


def test_resume_redoes_damaged_cache_entries_and_removes_leftovers(tmp_path: Path) -> None:
    """Items 8 and 9: a truncated ``.spk.work/tracks/*.npz`` broke ``--resume`` with a traceback, and
    a killed store stage's ``.spk.building-*`` stayed after the resumed build."""
    from talkinghead.analysis.build import build_speaker
    from talkinghead.analysis.settings import BuildSettings

    rec = grid_clip_folder(tmp_path, GRID4[:1])
    out = tmp_path / "spk"
    _killed_build(rec, out)
    tracks = [p for p in (tmp_path / ".spk.work" / "tracks").glob("*.npz") if not p.name.startswith(".")]
    for p in tracks:
        p.write_bytes(p.read_bytes()[:100])
    assert _killed_writer(out)
    report = build_speaker([rec], out, settings=BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16),
                           workers=1, resume=True, progress=False)  # fmt: skip
    damaged = [w for w in report.warnings if "a damaged entry of the build's work folder" in w]
    assert [w.split(":")[0] for w in damaged] == [str(p) for p in sorted(tracks)]
    assert report.utterances == 1 and open_speaker(out).meta.frames == report.frames
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec", "spk"]  # no work folder, building, lock


def test_a_second_build_of_one_output_is_refused(tmp_path: Path) -> None:
    """Item 10: two builds into one ``-o`` at once said "cache damaged"; the second is refused, and
    leaves what the first is writing alone."""
    from talkinghead.database.lock import build_lock, lock_path

    rec = grid_clip_folder(tmp_path, GRID4[:1])
    out = tmp_path / "spk"
    with build_lock(out):
        live = tmp_path / ".spk.building-live_123"
        (live / "mouths.zarr").mkdir(parents=True)
        r = _cli("build", str(rec), "-o", str(out))
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert f"{out}: another build is writing this speaker database (process {os.getpid()})" in r.stderr
        assert live.is_dir() and lock_path(out).is_file() and not out.exists()
    assert not lock_path(out).exists()


def test_an_interrupted_rebuild_of_the_default_speaker_keeps_the_old_one(
    tmp_path: Path, grid4_speaker: Path
) -> None:
    """Item 10: ``say --rebuild-default`` deleted the default speaker before the new one existed."""
    from talkinghead.studio.corpus import SENTENCES
    from talkinghead.studio.default import FOLDER, DefaultSession, cache_key

    env = {**_env(), "TALKINGHEAD_CACHE": str(tmp_path / "cache"), "TALKINGHEAD_DEFAULT_SENTENCES": "1"}
    final = (
        tmp_path
        / "cache"
        / FOLDER
        / cache_key(DefaultSession(sentences=1, smile=1, smile_after=1, switch=1), list(SENTENCES))
    )
    old = shutil.copytree(grid4_speaker, final / "speaker")
    before = (old / "speaker.json").read_bytes()
    cmd = [
        sys.executable,
        "-m",
        "talkinghead.cli",
        "say",
        "Hi",
        "-o",
        str(tmp_path / "hi.mp4"),
        "--rebuild-default",
    ]
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 90
        while "building the default speaker" not in proc.stderr.readline():
            assert proc.poll() is None and time.monotonic() < deadline, "say ended before the rebuild began"
        deadline = time.monotonic() + 30
        while not (final / ".session.tmp").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    assert (old / "speaker.json").read_bytes() == before
    assert open_speaker(old).meta.frames == 300
    assert not (tmp_path / "hi.mp4").exists()


def test_an_npz_write_interrupted_midway_leaves_no_half_open_archive(tmp_path, monkeypatch):
    """A SIGINT inside numpy's savez leaves its zip archive open; finalised later it must not print a
    traceback (the stderr of a stopped build stays clean), and nothing is written."""
    real, calls, unraisable = npy_format.write_array, [], []

    def interrupted(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(npy_format, "write_array", interrupted)
    monkeypatch.setattr(sys, "unraisablehook", unraisable.append)
    with pytest.raises(KeyboardInterrupt):
        write_npz(tmp_path / "x.npz", {"a": np.zeros(3), "b": np.ones(3)})
    gc.collect()
    assert unraisable == [] and not (tmp_path / "x.npz").exists()
