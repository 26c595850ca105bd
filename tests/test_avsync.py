"""Audio–video offsets: found from the lips and the loudness on real clips, corrected in the timing."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.analysis.avsync import corrected_timing, estimate_offset, frame_log_energy, lag_correlations
from talkinghead.speech.audio import Audio, delayed, load_audio
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.vision.landmarks import LandmarkDetector, lip_opening
from talkinghead.vision.video import read_frames

CLIPS = ("bgbb2p", "bbaz4n", "lgbs6n", "prbqzp", "swwjzp", "pgwy8n")


@pytest.fixture(scope="module")
def grid_clips():
    from conftest import data_path

    out = []
    with LandmarkDetector() as detector:
        for name in CLIPS:
            path = data_path("grid_s1", "dev", f"{name}.mpg")
            track = detector.track(read_frames(path))
            out.append((lip_opening(track.points), track.valid, load_audio(path)))
    return out


def test_synchronised_clips_are_left_alone(grid_clips):
    for opening, valid, audio in grid_clips:
        off = estimate_offset(opening, valid, audio, 25.0)
        assert not off.found and off.seconds == 0.0
        assert off.r_zero > 0.4  # lips and loudness go together


def test_offset_sounds_are_found(grid_clips):
    # A 3 s clip is a hard case (speech's rhythm gives side peaks a syllable away): most, not all,
    # offsets are resolved, and a wrong one is rare (benchmarks/avsync.py measures both).
    right = wrong = 0
    for opening, valid, audio in grid_clips:
        for seconds in (0.2, -0.16):
            off = estimate_offset(opening, valid, delayed(audio, seconds), 25.0)
            if off.found:
                ok = abs(off.seconds - seconds) <= 0.041
                right, wrong = right + ok, wrong + (not ok)
                assert off.r_best > off.r_zero
    assert right >= 6 and wrong <= 1  # of 12 (7 and 0 when written)


def test_lag_correlations_peak_at_the_shift():
    rng = np.random.default_rng(0)
    x = np.convolve(rng.normal(size=200), np.ones(4) / 4, mode="same")
    r = lag_correlations(x[:-3], x[3:], 10)  # envelope[t + k] == opening[t] at k = −3
    assert int(np.nanargmax(r)) - 10 == -3


def test_frame_log_energy_is_per_frame():
    audio = Audio(np.concatenate([np.zeros(1600), 0.5 * np.ones(1600)]).astype(np.float32), 16000)
    e = frame_log_energy(audio, 10.0, 3)  # frames of 0.1 s: silent, loud, past the end
    assert e[1] == pytest.approx(np.log(0.25))
    assert e[0] < e[1] and e[2] == e.min()


def test_corrected_timing_moves_phones_onto_the_video_clock():
    timing = Timing(
        2.0,
        (Segment("bob", 0.5, 1.0),),
        (
            Segment(SILENCE, 0.0, 0.5),
            Segment("b", 0.5, 0.6),
            Segment("aa", 0.6, 0.9),
            Segment("b", 0.9, 1.0),
            Segment(SILENCE, 1.0, 2.0),
        ),
    )
    late = corrected_timing(timing, 0.2, 2.0)  # the sound came 0.2 s after the mouth
    assert [(p.label, p.start) for p in late.phones[:2]] == [(SILENCE, 0.0), ("b", pytest.approx(0.3))]
    assert late.words[0].start == pytest.approx(0.3)
    assert late.phones[-1].end == 2.0 and late.phones[-1].label == SILENCE
    early = corrected_timing(timing, -0.2, 2.0)
    assert early.phones[1].start == pytest.approx(0.7)
    for a, b in zip(early.phones, early.phones[1:], strict=False):
        assert a.end == pytest.approx(b.start) and not (a.label == b.label == SILENCE)


def test_silent_audio_or_no_face_gives_no_offset():
    rng = np.random.default_rng(1)
    opening = np.abs(rng.normal(size=100))
    silent = Audio(np.zeros(64000, np.float32), 16000)
    off = estimate_offset(opening, np.ones(100, bool), silent, 25.0)
    assert not off.found and off.seconds == 0.0
    noise = Audio(rng.normal(0, 0.1, 64000).astype(np.float32), 16000)
    assert not estimate_offset(opening, np.zeros(100, bool), noise, 25.0).found  # no face anywhere
    short = Audio(rng.normal(0, 0.1, 8000).astype(np.float32), 16000)  # 0.5 s of sound for 4 s of video
    off = estimate_offset(opening, np.ones(100, bool), short, 25.0)  # frames past the sound: no error
    assert np.isfinite(off.r_zero)
