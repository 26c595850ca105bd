"""`talkinghead say` end to end on a tiny real speaker database, and its refusals."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import av
import pytest


@pytest.fixture(scope="module")
def speaker(grid4_speaker: Path) -> Path:
    return grid4_speaker


def run(*args: str) -> tuple[int, str]:
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True, timeout=300
    )
    return proc.returncode, proc.stderr


def streams(path: Path) -> dict[str, float]:
    with av.open(str(path)) as c:
        out = {s.type: float(s.duration * s.time_base) for s in c.streams}
        out["frames"] = sum(1 for _ in c.decode(video=0))
    return out


def test_say_text_writes_video_with_audio_timeline_and_cues(speaker, tmp_path):
    out, tl, cues = tmp_path / "hi.mp4", tmp_path / "hi.json", tmp_path / "hi.tsv"
    code, err = run("say", "Bin blue at f two now. <break time='300ms'/> Place red by b.", "--speaker", str(speaker),
                    "-o", str(out), "--timeline", str(tl), "--cues", str(cues))  # fmt: skip
    assert code == 0, err
    s = streams(out)
    assert abs(s["video"] - s["audio"]) <= 1 / 25 + 0.03  # audio and video in sync within a frame
    timeline = json.loads(tl.read_text())
    assert len(timeline["frames"]) == s["frames"]
    assert timeline["segments"][0][0] == 0 and timeline["segments"][-1][1] == s["frames"]
    assert {f["phone"] for f in timeline["frames"]} >= {"b", "sil"}
    lines = cues.read_text().splitlines()
    # "Bin …": the b's closure takes piper's short pause before it (closed lips: Rhubarb's A)
    assert lines[0].split("\t")[1] == "A" and all(line.split("\t")[1] in "ABCDEFGHX" for line in lines)


def test_say_with_recorded_speech(speaker, tmp_path):
    from conftest import data_path

    clip = data_path("grid_s1", "dev", "bbaz4n.mpg")
    out, cues = tmp_path / "rec.mp4", tmp_path / "rec.json"
    code, err = run("say", "--audio", str(clip), "--transcript", "bin blue at z four now", "--speaker", str(speaker),
                    "-o", str(out), "--cues", str(cues))  # fmt: skip
    assert code == 0, err
    s = streams(out)
    assert s["frames"] == 75
    data = json.loads(cues.read_text())
    assert data["mouthCues"][0]["value"] == "X" and data["metadata"]["duration"] > 2.9


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["hello", "--speaker", "SPK", "--rebuild-default"], "--rebuild-default"),
        (["", "--speaker", "SPK"], "empty"),
        (["<prosody motion='wobble'>hi</prosody>", "--speaker", "SPK"], "column"),
        (["say zxqvv", "--speaker", "SPK"], "zxqvv"),
        (["hello", "--speaker", "MISSING"], "talkinghead build"),
        (["hello", "--speaker", "SPK", "--cues", "OUT.txt"], ".json or .tsv"),
    ],
)
def test_say_refuses_bad_input_without_output(speaker, tmp_path, args, needle):
    out = tmp_path / "x.mp4"
    args = [
        a.replace("SPK", str(speaker))
        .replace("MISSING", str(tmp_path / "none"))
        .replace("OUT", str(tmp_path / "c"))
        for a in args
    ]
    code, err = run("say", *args, "-o", str(out))
    assert code == 2, err
    assert needle in err
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".x.mp4")]


def test_say_refuses_damaged_database_and_unwritable_output(speaker, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(speaker, broken)
    (broken / "frames.parquet").unlink()
    code, err = run("say", "hello", "--speaker", str(broken), "-o", str(tmp_path / "x.mp4"))
    assert code == 2 and "frames.parquet" in err
    code, err = run("say", "hello", "--speaker", str(speaker), "-o", str(tmp_path / "no" / "x.mp4"))
    assert code == 2 and "does not exist" in err


def test_evaluate_left_out_clip_and_refuse_a_database_clip(speaker, tmp_path):
    from conftest import data_path

    dev = tmp_path / "dev"
    dev.mkdir()
    for suffix in (".mpg", ".align"):
        (dev / f"bbaz4n{suffix}").symlink_to(data_path("grid_s1", "dev", f"bbaz4n{suffix}"))
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", "evaluate", "--speaker", str(speaker), str(dev), "--json",
         "--plots", str(tmp_path / "plots")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)
    assert report["recordings"] == 1
    us = report["summary"]["unit_selection"]
    assert us["r_h"] is not None and -1 <= us["r_h"] <= 1
    assert set(report["summary"]) == {"unit_selection", "target_only", "viseme_images", "heard_target_only"}
    assert (tmp_path / "plots" / "bbaz4n.png").stat().st_size > 1000
    # the rendered selection's look beside the recording's: same speaker, same studio, same figures
    look = report["composite"]
    assert look["real"]["frames"] == look["synthesized"]["frames"] == 75
    for k in ("seam_excess", "seam_flicker", "sharpness"):
        assert 0.3 < look["ratio"][k] < 3.0, (k, look)
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", "evaluate", "--speaker", str(speaker), str(dev), "--json",
         "--no-composite"],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0 and json.loads(proc.stdout)["composite"] is None
    inside = tmp_path / "inside"
    inside.mkdir()
    for suffix in (".mpg", ".align"):
        (inside / f"bbaf2n{suffix}").symlink_to(data_path("grid_s1", "train", f"bbaf2n{suffix}"))
    code, err = run("evaluate", "--speaker", str(speaker), str(inside))
    assert code == 2 and "part of the speaker database" in err


def test_say_checks_a_10000_word_text_before_speaking_any_of_it(speaker, tmp_path):
    text = tmp_path / "long.txt"
    text.write_text("Place the blue box by the window now. " * 1250 + "Then say zxqvv.", encoding="utf-8")
    out = tmp_path / "long.mp4"
    code, err = run("say", "--text-file", str(text), "--speaker", str(speaker), "-o", str(out))
    assert code == 2 and "zxqvv" in err, err
    assert list(tmp_path.iterdir()) == [text]  # nothing written, not even a partial video


def test_long_text_is_spoken_and_rendered_in_parts_in_sync(speaker, tmp_path):
    from talkinghead.database.store import open_speaker
    from talkinghead.export.video import VideoWriter
    from talkinghead.synthesis.pipeline import Synthesizer

    synth = Synthesizer(open_speaker(speaker), junctions="blend")
    text = "Bin blue at f two now. Place red by b again. <break time='300ms'/> Lay white with m soon please."
    out = tmp_path / "parts.mp4"
    frames = 0
    words = []
    with VideoWriter(out, synth.speaker.fps) as video:
        for plan in synth.stream_text(text, words=6):
            assert len(plan.audio.samples) == round(plan.frame_count / plan.fps * plan.audio.rate)
            video.add_audio(plan.audio)
            for frame in synth.frames(plan, start=video.frames):
                video.add_frame(frame)
            frames += plan.frame_count
            words.append([w.label for w in plan.timing.words])
    assert len(words) == 3 and [w for ws in words for w in ws][:3] == ["bin", "blue", "at"]
    s = streams(out)
    assert s["frames"] == frames
    assert abs(s["video"] - s["audio"]) <= 1024 / 44100 + 1e-6
