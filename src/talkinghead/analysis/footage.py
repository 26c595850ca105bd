"""Footage as people have it, made into utterances: one frame rate, long recordings cut at pauses.

Users bring one long video per speaker, filmed at 25 or 30 fps or at a variable rate. The build
turns it into what a speaker database needs (:func:`plan_utterances`, before the first stage):

**One frame rate** (:func:`database_rate`). A database has one frame rate: its rows are frames, the
unit selection joins them at that rate and ``say`` renders at it. It is the rate that holds the most
seconds of recordings with sound: speech is what the selection picks from, so the least of it is
converted. Silent recordings vote only when no recording has sound; equal shares go to the higher
rate, which keeps more of the motion. A recording's rate is its average rate, snapped to a common
camera rate within :data:`RATE_SNAP` (a variable-rate phone or browser recording averages a little
off its camera's nominal rate). A recording at another rate is converted, not skipped: every stage
reads its frames by presentation time on the database's clock
(:func:`~talkinghead.vision.video.read_frames_at`), so its timing in seconds stays and only frame
indices change.

**Long recordings** (:func:`cut_times`). A recording longer than :attr:`SplitRule.longer_than`
becomes utterances of :attr:`SplitRule.shortest` to :attr:`SplitRule.longest` seconds, each with its
span of the file (``NAME_001`` …): every stage reads only its span, from the file itself, so nothing
is cut, copied or re-encoded. Utterances of a few seconds are what the pipeline works in: the
per-utterance cache resumes an interrupted build by utterance, the audio lip models hold out folds
of utterances (one long utterance is one fold), the forced aligner loses its way in long audio, and
a background sequence of a few seconds is what ``say`` shows. The cuts fall at the speaker's pauses
(voice activity from the speech-band loudness), where the lips rest and no phone is split.

A long recording is kept whole when cutting it would lose what it says or does: a plain transcript
(its words cannot be told apart by time; subtitles can, :mod:`talkinghead.analysis.subtitles`), an
exact timing file, no sound, or a ``conversation`` take (its head motion is one sequence).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from talkinghead.analysis.avsync import speech_envelope
from talkinghead.analysis.recordings import Recording, sidecar_transcript, sound_for_video
from talkinghead.analysis.settings import Skip
from talkinghead.analysis.subtitles import SUBTITLE_SUFFIXES, Cue, read_subtitles, transcript
from talkinghead.errors import InputError
from talkinghead.series import true_runs
from talkinghead.speech.audio import Audio, load_audio
from talkinghead.vision.video import VideoInfo, probe

COMMON_RATES = (24000 / 1001, 24.0, 25.0, 30000 / 1001, 30.0, 48.0, 50.0, 60000 / 1001, 60.0)
"""Camera frame rates a recording's average rate is snapped to."""
RATE_SNAP = 0.03
"""Relative distance within which an average rate counts as the common rate nearest to it: a
variable-rate recording averages a little below its camera's rate; 24 and 25 fps are 4 % apart."""
HOP = 0.01
"""Seconds per voice-activity frame."""


def nominal_rate(fps: float) -> float:
    """``fps`` as a camera rate: the nearest of :data:`COMMON_RATES` when within :data:`RATE_SNAP`,
    else itself (rounded to 1/1000 fps)."""
    if not fps > 0:
        raise InputError(f"frame rate {fps}: expected a positive number")
    near = min(COMMON_RATES, key=lambda r: abs(r - fps))
    return near if abs(near - fps) <= RATE_SNAP * near else round(fps, 3)


def database_rate(recordings: Sequence[tuple[float, float, bool]]) -> float:
    """The database's frame rate from ``(fps, seconds, has_sound)`` of every recording: the nominal
    rate (:func:`nominal_rate`) holding the most seconds with sound (of all when none has sound),
    the higher on a tie (see the module docstring)."""
    if not recordings:
        raise InputError("no recordings to choose a frame rate from")
    voting = [r for r in recordings if r[2]] or list(recordings)
    seconds: dict[float, float] = {}
    for fps, duration, _ in voting:
        rate = nominal_rate(fps)
        seconds[rate] = seconds.get(rate, 0.0) + max(float(duration), 0.0)
    return max(seconds, key=lambda r: (round(seconds[r], 6), r))


@dataclass(frozen=True)
class SplitRule:
    """When and where a long recording is cut (module docstring).

    A 10 ms frame is *quiet* when its speech-band level (dB) lies below ``quiet`` of the way from the
    recording's background (its ``background_percentile``) to its speech (its
    ``speech_percentile``), so the rule follows the recording's own microphone and room. A *pause*
    is at least ``min_pause`` s of quiet frames (shorter gaps are stop closures and syllable
    edges); a cut goes in a pause's middle, so both utterances keep some of it. From each cut, the
    next one is the longest pause between ``shortest`` and ``longest`` s later (leaving at least
    ``shortest`` s after it); without one, the quietest frame there. With subtitles, no cut falls
    more than ``subtitle_slack`` s inside a cue, so each cue's words belong to one utterance.
    """

    longer_than: float = 15.0
    shortest: float = 2.0
    longest: float = 8.0
    min_pause: float = 0.15
    quiet: float = 0.3
    background_percentile: float = 10.0
    speech_percentile: float = 95.0
    subtitle_slack: float = 0.3


def quiet_frames(level_db: np.ndarray, rule: SplitRule) -> np.ndarray:
    """Per voice-activity frame: is it quiet (:class:`SplitRule`)?"""
    x = np.asarray(level_db, dtype=np.float64)
    if x.size == 0:
        return np.zeros(0, bool)
    background, speech = np.percentile(x, [rule.background_percentile, rule.speech_percentile])
    return x < background + rule.quiet * (speech - background)


def pauses(quiet: np.ndarray, rule: SplitRule, hop: float = HOP) -> list[tuple[float, float]]:
    """``(middle, length)`` in seconds of every run of quiet frames of at least ``rule.min_pause``
    that has sound on both sides (quiet at the recording's ends is no pause between utterances)."""
    out = []
    for a, b in true_runs(quiet):
        if a > 0 and b < len(quiet) and (b - a) * hop >= rule.min_pause - 1e-9:
            out.append(((a + b) / 2 * hop, (b - a) * hop))
    return out


def cut_times(
    level_db: np.ndarray, rule: SplitRule, hop: float = HOP, allowed: np.ndarray | None = None
) -> list[float]:
    """Where to cut a recording whose speech-band level per ``hop`` s is ``level_db`` (dB), in
    seconds, increasing (:class:`SplitRule`); none when it is not longer than ``rule.longer_than``.
    ``allowed`` (per frame): where a cut may fall (all frames when None)."""
    x = np.asarray(level_db, dtype=np.float64)
    total = x.size * hop
    if total <= rule.longer_than:
        return []
    ok = np.ones(x.size, bool) if allowed is None else np.asarray(allowed, bool)
    candidates = [
        (t, n) for t, n in pauses(quiet_frames(x, rule), rule, hop) if ok[min(int(t / hop), x.size - 1)]
    ]
    cuts: list[float] = []
    start = 0.0
    while total - start > rule.longest:
        last = total - rule.shortest
        cut = _next_cut(
            x, ok, candidates, (start + rule.shortest, min(start + rule.longest, last)), last, hop
        )
        if cut is None or cut <= start:
            break
        cuts.append(cut)
        start = cut
    return cuts


def _next_cut(
    x: np.ndarray,
    ok: np.ndarray,
    candidates: list[tuple[float, float]],
    window: tuple[float, float],
    last: float,
    hop: float,
) -> float | None:
    """The longest pause in ``window`` (the earliest of equal ones), else its quietest allowed frame,
    else the first allowed pause or frame after it up to ``last`` (subtitles may forbid a whole
    window); ``None``: nowhere, the rest stays one part."""
    lo, hi = window
    inside = [(n, -t) for t, n in candidates if lo <= t <= hi]
    if inside:
        return -max(inside)[1]
    a, b = math.ceil(lo / hop), int(hi / hop) + 1
    free = np.flatnonzero(ok[a:b])
    if len(free):
        return float((a + free[np.argmin(x[a:b][free])]) * hop)
    later = [t for t, _ in candidates if hi < t <= last]
    rest = np.flatnonzero(ok[b : int(last / hop) + 1])
    options = later + ([float((b + rest[0]) * hop)] if len(rest) else [])
    return min(options) if options else None


def cue_allowed(cues: Sequence[Cue], frames: int, slack: float, hop: float = HOP) -> np.ndarray:
    """Per voice-activity frame: may a cut fall there without splitting a cue by more than ``slack``?"""
    t = np.arange(frames) * hop
    ok = np.ones(frames, bool)
    for c in cues:
        ok &= (t <= c.start + slack) | (t >= c.end - slack)
    return ok


def part_text(cues: Sequence[Cue], start: float, end: float | None) -> str | None:
    """The words of the cues whose middle lies in ``[start, end)`` (None: no cue there)."""
    hi = math.inf if end is None else end
    mine = [c for c in cues if start <= (c.start + c.end) / 2 < hi]
    text = transcript(mine) if mine else ""
    return text or None


def part_spans(cuts: Sequence[float], fps: float) -> list[tuple[float, float | None]]:
    """The spans ``[start, end)`` (s; the last ends with the recording: None) between ``cuts``,
    moved onto the database's frame clock, so a part starts and ends on a frame."""
    on_clock = sorted({round(c * fps) for c in cuts} - {0})
    edges = [0.0, *(k / fps for k in on_clock)]
    return [(a, b) for a, b in zip(edges, [*edges[1:], None], strict=True)]


def voice_levels(audio: Audio) -> np.ndarray:
    """The speech-band level (dB) of every :data:`HOP` of ``audio`` (what voice activity is judged by)."""
    n = int(audio.duration / HOP)
    return speech_envelope(audio, 1.0 / HOP, n) * (10.0 / math.log(10.0))


@dataclass(frozen=True)
class Plan:
    """What :func:`plan_utterances` made of the recordings: the utterances to analyse (parts of long
    recordings among them), the database's frame rate, the recordings skipped and what the report
    says about conversions and cuts."""

    utterances: tuple[Recording, ...]
    fps: float
    skipped: tuple[Skip, ...] = ()
    notes: tuple[str, ...] = ()


def plan_utterances(recordings: Sequence[Recording], rule: SplitRule | None = None) -> Plan:
    """Probe every recording, choose the database's frame rate (:func:`database_rate`) and cut the
    long ones (:func:`split_recording`); a recording that cannot be read is skipped with its reason."""
    rule = rule or SplitRule()
    skipped: list[Skip] = []
    infos: dict[str, VideoInfo] = {}
    for r in recordings:
        try:
            infos[r.id] = _spoken_if_told(r, probe(r.video))
        except InputError as exc:
            skipped.append(Skip(r.id, str(r.video), str(exc)))
    usable = [r for r in recordings if r.id in infos]
    if not usable:
        return Plan((), 0.0, tuple(skipped))
    fps = database_rate([(infos[r.id].fps, infos[r.id].duration, _has_sound(r, infos[r.id])) for r in usable])
    notes = [
        f"{r.id}: recorded at {infos[r.id].fps:g} fps, converted to the database's {fps:g} fps "
        "(each frame the recorded one nearest in time)"
        for r in usable
        if abs(nominal_rate(infos[r.id].fps) - fps) > 1e-3
    ]
    parts: list[Recording] = []
    for r in usable:
        try:
            pieces, note = split_recording(r, infos[r.id], fps, rule)
        except InputError as exc:
            skipped.append(Skip(r.id, str(r.video), str(exc)))
            continue
        parts += pieces
        notes += [note] if note else []
    return Plan(tuple(_unique(parts)), fps, tuple(skipped), tuple(notes))


def split_recording(
    rec: Recording, info: VideoInfo, fps: float, rule: SplitRule
) -> tuple[list[Recording], str | None]:
    """``rec`` as utterances: itself when short or kept whole (module docstring), else its parts
    cut at pauses, each with its span and (with subtitles) its cues' words; and what the report
    says about it."""
    if info.duration <= rule.longer_than:
        return [rec], None
    cues = _subtitle_cues(rec)
    why = _kept_whole(rec, info, cues)
    if why is not None:
        return [rec], f"{rec.id}: {info.duration:.1f} s long, analysed as one utterance ({why})"
    audio = load_audio(rec.audio or rec.video)
    if rec.audio is not None:
        audio = sound_for_video(audio, info.duration, rec.audio, rec.video)
    levels = voice_levels(audio)
    allowed = None if cues is None else cue_allowed(cues, len(levels), rule.subtitle_slack)
    spans = part_spans(cut_times(levels, rule, HOP, allowed), fps)
    if len(spans) == 1:
        return [rec], None
    parts = [
        replace(
            rec,
            id=f"{rec.id}_{i:03d}",
            start=a,
            end=b,
            text=None if cues is None else part_text(cues, a, b),
        )
        for i, (a, b) in enumerate(spans, 1)
    ]
    lengths = [(b if b is not None else info.duration) - a for a, b in spans]
    note = (
        f"{rec.id}: {info.duration:.1f} s long, cut at its pauses into {len(parts)} utterances "
        f"{parts[0].id}…{parts[-1].id} of {min(lengths):.1f}–{max(lengths):.1f} s"
    )
    return parts, note


def _has_sound(rec: Recording, info: VideoInfo) -> bool:
    return rec.audio is not None or info.has_audio


def _spoken_if_told(rec: Recording, info: VideoInfo) -> VideoInfo:
    """``info``, unless the recording comes with a transcript or timing but has no sound to time it
    by (:class:`InputError`): it would be taken as silent footage and its words lost unnoticed."""
    if not _has_sound(rec, info) and (rec.text is not None or rec.timing is not None):
        raise InputError(
            f"{rec.video}: has a transcript but no audio track; put its sound beside it as "
            f"{rec.video.with_suffix('.wav').name}, or remove the transcript to use it as silent footage"
        )
    return info


def _kept_whole(rec: Recording, info: VideoInfo, cues: tuple[Cue, ...] | None) -> str | None:
    """Why a long recording is not cut (None: it is); ``cues`` its subtitles (:func:`_subtitle_cues`)."""
    if rec.kind == "conversation":
        return "a conversation take: its head motion is one sequence"
    if not _has_sound(rec, info):
        return "no sound to find its pauses in"
    if rec.timing is not None:
        return "its exact timing file covers it whole"
    if rec.text is not None and cues is None:
        return "its plain transcript cannot be divided by time; give subtitles (.srt, .vtt) to cut it"
    return None


def _subtitle_cues(rec: Recording) -> tuple[Cue, ...] | None:
    """The cues of ``rec``'s subtitle sidecar when its transcript is theirs (None: no subtitles,
    or the transcript came from elsewhere, e.g. a manifest's text)."""
    if rec.text is None:
        return None
    side = sidecar_transcript(rec.video)
    if side is None or side.suffix.lower() not in SUBTITLE_SUFFIXES:
        return None
    cues = read_subtitles(side)
    return cues if transcript(cues) == rec.text else None


def _unique(parts: list[Recording]) -> list[Recording]:
    """The parts with ids made unique (a part's id may be another recording's name)."""
    out: list[Recording] = []
    used: set[str] = set()
    for p in parts:
        uid, n = p.id, 0
        while uid in used:
            n += 1
            uid = f"{p.id}~{n}"
        used.add(uid)
        out.append(p if uid == p.id else replace(p, id=uid))
    return out
