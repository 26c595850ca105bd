"""Parsing a tag source into a :class:`~talkinghead.markup.script.Script`.

The scanner's raw text gets a space where a removed tag would glue two words together, and every
span and event is moved onto the words of that text; any exception escaping :func:`parse` other
than :class:`~talkinghead.markup.script.MarkupError` is a bug.
"""

from __future__ import annotations

from bisect import bisect_left, bisect_right

from talkinghead.markup.scanner import scan
from talkinghead.markup.script import MAX_SOURCE_CHARS, Event, MarkupError, Script, Span, Word, error_at
from talkinghead.markup.words import find_sentences, glue_points, tokenize, with_spaces


def strip_tags(source: str) -> str:
    """The plain text of ``source``: :attr:`Script.text` of :func:`parse`."""
    return parse(source).text


def parse(source: str) -> Script:
    """Parse tagged text into a :class:`Script`; raises :class:`MarkupError` on any mistake."""
    if len(source) > MAX_SOURCE_CHARS:
        raise error_at(
            source,
            MAX_SOURCE_CHARS,
            f"the text has {len(source):,} characters, more than the limit of {MAX_SOURCE_CHARS:,}: "
            "split it into smaller parts",
        )
    scanned = scan(source)
    inserted = glue_points(scanned.text, scanned.boundaries)
    text = with_spaces(scanned.text, inserted)
    tokens = tokenize(text)
    if not tokens:
        raise MarkupError("the text is empty: give some words to say")

    spaces_in_text = [p + j for j, p in enumerate(inserted)]
    words = tuple(
        Word(text[s:e], s, e, scanned.source_offset(s - bisect_left(spaces_in_text, s))) for s, e in tokens
    )
    starts = [w.start for w in words]
    ends = [w.end for w in words]

    def moved(position: int, after_space: bool) -> int:
        """Where a raw-text boundary lands once the glue spaces are in."""
        before = bisect_left(inserted, position)
        here = before < len(inserted) and inserted[before] == position
        return position + before + (1 if after_space and here else 0)

    spans: list[Span] = []
    for raw in scanned.spans:
        start, end = moved(raw.start, True), moved(raw.end, False)
        first, last = bisect_left(starts, start), bisect_right(ends, end) - 1
        if last < first:
            raise error_at(source, raw.source, "empty <prosody> span: put words inside it")
        for kind, value in (("expression", raw.expression), ("motion", raw.motion)):
            if value is not None:
                spans.append(Span(kind, value, first, last, start, end))

    events: list[Event] = []
    for ev in scanned.events:
        position = moved(ev.position, False)
        events.append(Event(ev.kind, bisect_left(starts, position), position, ev.seconds, ev.size))

    return Script(source, text, words, find_sentences(text, tokens), tuple(spans), tuple(events))
