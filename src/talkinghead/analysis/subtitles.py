"""Subtitles as transcripts: SubRip (``.srt``) and WebVTT (``.vtt``) files read into timed cues.

Footage people have often comes with subtitles rather than a transcript. Their text is what is said,
so :mod:`talkinghead.analysis.recordings` aligns it (forced alignment) instead of recognising phones.
A cue's text is cleaned down to the spoken words, since the aligner expects words it can hear:

- markup goes: HTML-like tags (``<i>``, ``<b>``, ``<font color=…>``, WebVTT's ``<v Name>`` voice,
  ``<c.class>``, karaoke timestamps ``<00:00:01.000>``; ruby annotations ``<rt>…</rt>`` with their
  text) and ASS overrides (``{\\an8}``); HTML entities are decoded;
- what is not speech goes: bracketed sound descriptions (``[music]``, ``(laughs)``), sung lyrics
  between music notes (``♪ … ♪``) and lone notes, speaker labels (``JOHN:``, ``>>``) and the dashes
  that mark a change of speaker;
- a cue left without words is dropped.

Times are seconds from the start of the video. Files are read as UTF-8 (with or without BOM), as
UTF-16 when they begin with its BOM, and otherwise as Windows-1252, the encoding of older subtitle
files. A malformed file is an :class:`~talkinghead.errors.InputError` naming the file and line.
Pure functions on text; only :func:`read_subtitles` reads a file.
"""

from __future__ import annotations

import html
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from talkinghead.errors import InputError

SUBTITLE_SUFFIXES = (".srt", ".vtt")
"""Subtitle files read as transcripts: SubRip, WebVTT."""

_TIME = r"(?:(\d+):)?(\d{1,2}):(\d{1,2})[,.](\d{1,3})"
_TIME_LINE = re.compile(rf"^\s*{_TIME}\s*-->\s*{_TIME}(?:\s.*)?$")
"""A cue's time line: start and end (hours optional, comma or point before the milliseconds); what
follows the end (WebVTT cue settings such as ``align:start``, SubRip ``X1:…`` coordinates) is ignored."""
_RUBY = re.compile(r"<rt\b[^>]*>.*?</rt\s*>", re.IGNORECASE | re.DOTALL)
_TAG = re.compile(r"<[^<>]*>")
_OVERRIDE = re.compile(r"\{\\[^{}]*\}")
_BRACKETED = re.compile(r"\[[^\[\]]*\]|\([^()]*\)|（[^（）]*）")
_LYRICS = re.compile(r"[♪♫♬]+[^♪♫♬]*[♪♫♬]+|[♪♫♬]+")
_SPEAKER = re.compile(r"^\s*(?:>>+\s*)?(?:[A-Z][A-Z0-9 .'’-]*[A-Z0-9]:(?=\s|$))?")
"""A speaker's label at the start of a line: broadcast captions' ``>>``, a name in capitals and a colon."""
_DASH = re.compile(r"(?:^|(?<=\s))[-‐‑–—]+(?=\s|$|[^\W\d_])")
"""A dash after a space or at the line's start, before a space or a letter: a change of speaker
("- Hi. -Hello.") or a pause, not a word (a minus before a digit stays)."""
_SPACE_BEFORE_PUNCTUATION = re.compile(r"\s+([,.;:!?])")
_COMMA_BEFORE_STOP = re.compile(r"[,;:]+([.!?])")
MIN_REPEATED_WORDS = 3
"""Captions that roll up (YouTube's among them) repeat each line in the next cue; a line equal to the
line just before is said once. Shorter lines are kept twice: people do say "No. No." in two cues."""


@dataclass(frozen=True)
class Cue:
    """One subtitle: its spoken text (lines joined by newlines, markup removed) and when it shows."""

    start: float
    end: float
    text: str


def read_subtitles(path: Path) -> tuple[Cue, ...]:
    """The cues of a ``.srt`` or ``.vtt`` file, in order of their start (see the module docstring)."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot be read ({exc.strerror}); check the file") from None
    suffix = path.suffix.lower()
    if suffix == ".srt":
        return parse_srt(decode(data), str(path))
    if suffix == ".vtt":
        return parse_vtt(decode(data), str(path))
    raise InputError(f"{path}: not a subtitle file; give SubRip (.srt) or WebVTT (.vtt)")


def decode(data: bytes) -> str:
    """Text of a subtitle file: UTF-16 after its BOM, UTF-8 (BOM dropped), else Windows-1252."""
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        return data.decode("utf-16", errors="replace")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError:
        return data.decode("cp1252", errors="replace")


def parse_srt(text: str, source: str = "subtitles") -> tuple[Cue, ...]:
    """The cues of SubRip text: blocks of an optional number, a time line
    (``00:00:01,000 --> 00:00:02,500``) and text lines, separated by blank lines. ``source`` names
    the file in errors."""
    cues: list[Cue] = []
    for block in _blocks(text.lstrip("\ufeff").splitlines()):
        cues += _cues_of(block, source, "00:00:01,000 --> 00:00:02,500")
    return _finished(cues, source)


def parse_vtt(text: str, source: str = "subtitles") -> tuple[Cue, ...]:
    """The cues of WebVTT text: a ``WEBVTT`` header block, then cue blocks (an optional identifier,
    a time line with optional hours and cue settings, text lines); NOTE, STYLE and REGION blocks are
    skipped. ``source`` names the file in errors."""
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or not re.match(r"WEBVTT(?:[ \t]|$)", lines[0]):
        raise InputError(
            f"{source}:1: a WebVTT file begins with the line 'WEBVTT'; add it, or name a SubRip file .srt"
        )
    cues: list[Cue] = []
    for i, block in enumerate(_blocks(lines)):
        if i == 0:  # the header and its metadata; a cue right below it (no blank line) still counts
            block = block[next((j for j, (_, t) in enumerate(block) if "-->" in t), len(block)) :]
        elif re.match(r"(?:NOTE|STYLE|REGION)(?:[ \t]|$)", block[0][1]):
            continue  # comments, styles, regions: no speech
        if not block:
            continue
        cues += _cues_of(block, source, "00:01.000 --> 00:02.500")
    return _finished(cues, source)


def transcript(cues: Sequence[Cue], start: float | None = None, end: float | None = None) -> str:
    """The text of the cues that overlap ``[start, end)`` (seconds; None: open), in order of their
    start, as one line; a line repeated from the cue before is said once (:data:`MIN_REPEATED_WORDS`)."""
    lo = float("-inf") if start is None else start
    hi = float("inf") if end is None else end
    chosen = sorted((c for c in cues if c.end > lo and c.start < hi), key=lambda c: c.start)
    lines: list[str] = []
    for cue in chosen:
        for line in cue.text.splitlines():
            repeated = bool(lines) and line == lines[-1] and len(line.split()) >= MIN_REPEATED_WORDS
            if not repeated:
                lines.append(line)
    return " ".join(lines)


def spoken_text(line: str) -> str:
    """One subtitle line reduced to its spoken words: markup, entities, sound descriptions, lyrics,
    speaker labels and dashes removed, spaces tidied."""
    s = _OVERRIDE.sub(" ", _TAG.sub("", _RUBY.sub("", line)))
    s = html.unescape(s)
    s = _LYRICS.sub(" ", _BRACKETED.sub(" ", s))
    s = _SPEAKER.sub(" ", _DASH.sub(" ", s))
    s = " ".join(s.split())
    s = _COMMA_BEFORE_STOP.sub(r"\1", _SPACE_BEFORE_PUNCTUATION.sub(r"\1", s))
    return s.lstrip(",.;:!? ").strip()


def _blocks(lines: Iterable[str]) -> list[list[tuple[int, str]]]:
    """Runs of non-blank lines, each line with its number (from 1)."""
    blocks: list[list[tuple[int, str]]] = []
    current: list[tuple[int, str]] = []
    for n, line in enumerate(lines, 1):
        if line.strip():
            current.append((n, line.rstrip()))
        elif current:
            blocks.append(current)
            current = []
    if current:
        blocks.append(current)
    return blocks


def _cues_of(block: list[tuple[int, str]], source: str, example: str) -> list[Cue]:
    """The cues of one block: its time line is the first line, or the second after a number or an
    identifier. A time line among the text (a blank line forgotten) starts another cue, the number
    just before it dropped."""
    cues: list[Cue] = []
    rest = block
    while rest:
        at = 1 if len(rest) > 1 and "-->" not in rest[0][1] and "-->" in rest[1][1] else 0
        start, end = _times(rest[at], source, example)
        after = next((i for i in range(at + 1, len(rest)) if "-->" in rest[i][1]), len(rest))
        text = rest[at + 1 : after]
        if after < len(rest) and text and text[-1][1].strip().isdigit():
            text = text[:-1]
        cues += _cue(start, end, text)
        rest = rest[after:]
    return cues


def _cue(start: float, end: float, lines: list[tuple[int, str]]) -> list[Cue]:
    spoken = [s for s in (spoken_text(line) for _, line in lines) if s]
    return [Cue(start, end, "\n".join(spoken))] if spoken else []


def _times(line: tuple[int, str], source: str, example: str) -> tuple[float, float]:
    """Start and end of a time line, checked."""
    n, text = line
    m = _TIME_LINE.match(text)
    if m is None:
        raise InputError(
            f"{source}:{n}: expected a time line like '{example}', got {text.strip()!r}; "
            "correct the line, or separate the cues by one blank line"
        )
    start, end = _seconds(m.groups()[:4]), _seconds(m.groups()[4:])
    if start is None or end is None:
        raise InputError(
            f"{source}:{n}: minutes and seconds run from 00 to 59 in {text.strip()!r}; correct the time"
        )
    if end < start:
        raise InputError(
            f"{source}:{n}: the cue ends ({end:.3f} s) before it starts ({start:.3f} s); correct its times"
        )
    return start, end


def _seconds(parts: Sequence[str | None]) -> float | None:
    """Seconds of a matched time (hours optional; the digits after the separator are a fraction),
    None when the minutes or seconds are out of range."""
    hours, minutes, seconds, fraction = parts
    if int(minutes or 0) > 59 or int(seconds or 0) > 59:
        return None
    return int(hours or 0) * 3600 + int(minutes or 0) * 60 + int(seconds or 0) + float(f"0.{fraction}")


def _finished(cues: list[Cue], source: str) -> tuple[Cue, ...]:
    if not cues:
        raise InputError(
            f"{source}: holds no spoken text (no cues, or only sounds such as [music]); "
            "remove it to have the phones recognised, or give a transcript NAME.txt"
        )
    return tuple(sorted(cues, key=lambda c: c.start))
