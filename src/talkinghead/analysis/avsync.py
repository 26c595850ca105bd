"""Audio–video offset of a recording: found from the mouth and the speech envelope, then corrected.

Footage from the wild is often out of sync: a re-encoded or re-muxed clip, a sidecar ``.wav`` cut
from another copy (some of the shared HDTF and VidTIMIT clips are several frames off). Phone labels
taken from the audio then sit on the wrong mouths, and a database built from them cannot lip-sync.
The mouth opening follows the loudness of the speech closely (syllable nuclei are open, closures are
quiet), so the lag that best correlates the two is the recording's offset.

:func:`estimate_offset` correlates the outer lip opening per video frame with the log energy of the
speech band (300–3000 Hz, where the vowels' formants are) over the same frame, at every lag within
±``max_offset_s``; the best lag counts as an offset only when the recording does not look in sync
and the lag is clearly better (:class:`SyncSettings`), so well-synchronised recordings (GRID: best
lag 0 or ±1 frame, the mouth's natural lead) are left alone. :func:`corrected_timing` moves the
audio's timing onto the video's clock. Pure functions on numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from talkinghead.series import cross_correlation
from talkinghead.speech.audio import ALIGN_RATE, Audio, resample
from talkinghead.speech.timing import SILENCE, Segment, Timing


@dataclass(frozen=True)
class SyncSettings:
    """When a lag counts as an offset to correct.

    Speech has a rhythm (a syllable every 5–7 frames), so the correlation of a well-synchronised
    3 s clip has side peaks at about ± a syllable that can top the one at no lag (some of GRID's
    studio-synchronised clips peak there). A recording therefore counts as in sync when its
    correlation has a local peak within ±1 frame of no lag that reaches
    ``in_sync_correlation`` and ``in_sync_ratio`` of the best lag's; otherwise the best lag is its
    offset if it correlates at least ``min_correlation``, ``min_gain`` better than no lag, is at least
    ``min_offset_s`` (smaller ones are the mouth's natural lead over the sound) and lies inside the
    search range ``max_offset_s`` (a peak on its edge is no peak). ``in_sync_ratio`` balances the two
    errors: correcting clips that were in sync, and missing real offsets.

    The values were chosen with ``benchmarks/avsync.py`` on GRID s1 with its sound moved by hand (as
    recorded, nothing may be corrected), and checked on the shared footage with sound (HDTF,
    VidTIMIT fadg0); figures in benchmarks/RESULTS.md.
    """

    max_offset_s: float = 0.6
    min_offset_s: float = 0.06
    in_sync_correlation: float = 0.3
    in_sync_ratio: float = 0.7
    min_correlation: float = 0.35
    min_gain: float = 0.1


@dataclass(frozen=True)
class Offset:
    """The result of :func:`estimate_offset`.

    ``seconds``: how much later the sound comes than the mouth movement it belongs to (positive: the
    audio is late), 0 when not ``found``; ``lag_frames`` the best lag; ``r_best`` / ``r_zero`` the
    correlations at it and at no lag (NaN when undefined).
    """

    seconds: float
    lag_frames: int
    r_best: float
    r_zero: float
    found: bool


def frame_log_energy(audio: Audio, fps: float, n: int) -> np.ndarray:
    """Log RMS of the audio over each of ``n`` video frames ``[i/fps, (i+1)/fps)`` (``(n,)``; frames
    past the audio's end get the quietest frame's value)."""
    x = np.asarray(audio.samples, dtype=np.float64)
    edges = np.round(np.arange(n + 1) * audio.rate / fps).astype(np.int64)
    edges = np.minimum(edges, x.size)
    sq = np.concatenate(([0.0], np.cumsum(x * x)))
    count = np.diff(edges)
    energy = np.full(n, np.nan)
    has = count > 0
    energy[has] = (sq[edges[1:]] - sq[edges[:-1]])[has] / count[has]
    floor = 1e-10
    out = np.log(np.maximum(energy, floor))
    quiet = np.nanmin(out) if has.any() else np.log(floor)
    return np.where(has, out, quiet)


SPEECH_BAND = (300.0, 3000.0)
"""Band of the envelope (Hz), where the vowels' formants are. Against the plain log energy it finds
slightly fewer offsets right but far fewer wrongly (``benchmarks/avsync.py``)."""


def speech_envelope(audio: Audio, fps: float, n: int) -> np.ndarray:
    """:func:`frame_log_energy` of the audio band-passed to :data:`SPEECH_BAND` (zero phase)."""
    # heavy: SciPy loads only where this is computed
    from scipy.signal import butter, sosfiltfilt

    a = resample(audio, ALIGN_RATE)
    sos = butter(4, SPEECH_BAND, btype="bandpass", fs=a.rate, output="sos")
    x = np.asarray(a.samples, dtype=np.float64)
    y = sosfiltfilt(sos, x) if x.size > 30 else x
    return frame_log_energy(Audio(y.astype(np.float32), a.rate), fps, n)


def lag_correlations(opening: np.ndarray, envelope: np.ndarray, max_lag: int) -> np.ndarray:
    """Pearson r of ``opening[t]`` with ``envelope[t + k]`` for ``k = −max_lag … max_lag``
    (``(2·max_lag + 1,)``; NaN where fewer than half the frames overlap)."""
    n = opening.size
    out = np.full(2 * max_lag + 1, np.nan)
    for i, k in enumerate(range(-max_lag, max_lag + 1)):
        lo, hi = max(0, -k), min(n, n - k)
        if hi - lo >= max(8, n // 2):
            out[i] = cross_correlation(opening[lo:hi], envelope[lo + k : hi + k])
    return out


def _peak_near_zero(r: np.ndarray, max_lag: int, level: float) -> bool:
    """Whether ``r`` (lags ``−max_lag … max_lag``) has a local maximum of at least ``level`` within
    ±1 frame of no lag."""
    for k in (-1, 0, 1):
        i = max_lag + k
        if 0 <= i < r.size and np.isfinite(r[i]) and r[i] >= level:
            window = r[max(0, i - 1) : i + 2]
            if r[i] >= np.nanmax(window):
                return True
    return False


def estimate_offset(
    opening: np.ndarray,
    valid: np.ndarray,
    audio: Audio,
    fps: float,
    settings: SyncSettings | None = None,
) -> Offset:
    """The audio–video offset of one recording from its per-frame lip ``opening`` (any scale;
    ``valid`` marks frames with a face) and its ``audio``; see the module docstring."""
    s = settings or SyncSettings()
    y = np.asarray(opening, dtype=np.float64)
    ok = np.asarray(valid, dtype=bool) & np.isfinite(y)
    none = Offset(0.0, 0, float("nan"), float("nan"), False)
    if ok.sum() < 8:
        return none
    t = np.arange(y.size)
    y = np.interp(t, t[ok], y[ok])
    envelope = speech_envelope(audio, fps, y.size)
    max_lag = max(1, round(s.max_offset_s * fps))
    r = lag_correlations(y, envelope, max_lag)
    if not np.isfinite(r).any():
        return none
    best = int(np.nanargmax(r))
    lag = best - max_lag
    r_best, r_zero = float(r[best]), float(r[max_lag])
    found = (
        not _peak_near_zero(r, max_lag, max(s.in_sync_correlation, s.in_sync_ratio * r_best))
        and s.min_offset_s <= abs(lag) / fps
        and abs(lag) < max_lag
        and r_best >= s.min_correlation
        and (not np.isfinite(r_zero) or r_best - r_zero >= s.min_gain)
    )
    return Offset(lag / fps if found else 0.0, lag, r_best, r_zero, bool(found))


def corrected_timing(timing: Timing, seconds: float, duration: float) -> Timing:
    """``timing`` (on the audio's clock) moved onto the video's: everything ``seconds`` earlier
    (a late audio), cut to ``[0, duration)`` and filled with silence where the audio has nothing."""

    def moved(segs: tuple[Segment, ...]) -> list[Segment]:
        out = []
        for g in segs:
            a, b = max(0.0, g.start - seconds), min(duration, g.end - seconds)
            if b - a > 1e-9:
                out.append(Segment(g.label, round(a, 6), round(b, 6)))
        return out

    covered: list[Segment] = []

    def push(label: str, a: float, b: float) -> None:
        if covered and covered[-1].label == label == SILENCE:
            covered[-1] = Segment(SILENCE, covered[-1].start, b)
        else:
            covered.append(Segment(label, a, b))

    t = 0.0
    for p in moved(timing.phones):
        if p.start > t + 1e-9:
            push(SILENCE, t, p.start)
        push(p.label, p.start, p.end)
        t = p.end
    if t < duration - 1e-9:
        push(SILENCE, t, duration)
    return Timing(duration, tuple(moved(timing.words)), tuple(covered))
