"""Words and sentences of the plain text, and the spaces a removed tag leaves inside a word.

A word is a run of letters and digits joined by combining marks, one apostrophe or hyphen, or one
``.``/``,`` between digits, so "don't", "x-ray" and "3.5" stay one word each. A tag that sat
inside such a run (``a<break/>b``) needs a space in its place, or the text around it would read as
one word (:func:`glue_points`).
"""

from __future__ import annotations

import re
import unicodedata
from bisect import bisect_right

from talkinghead.markup.script import Sentence

_ALNUM_RUN_RE = re.compile(r"[^\W_]+")
_SENTENCE_END_RE = re.compile(r"[.!?…]+[\"'”’»)\]]*\s")
_BLANK_LINE_RE = re.compile(r"\n[^\S\n]*\n")
_LEADING_INK_RE = re.compile(r"\S*")

_WORD_JOINERS = frozenset("'’-‐")
_NUMBER_JOINERS = frozenset(".,")


def _is_mark(char: str) -> bool:
    return unicodedata.category(char).startswith("M")


def _skip_marks(text: str, pos: int) -> int:
    while pos < len(text) and _is_mark(text[pos]):
        pos += 1
    return pos


def _joins(text: str, left_end: int, right_start: int) -> bool:
    """Whether the gap between two letter/digit runs belongs inside one word.

    It does if it is only combining marks, one apostrophe or hyphen (``don't``, ``x-ray``), or one
    ``.``/``,`` between digits (``3.5``, ``1,000``).
    """
    pos = _skip_marks(text, left_end)
    if pos == right_start:
        return True
    if right_start - pos != 1:
        return False
    char = text[pos]
    if char in _WORD_JOINERS:
        return True
    return (
        char in _NUMBER_JOINERS
        and pos == left_end
        and text[left_end - 1].isdigit()
        and text[right_start].isdigit()
    )


def tokenize(text: str) -> list[tuple[int, int]]:
    """``(start, end)`` of every word: letter/digit runs joined as :func:`_joins` allows."""
    tokens: list[tuple[int, int]] = []
    start = end = -1
    for run in _ALNUM_RUN_RE.finditer(text):
        if start >= 0 and _joins(text, end, run.start()):
            end = run.end()
            continue
        if start >= 0:
            tokens.append((start, _skip_marks(text, end)))
        start, end = run.span()
    if start >= 0:
        tokens.append((start, _skip_marks(text, end)))
    return tokens


def glue_points(text: str, boundaries: tuple[int, ...]) -> list[int]:
    """The tag boundaries that fall inside a word of the raw text: they need a space.

    Only those: ``Hello</prosody>, world`` keeps its comma next to the word.
    """
    points: list[int] = []
    for start, end in tokenize(text):
        k = bisect_right(boundaries, start)
        while k < len(boundaries) and boundaries[k] < end:
            points.append(boundaries[k])
            k += 1
    return points


def with_spaces(text: str, points: list[int]) -> str:
    if not points:
        return text
    parts: list[str] = []
    previous = 0
    for point in points:
        parts.append(text[previous:point])
        previous = point
    parts.append(text[previous:])
    return " ".join(parts)


def find_sentences(text: str, tokens: list[tuple[int, int]]) -> tuple[Sentence, ...]:
    """Sentences end after ``.``, ``!``, ``?`` (or ``…``) followed by whitespace, and at blank lines."""
    sentences: list[Sentence] = []
    first = 0
    for i, (_, end) in enumerate(tokens):
        last = i == len(tokens) - 1
        gap = text[end : len(text) if last else tokens[i + 1][0]]
        if last or _SENTENCE_END_RE.search(gap) or _BLANK_LINE_RE.search(gap):
            ink = _LEADING_INK_RE.match(gap)
            closing = ink.end() if ink is not None else 0
            sentences.append(Sentence(first, i, tokens[first][0], end + closing))
            first = i + 1
    return tuple(sentences)
