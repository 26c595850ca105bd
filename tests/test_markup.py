"""Tests of the tag language: examples per tag, one test per error kind, and properties."""

from __future__ import annotations

import pickle
import string
import unicodedata
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from talkinghead.errors import InputError
from talkinghead.markup import (
    HEAD_MOTION_PAUSE,
    MAX_SOURCE_CHARS,
    SMILE_PATTERN_PAUSE,
    MarkupError,
    Script,
    parse,
    strip_tags,
)
from talkinghead.markup.scanner import EXPRESSION_NAME


def word_texts(script: Script) -> list[str]:
    return [w.text for w in script.words]


def check_invariants(script: Script) -> None:
    """What must hold for every parsed script, whatever the source."""
    text, words = script.text, script.words
    assert words, "parse must refuse texts without words"
    previous_end = 0
    for word in words:
        assert text[word.start : word.end] == word.text
        assert previous_end <= word.start < word.end
        assert word.text[0].isalnum()
        assert word.text[-1].isalnum() or unicodedata.category(word.text[-1]).startswith("M")
        if script.source[word.source] != "&":  # a word may begin with a decoded entity
            assert script.source[word.source] == word.text[0]
        previous_end = word.end

    assert script.sentences[0].first_word == 0
    assert script.sentences[-1].last_word == len(words) - 1
    for before, after in zip(script.sentences, script.sentences[1:], strict=False):
        assert after.first_word == before.last_word + 1
    for sentence in script.sentences:
        assert sentence.first_word <= sentence.last_word
        assert sentence.start == words[sentence.first_word].start
        assert words[sentence.last_word].end <= sentence.end <= len(text)

    for span in script.spans:
        assert span.kind in ("expression", "motion")
        assert 0 <= span.first_word <= span.last_word < len(words)
        assert span.start <= words[span.first_word].start
        assert words[span.last_word].end <= span.end
        if span.first_word > 0:
            assert words[span.first_word - 1].end <= span.start
        if span.last_word + 1 < len(words):
            assert span.end <= words[span.last_word + 1].start
    assert [s.start for s in script.spans] == sorted(s.start for s in script.spans)

    positions = [e.position for e in script.events]
    assert positions == sorted(positions)
    for event in script.events:
        assert 0 <= event.before_word <= len(words)
        if event.before_word > 0:
            assert words[event.before_word - 1].end <= event.position
        if event.before_word < len(words):
            assert event.position <= words[event.before_word].start

    chunks = script.speech_chunks()
    pauses = sum(
        {"break": e.seconds, "head_motion_break": HEAD_MOTION_PAUSE}.get(e.kind, SMILE_PATTERN_PAUSE)
        for e in script.events
    )
    assert sum(seconds for _, seconds in chunks) == pytest.approx(pauses, abs=1e-4)
    for i in range(len(words)):
        assert EXPRESSION_NAME.fullmatch(script.expression_at(i))  # any label a database may hold
        assert script.motion_at(i) in (None, "strong", "medium", "nod", "shake")


# --- examples ---------------------------------------------------------------------------------------


def test_plain_text_is_kept_and_split_into_words() -> None:
    source = "Hello, world! Don't x-ray 3.5 apples or 1,000 pears."
    script = parse(source)
    assert script.text == source
    assert word_texts(script) == ["Hello", "world", "Don't", "x-ray", "3.5", "apples", "or", "1,000", "pears"]
    for word in script.words:
        assert script.text[word.start : word.end] == word.text
        assert source[word.source :].startswith(word.text)
    assert script.spans == () and script.events == ()
    check_invariants(script)


def test_words_keep_typographic_apostrophes_and_combining_marks() -> None:
    script = parse("It’s cafe\u0301 'quoted' (naïve) end.")
    assert word_texts(script) == ["It’s", "cafe\u0301", "quoted", "naïve", "end"]


def test_any_expression_a_database_may_hold_is_parsed() -> None:
    """Expressions are the database's labels (``surprise``, ``smile_small``): the parser takes any
    word, lower-cased; whether the speaker has it is checked by the synthesis."""
    script = parse('a <prosody expression="Surprise">b</prosody> <prosody expression="smile_big">c</prosody>')
    assert [(s.value, s.first_word) for s in script.spans] == [("surprise", 1), ("smile_big", 2)]


def test_expression_span() -> None:
    source = 'I am <prosody expression="smile">very happy</prosody> today.'
    script = parse(source)
    assert script.text == "I am very happy today."
    (span,) = script.spans
    assert (span.kind, span.value, span.first_word, span.last_word) == ("expression", "smile", 2, 3)
    assert script.text[span.start : span.end] == "very happy"
    assert [script.expression_at(i) for i in range(5)] == ["neutral", "neutral", "smile", "smile", "neutral"]
    assert all(script.motion_at(i) is None for i in range(5))
    for word in script.words:
        assert source[word.source :].startswith(word.text)


def test_motion_span_and_neutral_expression() -> None:
    script = parse('<prosody motion="nod">Yes indeed</prosody> and <prosody motion="shake">no</prosody>.')
    assert [(s.kind, s.value, s.first_word, s.last_word) for s in script.spans] == [
        ("motion", "nod", 0, 1),
        ("motion", "shake", 3, 3),
    ]
    assert [script.motion_at(i) for i in range(4)] == ["nod", "nod", None, "shake"]
    assert script.text == "Yes indeed and no."


def test_prosody_with_both_attributes_gives_two_spans() -> None:
    script = parse("a <prosody motion='strong' expression='smile'>b c</prosody> d")
    assert [(s.kind, s.value, s.first_word, s.last_word) for s in script.spans] == [
        ("expression", "smile", 1, 2),
        ("motion", "strong", 1, 2),
    ]
    assert script.spans[0].start == script.spans[1].start


def test_nested_spans_innermost_wins() -> None:
    source = (
        '<prosody expression="smile">one <prosody motion="medium">two '
        '<prosody expression="neutral">three</prosody></prosody> four</prosody> five'
    )
    script = parse(source)
    assert script.text == "one two three four five"
    assert [script.expression_at(i) for i in range(5)] == ["smile", "smile", "neutral", "smile", "neutral"]
    assert [script.motion_at(i) for i in range(5)] == [None, "medium", "medium", None, None]
    assert [(s.kind, s.first_word, s.last_word) for s in script.spans] == [
        ("expression", 0, 3),
        ("motion", 1, 2),
        ("expression", 2, 2),
    ]
    check_invariants(script)


def test_word_index_out_of_range() -> None:
    script = parse("one")
    with pytest.raises(IndexError):
        script.expression_at(1)
    with pytest.raises(IndexError):
        script.motion_at(-1)


def test_smilepattern_event() -> None:
    script = parse('Look <smilepattern size="large"/> here <smilepattern/> and <SmilePattern size="small">.')
    assert [(e.kind, e.before_word, e.size, e.seconds) for e in script.events] == [
        ("smilepattern", 1, "large", 0.0),
        ("smilepattern", 2, "medium", 0.0),
        ("smilepattern", 3, "small", 0.0),
    ]
    assert script.text == "Look  here  and ."


def test_head_motion_break_with_and_without_slash() -> None:
    script = parse("a <head_motion_break/> b <head_motion_break> c")
    assert [(e.kind, e.before_word, e.seconds, e.size) for e in script.events] == [
        ("head_motion_break", 1, 0.0, None),
        ("head_motion_break", 2, 0.0, None),
    ]
    assert word_texts(script) == ["a", "b", "c"]


@pytest.mark.parametrize(
    ("tag", "seconds"),
    [
        ("<break/>", 0.5),
        ("<break>", 0.5),
        ('<break time="500ms"/>', 0.5),
        ('<break time="2s"/>', 2.0),
        ('<break time="1.5s"/>', 1.5),
        ("<break time='10s'/>", 10.0),
        ('<break time=" 250 MS "/>', 0.25),
        ('<break time=".5s"/>', 0.5),
    ],
)
def test_break_times(tag: str, seconds: float) -> None:
    script = parse(f"before {tag} after")
    (event,) = script.events
    assert event.kind == "break" and event.before_word == 1 and event.size is None
    assert event.seconds == pytest.approx(seconds)


def test_event_at_start_and_end() -> None:
    script = parse("<break/>words here<smilepattern/>")
    assert [(e.kind, e.before_word, e.position) for e in script.events] == [
        ("break", 0, 0),
        ("smilepattern", 2, len("words here")),
    ]


def test_tag_between_letters_inserts_a_space() -> None:
    script = parse("a<break/>b")
    assert script.text == "a b"
    assert word_texts(script) == ["a", "b"]
    assert script.words[1].source == 9
    assert script.events[0].before_word == 1

    script = parse('ab<prosody motion="nod">cd</prosody>ef')
    assert script.text == "ab cd ef"
    (span,) = script.spans
    assert script.text[span.start : span.end] == "cd"
    assert (span.first_word, span.last_word) == (1, 1)

    assert strip_tags("3<break/>.5") == "3 .5"


def test_tag_next_to_punctuation_inserts_nothing() -> None:
    assert strip_tags('<prosody expression="smile">Hello</prosody>, world.') == "Hello, world."
    assert strip_tags('"<prosody motion="nod">quoted</prosody>"') == '"quoted"'


def test_sentences() -> None:
    script = parse('First one. Second "quoted!" Third?\n\nAfter blank line\n\nand more... 3.5 is a number')
    sentences = [script.text[s.start : s.end] for s in script.sentences]
    assert sentences == [
        "First one.",
        'Second "quoted!"',
        "Third?",
        "After blank line",
        "and more...",
        "3.5 is a number",
    ]
    assert [(s.first_word, s.last_word) for s in script.sentences] == [
        (0, 1),
        (2, 3),
        (4, 4),
        (5, 7),
        (8, 9),
        (10, 13),
    ]


def test_no_sentence_split_without_following_space() -> None:
    script = parse("e.g.this stays one, version 1.2 too; and this")
    assert len(script.sentences) == 1


def test_speech_chunks() -> None:
    script = parse('Hello <break time="1s"/> there <head_motion_break/> friend.')
    assert script.speech_chunks() == [("Hello", 1.0), ("there", HEAD_MOTION_PAUSE), ("friend.", 0.0)]


def test_speech_chunks_add_up_consecutive_pauses_and_leading_pause() -> None:
    script = parse(
        '<break time="200ms"/>Hi <break/><head_motion_break/><smilepattern/> <break time="1s"/>you'
    )
    assert script.speech_chunks() == [("", 0.2), ("Hi", 0.5 + HEAD_MOTION_PAUSE + SMILE_PATTERN_PAUSE + 1.0), ("you", 0.0)]


def test_speech_chunks_trailing_pause_and_no_pause() -> None:
    assert parse("Bye now.<break/>").speech_chunks() == [("Bye now.", 0.5)]
    assert parse("  just text  ").speech_chunks() == [("just text", 0.0)]


def test_entities_are_decoded() -> None:
    source = "Tom &amp; Jerry &lt;3 &quot;hi&quot; it&apos;s &GT; &#65;B &#x43;D & done"
    script = parse(source)
    assert script.text == 'Tom & Jerry <3 "hi" it\'s > AB CD & done'
    assert "it's" in word_texts(script)
    ab = script.words[word_texts(script).index("AB")]
    assert source[ab.source :].startswith("&#65;")
    check_invariants(script)


def test_lone_ampersand_at_end_is_text() -> None:
    assert strip_tags("fish and chips &") == "fish and chips &"


def test_typographic_quotes_and_spacing() -> None:
    script = parse(
        "<prosody expression = “smile”>happy</prosody> <break time=”1s”/> <smilepattern size=‘small’/>x"
    )
    assert script.spans[0].value == "smile"
    assert script.events[0].seconds == 1.0
    assert script.events[1].size == "small"


def test_names_and_values_are_case_insensitive() -> None:
    script = parse(
        '<PROSODY Expression="Smile" MOTION="NOD">Hey</Prosody><BREAK TIME="1S"/><Head_Motion_Break/>'
    )
    assert [(s.kind, s.value) for s in script.spans] == [("expression", "smile"), ("motion", "nod")]
    assert [e.kind for e in script.events] == ["break", "head_motion_break"]
    assert script.events[0].seconds == 1.0


def test_whitespace_and_newlines_inside_tags() -> None:
    script = parse('<prosody\n  motion="nod"\n>yes</prosody >')
    assert script.spans[0].value == "nod"
    assert script.text == "yes"


def test_longest_source_is_accepted() -> None:
    script = parse("a" * MAX_SOURCE_CHARS)
    assert len(script.words) == 1


# --- errors -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("source", "line", "column", "fragment"),
    [
        # unknown tag
        (
            "Hello <foo> there",
            1,
            7,
            "unknown tag <foo>; known tags: prosody, smilepattern, head_motion_break, break",
        ),
        ("Hello </Foo>", 1, 7, "unknown tag </Foo>"),
        # unknown attribute
        (
            'x <prosody mood="smile">y</prosody>',
            1,
            3,
            "unknown attribute mood in <prosody>; allowed attributes",
        ),
        ('x <break strength="weak"/>', 1, 3, "allowed attributes: time"),
        ('x <head_motion_break time="1s"/>', 1, 3, "<head_motion_break> takes no attributes"),
        # bad values, naming what is allowed
        ('x <prosody expression="happy face">y</prosody>', 1, 3, "an expression is one word"),
        ('x <prosody expression="2smile">y</prosody>', 1, 3, "an expression is one word"),
        ('x <prosody motion="wiggle">y</prosody>', 1, 3, "allowed values: strong, medium, nod, shake, idle"),
        ('x <smilepattern size="huge"/>', 1, 3, "allowed values: small, medium, large"),
        ('x <prosody expression="">y</prosody>', 1, 3, "an expression is one word"),
        ('x <break time="0s"/>', 1, 3, 'time="500ms"'),
        ('x <break time="11s"/>', 1, 3, "at most 10 s"),
        ('x <break time="500"/>', 1, 3, "bad value"),
        ('x <break time="soon"/>', 1, 3, "bad value"),
        # missing required attribute
        ("x <prosody>y</prosody>", 1, 3, "needs an expression or a motion attribute"),
        # unclosed tag: position of the opening tag
        ('one\ntwo <prosody motion="nod">three', 2, 5, "unclosed <prosody>"),
        # closing tag without opening
        ("one\n  two</prosody>", 2, 6, "without an opening <prosody>"),
        ('<prosody motion="nod">a</prosody></prosody>', 1, 34, "without an opening"),
        # duplicated attribute
        ('x <prosody motion="nod" MOTION="shake">y</prosody>', 1, 3, "duplicated attribute motion"),
        # closing tag with attributes
        ('<prosody motion="nod">y</prosody motion="nod">', 1, 24, "closing tag takes no attributes"),
        ('<prosody motion="nod">y</prosody/>', 1, 24, "closing tag takes no attributes"),
        # closing tag of a tag that closes itself
        ("a <break></break>", 1, 10, "</break> is not needed"),
        # self-closing prosody
        ('x <prosody expression="smile"/>', 1, 3, "<prosody/> encloses nothing"),
        # empty span
        (
            'x <prosody expression="smile"> <break/> </prosody>',
            1,
            3,
            "empty <prosody> span: put words inside it",
        ),
        # malformed tags
        ("a < b", 1, 3, "'<' does not start a tag"),
        ("a <3", 1, 3, "write &lt;"),
        ("a <!-- c -->", 1, 3, "does not start a tag"),
        ("a <break", 1, 3, "is not closed"),
        ('a <break time="1s" <break/>', 1, 3, "before the next '<'"),
        ("a <break time=1s/>", 1, 3, "must be in quotes"),
        ("a <break time/>", 1, 3, "has no value"),
        ('a <break time="1s/> b', 1, 3, "no closing quote"),
        ("a <break $/>", 1, 3, "unexpected '$'"),
        # entities
        ("tea\n& biscuits &nbsp;", 2, 12, "unknown entity &nbsp;"),
        ("&#0; x", 1, 1, "no valid character"),
        ("&#xD800; x", 1, 1, "no valid character"),
    ],
)
def test_errors_name_their_position(source: str, line: int, column: int, fragment: str) -> None:
    with pytest.raises(MarkupError) as caught:
        parse(source)
    error = caught.value
    assert (error.line, error.column) == (line, column), str(error)
    assert fragment in str(error)
    assert str(error).startswith(f"line {line}, column {column}: ")


def test_unknown_tag_message_is_exact() -> None:
    with pytest.raises(MarkupError) as caught:
        parse("Hello <foo>")
    assert str(caught.value) == (
        "line 1, column 7: unknown tag <foo>; known tags: prosody, smilepattern, head_motion_break, break"
    )


def test_multiline_error_position() -> None:
    source = 'first line\nsecond <prosody motion="nod">ok</prosody>\n\tthird <smilepattern size="xl"/>'
    with pytest.raises(MarkupError) as caught:
        parse(source)
    assert (caught.value.line, caught.value.column) == (3, 8)


@pytest.mark.parametrize(
    "source", ["", "   \n\t ", "<break/>", '<smilepattern/> <break time="1s"/>', "... !!! ,"]
)
def test_empty_text(source: str) -> None:
    with pytest.raises(MarkupError) as caught:
        parse(source)
    assert "the text is empty: give some words to say" in str(caught.value)


def test_too_long_source() -> None:
    with pytest.raises(MarkupError) as caught:
        parse("a" * (MAX_SOURCE_CHARS + 1))
    assert "more than the limit of 1,000,000" in str(caught.value)


def test_markup_error_is_an_input_error_and_pickles() -> None:
    with pytest.raises(InputError) as caught:
        parse("<foo>")
    error = caught.value
    assert isinstance(error, MarkupError)
    copy = pickle.loads(pickle.dumps(error))
    assert (copy.line, copy.column, str(copy)) == (error.line, error.column, str(error))
    assert copy.reason.startswith("unknown tag")


# --- properties -------------------------------------------------------------------------------------

_FRAGMENTS = [
    "<",
    ">",
    "/",
    "&",
    "&amp;",
    "&lt",
    ";",
    "=",
    '"',
    "'",
    "“",
    "”",
    " ",
    "\n",
    "a",
    "Word",
    "3.5",
    "-",
    ".",
    "<prosody",
    "</prosody>",
    'expression="smile"',
    'motion="nod"',
    "<break",
    "/>",
    "<head_motion_break>",
    "<smilepattern",
    'size="large"',
    'time="1s"',
    "\u0301",
]


@settings(max_examples=300, deadline=None)
@given(st.one_of(st.text(), st.lists(st.sampled_from(_FRAGMENTS) | st.text(max_size=2)).map("".join)))
def test_arbitrary_text_raises_only_markup_error(source: str) -> None:
    try:
        script = parse(source)
    except MarkupError as error:
        assert error.line >= 1 and error.column >= 1
        assert str(error).startswith(f"line {error.line}, column {error.column}: ")
        return
    check_invariants(script)


@dataclass(frozen=True)
class Expected:
    """What a generated source must parse to."""

    source: str
    words: tuple[str, ...]
    spans: tuple[tuple[str, str, int, int], ...]
    expressions: tuple[str, ...]
    motions: tuple[str | None, ...]
    events: tuple[tuple[str, int], ...]


_WORDS = st.sampled_from(
    ["hello", "World", "don't", "x-ray", "3.5", "1,000", "über", "It’s", "a", "Z9"]
) | st.text(string.ascii_letters, min_size=1, max_size=6)
_QUOTE_PAIRS = st.sampled_from([('"', '"'), ("'", "'"), ("“", "”")])
_SPACES = st.sampled_from(["", " ", "\n  "])


@st.composite
def tagged_text(draw: st.DrawFn) -> Expected:
    """A valid source from the tag grammar, with the words, spans and events it must yield."""
    words: list[str] = []
    spans: list[tuple[str, str, int, int]] = []
    expressions: list[str] = []
    motions: list[str | None] = []
    events: list[tuple[str, int]] = []

    def cased(name: str) -> str:
        return draw(st.sampled_from([name, name.upper(), name.capitalize()]))

    def attribute(name: str, value: str) -> str:
        left, right = draw(_QUOTE_PAIRS)
        around = draw(_SPACES)
        return f" {cased(name)}{around}={around}{left}{cased(value)}{right}"

    def items(depth: int, expression: str, motion: str | None, need_word: bool) -> str:
        parts: list[str] = []
        previous_is_word = False
        count = draw(st.integers(1, 4))
        has_word = False
        for index in range(count):
            kind = draw(
                st.sampled_from(["word", "word", "event", "prosody"] if depth < 3 else ["word", "event"])
            )
            if need_word and not has_word and index == count - 1:
                kind = "word"
            is_word = kind == "word"
            if parts:
                if previous_is_word and is_word:
                    parts.append(draw(st.sampled_from([" ", "  ", "\n", ", ", ". ", "! ", "\n\n"])))
                else:
                    parts.append(draw(st.sampled_from(["", " ", "\n"])))
            previous_is_word = is_word
            if kind == "word":
                has_word = True
                words.append(draw(_WORDS))
                expressions.append(expression)
                motions.append(motion)
                parts.append(words[-1])
            elif kind == "event":
                tag = draw(st.sampled_from(["break", "head_motion_break", "smilepattern"]))
                events.append((tag, len(words)))
                attributes = ""
                if tag == "break" and draw(st.booleans()):
                    attributes = attribute("time", draw(st.sampled_from(["500ms", "1s", "0.25s", "10s"])))
                if tag == "smilepattern" and draw(st.booleans()):
                    attributes = attribute("size", draw(st.sampled_from(["small", "medium", "large"])))
                parts.append(f"<{cased(tag)}{attributes}{draw(st.sampled_from(['/>', ' />', '>']))}")
            else:
                new_expression = draw(st.sampled_from([None, "smile", "neutral"]))
                new_motion = draw(st.sampled_from([None, "strong", "medium", "nod", "shake"]))
                if new_expression is None and new_motion is None:
                    new_expression = "smile"
                opened = len(spans)
                attributes = ""
                if new_expression is not None:
                    spans.append(("expression", new_expression, len(words), -1))
                    attributes += attribute("expression", new_expression)
                if new_motion is not None:
                    spans.append(("motion", new_motion, len(words), -1))
                    attributes += attribute("motion", new_motion)
                inner = items(depth + 1, new_expression or expression, new_motion or motion, True)
                has_word = True
                for k in range(opened, len(spans)):
                    if spans[k][3] == -1:
                        spans[k] = (*spans[k][:3], len(words) - 1)
                parts.append(f"<{cased('prosody')}{attributes}>{inner}</{cased('prosody')}>")
        return "".join(parts)

    source = items(0, "neutral", None, True)
    return Expected(source, tuple(words), tuple(spans), tuple(expressions), tuple(motions), tuple(events))


@st.composite
def damaged_tagged_text(draw: st.DrawFn) -> str:
    """A valid source with one character deleted, doubled or replaced: mostly near-misses."""
    source = draw(tagged_text()).source
    index = draw(st.integers(0, len(source) - 1))
    replacement = draw(st.sampled_from(["", source[index] * 2, "<", ">", "/", "&", '"', "“", " ", "x"]))
    return source[:index] + replacement + source[index + 1 :]


@settings(max_examples=300, deadline=None)
@given(damaged_tagged_text())
def test_damaged_markup_raises_only_markup_error(source: str) -> None:
    try:
        script = parse(source)
    except MarkupError as error:
        assert str(error).startswith(f"line {error.line}, column {error.column}: ")
        return
    check_invariants(script)


@settings(max_examples=150, deadline=None)
@given(tagged_text())
def test_grammar_texts_parse_as_generated(expected: Expected) -> None:
    script = parse(expected.source)
    assert tuple(word_texts(script)) == expected.words
    assert tuple((s.kind, s.value, s.first_word, s.last_word) for s in script.spans) == expected.spans
    assert tuple(script.expression_at(i) for i in range(len(script.words))) == expected.expressions
    assert tuple(script.motion_at(i) for i in range(len(script.words))) == expected.motions
    assert tuple((e.kind, e.before_word) for e in script.events) == expected.events
    for word in script.words:
        assert expected.source[word.source :].startswith(word.text)
    check_invariants(script)


@settings(max_examples=150, deadline=None)
@given(st.text(), st.characters(categories=["Lu", "Ll", "Lo"]), st.text())
def test_text_without_markup_is_kept_verbatim(before: str, letter: str, after: str) -> None:
    source = (before + letter + after).replace("<", "").replace("&", "")
    script = parse(source)
    assert script.text == source
    assert strip_tags(source) == source
    check_invariants(script)


def test_ampersand_without_entity_is_text():
    assert parse("AT&T and R&D").text == "AT&T and R&D"
