"""The analysis pipeline end to end on small slices of real recordings (GRID s1, VidTIMIT, HDTF)."""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from talkinghead.analysis.build import build_speaker
from talkinghead.analysis.settings import BuildSettings
from talkinghead.database.store import open_speaker
from talkinghead.export.video import write_video
from talkinghead.speech.audio import load_audio
from talkinghead.vision.video import read_frames

GRID_CLIPS = ["bbaf2n", "bbaf5a", "bbal8p"]
SMALL = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)


def grid_folder(tmp_path: Path, grid_train: Path, names=GRID_CLIPS) -> Path:
    from conftest import grid_clip_folder

    return grid_clip_folder(tmp_path, list(names))


@pytest.fixture
def grid_train():
    from conftest import data_path

    return data_path("grid_s1", "train")


def test_build_grid_slice_and_info(tmp_path, grid_train):
    rec = grid_folder(tmp_path, grid_train)
    report = build_speaker([rec], tmp_path / "spk", settings=SMALL, workers=1, progress=False)
    assert report.utterances == 3 and not report.skipped
    spk = open_speaker(tmp_path / "spk")
    f = spk.frames
    assert len(f) == report.frames == 225
    assert f.valid.all()
    images, _ = spk.mouths(slice(0, 5))
    assert images.shape == (5, 96, 128, 3)
    # closures: every frame labelled b/p/m in the middle of its segment is (nearly) closed
    mid = [
        i
        for i in range(1, len(f) - 1)
        if f.phone[i] in ("b", "p", "m") and f.phone[i - 1] == f.phone[i + 1] == f.phone[i]
    ]
    assert mid and np.mean(f.inner_height[mid] < 1.5) >= 0.8
    # open vowels are open
    opened = [i for i in range(len(f)) if f.phone[i] in ("aa", "ae", "ay", "aw")]
    assert opened and np.median(f.inner_height[opened]) > 3
    out = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", "info", str(tmp_path / "spk"), "--json"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    data = json.loads(out.stdout)
    assert data["frames"] == 225 and data["utterances"] == 3 and data["fps"] == 25
    assert data["mouth_size"] == [128, 96]
    assert sum(data["phones"].values()) == 225
    assert "pca_explained_variance" in data


def test_bad_recordings_are_skipped_with_reasons(tmp_path, grid_train):
    rec = grid_folder(tmp_path, grid_train, names=GRID_CLIPS[:2])
    src = grid_train / "bbaf2n.mpg"
    frames = list(itertools.islice(read_frames(src), 50))
    audio = load_audio(src, rate=None)
    # no face: the frames blanked
    write_video(rec / "noface.mp4", [np.full_like(f, 128) for f in frames], 25, audio)
    (rec / "noface.txt").write_text("bin blue at f two now")
    # a transcript that does not match the audio
    write_video(rec / "mismatch.mp4", frames, 25, audio)
    (rec / "mismatch.txt").write_text(" ".join(["extraordinary"] * 30))
    # corrupt media
    (rec / "corrupt.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + os.urandom(4000))
    # two faces side by side
    write_video(rec / "twofaces.mp4", [np.hstack([f, f]) for f in frames], 25, audio)
    (rec / "twofaces.txt").write_text("bin blue at f two now")
    report = build_speaker([rec], tmp_path / "spk", settings=SMALL, workers=2, progress=False)
    reasons = {s.utterance: s.reason for s in report.skipped}
    assert set(reasons) == {"noface", "mismatch", "corrupt"}, reasons  # another frame rate: test_footage
    assert "no face" in reasons["noface"]
    assert "does not match" in reasons["mismatch"] or "too short" in reasons["mismatch"]
    assert "corrupt.mp4" in reasons["corrupt"]
    assert any("twofaces" in w and "two faces" in w for w in report.warnings)
    assert report.utterances == 3  # two GRID clips and the two-face clip
    assert open_speaker(tmp_path / "spk").frames.valid.sum() > 0


def _tables_equal(a: Path, b: Path) -> None:
    fa, fb = open_speaker(a), open_speaker(b)
    assert fa.table.equals(fb.table)
    ia, _ = fa.mouths(slice(None))
    ib, _ = fb.mouths(slice(None))
    assert np.array_equal(ia, ib)


def test_killed_build_resumes_to_the_same_database(tmp_path, grid_train):
    rec = grid_folder(tmp_path, grid_train)
    one_go = tmp_path / "one"
    build_speaker([rec], one_go, settings=SMALL, workers=1, progress=False)
    target = tmp_path / "two"
    code = (
        "import sys; from talkinghead.analysis.build import build_speaker; from talkinghead.analysis.settings import BuildSettings;"
        f"build_speaker([{str(rec)!r}], {str(target)!r}, settings=BuildSettings(aam_training=20, aam_max_iter=4,"
        " pca_components=16), workers=1, progress=False)"
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    work = tmp_path / ".two.work"
    deadline = time.monotonic() + 120

    def finished_tracks() -> list[Path]:  # a killed writer may leave its hidden temp file
        return [p for p in (work / "tracks").glob("*.npz") if not p.name.startswith(".")]

    while time.monotonic() < deadline and len(finished_tracks()) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = {p.name: p.stat().st_mtime_ns for p in finished_tracks()}
    assert len(finished) >= 2 and not target.exists()
    report = build_speaker([rec], target, settings=SMALL, workers=1, resume=True, progress=False)
    assert report.reused >= len(finished)
    _tables_equal(one_go, target)
    assert not work.exists()


def test_resume_after_a_finished_stage_redoes_nothing(tmp_path, grid_train, monkeypatch):
    """With the track stage finished, a resumed build never runs the tracker again."""
    rec = grid_folder(tmp_path, grid_train, names=GRID_CLIPS[:2])
    import talkinghead.analysis.build as build

    calls = []
    real = build.track_recording

    def counting(r, *args):
        calls.append(r.id)
        return real(r, *args)

    monkeypatch.setattr(build, "track_recording", counting)

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(build, "train_aam", boom)
    with pytest.raises(KeyboardInterrupt):
        build_speaker([rec], tmp_path / "spk", settings=SMALL, workers=1, progress=False)
    assert sorted(calls) == sorted(GRID_CLIPS[:2])
    monkeypatch.undo()
    monkeypatch.setattr(build, "track_recording", counting)
    build_speaker([rec], tmp_path / "spk", settings=SMALL, workers=1, resume=True, progress=False)
    assert len(calls) == 2
    shutil.rmtree(tmp_path / "spk")


def _cli(*args: str) -> tuple[int, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True, timeout=300
    )
    return proc.returncode, proc.stderr


def test_build_and_info_refuse_bad_arguments(tmp_path):
    code, err = _cli("build", str(tmp_path / "nothing"), "-o", str(tmp_path / "spk"))
    assert code == 2 and "no such folder" in err
    (tmp_path / "empty").mkdir()
    code, err = _cli("build", str(tmp_path / "empty"), "-o", str(tmp_path / "spk"))
    assert code == 2 and "no videos" in err
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    (tmp_path / "v").mkdir()
    (tmp_path / "v" / "a.mp4").write_bytes(b"x")
    code, err = _cli("build", str(tmp_path / "v"), "-o", str(other))
    assert code == 2 and "not a speaker database" in err
    assert (other / "notes.txt").read_text() == "mine"
    code, err = _cli("build", str(tmp_path / "v"), "-o", str(tmp_path / "spk"), "--mouth-size", "12x9")
    assert code == 2 and "mouth-size" in err
    code, err = _cli("info", str(tmp_path / "missing"))
    assert code == 2 and "talkinghead build" in err


def test_manifest_with_unknown_field_is_refused(tmp_path):
    m = tmp_path / "plan.jsonl"
    m.write_text('{"video": "a.mp4", "mood": "happy"}\n')
    code, err = _cli("build", str(m), "-o", str(tmp_path / "spk"))
    assert code == 2 and "unknown fields" in err and "plan.jsonl:1" in err


def test_manifest_build_with_a_missing_video(tmp_path, grid_train):
    m = tmp_path / "plan.jsonl"
    rows = [
        {"video": str(grid_train / "bbaf2n.mpg"), "text": "bin blue at f two now", "expression": "neutral"},
        {"video": str(grid_train / "bbaf5a.mpg"), "text": "bin blue at f five again", "expression": "smile"},
        {"video": str(tmp_path / "gone.mp4"), "text": "hello"},
    ]
    m.write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    report = build_speaker([m], tmp_path / "spk", settings=SMALL, workers=1, progress=False)
    assert report.utterances == 2
    assert [s.utterance for s in report.skipped] == ["gone"] and "no such file" in report.skipped[0].reason
    f = open_speaker(tmp_path / "spk").frames
    assert set(np.unique(f.expression)) == {"neutral", "smile"}


def test_exact_timing_sidecar_is_used_instead_of_alignment(tmp_path, grid_train):
    from talkinghead.analysis.recordings import discover
    from talkinghead.analysis.track import track_recording
    from talkinghead.speech.timing import Segment, Timing

    folder = grid_folder(tmp_path, grid_train, names=GRID_CLIPS[:1])
    video = next(folder.glob("*.mpg"))
    duration = load_audio(video).duration
    exact = Timing(duration, (Segment("bin", 0.5, 0.9),),
                   (Segment("sil", 0.0, 0.5), Segment("b", 0.5, 0.6), Segment("ih", 0.6, 0.9), Segment("sil", 0.9, duration)))  # fmt: skip
    (folder / f"{video.stem}.timing.json").write_text(json.dumps(exact.to_dict()))
    (rec,) = discover([folder])
    assert rec.timing is not None
    got = Timing.from_dict(track_recording(rec).timing)
    assert [p.label for p in got.phones] == ["sil", "b", "ih", "sil"]  # not the aligner's "bin blue at …"
    assert got.phones[1].start == pytest.approx(0.5, abs=1e-3)


@pytest.mark.parametrize(
    ("change", "needle"),
    [
        (lambda d: d["phones"].__setitem__(1, {"phone": "xx", "start": 0.5, "end": 0.6}), "unknown phones"),
        (lambda d: d["phones"].__setitem__(1, {"phone": "b", "start": 0.55, "end": 0.6}), "without gaps"),
        (lambda d: d.__setitem__("duration", 9.0), "is it the timing of this recording"),
    ],
)
def test_bad_timing_sidecars_are_refused(tmp_path, change, needle):
    from talkinghead.analysis.recordings import discover, read_timing
    from talkinghead.errors import InputError

    data = {"duration": 1.0, "words": [], "phones": [{"phone": "sil", "start": 0.0, "end": 0.5},
            {"phone": "b", "start": 0.5, "end": 0.6}, {"phone": "sil", "start": 0.6, "end": 1.0}]}  # fmt: skip
    change(data)
    path = tmp_path / "a.timing.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InputError, match=needle):
        read_timing(path, 1.0)
    (tmp_path / "m.jsonl").write_text(json.dumps({"video": "a.mp4", "timing": "missing.timing.json"}) + "\n")
    with pytest.raises(InputError, match="does not exist"):
        discover([tmp_path / "m.jsonl"])


def test_build_corrects_a_recording_whose_sound_is_early(tmp_path, grid_train):
    # One clip's audio as a sidecar .wav, 200 ms early (its start cut): the build finds the offset
    # from lips and loudness, says so, and puts the phones back on the mouths they belong to. (A 3 s
    # clip is a hard case, resolved for about 3 in 4 clips and offsets: benchmarks/avsync.py.)
    from talkinghead.speech.align import align_audio
    from talkinghead.speech.audio import delayed, write_wav
    from talkinghead.speech.timing import SILENCE

    rec = grid_folder(tmp_path, grid_train, names=["bbaf2n", "bbaf5a"])
    audio = load_audio(grid_train / "bbaf2n.mpg")
    write_wav(delayed(audio, -0.2), rec / "bbaf2n.wav")
    report = build_speaker([rec], tmp_path / "spk", settings=SMALL, workers=1, progress=False)
    assert any(w.startswith("bbaf2n: the sound comes 200 ms before the mouth") for w in report.warnings)
    spk = open_speaker(tmp_path / "spk")
    offsets = {s.utterance: s.av_offset_s for s in spk.meta.sources}
    assert offsets == {"bbaf2n": pytest.approx(-0.2, abs=0.041), "bbaf5a": 0.0}
    from talkinghead.database.info import info

    assert list(info(spk)["av_offsets"]) == ["bbaf2n"]
    f = spk.frames
    rows = np.flatnonzero(f.utterance == "bbaf2n")
    words = [w for w in (grid_train / "bbaf2n.align").read_text().split()[2::3] if w not in ("sil", "sp")]
    truth = np.asarray(align_audio(audio, " ".join(words)).phones_at_frames(25, len(rows)))
    speech = truth != SILENCE
    assert np.mean(f.phone[rows][speech] == truth[speech]) > 0.8


def test_cli_build_of_a_small_database_reports_it(tmp_path, grid_train, capsys):
    from talkinghead.cli import main

    rec = grid_folder(tmp_path, grid_train, names=GRID_CLIPS[:2])
    assert main(["build", str(rec), "-o", str(tmp_path / "spk"), "--workers", "1"]) == 0
    err = capsys.readouterr().err
    assert "2 utterances, 150 frames" in err
    # optimising a few minutes' own sentences does not carry to others (benchmarks/small_defaults.py)
    assert "optimize" not in err
