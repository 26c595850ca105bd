"""The `tts` and `align` commands end to end, and every kind of bad input they must refuse.

Each bad input must give exit code 2, a message naming the input, and no output file.
"""

from __future__ import annotations

import json
import subprocess
import sys
import wave

import numpy as np
import pytest

from talkinghead.cli import main


def run(*args: str) -> tuple[int, str]:
    """Run the CLI in a fresh process (as a user would) and return (exit code, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True, timeout=120
    )
    return proc.returncode, proc.stderr


def write_wav(path, samples, rate=16000):
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes((np.clip(samples, -1, 1) * 32767).astype(np.int16).tobytes())


def test_align_writes_json_with_frames(tmp_path, grid_dev):
    out = tmp_path / "a.json"
    code = main(["align", str(grid_dev / "bbaz4n.mpg"), "--text", "bin blue at z four now", "--fps", "25",
                 "-o", str(out)])  # fmt: skip
    assert code == 0
    data = json.loads(out.read_text())
    assert set(data) >= {"duration", "words", "phones", "frames"}
    assert len(data["frames"]) == 75
    assert [w["word"] for w in data["words"]] == ["bin", "blue", "at", "z", "four", "now"]


def test_align_textgrid_and_tsv(tmp_path, grid_dev, capsys):
    out = tmp_path / "a.TextGrid"
    assert main(["align", str(grid_dev / "bbaz4n.mpg"), "--text", "bin blue at z four now",
                 "--format", "textgrid", "-o", str(out)]) == 0  # fmt: skip
    assert 'name = "phones"' in out.read_text()
    assert (
        main(["align", str(grid_dev / "bbaz4n.mpg"), "--text", "bin blue at z four now", "--format", "tsv"])
        == 0
    )
    assert "words\t" in capsys.readouterr().out


def test_align_without_transcript(vidtimit, capsys):
    assert main(["align", str(vidtimit / "si649.wav"), "--no-transcript"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["words"] == [] and len(data["phones"]) > 10


@pytest.fixture
def bad_inputs(tmp_path, hdtf):
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 40)
    text_file = tmp_path / "notmedia.mp4"
    text_file.write_text("this is not a video\n" * 50)
    silent = tmp_path / "silent.wav"
    write_wav(silent, np.zeros(16000 * 2))
    short = tmp_path / "short.wav"
    rng = np.random.default_rng(0)
    write_wav(short, 0.3 * rng.standard_normal(8000))
    return {
        "missing": tmp_path / "nope.wav",
        "corrupt": corrupt,
        "unsupported": text_file,
        "no_audio": hdtf / "Obama_clip1.mp4",  # HDTF face crops are silent video
        "silent": silent,
        "short": short,
    }


@pytest.mark.parametrize(
    ("case", "text", "needle"),
    [
        ("missing", "hello", "no such file"),
        ("corrupt", "hello", "not a readable"),
        ("unsupported", "hello", "not a readable"),
        ("no_audio", "hello", "no audio track"),
        ("silent", "hello there", "silent"),
        (
            "short",
            "a very long text that cannot possibly fit into half a second of audio at all",
            "too short",
        ),
    ],
)
def test_align_bad_media_exit_2_without_output(bad_inputs, tmp_path, case, text, needle):
    out = tmp_path / "out.json"
    code, err = run("align", str(bad_inputs[case]), "--text", text, "-o", str(out))
    assert code == 2, err
    assert needle in err
    assert str(bad_inputs[case].name) in err
    assert not out.exists()
    assert not list(tmp_path.glob(".out.json*"))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ("   ", "empty"),
        ("bin blue at zxqvv now", "zxqvv"),
        ('bin <prosody expression="smile">blue', "line 1"),
    ],
)
def test_align_bad_text_exit_2(grid_dev, tmp_path, text, needle):
    out = tmp_path / "out.json"
    code, err = run("align", str(grid_dev / "bbaz4n.mpg"), "--text", text, "-o", str(out))
    assert code == 2, err
    assert needle in err
    assert not out.exists()


def test_align_unwritable_output(grid_dev, tmp_path):
    code, err = run(
        "align", str(grid_dev / "bbaz4n.mpg"), "--text", "bin", "-o", str(tmp_path / "no" / "x.json")
    )
    assert code == 2 and "does not exist" in err


def test_usage_errors_are_exit_2():
    code, err = run("align", "x.wav")
    assert code == 2 and "--text" in err


def test_tts_writes_wav_and_timing(tmp_path):
    wav, timing = tmp_path / "hi.wav", tmp_path / "hi.json"
    text = 'Hello there. <break time="300ms"/> <prosody expression="smile">Nice to meet you.</prosody>'
    assert main(["tts", text, "-o", str(wav), "--timing", str(timing), "--fps", "25"]) == 0
    with wave.open(str(wav)) as w:
        duration = w.getnframes() / w.getframerate()
    data = json.loads(timing.read_text())
    assert abs(data["duration"] - duration) < 0.01
    assert [w["word"] for w in data["words"]] == ["hello", "there", "nice", "to", "meet", "you"]
    assert len(data["frames"]) == int(np.ceil(duration * 25 - 1e-9))


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ("", "empty"),
        ('<break time="1s"/>', "empty"),
        ("Say zxqvv now", "zxqvv"),
        ('Hello <prosody expression="big grin">you</prosody>', "column"),
        ("Hello <unknown>you</unknown>", "unknown tag"),
        ('Hello <prosody motion="nod">you', "line 1"),
    ],
)
def test_tts_bad_text_exit_2_without_output(tmp_path, text, needle):
    wav, timing = tmp_path / "x.wav", tmp_path / "x.json"
    code, err = run("tts", text, "-o", str(wav), "--timing", str(timing))
    assert code == 2, err
    assert needle in err
    assert not wav.exists() and not timing.exists()
    assert list(tmp_path.iterdir()) == []


def test_tts_unwritable_output_and_bad_voice(tmp_path):
    code, err = run("tts", "hello", "-o", str(tmp_path / "missing" / "x.wav"))
    assert code == 2 and "does not exist" in err
    code, err = run("tts", "hello", "-o", str(tmp_path / "x.wav"), "--voice", "nobody")
    assert code == 2 and "invalid choice" in err
