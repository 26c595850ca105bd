"""Refinement of the word edges that border silence, after forced alignment.

pocketsphinx' silence model is tight around voiced speech: it leaves the acoustic activity just
before the first sound of a phrase (lip smacks and clicks as the lips part, breath, the friction
onset) and just after its last (releases, decays) in the silence, and it lets a phrase-initial
stop's closure, which sounds exactly like silence, absorb the pause before it. Both matter to a
talking head, whose lips part at the smack and stay closed until the burst. Two general rules:

1. A stop (p b t d k g) right after silence is anchored at its **burst**: the first 10 ms frame of
   the contiguous acoustic activity that ends it (release burst, aspiration, the voicing of the
   next sound's onset). It gets ``max_stop_closure`` seconds of closure before the burst, taken
   from the pause when the aligner gave it less (a post-pausal closure is silent, so the aligner
   cannot see where it begins) and given back to the pause when it gave it more. Measuring the
   closure back from the segment's end instead (the vowel onset) leaves the aspiration of a /p/ —
   lips already apart — in the middle of a short segment, so fewer p/b/m middle frames show closed
   lips (``benchmarks/build_grid.py``).
2. A word edge next to silence moves into the silence over contiguous acoustic activity: frames
   where any of three bands (80–1000, 1000–4000, 4000–8000 Hz) is ``margin_db`` above that band's
   background level (its 20th percentile over the recording), within ``reach`` seconds, bridging
   gaps of up to ``max_gap`` seconds. Not for a phrase-initial stop: noise before its closure
   (breath, a smack as the lips part for it) is not the stop, whose lips are closed.

The rules are measured against the GRID s1 corpus' own word alignments, which put phrase onsets at
the first articulation noise (``benchmarks/align_grid.py``; figures in benchmarks/RESULTS.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from talkinghead.speech.audio import Audio
from talkinghead.speech.timing import SILENCE, Segment, Timing

STOPS = frozenset({"p", "b", "t", "d", "k", "g"})
HOP = 0.01
WINDOW = 0.025
BANDS = ((80.0, 1000.0), (1000.0, 4000.0), (4000.0, 8000.0))


@dataclass(frozen=True)
class EdgeSettings:
    max_stop_closure: float = 0.08
    margin_db: float = 15.0
    reach: float = 0.25
    max_gap: float = 0.10
    background_percentile: float = 20.0


def band_levels(audio: Audio) -> np.ndarray:
    """Level (dB) of each band in 25 ms Hann windows every 10 ms: shape (len(BANDS), frames)."""
    win = round(WINDOW * audio.rate)
    hop = round(HOP * audio.rate)
    x = audio.samples.astype(np.float64)
    n = max(0, (len(x) - win) // hop + 1)
    if n == 0:
        return np.full((len(BANDS), 0), -120.0)
    frames = np.lib.stride_tricks.sliding_window_view(x, win)[::hop][:n]
    power = np.abs(np.fft.rfft(frames * np.hanning(win), axis=1)) ** 2
    freqs = np.fft.rfftfreq(win, 1.0 / audio.rate)
    levels = [10 * np.log10(power[:, (freqs >= lo) & (freqs < hi)].sum(axis=1) + 1e-12) for lo, hi in BANDS]
    return np.array(levels)


def activity(audio: Audio, settings: EdgeSettings) -> np.ndarray:
    """Per 10 ms frame: is anything audible above the recording's background?"""
    levels = band_levels(audio)
    if levels.shape[1] == 0:
        return np.zeros(0, bool)
    floor = np.percentile(levels, settings.background_percentile, axis=1, keepdims=True)
    return (levels > floor + settings.margin_db).any(axis=0)


def _reach_back(active: np.ndarray, t: float, limit: float, max_gap: int) -> float:
    """Earliest time before ``t`` (not before ``limit``) reached over active frames."""
    k = round(t / HOP) - 1
    stop = max(0, int(np.ceil(limit / HOP - 1e-9)))
    best, miss = t, 0
    while k >= stop and k < len(active):
        if active[k]:
            best, miss = k * HOP, 0
        else:
            miss += 1
            if miss > max_gap:
                break
        k -= 1
    return best


def _reach_forward(active: np.ndarray, t: float, limit: float, max_gap: int) -> float:
    """Latest time after ``t`` (not after ``limit``) reached over active frames."""
    k = round(t / HOP)
    stop = min(len(active) - 1, int(np.floor(limit / HOP + 1e-9)) - 1)
    best, miss = t, 0
    while 0 <= k <= stop:
        if active[k]:
            best, miss = (k + 1) * HOP, 0
        else:
            miss += 1
            if miss > max_gap:
                break
        k += 1
    return best


def burst_time(active: np.ndarray, stop: Segment) -> float:
    """Start of the contiguous run of active 10 ms frames that ends the ``stop`` segment (its release
    burst and what follows it, within the segment); the segment's end when its last frame is silent."""
    first = max(0, round(stop.start / HOP))
    k = min(round(stop.end / HOP), len(active)) - 1
    while k >= first and active[k]:
        k -= 1
    return max(stop.start, min(stop.end, (k + 1) * HOP))


def _anchor_stops(
    phones: list[Segment], active: np.ndarray, s: EdgeSettings, moves: dict[float, float]
) -> set[int]:
    """Rule 1 in place on ``phones`` (a phrase-initial stop at the very start gets an empty pause
    before it first); records moved edges in ``moves``; the indices of the anchored stops."""
    if phones and phones[0].label in STOPS:
        phones.insert(0, Segment(SILENCE, phones[0].start, phones[0].start))
    anchored: set[int] = set()
    for i in range(1, len(phones)):
        prev, ph = phones[i - 1], phones[i]
        if prev.label == SILENCE and ph.label in STOPS:
            new_start = round(max(prev.start, burst_time(active, ph) - s.max_stop_closure), 3)
            moves[ph.start] = new_start
            phones[i - 1] = Segment(SILENCE, prev.start, new_start)
            phones[i] = Segment(ph.label, new_start, ph.end)
            anchored.add(i)
    return anchored


def _moved(timing: Timing, phones: list[Segment], moves: dict[float, float]) -> Timing:
    """``timing`` with ``phones`` and its word edges moved as ``moves`` says (empty phones dropped)."""
    words = tuple(
        Segment(w.label, moves.get(w.start, w.start), moves.get(w.end, w.end))
        if w.start in moves or w.end in moves
        else w
        for w in timing.words
    )
    return Timing(timing.duration, words, tuple(p for p in phones if p.end - p.start > 1e-9))


def anchor_stops(timing: Timing, audio: Audio, settings: EdgeSettings | None = None) -> Timing:
    """Rule 1 alone: phrase-initial stops get ``max_stop_closure`` of closure before their burst.

    For timings that are exact otherwise: piper gives a phrase-initial stop less than one video frame
    at 25 fps and leaves its closure in the pause, so no video frame may show the closed lips;
    anchored, text to speech follows the convention of aligned recordings. Applying it twice changes
    nothing more.
    """
    s = settings or EdgeSettings()
    phones = list(timing.phones)
    moves: dict[float, float] = {}
    _anchor_stops(phones, activity(audio, s), s, moves)
    return _moved(timing, phones, moves)


def refine_edges(timing: Timing, audio: Audio, settings: EdgeSettings | None = None) -> Timing:
    """The timing with word edges next to silence refined by the two rules of this module."""
    s = settings or EdgeSettings()
    phones = list(timing.phones)
    moves: dict[float, float] = {}  # old edge time -> new edge time
    active = activity(audio, s)
    anchored = _anchor_stops(phones, active, s, moves)  # rule 1
    # rule 2: edges over acoustic activity
    gap = round(s.max_gap / HOP)
    for i, ph in enumerate(phones):
        if ph.label == SILENCE:
            continue
        if i > 0 and phones[i - 1].label == SILENCE and i not in anchored:
            sil = phones[i - 1]
            new = _reach_back(active, ph.start, max(sil.start, ph.start - s.reach), gap)
            if new < ph.start:
                moves[ph.start] = round(new, 3)
                phones[i - 1] = Segment(SILENCE, sil.start, round(new, 3))
                phones[i] = Segment(ph.label, round(new, 3), ph.end)
        if i + 1 < len(phones) and phones[i + 1].label == SILENCE:
            sil = phones[i + 1]
            ph = phones[i]
            new = _reach_forward(active, ph.end, min(sil.end, ph.end + s.reach), gap)
            if new > ph.end:
                moves[ph.end] = round(new, 3)
                phones[i] = Segment(ph.label, ph.start, round(new, 3))
                phones[i + 1] = Segment(SILENCE, round(new, 3), sil.end)
    return _moved(timing, phones, moves)
