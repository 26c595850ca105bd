"""What a parsed tag source is: the :class:`Script` value, its parts, the tag vocabulary and its error.

A :class:`Script` is the plain text a TTS engine reads, its words with offsets into both the plain
text and the source, its sentences, the spans the ``<prosody>`` tags cover and the point events of
the other tags. Every mistake in a source is a :class:`MarkupError` naming its line and column
(:func:`error_at`), so a user can find it.
"""

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

from talkinghead.errors import InputError

MAX_SOURCE_CHARS = 1_000_000
"""Longest accepted source; a bound on the memory one request can make us use."""

HEAD_MOTION_PAUSE = 0.3
"""Seconds of speech pause that :meth:`Script.speech_chunks` puts at a ``<head_motion_break/>``."""
SMILE_PATTERN_PAUSE = 1.2
"""Seconds a ``<smilepattern/>`` pauses the speech for the smile it shows (sec. 3.3, case 4)."""

DEFAULT_BREAK = 0.5
"""Seconds of a ``<break/>`` without a ``time`` attribute."""

MAX_BREAK = 10.0
"""Longest accepted ``<break>`` in seconds."""

EXPRESSIONS = ("smile", "neutral")
MOTIONS = ("strong", "medium", "nod", "shake", "idle")
SMILE_SIZES = ("small", "medium", "large")
DEFAULT_SMILE_SIZE = "medium"
NEUTRAL = "neutral"

KNOWN_TAGS = ("prosody", "smilepattern", "head_motion_break", "break")
EVENT_KINDS = ("break", "head_motion_break", "smilepattern")
PAUSE_KINDS = ("break", "head_motion_break", "smilepattern")


class MarkupError(InputError):
    """The tag source is malformed; ``line`` and ``column`` (1-based) point at the culprit.

    ``reason`` is the message without the position, for callers that show the position their own way.
    """

    def __init__(self, reason: str, line: int = 1, column: int = 1) -> None:
        super().__init__(f"line {line}, column {column}: {reason}")
        self.reason = reason
        self.line = line
        self.column = column

    def __reduce__(self) -> tuple[type[MarkupError], tuple[str, int, int]]:
        # Keeps the error picklable (worker processes) despite the custom constructor.
        return (type(self), (self.reason, self.line, self.column))


def error_at(source: str, offset: int, reason: str) -> MarkupError:
    """A :class:`MarkupError` positioned at ``source[offset]``."""
    line = source.count("\n", 0, offset) + 1
    column = offset - (source.rfind("\n", 0, offset) + 1) + 1
    return MarkupError(reason, line, column)


@dataclass(frozen=True)
class Word:
    """A word of the plain text, punctuation stripped from its ends.

    ``start``/``end`` (exclusive) index :attr:`Script.text`; ``source`` is the offset of the word's
    first character in :attr:`Script.source`, so errors of later stages can point into the input.
    """

    text: str
    start: int
    end: int
    source: int


@dataclass(frozen=True)
class Span:
    """The words one ``<prosody>`` attribute applies to.

    ``kind`` is ``"expression"`` or ``"motion"``; a ``<prosody>`` with both yields two spans.
    ``text[start:end]`` of the script is exactly what the tags enclosed.
    """

    kind: str
    value: str
    first_word: int
    last_word: int
    start: int
    end: int


@dataclass(frozen=True)
class Event:
    """A point tag: ``break``, ``head_motion_break`` or ``smilepattern``.

    ``before_word`` is the index of the word that follows it (``len(words)`` at the end),
    ``position`` its offset in :attr:`Script.text`. ``seconds`` is the pause of a ``break`` and 0.0
    otherwise; ``size`` is set for ``smilepattern`` only.
    """

    kind: str
    before_word: int
    position: int
    seconds: float
    size: str | None


@dataclass(frozen=True)
class Sentence:
    """Words ``first_word..last_word`` (inclusive); ``start``/``end`` index :attr:`Script.text`.

    ``end`` includes the sentence's closing punctuation.
    """

    first_word: int
    last_word: int
    start: int
    end: int


@dataclass(frozen=True)
class Script:
    """A parsed source: the plain text and everything the tags said about it.

    ``text`` is the source with tags removed and entities decoded. Where a removed tag would glue
    two words together (``a<break/>b``) a single space stands in for it.
    """

    source: str
    text: str
    words: tuple[Word, ...]
    sentences: tuple[Sentence, ...]
    spans: tuple[Span, ...]
    events: tuple[Event, ...]

    @cached_property
    def _innermost(self) -> Mapping[str, tuple[str | None, ...]]:
        """Per kind, the value of the innermost span over every word (None where none applies).

        One sweep with a stack per kind: spans nest and come in opening order, so the top of the
        stack, once spans that ended are popped, is the innermost span over the current word.
        """
        result: dict[str, tuple[str | None, ...]] = {}
        for kind in ("expression", "motion"):
            spans = [s for s in self.spans if s.kind == kind]
            stack: list[Span] = []
            values: list[str | None] = []
            k = 0
            for i in range(len(self.words)):
                while stack and stack[-1].last_word < i:
                    stack.pop()
                while k < len(spans) and spans[k].first_word <= i:
                    if spans[k].last_word >= i:
                        stack.append(spans[k])
                    k += 1
                values.append(stack[-1].value if stack else None)
            result[kind] = tuple(values)
        return result

    def _covering(self, kind: str, word_index: int) -> str | None:
        """The innermost value of ``kind`` over the word; IndexError outside the words."""
        if not 0 <= word_index < len(self.words):
            raise IndexError(f"word index {word_index} out of range 0..{len(self.words) - 1}")
        return self._innermost[kind][word_index]

    def expression_at(self, word_index: int) -> str:
        """The facial expression while the word is spoken: the innermost span's, else ``neutral``."""
        return self._covering("expression", word_index) or NEUTRAL

    def motion_at(self, word_index: int) -> str | None:
        """The head motion over the word (innermost span), or None where no motion tag applies."""
        return self._covering("motion", word_index)

    def speech_chunks(self) -> list[tuple[str, float]]:
        """The text cut at its pauses, for a TTS engine: ``(text, pause_after_seconds)`` pairs.

        A ``<break>`` pauses for its time, a ``<head_motion_break/>`` for :data:`HEAD_MOTION_PAUSE`, a
        ``<smilepattern/>`` for :data:`SMILE_PATTERN_PAUSE`;
        pauses with no word between them add up. A chunk without words (a leading pause) has the
        text ``""``; trailing text without words is dropped, as there is nothing to say in it.
        """
        starts = [w.start for w in self.words]

        def spoken(start: int, end: int) -> str:
            """``text[start:end]`` stripped if it holds a word, else ``""``."""
            first = bisect_left(starts, start)
            if first < len(self.words) and self.words[first].end <= end:
                return self.text[start:end].strip()
            return ""

        chunks: list[tuple[str, float]] = []
        pauses = [e for e in self.events if e.kind in PAUSE_KINDS]
        cut = 0
        k = 0
        while k < len(pauses):
            group = pauses[k].before_word
            seconds = 0.0
            position = pauses[k].position
            while k < len(pauses) and pauses[k].before_word == group:
                seconds += {"break": pauses[k].seconds, "head_motion_break": HEAD_MOTION_PAUSE}.get(
                    pauses[k].kind, SMILE_PATTERN_PAUSE
                )
                position = pauses[k].position
                k += 1
            chunks.append((spoken(cut, position), round(seconds, 6)))
            cut = position
        rest = spoken(cut, len(self.text))
        if rest or not chunks:
            chunks.append((rest, 0.0))
        return chunks
