"""Synthesised speech as one value, and the operations that keep its audio and timing in step.

A :class:`Speech` is audio plus a :class:`~talkinghead.speech.timing.Timing` on the same clock;
joining parts, padding with silence and timing by forced alignment all end with the timing fitted
to the audio's exact length, so sample rounding never lets the two drift apart.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.speech.align import align_audio
from talkinghead.speech.audio import Audio, resample
from talkinghead.speech.timing import SILENCE, Segment, Timing


@dataclass(frozen=True)
class Speech:
    """Synthesised speech: the audio, its word/phone timing on the same clock, and who spoke it."""

    audio: Audio
    timing: Timing
    engine: str


def silence(seconds: float, rate: int, engine: str) -> Speech:
    """``seconds`` of digital silence (rounded to whole samples) with a single ``sil`` phone."""
    n = max(0, round(seconds * rate))
    duration = n / rate
    phones = (Segment(SILENCE, 0.0, duration),) if n else ()
    return Speech(Audio(np.zeros(n, np.float32), rate), Timing(duration, (), phones), engine)


def concatenate(parts: Sequence[Speech], rate: int, engine: str) -> Speech:
    """Speech parts one after another (resampled to ``rate`` if needed); timings concatenated."""
    audios = [resample(p.audio, rate).samples for p in parts]
    samples = np.concatenate(audios).astype(np.float32) if audios else np.zeros(0, np.float32)
    timing = Timing.concatenate([p.timing for p in parts])
    return Speech(Audio(samples, rate), fit_timing(timing, len(samples) / rate), engine)


def fit_timing(timing: Timing, duration: float) -> Timing:
    """``timing`` stretched or cut at its end to last exactly ``duration`` (sample rounding, resampling)."""
    if abs(timing.duration - duration) < 1e-12:
        return timing
    phones = [p for p in timing.phones if p.start < duration]
    if phones:
        phones[-1] = Segment(phones[-1].label, phones[-1].start, duration)
    elif duration > 0:
        phones = [Segment(SILENCE, 0.0, duration)]
    words = tuple(Segment(w.label, min(w.start, duration), min(w.end, duration)) for w in timing.words)
    return Timing(duration, words, tuple(phones))


def merge_silences(segments: Sequence[Segment], duration: float) -> tuple[Segment, ...]:
    """Drop empty segments, merge adjacent ``sil``s, and end the last one exactly at ``duration``."""
    out: list[Segment] = []
    for seg in segments:
        if seg.end - seg.start <= 1e-12:
            continue
        if out and out[-1].label == SILENCE and seg.label == SILENCE:
            out[-1] = Segment(SILENCE, out[-1].start, seg.end)
        else:
            out.append(seg)
    if out:
        out[-1] = Segment(out[-1].label, out[-1].start, duration)
    elif duration > 0:
        out.append(Segment(SILENCE, 0.0, duration))
    return tuple(out)


def aligned_timing(audio: Audio, words: Sequence[str]) -> Timing:
    """Timing of ``words`` in ``audio`` by forced alignment, fitted to the audio's exact duration."""
    if not words or audio.duration == 0:
        return Timing(
            audio.duration, tuple(Segment(w, 0.0, 0.0) for w in words), merge_silences([], audio.duration)
        )
    return fit_timing(align_audio(audio, " ".join(words), name="synthesized speech"), audio.duration)
