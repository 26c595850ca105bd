"""The tag language of ``talkinghead say``: plain text plus SSML-like tags.

After the thesis' Tables 3.2 and 4.1: ``<prosody expression="smile">…</prosody>`` makes the head
smile while it speaks the enclosed words, ``<prosody motion="nod">…</prosody>`` moves the head
over them, ``<smilepattern size="large"/>`` smiles without speaking, ``<head_motion_break/>``
holds the head still for a moment and ``<break time="500ms"/>`` pauses the speech.

:func:`parse` turns a source string into a :class:`Script`: the plain text a TTS engine reads,
its words with offsets into both the plain text and the source, its sentences, the spans the
``<prosody>`` tags cover and the point events of the other tags. Every mistake in the source is a
:class:`MarkupError` that names its line and column and says what to write instead; any other
exception escaping :func:`parse` is a bug.
"""

from __future__ import annotations

import re
import unicodedata
from bisect import bisect_left, bisect_right
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property

from talkinghead.errors import InputError

MAX_SOURCE_CHARS = 1_000_000
"""Longest accepted source; a bound on the memory one request can make us use."""

HEAD_MOTION_PAUSE = 0.3
"""Seconds of speech pause that :meth:`Script.speech_chunks` puts at a ``<head_motion_break/>``."""

DEFAULT_BREAK = 0.5
"""Seconds of a ``<break/>`` without a ``time`` attribute."""

MAX_BREAK = 10.0
"""Longest accepted ``<break>`` in seconds."""

EXPRESSIONS = ("smile", "neutral")
MOTIONS = ("strong", "medium", "nod", "shake")
SMILE_SIZES = ("small", "medium", "large")
DEFAULT_SMILE_SIZE = "medium"
NEUTRAL = "neutral"

KNOWN_TAGS = ("prosody", "smilepattern", "head_motion_break", "break")
EVENT_KINDS = ("break", "head_motion_break", "smilepattern")
PAUSE_KINDS = ("break", "head_motion_break")

_VOID_TAGS = frozenset(EVENT_KINDS)
_ALLOWED_ATTRIBUTES: Mapping[str, tuple[str, ...]] = {
    "prosody": ("expression", "motion"),
    "smilepattern": ("size",),
    "head_motion_break": (),
    "break": ("time",),
}
_ENTITIES: Mapping[str, str] = {"amp": "&", "lt": "<", "gt": ">", "quot": '"', "apos": "'"}
_ENTITY_LIST = "&amp; &lt; &gt; &quot; &apos;"

# An opening quote and the characters that may close it; the thesis writes “smile”.
_QUOTES: Mapping[str, str] = {
    '"': '"',
    "'": "'",
    "“": "”“",
    "”": "”“",
    "„": "“”",
    "‘": "’‘",
    "’": "’‘",
    "«": "»",
    "»": "«",
}
_VALUE_RE: Mapping[str, re.Pattern[str]] = {
    quote: re.compile(f"[^<>{re.escape(closers)}]*") for quote, closers in _QUOTES.items()
}
_SPECIAL_RE = re.compile(r"[<&]")
_NAME_RE = re.compile(r"[^\W\d][\w.:-]*")
_ENTITY_RE = re.compile(r"&(?:#([0-9]{1,7})|#[xX]([0-9A-Fa-f]{1,6})|([A-Za-z][A-Za-z0-9]*));")
_TIME_RE = re.compile(r"([0-9]+(?:\.[0-9]*)?|\.[0-9]+)\s*(ms|s)", re.IGNORECASE)
_ALNUM_RUN_RE = re.compile(r"[^\W_]+")
_SENTENCE_END_RE = re.compile(r"[.!?…]+[\"'”’»)\]]*\s")
_BLANK_LINE_RE = re.compile(r"\n[^\S\n]*\n")
_LEADING_INK_RE = re.compile(r"\S*")

_WORD_JOINERS = frozenset("'’-‐")
_NUMBER_JOINERS = frozenset(".,")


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

        A ``<break>`` pauses for its time, a ``<head_motion_break/>`` for :data:`HEAD_MOTION_PAUSE`;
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
                seconds += pauses[k].seconds if pauses[k].kind == "break" else HEAD_MOTION_PAUSE
                position = pauses[k].position
                k += 1
            chunks.append((spoken(cut, position), round(seconds, 6)))
            cut = position
        rest = spoken(cut, len(self.text))
        if rest or not chunks:
            chunks.append((rest, 0.0))
        return chunks


def strip_tags(source: str) -> str:
    """The plain text of ``source``: :attr:`Script.text` of :func:`parse`."""
    return parse(source).text


def parse(source: str) -> Script:
    """Parse tagged text into a :class:`Script`; raises :class:`MarkupError` on any mistake."""
    if len(source) > MAX_SOURCE_CHARS:
        raise _fail(
            source,
            MAX_SOURCE_CHARS,
            f"the text has {len(source):,} characters, more than the limit of {MAX_SOURCE_CHARS:,}: "
            "split it into smaller parts",
        )
    scan = _scan(source)
    inserted = _glue_points(scan.text, scan.boundaries)
    text = _with_spaces(scan.text, inserted)
    tokens = _tokenize(text)
    if not tokens:
        raise MarkupError("the text is empty: give some words to say")

    spaces_in_text = [p + j for j, p in enumerate(inserted)]
    words = tuple(
        Word(text[s:e], s, e, scan.source_offset(s - bisect_left(spaces_in_text, s))) for s, e in tokens
    )
    starts = [w.start for w in words]
    ends = [w.end for w in words]

    def moved(position: int, after_space: bool) -> int:
        """Where a raw-text boundary lands once the glue spaces are in."""
        before = bisect_left(inserted, position)
        here = before < len(inserted) and inserted[before] == position
        return position + before + (1 if after_space and here else 0)

    spans: list[Span] = []
    for raw in scan.spans:
        start, end = moved(raw.start, True), moved(raw.end, False)
        first, last = bisect_left(starts, start), bisect_right(ends, end) - 1
        if last < first:
            raise _fail(source, raw.source, "empty <prosody> span: put words inside it")
        for kind, value in (("expression", raw.expression), ("motion", raw.motion)):
            if value is not None:
                spans.append(Span(kind, value, first, last, start, end))

    events: list[Event] = []
    for ev in scan.events:
        position = moved(ev.position, False)
        events.append(Event(ev.kind, bisect_left(starts, position), position, ev.seconds, ev.size))

    return Script(source, text, words, _sentences(text, tokens), tuple(spans), tuple(events))


# --- scanning -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Tag:
    """One tag as written: lower-cased name, raw attribute values, ``[start, end)`` in the source."""

    name: str
    closing: bool
    self_closing: bool
    attributes: Mapping[str, str]
    start: int
    end: int

    @property
    def shown(self) -> str:
        return f"</{self.name}>" if self.closing else f"<{self.name}>"


@dataclass(frozen=True)
class _RawSpan:
    """A ``<prosody>`` span in raw-text offsets (before glue spaces), with its tag's source offset."""

    source: int
    start: int
    end: int
    expression: str | None
    motion: str | None


@dataclass(frozen=True)
class _RawEvent:
    kind: str
    position: int
    seconds: float
    size: str | None


@dataclass(frozen=True)
class _Scan:
    """The source with tags cut out; ``boundaries`` are the raw-text offsets where tags sat.

    The raw text is built from segments: the text character at ``segment_text[k] + d`` came from
    the source character at ``segment_source[k] + d`` (an entity is a segment of one character).
    """

    text: str
    segment_text: tuple[int, ...]
    segment_source: tuple[int, ...]
    boundaries: tuple[int, ...]
    spans: tuple[_RawSpan, ...]
    events: tuple[_RawEvent, ...]

    def source_offset(self, raw_offset: int) -> int:
        k = bisect_right(self.segment_text, raw_offset) - 1
        return self.segment_source[k] + raw_offset - self.segment_text[k]


@dataclass(frozen=True)
class _Open:
    """An opened, not yet closed ``<prosody>``."""

    source: int
    start: int
    expression: str | None
    motion: str | None


def _fail(source: str, offset: int, reason: str) -> MarkupError:
    """A :class:`MarkupError` positioned at ``source[offset]``."""
    line = source.count("\n", 0, offset) + 1
    column = offset - (source.rfind("\n", 0, offset) + 1) + 1
    return MarkupError(reason, line, column)


def _scan(source: str) -> _Scan:
    """Split the source into plain text and tags, checking every tag and their nesting."""
    pieces: list[str] = []
    segment_text: list[int] = []
    segment_source: list[int] = []
    boundaries: list[int] = []
    spans: list[_RawSpan] = []
    events: list[_RawEvent] = []
    stack: list[_Open] = []
    length = 0
    pos = 0
    while True:
        special = _SPECIAL_RE.search(source, pos)
        stop = len(source) if special is None else special.start()
        if stop > pos:
            pieces.append(source[pos:stop])
            segment_text.append(length)
            segment_source.append(pos)
            length += stop - pos
        if special is None:
            break
        if source[stop] == "&":
            char, pos = _read_entity(source, stop)
            pieces.append(char)
            segment_text.append(length)
            segment_source.append(stop)
            length += 1
            continue
        tag = _read_tag(source, stop)
        pos = tag.end
        if not boundaries or boundaries[-1] != length:
            boundaries.append(length)
        if tag.closing:
            opened = _close(source, tag, stack)
            spans.append(_RawSpan(opened.source, opened.start, length, opened.expression, opened.motion))
        elif tag.name == "prosody":
            stack.append(_open_prosody(source, tag, length))
        else:
            events.append(_event(source, tag, length))
    if stack:
        raise _fail(source, stack[-1].source, "unclosed <prosody>: end the span with </prosody>")
    spans.sort(key=lambda s: (s.start, s.source))
    return _Scan(
        "".join(pieces),
        tuple(segment_text),
        tuple(segment_source),
        tuple(boundaries),
        tuple(spans),
        tuple(events),
    )


def _read_entity(source: str, start: int) -> tuple[str, int]:
    """Decode the entity at ``source[start] == "&"``; a ``&`` that starts no entity is just text.

    Plain text is full of ampersands ("AT&T", "R&D"), so only a complete ``&name;`` or ``&#N;``
    is read as an entity, and only an unknown or invalid one of those is an error.
    """
    match = _ENTITY_RE.match(source, start)
    if match is None:
        return "&", start + 1
    decimal, hexadecimal, name = match.groups()
    if name is not None:
        char = _ENTITIES.get(name.lower())
        if char is None:
            raise _fail(
                source,
                start,
                f"unknown entity &{name};: use one of {_ENTITY_LIST}, or &amp; for a literal '&'",
            )
        return char, match.end()
    code = int(decimal) if decimal is not None else int(hexadecimal, 16)
    if not 0 < code <= 0x10FFFF or 0xD800 <= code <= 0xDFFF:
        raise _fail(source, start, f"{match.group()} is no valid character: write a Unicode code point")
    return chr(code), match.end()


def _skip_space(source: str, pos: int) -> int:
    while pos < len(source) and source[pos].isspace():
        pos += 1
    return pos


def _read_tag(source: str, start: int) -> _Tag:
    """Read the tag at ``source[start] == "<"``: name, attributes and where it ends."""
    pos = start + 1
    closing = source.startswith("/", pos)
    if closing:
        pos += 1
    name_match = _NAME_RE.match(source, pos)
    if name_match is None:
        raise _fail(
            source,
            start,
            "'<' does not start a tag: write &lt; for a literal '<'; tags look like <break/> "
            "(no space after '<')",
        )
    name = name_match.group().lower()
    if name not in KNOWN_TAGS:
        written = f"</{name_match.group()}>" if closing else f"<{name_match.group()}>"
        raise _fail(source, start, f"unknown tag {written}; known tags: {', '.join(KNOWN_TAGS)}")
    shown = f"</{name}>" if closing else f"<{name}>"
    attributes: dict[str, str] = {}
    pos = name_match.end()
    while True:
        pos = _skip_space(source, pos)
        if pos >= len(source):
            raise _fail(source, start, f"the tag {shown} is not closed: end it with '>'")
        char = source[pos]
        if char == ">":
            return _Tag(name, closing, False, attributes, start, pos + 1)
        if source.startswith("/>", pos):
            return _Tag(name, closing, True, attributes, start, pos + 2)
        if char == "<":
            raise _fail(source, start, f"the tag {shown} is not closed: end it with '>' before the next '<'")
        attribute_match = _NAME_RE.match(source, pos)
        if attribute_match is None:
            raise _fail(
                source, start, f'unexpected {char!r} in the tag {shown}: attributes look like name="value"'
            )
        attribute = attribute_match.group().lower()
        pos = _skip_space(source, attribute_match.end())
        if not source.startswith("=", pos):
            raise _fail(
                source, start, f'the attribute {attribute} in {shown} has no value: write {attribute}="…"'
            )
        pos = _skip_space(source, pos + 1)
        quote = source[pos : pos + 1]
        if quote not in _QUOTES:
            raise _fail(
                source, start, f'the value of {attribute} in {shown} must be in quotes: write {attribute}="…"'
            )
        value_match = _VALUE_RE[quote].match(source, pos + 1)
        assert value_match is not None  # the pattern also matches the empty string
        close = value_match.end()
        if close >= len(source) or source[close] not in _QUOTES[quote]:
            raise _fail(
                source,
                start,
                f"the value of {attribute} in {shown} has no closing quote: end it with {_QUOTES[quote][0]}",
            )
        if attribute in attributes:
            raise _fail(
                source, start, f"duplicated attribute {attribute} in {shown}: give each attribute once"
            )
        attributes[attribute] = source[pos + 1 : close]
        pos = close + 1


def _close(source: str, tag: _Tag, stack: list[_Open]) -> _Open:
    """Check a closing tag and pop the ``<prosody>`` it closes."""
    if tag.attributes or tag.self_closing:
        raise _fail(
            source, tag.start, f"a closing tag takes no attributes and no '/' at its end: write </{tag.name}>"
        )
    if tag.name in _VOID_TAGS:
        raise _fail(source, tag.start, f"</{tag.name}> is not needed: <{tag.name}/> closes itself; remove it")
    if not stack:
        raise _fail(
            source,
            tag.start,
            f"closing tag </{tag.name}> without an opening <{tag.name}>: remove it or open the span before",
        )
    return stack.pop()


def _check_attribute_names(source: str, tag: _Tag) -> None:
    allowed = _ALLOWED_ATTRIBUTES[tag.name]
    for attribute in tag.attributes:
        if attribute in allowed:
            continue
        if not allowed:
            raise _fail(source, tag.start, f"{tag.shown} takes no attributes: remove {attribute}=…")
        raise _fail(
            source,
            tag.start,
            f"unknown attribute {attribute} in {tag.shown}; allowed attributes: {', '.join(allowed)}",
        )


def _choice(source: str, tag: _Tag, attribute: str, choices: tuple[str, ...]) -> str | None:
    """The attribute's value, normalised, if one of ``choices``; None if absent."""
    written = tag.attributes.get(attribute)
    if written is None:
        return None
    value = written.strip().lower()
    if value not in choices:
        raise _fail(
            source,
            tag.start,
            f'bad value "{written}" for {attribute} in {tag.shown}; allowed values: {", ".join(choices)}',
        )
    return value


def _open_prosody(source: str, tag: _Tag, position: int) -> _Open:
    _check_attribute_names(source, tag)
    expression = _choice(source, tag, "expression", EXPRESSIONS)
    motion = _choice(source, tag, "motion", MOTIONS)
    if tag.self_closing:
        raise _fail(
            source,
            tag.start,
            "<prosody/> encloses nothing: write <prosody …>words</prosody> around the words it is for",
        )
    if expression is None and motion is None:
        raise _fail(
            source,
            tag.start,
            '<prosody> needs an expression or a motion attribute, e.g. <prosody expression="smile"> '
            f"(expressions: {', '.join(EXPRESSIONS)}; motions: {', '.join(MOTIONS)})",
        )
    return _Open(tag.start, position, expression, motion)


def _break_seconds(source: str, tag: _Tag) -> float:
    written = tag.attributes.get("time")
    if written is None:
        return DEFAULT_BREAK
    match = _TIME_RE.fullmatch(written.strip())
    seconds = -1.0
    if match is not None:
        number, unit = match.groups()
        seconds = float(number) / (1000.0 if unit.lower() == "ms" else 1.0)
    if not 0.0 < seconds <= MAX_BREAK:
        raise _fail(
            source,
            tag.start,
            f'bad value "{written}" for time in <break>; write e.g. time="500ms" or time="1.5s" '
            f"(more than 0, at most {MAX_BREAK:g} s)",
        )
    return seconds


def _event(source: str, tag: _Tag, position: int) -> _RawEvent:
    _check_attribute_names(source, tag)
    if tag.name == "break":
        return _RawEvent("break", position, _break_seconds(source, tag), None)
    if tag.name == "smilepattern":
        size = _choice(source, tag, "size", SMILE_SIZES) or DEFAULT_SMILE_SIZE
        return _RawEvent("smilepattern", position, 0.0, size)
    return _RawEvent("head_motion_break", position, 0.0, None)


# --- words and sentences --------------------------------------------------------------------------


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


def _tokenize(text: str) -> list[tuple[int, int]]:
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


def _glue_points(text: str, boundaries: tuple[int, ...]) -> list[int]:
    """The tag boundaries that fall inside a word of the raw text: they need a space.

    Only those: ``Hello</prosody>, world`` keeps its comma next to the word.
    """
    points: list[int] = []
    for start, end in _tokenize(text):
        k = bisect_right(boundaries, start)
        while k < len(boundaries) and boundaries[k] < end:
            points.append(boundaries[k])
            k += 1
    return points


def _with_spaces(text: str, points: list[int]) -> str:
    if not points:
        return text
    parts: list[str] = []
    previous = 0
    for point in points:
        parts.append(text[previous:point])
        previous = point
    parts.append(text[previous:])
    return " ".join(parts)


def _sentences(text: str, tokens: list[tuple[int, int]]) -> tuple[Sentence, ...]:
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
