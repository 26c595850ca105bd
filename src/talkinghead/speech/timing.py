"""Timed words and phones: the one value type that TTS and the aligner both produce.

Synthesis never knows whether a :class:`Timing` came from a TTS engine's own durations or
from forced alignment of recorded speech.
"""

from __future__ import annotations

import math
from collections.abc import Collection
from dataclasses import dataclass, field

import numpy as np

SILENCE = "sil"
BILABIALS = ("p", "b", "m")
"""The phones made by closing the lips (viseme 22): none of them may fall between two video frames."""


@dataclass(frozen=True)
class Segment:
    """One labelled interval in seconds (``start`` inclusive, ``end`` exclusive)."""

    label: str
    start: float
    end: float

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class Timing:
    """Words and SAPI phones of an utterance on one time axis.

    ``phones`` covers ``[0, duration)`` without gaps: pauses are ``sil`` segments. ``words``
    holds only spoken words (no silence entries).
    """

    duration: float
    words: tuple[Segment, ...] = field(default_factory=tuple)
    phones: tuple[Segment, ...] = field(default_factory=tuple)

    def phone_labels(self, spoken_only: bool = False) -> list[str]:
        """Phone labels in order; with ``spoken_only`` silences are dropped."""
        return [p.label for p in self.phones if not (spoken_only and p.label == SILENCE)]

    def frame_count(self, fps: float) -> int:
        """Number of video frames at ``fps`` that cover the utterance."""
        return max(1, math.ceil(self.duration * fps - 1e-9))

    def phones_at_frames(self, fps: float, n: int | None = None) -> list[str]:
        """The phone at the centre of every video frame at ``fps`` (the thesis' phone track).

        ``n`` frames (default :meth:`frame_count`); frames past the timing are silence. A p, b or m
        (:data:`BILABIALS`) too short to hold a frame centre takes the frame holding its middle: at
        25 fps a closure under 40 ms may fall between two centres (piper's m in "I am" can be that
        short, and its length varies from run to run), and a lip closure lost to the sampling is one the
        video never shows."""
        out = _labels_at(self.phones, self._centres(fps, n), SILENCE)
        for p in self.phones:
            if p.label not in BILABIALS:
                continue
            first = math.ceil(p.start * fps - 0.5)  # the first frame whose centre is at or after the start
            if (first + 0.5) / fps < p.end:
                continue  # it holds a centre: labelled already
            k = math.floor(0.5 * (p.start + p.end) * fps)
            if 0 <= k < len(out):
                out[k] = p.label
        return out

    def middle_frames(self, labels: Collection[str], fps: float, n: int | None = None) -> np.ndarray:
        """Index of the frame holding the temporal middle of every phone whose label is in ``labels``
        (those of ``n`` frames, default :meth:`frame_count`), e.g. to look at every p/b/m closure."""
        count = self.frame_count(fps) if n is None else n
        mids = [0.5 * (p.start + p.end) for p in self.phones if p.label in labels]
        idx = np.floor(np.asarray(mids, np.float64) * fps).astype(np.int64)
        return idx[(idx >= 0) & (idx < count)]

    def words_at_frames(self, fps: float, n: int | None = None) -> list[str]:
        """The word at the centre of every video frame (``""`` in pauses)."""
        return _labels_at(self.words, self._centres(fps, n), "")

    def _centres(self, fps: float, n: int | None) -> np.ndarray:
        count = self.frame_count(fps) if n is None else n
        return (np.arange(count) + 0.5) / fps

    def shifted(self, offset: float) -> Timing:
        """The same timing moved ``offset`` seconds later, for concatenation."""
        return Timing(
            duration=self.duration + offset,
            words=tuple(Segment(w.label, w.start + offset, w.end + offset) for w in self.words),
            phones=tuple(Segment(p.label, p.start + offset, p.end + offset) for p in self.phones),
        )

    def extended(self, duration: float) -> Timing:
        """The same timing lasting ``duration`` seconds (≥ its own): silence added at the end."""
        if duration < self.duration:
            raise ValueError(f"extended: {duration} s is shorter than the timing's {self.duration} s")
        if duration == self.duration:
            return self
        pad = Timing(duration - self.duration, (), (Segment(SILENCE, 0.0, duration - self.duration),))
        return Timing.concatenate([self, pad])

    @staticmethod
    def concatenate(parts: list[Timing]) -> Timing:
        """Timings placed one after another; adjacent silences are merged."""
        words: list[Segment] = []
        phones: list[Segment] = []
        t = 0.0
        for part in parts:
            for w in part.words:
                words.append(Segment(w.label, w.start + t, w.end + t))
            for p in part.phones:
                seg = Segment(p.label, p.start + t, p.end + t)
                if phones and phones[-1].label == SILENCE and seg.label == SILENCE:
                    phones[-1] = Segment(SILENCE, phones[-1].start, seg.end)
                else:
                    phones.append(seg)
            t += part.duration
        return Timing(duration=t, words=tuple(words), phones=tuple(phones))

    # -- export -----------------------------------------------------------------------------

    def to_dict(self, fps: float | None = None) -> dict:
        """The JSON form: seconds, SAPI phones; ``fps`` adds the phone of every video frame."""
        out: dict = {
            "duration": round(self.duration, 4),
            "words": [
                {"word": w.label, "start": round(w.start, 4), "end": round(w.end, 4)} for w in self.words
            ],
            "phones": [
                {"phone": p.label, "start": round(p.start, 4), "end": round(p.end, 4)} for p in self.phones
            ],
        }
        if fps is not None:
            out["fps"] = fps
            out["frames"] = self.phones_at_frames(fps)
        return out

    @staticmethod
    def from_dict(data: dict) -> Timing:
        """Inverse of :meth:`to_dict` (``frames`` is derived, so it is ignored)."""
        return Timing(
            duration=float(data["duration"]),
            words=tuple(
                Segment(w["word"], float(w["start"]), float(w["end"])) for w in data.get("words", [])
            ),
            phones=tuple(
                Segment(p["phone"], float(p["start"]), float(p["end"])) for p in data.get("phones", [])
            ),
        )

    def to_tsv(self) -> str:
        """Tab-separated ``tier start end label`` lines, words then phones."""
        lines = ["tier\tstart\tend\tlabel"]
        lines += [f"words\t{w.start:.3f}\t{w.end:.3f}\t{w.label}" for w in self.words]
        lines += [f"phones\t{p.start:.3f}\t{p.end:.3f}\t{p.label}" for p in self.phones]
        return "\n".join(lines) + "\n"

    def to_textgrid(self) -> str:
        """Praat TextGrid, long format, with interval tiers ``words`` and ``phones``."""
        word_tier = _fill_gaps(self.words, self.duration)
        tiers = [("words", word_tier), ("phones", list(self.phones))]
        out = [
            'File type = "ooTextFile"',
            'Object class = "TextGrid"',
            "",
            "xmin = 0",
            f"xmax = {self.duration:.4f}",
            "tiers? <exists>",
            f"size = {len(tiers)}",
            "item []:",
        ]
        for i, (name, segs) in enumerate(tiers, start=1):
            out += [
                f"    item [{i}]:",
                '        class = "IntervalTier"',
                f'        name = "{name}"',
                "        xmin = 0",
                f"        xmax = {self.duration:.4f}",
                f"        intervals: size = {len(segs)}",
            ]
            for j, s in enumerate(segs, start=1):
                label = s.label.replace('"', '""')
                out += [
                    f"        intervals [{j}]:",
                    f"            xmin = {s.start:.4f}",
                    f"            xmax = {s.end:.4f}",
                    f'            text = "{label}"',
                ]
        return "\n".join(out) + "\n"


def _labels_at(segments: tuple[Segment, ...], times: np.ndarray, default: str) -> list[str]:
    """Label of the segment holding each time (``default`` where none does)."""
    out = np.full(len(times), default, dtype=object)
    if segments:
        starts = np.array([s.start for s in segments])
        ends = np.array([s.end for s in segments])
        k = np.searchsorted(starts, times, side="right") - 1
        hit = (k >= 0) & (times < ends[np.clip(k, 0, None)])
        out[hit] = np.array([s.label for s in segments], dtype=object)[k[hit]]
    return [str(v) for v in out]


def _fill_gaps(segments: tuple[Segment, ...], duration: float) -> list[Segment]:
    """Intervals covering ``[0, duration]``: gaps between ``segments`` become empty labels."""
    out: list[Segment] = []
    t = 0.0
    for s in segments:
        if s.start > t + 1e-6:
            out.append(Segment("", t, s.start))
        out.append(s)
        t = s.end
    if duration > t + 1e-6:
        out.append(Segment("", t, duration))
    if not out:
        out.append(Segment("", 0.0, duration))
    return out
