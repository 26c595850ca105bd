"""Footage as people have it: the database's frame rate, frames by presentation time at that rate,
long recordings cut at their pauses, and a database built from recordings at 25 and 30 fps."""

from __future__ import annotations

import itertools
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np
import pytest

from talkinghead.analysis.build import build_speaker
from talkinghead.analysis.footage import (
    HOP,
    SplitRule,
    cue_allowed,
    cut_times,
    database_rate,
    nominal_rate,
    part_spans,
    part_text,
    plan_utterances,
    voice_levels,
)
from talkinghead.analysis.normalize import normalize_recording
from talkinghead.analysis.recordings import Recording, discover
from talkinghead.analysis.settings import BuildSettings
from talkinghead.analysis.subtitles import Cue
from talkinghead.analysis.track import track_recording
from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.export.video import write_video
from talkinghead.speech.audio import Audio, excerpt, load_audio, load_audio_span, write_wav
from talkinghead.speech.timing import Timing
from talkinghead.synthesis.render import Renderer, load_background
from talkinghead.vision.landmarks import FaceTrack
from talkinghead.vision.mask import build_mask
from talkinghead.vision.video import nearest_in_time, read_frames, read_frames_at

BITS = 7
STRIPE = 16


# --------------------------------------------------------------------------------------------------
# the database's frame rate


def test_the_rate_with_the_most_speech_wins():
    assert database_rate([(25.0, 21.0, True), (30.0, 10.0, True), (30.0, 10.0, True)]) == 25.0
    assert database_rate([(25.0, 20.0, True), (30.0, 23.0, True), (30.0, 24.0, True)]) == 30.0
    # silent recordings vote only when nothing has sound
    assert database_rate([(25.0, 600.0, False), (30.0, 5.0, True)]) == 30.0
    assert database_rate([(25.0, 600.0, False), (30.0, 5.0, False)]) == 25.0
    # a tie goes to the higher rate
    assert database_rate([(25.0, 10.0, True), (30.0, 10.0, True)]) == 30.0
    # a variable-rate recording votes for the camera rate nearest its average
    assert database_rate([(29.99, 30.0, True), (25.0, 35.0, True), (30.0, 10.0, True)]) == 30.0
    with pytest.raises(InputError):
        database_rate([])


def test_average_rates_snap_to_camera_rates():
    assert nominal_rate(29.99) == 30.0
    assert nominal_rate(29.9) == pytest.approx(30000 / 1001)
    assert nominal_rate(25.4) == 25.0
    assert nominal_rate(30000 / 1001) == pytest.approx(29.97, abs=1e-3)
    assert nominal_rate(20.0) == 20.0  # no camera rate near: its own
    assert nominal_rate(15.0) == 15.0
    with pytest.raises(InputError):
        nominal_rate(0.0)


# --------------------------------------------------------------------------------------------------
# frames by presentation time


def nearest_by_search(times: list[float], targets: list[float]) -> list[int]:
    """The index of the time nearest each target, the earlier of two equally near (brute force)."""
    return [min(range(len(times)), key=lambda i: (round(abs(times[i] - x), 9), i)) for x in targets]


def test_nearest_in_time_converts_30_to_25_and_25_to_30():
    thirty = [(i / 30, i) for i in range(60)]  # 2 s
    got = list(nearest_in_time(thirty, 25.0))
    assert len(got) == 50
    assert got == nearest_by_search([t for t, _ in thirty], [k / 25 for k in range(50)])
    assert got[:8] == [0, 1, 2, 4, 5, 6, 7, 8]
    twenty_five = [(i / 25, i) for i in range(50)]
    got = list(nearest_in_time(twenty_five, 30.0))
    assert len(got) == 60
    assert got[:8] == [0, 1, 2, 2, 3, 4, 5, 6]  # 3/30 s lies between frames 2 and 3: the earlier


def test_nearest_in_time_keeps_a_stream_at_its_rate_and_cuts_spans_on_the_clock():
    jitter = [(round(i / 30, 3), i) for i in range(90)]  # a millisecond time base: 33, 67, 100 ms …
    assert list(nearest_in_time(jitter, 30.0)) == list(range(90))
    span = list(nearest_in_time([(i / 25, i) for i in range(100)], 25.0, start=1.2, end=2.0))
    assert span == list(range(30, 50))
    assert list(nearest_in_time([], 25.0)) == []
    assert list(nearest_in_time([(0.0, "only")], 25.0)) == ["only"]


def numbered(i: int) -> np.ndarray:
    """A frame showing ``i`` in binary: :data:`BITS` stripes, white for a one (survives any codec)."""
    bits = [(i >> b) & 1 for b in range(BITS)]
    row = np.repeat(np.array(bits, np.uint8) * 255, STRIPE)
    return np.repeat(np.repeat(row[None, :, None], 32, axis=0), 3, axis=2)


def number_of(frame: np.ndarray) -> int:
    centres = frame[16, STRIPE // 2 :: STRIPE, 0][:BITS]
    return int(sum(1 << b for b, v in enumerate(centres) if v > 128))


def write_timed_clip(path: Path, times_ms: list[int], gop: int = 12) -> None:
    """An H.264 MP4 of frame ``i`` (:func:`numbered`) presented at ``times_ms[i]`` (ms)."""
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=30)
        stream.width, stream.height, stream.pix_fmt = BITS * STRIPE, 32, "yuv420p"
        stream.time_base = Fraction(1, 1000)
        stream.codec_context.time_base = Fraction(1, 1000)
        stream.options = {"g": str(gop), "bf": "0"}
        for i, t in enumerate(times_ms):
            frame = av.VideoFrame.from_ndarray(numbered(i), format="rgb24")
            frame.pts, frame.time_base = t, Fraction(1, 1000)
            for packet in stream.encode(frame):
                out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)


@pytest.fixture
def clip30(tmp_path) -> Path:
    """Three seconds of numbered frames at 30 fps, a keyframe every 12 frames."""
    path = tmp_path / "thirty.mp4"
    write_timed_clip(path, [round(i * 1000 / 30) for i in range(90)])
    return path


def test_a_30_fps_clip_read_at_25_fps_gives_the_nearest_frames(clip30):
    assert [number_of(f) for f in read_frames(clip30)] == list(range(90))
    at25 = [number_of(f) for f in read_frames_at(clip30, 25.0)]
    assert len(at25) == 75
    assert at25 == [int(np.floor(1.2 * k + 0.5)) for k in range(75)]  # nearest of k/25 s (no ties)
    assert [number_of(f) for f in read_frames_at(clip30, 30.0)] == list(range(90))


def test_a_span_read_late_in_a_clip_is_the_same_as_in_a_full_read(clip30):
    full = [number_of(f) for f in read_frames_at(clip30, 25.0)]
    late = [number_of(f) for f in read_frames_at(clip30, 25.0, start=2.0, end=2.8)]  # seeks
    assert late == full[50:70]
    with pytest.raises(InputError, match="no video frame"):
        list(read_frames_at(clip30, 25.0, start=5.0))


def test_a_variable_rate_clip_is_read_by_presentation_time(tmp_path):
    rng = np.random.default_rng(3)
    times = np.concatenate([[0], np.cumsum(rng.integers(20, 60, 59))])  # ms: 17–50 fps
    path = tmp_path / "vfr.mp4"
    write_timed_clip(path, times.tolist())
    got = [number_of(f) for f in read_frames_at(path, 25.0)]
    end = (times[-1] + (times[-1] - times[-2])) / 1000
    targets = [k / 25 for k in range(100) if k / 25 + 0.02 < end]
    assert got == nearest_by_search((times / 1000).tolist(), targets)


def test_the_sound_of_a_late_span_is_decoded_from_a_seek_as_from_the_start(tmp_path):
    rng = np.random.default_rng(1)
    wav = tmp_path / "long.wav"
    write_wav(Audio((0.3 * rng.standard_normal(44100 * 12)).astype(np.float32), 44100), wav)
    whole = load_audio(wav)  # 16 kHz
    for start, end in ((7.3, 9.05), (10.0, None), (0.4, 2.0)):
        span = load_audio_span(wav, start, end)
        assert np.allclose(span.samples, excerpt(whole, start, end).samples, atol=1e-6)
    assert load_audio_span(wav, 0.0).samples.size == whole.samples.size
    with pytest.raises(InputError, match="no sound"):
        load_audio_span(wav, 13.0)


# --------------------------------------------------------------------------------------------------
# long recordings cut at pauses


SPEECH = [(0.3, 3.5), (3.9, 6.9), (7.5, 9.0), (9.3, 13.8), (14.4, 17.5), (17.7, 19.7)]
"""Voiced stretches (s) of a 20 s synthetic recording; its pauses are 0.4, 0.6, 0.3, 0.6, 0.2 s long."""


def speech_like(spans: list[tuple[float, float]], seconds: float, rate: int = 16000) -> Audio:
    """Quiet noise with loud, syllable-modulated tones (in the speech band) over ``spans``."""
    rng = np.random.default_rng(0)
    t = np.arange(round(seconds * rate)) / rate
    x = 0.001 * rng.standard_normal(t.size)
    voiced = np.zeros(t.size, bool)
    for a, b in spans:
        voiced |= (t >= a) & (t < b)
    syllables = 0.6 + 0.4 * np.sin(2 * np.pi * 4 * t)
    tone = 0.2 * syllables * (np.sin(2 * np.pi * 500 * t) + 0.5 * np.sin(2 * np.pi * 1500 * t))
    return Audio((x + np.where(voiced, tone, 0.0)).astype(np.float32), rate)


def test_a_long_recording_is_cut_in_its_longest_pauses():
    levels = voice_levels(speech_like(SPEECH, 20.0))
    cuts = cut_times(levels, SplitRule())
    # from 0: pauses at 3.7 and 7.2 s within 2–8 s, 7.2 the longer; from 7.2: 9.15 and 14.1 s, 14.1
    assert cuts == pytest.approx([7.2, 14.1], abs=0.03)
    assert cut_times(levels[: int(14.0 / HOP)], SplitRule()) == []  # not longer than 15 s: whole


def test_without_a_pause_a_recording_is_cut_where_it_is_quietest():
    levels = np.full(int(20 / HOP), -20.0)
    levels[int(5.0 / HOP)] = -30.0  # one quiet 10 ms frame: no pause, but the quietest point
    levels[int(12.0 / HOP)] = -30.0
    assert cut_times(levels, SplitRule()) == pytest.approx([5.0, 12.0])


def test_with_subtitles_no_cue_is_cut_and_each_part_gets_its_cues_words():
    levels = voice_levels(speech_like(SPEECH, 20.0))
    cues = (Cue(0.2, 3.6, "one two"), Cue(3.8, 9.2, "three four"), Cue(9.2, 20.0, "five six"))
    allowed = cue_allowed(cues, len(levels), SplitRule().subtitle_slack)
    cuts = cut_times(levels, SplitRule(), HOP, allowed)
    assert cuts[0] == pytest.approx(3.7, abs=0.03)  # 7.2 s is inside the second cue
    assert cuts[1] == pytest.approx(9.15, abs=0.03)  # the cues' boundary, in a pause
    assert len(cuts) == 2  # 14.1 s and 17.6 s are inside the third cue: the rest is one part
    spans = part_spans(cuts, 25.0)
    assert [part_text(cues, a, b) for a, b in spans] == ["one two", "three four", "five six"]


def test_parts_start_and_end_on_the_database_frame_clock():
    assert part_spans([7.2, 14.1], 25.0) == [(0.0, 7.2), (7.2, 352 / 25), (352 / 25, None)]
    assert part_spans([0.001, 5.0], 30.0) == [(0.0, 5.0), (5.0, None)]  # no empty part
    assert part_spans([], 30.0) == [(0.0, None)]


def test_an_uncropped_hdtf_speech_is_planned_as_parts_of_a_few_seconds(hdtf):
    long = hdtf / "uncrop_Obama.mp4"  # 20 s, 25 fps, sound inside, no transcript
    plan = plan_utterances(discover([long]))
    assert plan.fps == 25.0 and not plan.skipped
    parts = plan.utterances
    assert [p.id for p in parts] == [f"uncrop_Obama_{i:03d}" for i in range(1, len(parts) + 1)]
    assert len(parts) >= 3 and parts[0].start == 0.0 and parts[-1].end is None
    assert all(a.end == b.start for a, b in itertools.pairwise(parts))  # contiguous, nothing lost
    assert all(2.0 <= p.end - p.start <= 8.0 for p in parts[:-1])
    assert all(round(p.start * 25) == p.start * 25 for p in parts)  # each starts on a frame
    assert any("cut at its pauses" in n for n in plan.notes)
    whole = Recording("Obama", long, None, "a plain transcript")  # cannot be divided by time
    kept = plan_utterances([whole])
    assert kept.utterances == (whole,) and "plain transcript" in kept.notes[0]


# --------------------------------------------------------------------------------------------------
# a database of 25 and 30 fps recordings


def test_a_25_and_a_30_fps_recording_build_into_one_database(tmp_path, hdtf):
    from conftest import grid_clip_folder

    rec = grid_clip_folder(tmp_path, ["bbaf2n"])  # 25 fps, 2.98 s, transcript
    hd = hdtf / "Obama_clip1.mp4"  # 30 fps: its first 4 s, its sound beside it
    write_video(rec / "obama.mp4", itertools.islice(read_frames(hd), 120), 30)
    write_wav(excerpt(load_audio(hdtf / "Obama_clip1.wav", rate=None), 0.0, 4.0), rec / "obama.wav")
    settings = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)
    report = build_speaker([rec], tmp_path / "spk", settings=settings, workers=1, progress=False)
    assert not report.skipped, report.skipped
    assert any("bbaf2n" in w and "converted" in w for w in report.warnings)
    spk = open_speaker(tmp_path / "spk")
    assert spk.fps == 30.0 and report.utterances == 2
    f = spk.frames
    grid = np.flatnonzero(f.utterance == "bbaf2n")
    assert len(grid) == 90 and len(f) == 210  # 3 s of GRID at 30 fps, 4 s of HDTF
    # the background of the converted recording shows the recorded frame nearest each frame's time
    bg = load_background(spk, "bbaf2n")
    recorded = list(read_frames(rec / "bbaf2n.mpg"))
    nearest = nearest_by_search([i / 25 for i in range(len(recorded))], [j / 30 for j in range(90)])
    assert all(np.array_equal(bg.frames[j], recorded[i]) for j, i in enumerate(nearest))
    # and is what was analysed: its normalized view at the stored pose is the stored mouth
    normalizer = Renderer(spk, bg).normalizer
    images, _ = spk.mouths(grid)
    diffs = [
        np.abs(normalizer.view(bg.frames[j], bg.pose(j), cv2.INTER_CUBIC)[0].astype(float) - images[j]).mean()
        for j in range(0, 90, 10)
        if bg.valid[j]
    ]
    assert diffs and max(diffs) < 0.5, diffs


def test_a_span_of_a_30_fps_recording_is_tracked_and_normalized_at_25_fps(hdtf):
    rec = Recording(
        "clip_004", hdtf / "Obama_clip1.mp4", hdtf / "Obama_clip1.wav", None, start=10.0, end=11.2
    )
    t = track_recording(rec, av_sync=False, fps=25.0)
    assert t.fps == 25.0 and len(t.valid) == 30 and t.valid.all()
    assert Timing.from_dict(t.timing).duration == pytest.approx(1.2)
    assert t.spectra is not None and len(t.spectra) == 30
    mask = build_mask([FaceTrack(points=t.points, valid=t.valid, faces=t.faces)])
    res = normalize_recording(rec, t, mask, BuildSettings())
    assert res.frame.tolist() == list(range(250, 280))  # frame j of the file at 25 fps shows j / 25 s
    assert res.time[0] == 0.0 and res.valid.all()
