"""The tag and entity scanner: a source cut into raw text and checked tags, in one pass.

:func:`scan` checks every tag (known name, allowed attributes and values, quoting, nesting) and
decodes entities, and keeps the map from raw-text offsets back to the source, so every error points
at the character that caused it. A ``&`` that starts no complete entity is plain text ("AT&T").
"""

from __future__ import annotations

import re
from bisect import bisect_right
from collections.abc import Mapping
from dataclasses import dataclass

from talkinghead.markup.script import (
    DEFAULT_BREAK,
    DEFAULT_SMILE_SIZE,
    EVENT_KINDS,
    EXPRESSIONS,
    KNOWN_TAGS,
    MAX_BREAK,
    MOTIONS,
    SMILE_SIZES,
    error_at,
)

EXPRESSION_NAME = re.compile(r"[a-z][a-z_]*")
"""What an expression label may be: a lower-case word of letters and ``_``."""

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
class RawSpan:
    """A ``<prosody>`` span in raw-text offsets (before glue spaces), with its tag's source offset."""

    source: int
    start: int
    end: int
    expression: str | None
    motion: str | None


@dataclass(frozen=True)
class RawEvent:
    """A point tag at a raw-text offset (before glue spaces), with its pause or smile size."""

    kind: str
    position: int
    seconds: float
    size: str | None


@dataclass(frozen=True)
class Scan:
    """The source with tags cut out; ``boundaries`` are the raw-text offsets where tags sat.

    The raw text is built from segments: the text character at ``segment_text[k] + d`` came from
    the source character at ``segment_source[k] + d`` (an entity is a segment of one character).
    """

    text: str
    segment_text: tuple[int, ...]
    segment_source: tuple[int, ...]
    boundaries: tuple[int, ...]
    spans: tuple[RawSpan, ...]
    events: tuple[RawEvent, ...]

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


def scan(source: str) -> Scan:
    """Split the source into plain text and tags, checking every tag and their nesting."""
    pieces: list[str] = []
    segment_text: list[int] = []
    segment_source: list[int] = []
    boundaries: list[int] = []
    spans: list[RawSpan] = []
    events: list[RawEvent] = []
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
            spans.append(RawSpan(opened.source, opened.start, length, opened.expression, opened.motion))
        elif tag.name == "prosody":
            stack.append(_open_prosody(source, tag, length))
        else:
            events.append(_event(source, tag, length))
    if stack:
        raise error_at(source, stack[-1].source, "unclosed <prosody>: end the span with </prosody>")
    spans.sort(key=lambda s: (s.start, s.source))
    return Scan(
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
            raise error_at(
                source,
                start,
                f"unknown entity &{name};: use one of {_ENTITY_LIST}, or &amp; for a literal '&'",
            )
        return char, match.end()
    code = int(decimal) if decimal is not None else int(hexadecimal, 16)
    if not 0 < code <= 0x10FFFF or 0xD800 <= code <= 0xDFFF:
        raise error_at(source, start, f"{match.group()} is no valid character: write a Unicode code point")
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
        raise error_at(
            source,
            start,
            "'<' does not start a tag: write &lt; for a literal '<'; tags look like <break/> "
            "(no space after '<')",
        )
    name = name_match.group().lower()
    if name not in KNOWN_TAGS:
        written = f"</{name_match.group()}>" if closing else f"<{name_match.group()}>"
        raise error_at(source, start, f"unknown tag {written}; known tags: {', '.join(KNOWN_TAGS)}")
    shown = f"</{name}>" if closing else f"<{name}>"
    attributes: dict[str, str] = {}
    pos = name_match.end()
    while True:
        pos = _skip_space(source, pos)
        if pos >= len(source):
            raise error_at(source, start, f"the tag {shown} is not closed: end it with '>'")
        char = source[pos]
        if char == ">":
            return _Tag(name, closing, False, attributes, start, pos + 1)
        if source.startswith("/>", pos):
            return _Tag(name, closing, True, attributes, start, pos + 2)
        if char == "<":
            raise error_at(
                source, start, f"the tag {shown} is not closed: end it with '>' before the next '<'"
            )
        attribute_match = _NAME_RE.match(source, pos)
        if attribute_match is None:
            raise error_at(
                source, start, f'unexpected {char!r} in the tag {shown}: attributes look like name="value"'
            )
        attribute = attribute_match.group().lower()
        pos = _skip_space(source, attribute_match.end())
        if not source.startswith("=", pos):
            raise error_at(
                source, start, f'the attribute {attribute} in {shown} has no value: write {attribute}="…"'
            )
        pos = _skip_space(source, pos + 1)
        quote = source[pos : pos + 1]
        if quote not in _QUOTES:
            raise error_at(
                source, start, f'the value of {attribute} in {shown} must be in quotes: write {attribute}="…"'
            )
        value_match = _VALUE_RE[quote].match(source, pos + 1)
        assert value_match is not None  # the pattern also matches the empty string
        close = value_match.end()
        if close >= len(source) or source[close] not in _QUOTES[quote]:
            raise error_at(
                source,
                start,
                f"the value of {attribute} in {shown} has no closing quote: end it with {_QUOTES[quote][0]}",
            )
        if attribute in attributes:
            raise error_at(
                source, start, f"duplicated attribute {attribute} in {shown}: give each attribute once"
            )
        attributes[attribute] = source[pos + 1 : close]
        pos = close + 1


def _close(source: str, tag: _Tag, stack: list[_Open]) -> _Open:
    """Check a closing tag and pop the ``<prosody>`` it closes."""
    if tag.attributes or tag.self_closing:
        raise error_at(
            source, tag.start, f"a closing tag takes no attributes and no '/' at its end: write </{tag.name}>"
        )
    if tag.name in _VOID_TAGS:
        raise error_at(
            source, tag.start, f"</{tag.name}> is not needed: <{tag.name}/> closes itself; remove it"
        )
    if not stack:
        raise error_at(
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
            raise error_at(source, tag.start, f"{tag.shown} takes no attributes: remove {attribute}=…")
        raise error_at(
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
        raise error_at(
            source,
            tag.start,
            f'bad value "{written}" for {attribute} in {tag.shown}; allowed values: {", ".join(choices)}',
        )
    return value


def _expression(source: str, tag: _Tag) -> str | None:
    """The ``expression`` attribute, lower-cased, if any: one word of letters (and ``_``), any label a
    speaker database may hold (whether it holds it is for the synthesis to say)."""
    written = tag.attributes.get("expression")
    if written is None:
        return None
    value = written.strip().lower()
    if not EXPRESSION_NAME.fullmatch(value):
        raise error_at(source, tag.start, f'bad value "{written}" for expression in {tag.shown}: an expression '
                       f"is one word of letters and _, e.g. {', '.join(EXPRESSIONS)}")  # fmt: skip
    return value


def _open_prosody(source: str, tag: _Tag, position: int) -> _Open:
    _check_attribute_names(source, tag)
    expression = _expression(source, tag)
    motion = _choice(source, tag, "motion", MOTIONS)
    if tag.self_closing:
        raise error_at(
            source,
            tag.start,
            "<prosody/> encloses nothing: write <prosody …>words</prosody> around the words it is for",
        )
    if expression is None and motion is None:
        raise error_at(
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
        raise error_at(
            source,
            tag.start,
            f'bad value "{written}" for time in <break>; write e.g. time="500ms" or time="1.5s" '
            f"(more than 0, at most {MAX_BREAK:g} s)",
        )
    return seconds


def _event(source: str, tag: _Tag, position: int) -> RawEvent:
    _check_attribute_names(source, tag)
    if tag.name == "break":
        return RawEvent("break", position, _break_seconds(source, tag), None)
    if tag.name == "smilepattern":
        size = _choice(source, tag, "size", SMILE_SIZES) or DEFAULT_SMILE_SIZE
        return RawEvent("smilepattern", position, 0.0, size)
    return RawEvent("head_motion_break", position, 0.0, None)
