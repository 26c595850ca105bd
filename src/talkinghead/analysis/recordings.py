"""What ``talkinghead build`` reads: recordings as folders or ``.jsonl`` manifests (DESIGN.md).

A folder holds videos, each with an optional sidecar transcript and optional sidecar audio
(``NAME.wav``, preferred over the video's own track). A manifest has one JSON object per line:
``{"video": "a/01.mp4", "audio": null, "text": "…", "expression": "neutral", "kind": "speech"}``
with paths relative to the manifest; without ``"text"`` its video's sidecar transcript is used.
A recording without ``"expression"`` (every video of a folder) is unlabelled: the build finds its
smiles (``build --expressions auto``, :mod:`talkinghead.models.smiles`) or takes it as neutral. A take
whose expression changes while it is spoken says where in ``"changes"``: ``[[2.16, "smile"], [3.9,
"neutral"]]``, the expression from each second of the recording on (``"expression"`` is the one before
the first change); the selection can then switch expression inside that recording (thesis sec. 3.2.1:
smiles begin between words and clauses, or before the last syllable).
Without any transcript the build recognises phones.

Sidecar transcripts, the first found counts (:func:`sidecar_transcript`): ``NAME.txt`` plain text,
``NAME.align`` GRID word timings, ``NAME.TextGrid`` Praat, then subtitles ``NAME.srt`` (SubRip) and
``NAME.vtt`` (WebVTT), read by :mod:`talkinghead.analysis.subtitles`, and last subtitles named in
upper case or with an English language tag as downloaders write them (``NAME.en.vtt``,
``NAME.en-US.srt``: the aligner hears English). A transcript written for the build comes first;
subtitles come with footage, and may shorten what is said or describe sounds.

A separate sound file (sidecar ``NAME.wav`` or a manifest's ``"audio"``) is fitted to its video's
length when they differ by at most :data:`SOUND_TOLERANCE_S` (:func:`sound_for_video`); a larger
difference makes the recording unusable.

Where the exact timing is known (hand-labelled phones, or a synthetic session whose TTS gives its
phone durations), a sidecar ``NAME.timing.json`` (or a manifest's ``"timing"`` field) holds it in
the JSON form of ``talkinghead tts --timing``: the build then uses it instead of aligning the audio.
"""

from __future__ import annotations

import glob
import hashlib
import json
import re
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from talkinghead.analysis.expressions import AFTER
from talkinghead.analysis.subtitles import SUBTITLE_SUFFIXES, read_subtitles, transcript
from talkinghead.errors import InputError
from talkinghead.files import jsonl_rows
from talkinghead.speech.audio import Audio, lasting
from talkinghead.speech.phones import SAPI_PHONES
from talkinghead.speech.timing import Timing

VIDEO_SUFFIXES = (".mp4", ".mpg", ".mpeg", ".avi", ".mov", ".mkv", ".webm", ".m4v")
EXPRESSIONS = ("neutral", "smile", "smile_after")
"""The thesis' takes; a manifest may label any other expression too (one lower-case word, e.g.
``surprise``, or ``surprise_after`` for one shown after the speech): :data:`EXPRESSION_LABEL`."""
EXPRESSION_LABEL = re.compile(r"[a-z][a-z_]*")
KINDS = ("speech", "conversation")
MANIFEST_FIELDS = frozenset({"video", "audio", "text", "timing", "expression", "changes", "kind", "id"})
TIMING_SUFFIX = ".timing.json"
"""Sidecar with the exact word and phone timing of a video (the JSON of ``talkinghead tts --timing``)."""
TRANSCRIPT_SUFFIXES = (".txt", ".align", ".TextGrid", *SUBTITLE_SUFFIXES)
"""Sidecar transcripts of a video, in order of precedence (the first found is read)."""
SOUND_TOLERANCE_S = 0.5
"""How much longer or shorter than its video a separate sound file may be, in seconds, and still be
fitted to it (its end cut or padded with silence). Encoding alone makes the two differ by a few
frames: AAC's priming samples (1024–2112, under 50 ms), the last audio frame filled up (at most
1152 samples, 26 ms), the video's last frame (1/fps, 33–42 ms); the shared HDTF sound files differ
from their videos by 16–66 ms. Half a second leaves room for that and stays inside the ±0.6 s the
audio–video offset is searched in (:mod:`talkinghead.analysis.avsync`), so a start cut of that size
is still found; more is another take or an edited one, whose phones would land on other mouths. A
fixed bound, not a share of the length: a share would let a long video's sound be off by more than
the offset search reaches."""
STUDIO_FIELDS = frozenset({"instruction", "seconds"})
"""Fields of a recording plan (``talkinghead studio plan``) for the speaker, not for the analysis:
accepted in a manifest so that a plan can be built as it is, and otherwise ignored."""


@dataclass(frozen=True)
class Recording:
    """One utterance to analyse: a video, where its audio comes from, and what is said; ``start``
    and ``end`` its span of the files in seconds on their clock (0 at the video's first frame and
    the sound's first sample), the whole of them by default (a part of a long recording,
    :mod:`talkinghead.analysis.footage`, has its own)."""

    id: str
    video: Path
    audio: Path | None  # None: the video's own audio track
    text: str | None  # None: no transcript, phones are recognised
    expression: str | None = None  # None: not labelled (the build detects smiles or takes it neutral)
    kind: str = "speech"
    timing: Path | None = None  # exact word/phone timing (JSON): used instead of aligning the audio
    start: float = 0.0
    end: float | None = None  # None: to the end of the recording
    changes: tuple[tuple[float, str], ...] = ()  # (s on the recording's clock, expression from then on)

    @property
    def whole(self) -> bool:
        """Whether the utterance is the whole recording (not a span of it)."""
        return self.start == 0.0 and self.end is None

    def key(self) -> str:
        """A stable identity of the inputs (paths, sizes, times, text, span) for resumable caching."""
        h = hashlib.sha1()
        for p in (self.video, self.audio, self.timing):
            if p is not None:
                st = p.stat()
                h.update(f"{p.resolve()}|{st.st_size}|{st.st_mtime_ns}".encode())
        h.update(f"|{self.text}|{self.expression}|{self.kind}".encode())
        if self.changes:
            h.update(f"|{self.changes!r}".encode())
        if not self.whole:
            h.update(f"|{self.start!r}|{self.end!r}".encode())
        return h.hexdigest()[:16]


def read_grid_align(path: Path) -> str:
    """The spoken words of a GRID ``.align`` file (``start end word`` lines; sil/sp dropped)."""
    words = []
    for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3:
            raise InputError(f"{path}:{n}: expected 'start end word', got {line!r}")
        if parts[2] not in ("sil", "sp"):
            words.append(parts[2])
    return " ".join(words)


def read_textgrid_words(path: Path) -> str:
    """The non-empty interval labels of a TextGrid's ``words`` tier (else its first tier)."""
    text = path.read_text(encoding="utf-8", errors="replace")
    tiers = re.split(r'name\s*=\s*"', text)[1:]
    if not tiers:
        raise InputError(f"{path}: no tiers found; is it a Praat TextGrid?")
    chosen = next((t for t in tiers if t.lower().startswith("words")), tiers[0])
    labels = re.findall(r'text\s*=\s*"((?:[^"]|"")*)"', chosen)
    return " ".join(
        lbl.replace('""', '"').strip() for lbl in labels if lbl.strip() and lbl.strip() not in ("sil", "sp")
    )


def read_timing(path: Path, duration: float) -> Timing:
    """The word/phone timing of ``path`` (``{"duration", "words", "phones"}``, seconds, SAPI phones),
    checked against the recording's ``duration``: phones must cover it without gaps or overlaps."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        timing = Timing.from_dict(data)
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
        raise InputError(
            f"{path}: not a timing file ({exc}); write one with 'talkinghead tts --timing' or "
            "'talkinghead align --format json'"
        ) from None
    bad = sorted({p.label for p in timing.phones} - set(SAPI_PHONES))
    if bad:
        raise InputError(f"{path}: unknown phones {bad}; use the SAPI phone set (see README, Phone set)")
    if not timing.phones:
        raise InputError(f"{path}: no phones; give the phones of the whole recording")
    ends = np.array([(p.start, p.end) for p in timing.phones])
    if (
        abs(ends[0, 0]) > 1e-3
        or np.any(np.abs(ends[1:, 0] - ends[:-1, 1]) > 1e-3)
        or np.any(ends[:, 1] < ends[:, 0])
    ):
        raise InputError(f"{path}: the phones must follow each other from 0 s without gaps or overlaps")
    if abs(timing.duration - duration) > 0.1:
        raise InputError(
            f"{path}: the timing lasts {timing.duration:.2f} s but the recording {duration:.2f} s; "
            "is it the timing of this recording?"
        )
    return timing


def read_plain_text(path: Path) -> str:
    """A plain-text transcript (UTF-8, a BOM allowed)."""
    try:
        return path.read_text(encoding="utf-8-sig").strip()
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not UTF-8 text ({exc.reason}); save the transcript as UTF-8") from None


def read_subtitle_text(path: Path) -> str:
    """The spoken text of a subtitle file, its cues in order."""
    return transcript(read_subtitles(path))


_READERS: dict[str, Callable[[Path], str]] = {  # by the suffix in lower case
    ".txt": read_plain_text,
    ".align": read_grid_align,
    ".textgrid": read_textgrid_words,
    ".srt": read_subtitle_text,
    ".vtt": read_subtitle_text,
}
_ENGLISH_TAG = re.compile(r"en(?:[-_][A-Za-z0-9]+)*", re.IGNORECASE)
"""The language tag of English subtitles as downloaders name them (``NAME.en.vtt``, ``NAME.en-GB.srt``)."""


def sidecar_transcript(video: Path) -> Path | None:
    """The transcript file of ``video``, ``None`` when there is none: the first of
    :data:`TRANSCRIPT_SUFFIXES` found, then subtitles named otherwise (in upper case, ``NAME.SRT``;
    with an English language tag, ``NAME.en.vtt``)."""
    named = [video.with_suffix(s) for s in TRANSCRIPT_SUFFIXES]
    named += [video.with_suffix(s.upper()) for s in SUBTITLE_SUFFIXES]
    found = next((p for p in named if p.is_file()), None)
    if found is not None:
        return found
    for suffix in SUBTITLE_SUFFIXES:
        tagged = sorted(
            p
            for p in video.parent.glob(glob.escape(video.stem) + ".*" + suffix)
            if _ENGLISH_TAG.fullmatch(p.name[len(video.stem) + 1 : -len(suffix)]) and p.is_file()
        )
        if tagged:
            return tagged[0]
    return None


def _sidecar_text(video: Path) -> str | None:
    side = sidecar_transcript(video)
    return None if side is None else _READERS[side.suffix.lower()](side)


def sound_for_video(audio: Audio, video_seconds: float, sound: Path, video: Path) -> Audio:
    """A separate sound file's ``audio`` at its video's length (:data:`SOUND_TOLERANCE_S`), or an
    :class:`InputError` naming both files and their lengths when they differ by more."""
    if abs(audio.duration - video_seconds) > SOUND_TOLERANCE_S:
        raise InputError(
            f"{sound}: the sound lasts {audio.duration:.2f} s but its video {video} {video_seconds:.2f} s "
            f"(more than {SOUND_TOLERANCE_S} s apart); give the sound of the same take, or trim it to the video"
        )
    return lasting(audio, video_seconds)


def _from_folder(folder: Path) -> list[Recording]:
    videos = sorted(p for p in folder.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES and p.is_file())
    out = []
    for v in videos:
        wav = v.with_suffix(".wav")
        out.append(
            Recording(
                id=v.stem,
                video=v,
                audio=wav if wav.is_file() else None,
                text=_sidecar_text(v),
                timing=_sidecar_timing(v),
            )
        )
    return out


def _sidecar_timing(video: Path) -> Path | None:
    side = video.with_name(video.stem + TIMING_SUFFIX)
    return side if side.is_file() else None


def _from_manifest(path: Path) -> list[Recording]:
    out = []
    for where, row in jsonl_rows(path):
        if not isinstance(row, dict) or "video" not in row:
            raise InputError(f'{where}: each line needs at least {{"video": "path"}}')
        unknown = set(row) - MANIFEST_FIELDS - STUDIO_FIELDS
        if unknown:
            known = sorted(MANIFEST_FIELDS | STUDIO_FIELDS)
            raise InputError(f"{where}: unknown fields {sorted(unknown)}; known: {known}")
        expression = row.get("expression") or None
        kind = row.get("kind") or "speech"
        if expression is not None and not (isinstance(expression, str) and EXPRESSION_LABEL.fullmatch(expression)):
            raise InputError(f"{where}: expression {expression!r} is not one lower-case word; give e.g. "
                             f"{', '.join(EXPRESSIONS)}")  # fmt: skip
        if kind not in KINDS:
            raise InputError(f"{where}: kind {kind!r} is not one of {', '.join(KINDS)}")
        changes = expression_changes(row.get("changes"), expression, where)
        video = (path.parent / row["video"]).resolve()
        audio = (path.parent / row["audio"]).resolve() if row.get("audio") else None
        text = row.get("text")
        if text is None:
            text = _sidecar_text(video) if video.exists() else None
        timing = (path.parent / row["timing"]).resolve() if row.get("timing") else None
        if timing is not None and not timing.is_file():
            raise InputError(f"{where}: the timing file {timing} does not exist")
        out.append(
            Recording(
                id=str(row.get("id") or video.stem),
                video=video,
                audio=audio,
                text=text,
                expression=expression,
                kind=kind,
                timing=timing,
                changes=changes,
            )
        )
    return out


def expression_changes(raw: object, expression: str | None, where: str) -> tuple[tuple[float, str], ...]:
    """A manifest's ``"changes"`` (None: none) as ``((seconds, expression), …)``, checked: each a pair of
    a time ≥ 0 and an expression label, the times rising, each a change from the one before."""
    if raw is None:
        return ()
    hint = 'give [[seconds, "expression"], ...], e.g. [[2.16, "smile"], [3.9, "neutral"]]'
    if not isinstance(raw, list):
        raise InputError(f"{where}: changes {raw!r} is not a list; {hint}")
    if expression is not None and expression.endswith(AFTER):
        raise InputError(f"{where}: expression {expression!r} shows after the speech already; give changes "
                         f"with a plain expression (e.g. neutral), or no changes")  # fmt: skip
    out: list[tuple[float, str]] = []
    before = expression or "neutral"
    for item in raw:
        ok = isinstance(item, list) and len(item) == 2 and isinstance(item[0], (int, float))
        if not ok or not isinstance(item[1], str) or not EXPRESSION_LABEL.fullmatch(item[1]):
            raise InputError(f"{where}: change {item!r} is not [seconds, expression]; {hint}")
        t, label = float(item[0]), item[1]
        if label.endswith(AFTER):
            raise InputError(f"{where}: change {item!r}: {label!r} is a take's label; give the expression shown")
        if t < 0 or (out and t <= out[-1][0]):
            raise InputError(f"{where}: change {item!r}: the times must be >= 0 and rise; {hint}")
        if label == before:
            raise InputError(f"{where}: change {item!r}: the take shows {label!r} already; drop that change")
        out.append((t, label))
        before = label
    return tuple(out)


def discover(inputs: list[str | Path]) -> list[Recording]:
    """All recordings named by ``inputs`` (folders, manifests or single videos), ids made unique."""
    found: list[Recording] = []
    for item in inputs:
        p = Path(item)
        if not p.exists():
            raise InputError(f"{p}: no such folder or manifest; check the path")
        if p.is_dir():
            recs = _from_folder(p)
            if not recs:
                raise InputError(f"{p}: no videos found ({', '.join(VIDEO_SUFFIXES)})")
        elif p.suffix == ".jsonl":
            recs = _from_manifest(p)
        elif p.suffix.lower() in VIDEO_SUFFIXES:
            wav = p.with_suffix(".wav")
            recs = [
                Recording(
                    p.stem, p, wav if wav.is_file() else None, _sidecar_text(p), timing=_sidecar_timing(p)
                )
            ]
        else:
            raise InputError(f"{p}: give a folder of videos, a .jsonl manifest or a video file")
        found += recs
    seen: dict[str, int] = {}
    unique = []
    for r in found:
        n = seen.get(r.id, 0)
        seen[r.id] = n + 1
        unique.append(r if n == 0 else replace(r, id=f"{r.id}~{n}"))
    return unique
