"""What the tags say about every spoken word and every output frame: its expression and its head motion.

The tags apply to written words (:class:`~talkinghead.markup.Script`); the TTS and the aligner time
spoken ones ("21" is spoken "twenty one"). Each written word is normalised on its own so spoken words
trace back to written ones (:func:`spoken_word_values`); a frame takes the value of the word it falls
in, and a pause the value of the word before it (:func:`frame_values`: a smile lasts through the
breath, a nod through the comma).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import TypeVar

from talkinghead.markup import NEUTRAL, Event, Script
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import Timing

log = logging.getLogger(__name__)

T = TypeVar("T")


def spoken_word_values(script: Script, value_at: Callable[[int], T]) -> list[T]:
    """``value_at(written word index)`` for every spoken word of ``script``."""
    values: list[T] = []
    for i, w in enumerate(script.words):
        values += [value_at(i)] * len(normalize_words(w.text))
    return values


def script_word_expressions(script: Script) -> list[str]:
    """The expression of every spoken word of ``script`` (its ``<prosody expression>`` spans)."""
    return spoken_word_values(script, script.expression_at)


def script_word_motions(script: Script) -> list[str | None]:
    """The head-motion tag of every spoken word of ``script`` (None: untagged speech)."""
    return spoken_word_values(script, script.motion_at)


def script_motion_breaks(script: Script) -> list[int]:
    """The spoken-word index before which each ``<head_motion_break/>`` stands."""
    return [k for k, _ in _spoken_events(script, "head_motion_break")]


def script_smile_patterns(script: Script) -> list[tuple[int, str]]:
    """``(spoken-word index it stands before, size)`` of each ``<smilepattern/>``."""
    return [(k, e.size or "medium") for k, e in _spoken_events(script, "smilepattern")]


def _spoken_events(script: Script, kind: str) -> list[tuple[int, Event]]:
    spoken = [0]
    for w in script.words:
        spoken.append(spoken[-1] + len(normalize_words(w.text)))
    return [(spoken[e.before_word], e) for e in script.events if e.kind == kind]


def warn_unplaced(written: int, spoken: int, script: Script) -> None:
    """Log that the tags cannot be placed: ``written`` words became ``spoken`` ones."""
    if script.spans:
        log.warning(
            "cannot place the expression and motion tags: %d written words became %d spoken ones; "
            "speaking neutral, with untagged head motion",
            written,
            spoken,
        )


def word_expressions(script: Script, words: Sequence[object]) -> list[str] | None:
    """The expression of every word of a timing's ``words``, or None (logged) when the script's
    words do not add up to them."""
    labels = script_word_expressions(script)
    if len(labels) != len(words):
        warn_unplaced(len(labels), len(words), script)
        return None
    return labels


def frame_values(timing: Timing, word_values: Sequence[T] | None, n: int, fps: float, default: T) -> list[T]:
    """The value of each of ``n`` output frames: that of the word it falls in; a pause takes the
    word's before it, frames before the first word ``default``."""
    if not word_values:
        return [default] * n
    out = []
    k = 0
    current = default
    for i in range(n):
        t = (i + 0.5) / fps
        while k < len(timing.words) and timing.words[k].start <= t:
            current = word_values[k]
            k += 1
        out.append(current)
    return out


def frame_expressions(timing: Timing, word_expr: list[str] | None, n: int, fps: float) -> list[str]:
    """Expression per output frame (:func:`frame_values`); the frames before the first word show its
    expression (a text that starts smiling smiles from its first frame)."""
    return frame_values(timing, word_expr, n, fps, word_expr[0] if word_expr else NEUTRAL)


def word_frames(timing: Timing, fps: float, n: int) -> list[tuple[int, int]]:
    """The ``[start, stop)`` output frames of every spoken word of ``timing`` (of ``n`` frames): from
    the first frame whose centre lies in it to the last."""
    out = []
    for w in timing.words:
        a = min(n, max(0, round(w.start * fps)))
        out.append((a, min(n, max(a + 1, round(w.end * fps)))))
    return out


def frame_motions(
    timing: Timing, word_motion: Sequence[str | None] | None, breaks: Sequence[int], n: int, fps: float,
    pause: str | None,
) -> tuple[list[str | None], list[int]]:  # fmt: skip
    """Head-motion tag per output frame, and the frames where a ``<head_motion_break/>`` cuts it:
    each break (before spoken word ``k`` of ``breaks``) cuts at both ends of the pause before word
    ``k``, which moves as ``pause`` (``"idle"``) when given. Frames before the first word move as it."""
    first = word_motion[0] if word_motion else None
    labels = frame_values(timing, word_motion, n, fps, first)
    cuts = []
    words = timing.words
    for k in breaks:
        if not 0 < k < len(words):
            continue
        a = min(n, round(words[k - 1].end * fps))
        b = min(n, max(a, round(words[k].start * fps)))
        if pause is not None:
            labels[a:b] = [pause] * (b - a)
        cuts += [a, b]
    return labels, cuts
