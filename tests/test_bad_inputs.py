"""The bad-input corpus: what a hostile or unlucky user gives, and how every command must answer.

Each bad input gives exit code 2, a message naming the input, no traceback and no file left behind.
This part holds bad numbers (every numeric option of every command), bad media (generated: empty,
truncated, without sound or picture, a wrong extension, huge frames) and bounded text (a word or a
phrase too long for the TTS); property tests of the tag parser and the text normaliser are in
``tests/test_text_properties.py``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import wave
from pathlib import Path

import pytest

from talkinghead.app import numbers
from talkinghead.cli import build_parser, main
from talkinghead.studio.corpus import SENTENCES

BAD_NUMBERS = ("nan", "inf", "-inf", "1e400", "-3", "0x10", "", "12abc")
"""Written numbers no option accepts (each option's range refuses -3; 0x10 and 12abc are not numbers)."""

OPTIONS: dict[str, tuple[list[str], str]] = {
    "tts --fps": (["tts", "Hi", "-o", "{out}.wav", "--timing", "{out}.json"], "--fps"),
    "align --fps": (["align", "{out}.wav", "--text", "hi"], "--fps"),
    "say --fps": (["say", "Hi", "-o", "{out}.mp4"], "--fps"),
    "say --expression-window": (["say", "Hi", "-o", "{out}.mp4"], "--expression-window"),
    "build --workers": (["build", "{out}", "-o", "{out}.spk"], "--workers"),
    "build --mouth-size": (["build", "{out}", "-o", "{out}.spk"], "--mouth-size"),
    "optimize --generations": (["optimize", "--speaker", "{out}", "-o", "{out}.json"], "--generations"),
    "optimize --population": (["optimize", "--speaker", "{out}", "-o", "{out}.json"], "--population"),
    "optimize --database-sentences": (
        ["optimize", "--speaker", "{out}", "-o", "{out}.json"],
        "--database-sentences",
    ),
    "optimize --seed": (["optimize", "--speaker", "{out}", "-o", "{out}.json"], "--seed"),
    "optimize --workers": (["optimize", "--speaker", "{out}", "-o", "{out}.json"], "--workers"),
    "report-expressions --threshold": (["report-expressions", "-o", "{out}"], "--threshold"),
    "studio plan -n": (["studio", "plan", "-o", "{out}.jsonl"], "-n"),
    "studio record --port": (["studio", "record", "{out}.jsonl", "-o", "{out}"], "--port"),
    "serve --port": (["serve"], "--port"),
    "serve --workers": (["serve"], "--workers"),
    "serve --queue": (["serve"], "--queue"),
    "serve --max-text": (["serve"], "--max-text"),
    "serve --sessions": (["serve"], "--sessions"),
}
"""Every numeric option of every command, with the rest of a command line that would otherwise run."""


def _subparsers(parser: argparse.ArgumentParser, prefix: str = "") -> dict[str, argparse.ArgumentParser]:
    out = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out[f"{prefix}{name}"] = sub
                out |= _subparsers(sub, f"{prefix}{name} ")
    return out


def _numeric_options() -> set[str]:
    """``"COMMAND OPTION"`` of every option whose type or default is a number."""
    found = set()
    for command, sub in _subparsers(build_parser()).items():
        for action in sub._actions:
            numeric = isinstance(action.default, int | float) and not isinstance(action.default, bool)
            if numeric or action.type is not None:
                found.add(f"{command} {action.option_strings[0]}")
    return found


def test_every_numeric_option_is_a_checked_range():
    """One mechanism: each numeric option's type is a :class:`numbers.Range` (the mouth size: two of
    them), and the corpus below covers each; its range is shown in ``--help``."""
    assert _numeric_options() == set(OPTIONS)
    for command, sub in _subparsers(build_parser()).items():
        for action in sub._actions:
            if action.option_strings and f"{command} {action.option_strings[0]}" in OPTIONS:
                if action.dest == "mouth_size":
                    assert numbers.MOUTH_SIDE.text() in action.help
                else:
                    assert isinstance(action.type, numbers.Range), (command, action.dest)
                    assert action.type.text() in action.help
    assert numbers.PLAN_SENTENCES.high == len(SENTENCES)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    return capsys.readouterr().err


@pytest.mark.parametrize("case", sorted(OPTIONS))
def test_bad_numbers_are_refused_before_any_work(case, tmp_path, capsys):
    """Item 7 and item 10's ``--workers -3``: nan, inf, out-of-range and non-numbers give exit code
    2 naming the option and the range, no traceback, no file."""
    head, option = OPTIONS[case]
    argv = [a.replace("{out}", str(tmp_path / "x")) for a in head]
    for bad in BAD_NUMBERS:
        value = f"{bad}x96" if option == "--mouth-size" else bad
        err = _refused([*argv, f"{option}={value}"], capsys)
        assert f"argument {option}" in err and repr(value) in err, err
        assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_out_of_range_numbers_name_the_range(capsys):
    err = _refused(["say", "Hi", "--fps", "60000"], capsys)
    assert "1 to 120 frames per second" in err and "30 minutes" not in err
    err = _refused(["build", "x", "-o", "y", "--workers", "-3"], capsys)
    assert "1 to 64 worker processes" in err


def test_tts_with_an_infinite_frame_rate_writes_nothing(tmp_path):
    """Item 7 as the issue found it: ``tts … --fps inf`` wrote the WAV, then crashed."""
    wav, timing = tmp_path / "a.wav", tmp_path / "a.json"
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", "tts", "Hi", "-o", str(wav), "--timing", str(timing),
         "--fps", "inf"], capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2 and "--fps" in proc.stderr and "Traceback" not in proc.stderr
    assert list(tmp_path.iterdir()) == []


def test_the_application_layer_checks_numbers_too(tmp_path):
    """A library caller (the coming server) is refused by the same rule."""
    from talkinghead.app.speech import tts_to_files
    from talkinghead.errors import InputError

    with pytest.raises(InputError, match="fps nan"):
        tts_to_files("Hi", tmp_path / "a.wav", fps=float("nan"))
    assert list(tmp_path.iterdir()) == []


def test_ranges_accept_what_they_document():
    assert numbers.FPS("29.97") == pytest.approx(29.97) and numbers.FPS("120") == 120
    assert numbers.WORKERS("1") == 1 and numbers.SEED(str(2**32 - 1)) == 2**32 - 1
    assert numbers.DATABASE_SENTENCES("0") == 0
    with pytest.raises(argparse.ArgumentTypeError, match="whole number"):
        numbers.WORKERS("2.5")


# -- bounded text --------------------------------------------------------------------------------


def run_measured(argv: list[str], limit_bytes: int = 3 << 30) -> tuple[int, str, int]:
    """Run the CLI in a child limited to ``limit_bytes`` of address space; its exit code, stderr and
    peak resident memory in MB (``os.wait4``: this child's own, not the test session's others)."""
    import os
    import resource

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    with subprocess.Popen(
        [sys.executable, "-m", "talkinghead.cli", *argv],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, preexec_fn=limit,
    ) as proc:  # fmt: skip
        assert proc.stderr is not None
        err = proc.stderr.read()
        _, status, usage = os.wait4(proc.pid, 0)
        proc.returncode = os.waitstatus_to_exitcode(status)
    return proc.returncode, err, usage.ru_maxrss // 1024


def test_an_absurd_word_is_refused_in_bounded_memory(tmp_path):
    """Item 2: one 30,000-letter word made piper grow past 6.7 GB, then crash; now it is refused,
    naming the word, before any synthesis."""
    text, wav = tmp_path / "t.txt", tmp_path / "out.wav"
    text.write_text("ba" * 15000 + "\n")
    code, err, peak_mb = run_measured(["tts", "--text-file", str(text), "-o", str(wav)])
    assert code == 2, err
    assert "'babababa" in err and "30,000 letters" in err and "Traceback" not in err
    assert peak_mb < 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]


def test_say_refuses_an_absurd_word_before_any_work(tmp_path, capsys):
    """``say`` checks its text before it opens a speaker (the one named here does not exist; the
    default one may first take minutes to build)."""
    text = tmp_path / "t.txt"
    text.write_text("Hello " + "ba" * 15000 + "\n")
    argv = [
        "say",
        "--text-file",
        str(text),
        "--speaker",
        str(tmp_path / "none"),
        "-o",
        str(tmp_path / "o.mp4"),
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "'babababa" in err and "30,000 letters" in err
    _only(tmp_path, "t.txt")


def test_a_long_phrase_reaches_the_voice_in_bounded_parts():
    """Item 2: a single token standing for many words ("hello-hello-…") reached piper as one call;
    now every call gets at most MAX_PHRASE_CHARS characters and the words still add up."""
    from talkinghead.speech.sentences import MAX_PHRASE_CHARS
    from talkinghead.speech.tts import get_engine

    rendered = get_engine("joe").render("-".join(["hello"] * 70) + ".")
    assert len(rendered) >= 2
    assert all(len(s.text) <= MAX_PHRASE_CHARS for s in rendered)
    assert [w for s in rendered for w in s.words] == ["hello"] * 70


# -- audio output by its name --------------------------------------------------------------------


def test_tts_encodes_what_the_file_name_says_and_refuses_unknown_kinds(tmp_path, capsys):
    """Item 10: ``tts -o x.mp3`` wrote WAV data under an .mp3 name; now it is MP3, and a kind we
    cannot write is refused before anything is spoken."""
    import av

    mp3 = tmp_path / "x.mp3"
    assert main(["tts", "Hello there.", "-o", str(mp3)]) == 0
    with av.open(str(mp3)) as f:
        assert f.format.name == "mp3" and f.streams.audio[0].codec_context.name.startswith("mp3")
    mp3.unlink()
    for name in ("x.aiff", "x"):
        assert main(["tts", "Hello there.", "-o", str(tmp_path / name)]) == 2
        err = capsys.readouterr().err
        assert str(tmp_path / name) in err and ".mp3" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


# -- bad media -----------------------------------------------------------------------------------


def write_clip(path: Path, seconds: float = 4.0, *, audio: bool = True, video: bool = True,
               faststart: bool = False, size: tuple[int, int] = (64, 64), fps: int = 25) -> Path:  # fmt: skip
    """A small H.264 + AAC MP4 (a grey ramp and a 220 Hz tone); ``faststart`` puts its index first."""
    import av
    import numpy as np

    with av.open(str(path), "w", options={"movflags": "faststart"} if faststart else {}) as out:
        vs = out.add_stream("libx264", rate=fps, options={"preset": "ultrafast"}) if video else None
        a = out.add_stream("aac", rate=16000, layout="mono") if audio else None  # streams before packets
        if vs is not None:
            vs.width, vs.height, vs.pix_fmt = size[0], size[1], "yuv420p"
            for k in range(round(seconds * fps)):
                img = np.full((size[1], size[0], 3), (5 * k) % 256, np.uint8)
                out.mux(vs.encode(av.VideoFrame.from_ndarray(img, format="rgb24")))
            out.mux(vs.encode(None))
        if a is not None:
            tone = 0.3 * np.sin(2 * np.pi * 220 * np.arange(round(seconds * 16000)) / 16000)
            frame = av.AudioFrame.from_ndarray(tone.astype(np.float32)[None, :], format="flt", layout="mono")
            frame.sample_rate = 16000
            for part in av.AudioResampler(format=a.codec_context.format, layout="mono", rate=16000).resample(
                frame
            ):
                out.mux(a.encode(part))
            out.mux(a.encode(None))
    return path


def cut(src: Path, dst: Path, share: float) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: int(len(data) * share)])
    return dst


def y4m_header(path: Path, width: int, height: int) -> Path:
    """A raw-video file whose header claims ``width × height`` frames (and holds almost nothing)."""
    path.write_bytes(
        f"YUV4MPEG2 W{width} H{height} F25:1 Ip A1:1 C420jpeg\n".encode() + b"FRAME\n" + bytes(1000)
    )
    return path


@pytest.fixture(scope="module")
def bad_media(tmp_path_factory) -> dict[str, Path]:
    """The corpus: name → a bad recording (each named as a recording would be)."""
    root = tmp_path_factory.mktemp("media")
    long_fast = write_clip(root / "long_fast.mp4", 20.0, faststart=True)
    long_slow = write_clip(root / "long_slow.mp4", 20.0)
    (root / "empty.mp4").write_bytes(b"")
    (root / "text.mp4").write_text("this is not a video\n")
    media = {
        "zero-byte": root / "empty.mp4",
        "text named .mp4": root / "text.mp4",
        "sound only": write_clip(root / "sound_only.mp4", video=False),
        "WAV named .mp4": root / "wav.mp4",
        "index first, cut at 20 %": cut(long_fast, root / "fast20.mp4", 0.2),
        "index first, cut at 50 %": cut(long_fast, root / "fast50.mp4", 0.5),
        "index first, cut at 90 %": cut(long_fast, root / "fast90.mp4", 0.9),
        "index last, cut at 50 %": cut(long_slow, root / "slow50.mp4", 0.5),
        "index last, cut at 99 %": cut(long_slow, root / "slow99.mp4", 0.99),
        "huge frames": y4m_header(root / "huge.avi", 10_000, 10_000),
        "impossible frames": y4m_header(root / "impossible.avi", 40_000, 40_000),
    }
    with wave.open(str(root / "wav.mp4"), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(16000)
        w.writeframes(bytes(32000))
    return media


BUILD_REASONS = {
    "zero-byte": "not a readable video",
    "text named .mp4": "not a readable video",
    "sound only": "has no video stream",
    "WAV named .mp4": "has no video stream",
    "index first, cut at 20 %": "cut short",
    "index first, cut at 50 %": "cut short",
    "index first, cut at 90 %": "cut short",
    "index last, cut at 50 %": "not a readable video",
    "index last, cut at 99 %": "not a readable video",
    "huge frames": "larger than the 7680×4320",
    "impossible frames": "not a readable video",
}
"""What ``build`` must say of each bad recording (besides naming it)."""


def _only(folder: Path, *names: str) -> None:
    """Nothing but ``names`` in ``folder``: no database, work folder or temporary file left."""
    assert sorted(p.name for p in folder.iterdir()) == sorted(names)


@pytest.mark.parametrize("case", sorted(BUILD_REASONS))
def test_build_refuses_bad_media_naming_it(case, bad_media, tmp_path, capsys):
    """Item 10 (a truncated MP4 whose index is at the front was used for 7.8 of its 20 s) and the
    corpus: each bad recording gives exit code 2 naming it and why, and leaves nothing behind."""
    rec = tmp_path / "rec"
    rec.mkdir()
    video = rec / f"clip{bad_media[case].suffix}"
    video.write_bytes(bad_media[case].read_bytes())
    (rec / "clip.txt").write_text("hello there\n")
    assert main(["build", str(rec), "-o", str(tmp_path / "spk"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert str(video) in err and BUILD_REASONS[case] in err, err
    assert "Traceback" not in err
    _only(tmp_path, "rec")


def test_a_recording_without_sound_is_refused(grid_dev, tmp_path, capsys):
    """A real face, but no sound and no sidecar WAV: nothing to time its phones by."""
    import av

    rec = tmp_path / "rec"
    rec.mkdir()
    silent = rec / "bbaz4n.mp4"
    with av.open(str(grid_dev / "bbaz4n.mpg")) as src, av.open(str(silent), "w") as out:
        stream = out.add_stream_from_template(src.streams.video[0])
        for packet in src.demux(src.streams.video[0]):
            if packet.dts is not None:
                packet.stream = stream
                out.mux(packet)
    (rec / "bbaz4n.txt").write_text("bin blue at z four now\n")
    assert main(["build", str(rec), "-o", str(tmp_path / "spk"), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert str(silent) in err and "audio" in err and "Traceback" not in err, err
    _only(tmp_path, "rec")


SOUND_CASES = ("zero-byte", "text named .mp4", "index last, cut at 50 %", "impossible frames")


@pytest.mark.parametrize("command", ["say", "align"])
def test_commands_reading_speech_refuse_bad_media_first(command, bad_media, tmp_path, capsys):
    """``say --audio`` and ``align`` refuse a bad recording naming it, before any other work (``say``
    before it opens a speaker: the one named here does not exist)."""
    silent = write_clip(tmp_path / "silent.mp4", 1.0, audio=False)
    for media in [silent, *(bad_media[c] for c in SOUND_CASES)]:
        argv = (
            ["say", "--audio", str(media), "--speaker", str(tmp_path / "none"), "-o", str(tmp_path / "o.mp4")]
            if command == "say"
            else ["align", str(media), "--text", "hello", "-o", str(tmp_path / "o.json")]
        )
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert str(media) in err and "Traceback" not in err, err
    _only(tmp_path, "silent.mp4")
