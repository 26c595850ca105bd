"""What ``build`` reads: sidecar transcripts (subtitles among them) and sidecar sound of another length."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import data_path
from talkinghead.analysis.expressions import frame_expressions
from talkinghead.analysis.recordings import SOUND_TOLERANCE_S, discover, read_grid_align, sound_for_video
from talkinghead.analysis.track import track_recording
from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio, load_audio, write_wav
from talkinghead.speech.timing import Segment, Timing

GRID_RATE = 25_000
"""GRID ``.align`` times are in 1/25000 s."""


def srt_time(seconds: float) -> str:
    ms = round(seconds * 1000)
    return f"{ms // 3_600_000:02d}:{ms // 60_000 % 60:02d}:{ms // 1000 % 60:02d},{ms % 1000:03d}"


def srt_from_align(align: Path, words_per_cue: int = 3) -> str:
    """A GRID clip's word timings as SubRip, a few words a cue (silences left out)."""
    rows = [line.split() for line in align.read_text().splitlines() if line.strip()]
    words = [(int(a) / GRID_RATE, int(b) / GRID_RATE, w) for a, b, w in rows if w not in ("sil", "sp")]
    blocks = []
    for i in range(0, len(words), words_per_cue):
        part = words[i : i + words_per_cue]
        text = " ".join(w for _, _, w in part)
        blocks.append(f"{len(blocks) + 1}\n{srt_time(part[0][0])} --> {srt_time(part[-1][1])}\n{text}\n")
    return "\n".join(blocks)


def touch(folder: Path, *names: str, text: str = "") -> None:
    for n in names:
        (folder / n).write_text(text)


SUB = "1\n00:00:00,500 --> 00:00:01,500\nfrom the subtitles\n"
VTT = "WEBVTT\n\n00:00.500 --> 00:01.500\nfrom the captions\n"


def test_subtitles_are_read_after_the_other_transcripts(tmp_path):
    touch(tmp_path, "a.mp4", "b.mp4", "c.mp4", "d.mp4", "e.mp4", "f.MP4")
    touch(tmp_path, "a.txt", text="typed for the build\n")
    touch(tmp_path, "a.srt", "b.srt", "c.SRT", "e.en-US.srt", text=SUB)
    touch(tmp_path, "b.vtt", "d.vtt", "e.fr.vtt", "f.en.vtt", text=VTT)
    texts = {r.id: r.text for r in discover([tmp_path])}
    assert texts == {
        "a": "typed for the build",
        "b": "from the subtitles",  # .srt before .vtt
        "c": "from the subtitles",
        "d": "from the captions",
        "e": "from the subtitles",  # English, not French
        "f": "from the captions",
    }


def test_a_manifest_row_without_text_reads_the_subtitles_beside_its_video(tmp_path):
    touch(tmp_path, "a.mp4", "b.mp4")
    touch(tmp_path, "a.vtt", text=VTT)
    rows = [{"video": "a.mp4"}, {"video": "b.mp4", "text": "given"}]
    (tmp_path / "m.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert [r.text for r in discover([tmp_path / "m.jsonl"])] == ["from the captions", "given"]


def test_a_malformed_subtitle_file_stops_discovery_naming_it(tmp_path):
    touch(tmp_path, "a.mp4")
    touch(tmp_path, "a.srt", text="1\n0:01 --> 0:02\nhi\n")
    with pytest.raises(InputError, match=r"a\.srt:2: expected a time line"):
        discover([tmp_path])


def test_a_real_clip_with_a_subtitle_sidecar_is_discovered_with_its_text(tmp_path):
    clip = data_path("hdtf", "Obama_clip1.mp4")
    (tmp_path / clip.name).symlink_to(clip)
    (tmp_path / "Obama_clip1.wav").symlink_to(clip.with_suffix(".wav"))
    srt = "1\n00:00:00,000 --> 00:00:03,000\n<i>Good afternoon,</i>\n\n2\n00:00:03,000 --> 00:00:05,000\n[applause]\n"
    (tmp_path / "Obama_clip1.srt").write_text(srt)
    (rec,) = discover([tmp_path])
    assert rec.text == "Good afternoon," and rec.audio == tmp_path / "Obama_clip1.wav"


def test_a_grid_clip_with_subtitles_is_aligned_to_their_words(tmp_path):
    src = data_path("grid_s1", "train", "bbaf2n.mpg")
    (tmp_path / src.name).symlink_to(src)
    (tmp_path / "bbaf2n.srt").write_text(srt_from_align(src.with_suffix(".align")))
    (rec,) = discover([tmp_path])
    assert rec.text == read_grid_align(src.with_suffix(".align")) == "bin blue at f two now"
    timing = Timing.from_dict(track_recording(rec, av_sync=False).timing)
    assert [w.label for w in timing.words] == rec.text.split()  # aligned, not recognised


def tone(seconds: float, rate: int = 16_000) -> Audio:
    t = np.arange(round(seconds * rate)) / rate
    return Audio((0.1 * np.sin(2 * np.pi * 220 * t)).astype(np.float32), rate)


@pytest.mark.parametrize("seconds", [2.0 - SOUND_TOLERANCE_S, 1.96, 2.0, 2.07, 2.0 + SOUND_TOLERANCE_S])
def test_sound_a_little_off_the_video_length_is_cut_or_padded(seconds):
    sound = tone(seconds)
    fitted = sound_for_video(sound, 2.0, Path("a.wav"), Path("a.mp4"))
    assert fitted.rate == sound.rate and fitted.duration == 2.0
    common = min(len(sound.samples), len(fitted.samples))
    assert np.array_equal(fitted.samples[:common], sound.samples[:common])  # the start stays in place
    assert not fitted.samples[common:].any()  # padding is silence


@pytest.mark.parametrize("seconds", [1.4, 2.6, 30.0])
def test_sound_far_off_the_video_length_is_refused_naming_both(seconds):
    with pytest.raises(InputError) as err:
        sound_for_video(tone(seconds), 2.0, Path("take/a.wav"), Path("take/a.mp4"))
    message = str(err.value)
    assert message.startswith(f"take/a.wav: the sound lasts {seconds:.2f} s but its video take/a.mp4 2.00 s")
    assert "give the sound of the same take, or trim it" in message


def test_a_real_clip_with_a_cut_sound_file_is_refused_or_fitted(tmp_path):
    src = data_path("grid_s1", "train", "bbaf2n.mpg")
    (tmp_path / src.name).symlink_to(src)
    sound = load_audio(src)
    (rec,) = discover([tmp_path])
    assert rec.audio is None
    write_wav(Audio(sound.samples[: 2 * sound.rate], sound.rate), tmp_path / "bbaf2n.wav")  # 3 s → 2 s
    (rec,) = discover([tmp_path])
    with pytest.raises(
        InputError, match=r"bbaf2n\.wav: the sound lasts 2\.00 s but its video .*bbaf2n\.mpg 3\.00 s"
    ):
        track_recording(rec, av_sync=False)
    write_wav(Audio(sound.samples[: round(2.8 * sound.rate)], sound.rate), tmp_path / "bbaf2n.wav")
    (rec,) = discover([tmp_path])
    track = track_recording(rec, av_sync=False)
    n = len(track.points)
    assert track.timing["duration"] == pytest.approx(n / track.fps) and track.spectra.shape[0] == n


def test_a_manifest_may_label_any_expression_and_one_shown_after_the_speech(tmp_path):
    """Any lower-case word is an expression label (``surprise``; ``surprise_after``: neutral while
    speaking, surprised after); anything else is refused naming the row."""
    touch(tmp_path, "a.mp4", "b.mp4")
    rows = [{"video": "a.mp4", "text": "hi", "expression": "surprise"},
            {"video": "b.mp4", "text": "hi", "expression": "surprise_after"}]  # fmt: skip
    (tmp_path / "m.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert [r.expression for r in discover([tmp_path / "m.jsonl"])] == ["surprise", "surprise_after"]
    timing = Timing(2.0, (Segment("hi", 0.2, 1.0),), (Segment("hh", 0.2, 1.0),))
    labels = frame_expressions("surprise_after", timing, 50, 25.0)
    assert list(labels[:25]) == ["neutral"] * 25 and set(labels[25:]) == {"surprise"}
    (tmp_path / "bad.jsonl").write_text(json.dumps({"video": "a.mp4", "expression": "Big smile"}) + "\n")
    with pytest.raises(InputError, match=r"bad\.jsonl:1: expression 'Big smile' is not one lower-case word"):
        discover([tmp_path / "bad.jsonl"])


def test_a_manifest_may_say_where_a_take_changes_expression(tmp_path):
    """``changes`` gives the expression from each second on; the frames whose centre has passed a change
    show it (also in a part of a long recording, by its frame numbers); bad changes are refused naming
    the row and the change."""
    touch(tmp_path, "a.mp4")
    row = {"video": "a.mp4", "text": "hi there", "expression": "neutral", "changes": [[0.5, "smile"], [1.2, "neutral"]]}
    (tmp_path / "m.jsonl").write_text(json.dumps(row) + "\n")
    (rec,) = discover([tmp_path / "m.jsonl"])
    assert rec.changes == ((0.5, "smile"), (1.2, "neutral"))
    assert replace(rec, changes=()).key() != rec.key()  # new labels: the take is analysed again
    timing = Timing(2.0, (Segment("hi", 0.2, 1.0),), (Segment("hh", 0.2, 1.0),))
    labels = frame_expressions("neutral", timing, 50, 25.0, rec.changes)
    assert list(labels) == ["neutral"] * 12 + ["smile"] * 18 + ["neutral"] * 20
    part = frame_expressions("neutral", timing, 10, 25.0, rec.changes, frames=np.arange(25, 35))
    assert list(part) == ["smile"] * 5 + ["neutral"] * 5
    assert list(frame_expressions(None, timing, 20, 25.0, rec.changes)[10:14]) == ["", "", "smile", "smile"]
    bad = [
        ({"changes": "smile"}, "is not a list"),
        ({"changes": [[0.5]]}, r"change \[0\.5\] is not \[seconds, expression\]"),
        ({"changes": [[0.5, "Smile"]]}, "is not"),
        ({"changes": [[1.0, "smile"], [0.5, "neutral"]]}, "must be >= 0 and rise"),
        ({"changes": [[0.5, "neutral"]]}, "shows 'neutral' already"),
        ({"changes": [[0.5, "smile_after"]]}, "is a take's label"),
        ({"expression": "smile_after", "changes": [[0.5, "neutral"]]}, "shows after the speech already"),
    ]
    for k, (fields, message) in enumerate(bad):
        path = tmp_path / f"bad{k}.jsonl"
        path.write_text(json.dumps({"video": "a.mp4", "text": "hi", **fields}) + "\n")
        with pytest.raises(InputError, match=rf"bad{k}\.jsonl:1: .*{message}"):
            discover([path])
