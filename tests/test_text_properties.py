"""Property tests of the text a user gives: the tag parser, the normaliser, the phrases the voice gets.

Part of the bad-input corpus (``tests/test_bad_inputs.py``): for any text at all, each stage either
answers or raises :class:`InputError` (never another exception), within a bounded time per text
(hypothesis' deadline: a generous one, so only a blow-up fails it on a busy machine) and with output
bounded by the input's length (no text expands without bound on its way to the voice).
"""

from __future__ import annotations

from datetime import timedelta

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from talkinghead.errors import InputError
from talkinghead.markup import MarkupError, parse
from talkinghead.speech.lexicon import MAX_WORD_LETTERS
from talkinghead.speech.sentences import MAX_PHRASE_CHARS, PAUSE_MARKS, phrases
from talkinghead.speech.text import normalize, normalize_words

_PIECES = st.sampled_from(
    [
        " ", "  ", "\n", "\n\n", ".", ",", "!", "?", "...", "…", "-", "—", "'", "’", "&", "%", "#", "$", "€", "+",
        "e.g.", "i.e.", "Dr.", "No.", "no. 5", "1,000", "3.5", "1.2.3", "21st", "1990s", "007", "12th", "$20.50",
        "ba", "the", "café", "well-known", "rock'n'roll", "zxqvv", "\u0301", "ß", "日本", "🙂",
        "<prosody", "</prosody>", 'expression="smile"', 'motion="nod"', "<break", "/>", 'time="1s"',
        "<head_motion_break/>", "<smilepattern", 'size="large"', ">", "<", "&amp;", "&lt;", "&#x41;", "&#99999999;",
    ]
)  # fmt: skip
"""Fragments of tagged text and of what the normaliser spells out, hostile ones among them."""

TEXTS = st.one_of(
    st.text(max_size=200),
    st.lists(st.one_of(_PIECES, st.text(max_size=3)), max_size=60).map("".join),
    st.tuples(st.one_of(_PIECES, st.sampled_from(["9", "1,", "a-", "7", "ba"])), st.integers(1, 3000)).map(
        lambda t: t[0] * t[1]
    ),
)
"""Any text, fragments glued together, and one fragment repeated into a long run ("99999…",
"a-a-a-…", "bababa…")."""

BOUNDED = settings(
    max_examples=150, deadline=timedelta(seconds=3), suppress_health_check=[HealthCheck.too_slow]
)


@BOUNDED
@given(TEXTS)
def test_the_tag_parser_answers_or_names_the_mistake(source: str) -> None:
    try:
        script = parse(source)
    except MarkupError as error:
        assert str(error).startswith(f"line {error.line}, column {error.column}: ")
        return
    assert len(script.text) <= len(source) + 1
    assert len(script.words) <= len(source)


@BOUNDED
@given(TEXTS)
def test_the_normaliser_answers_any_text_within_bounds(text: str) -> None:
    """Numbers of any length included (once a traceback: "1.2.3", or more than 66 digits)."""
    try:
        words = normalize(text)
    except InputError:
        return
    assert len(words) <= 3 * len(text) + 1
    assert sum(len(w.word) + 1 for w in words) <= 16 * len(text) + 16
    assert all(w.word and " " not in w.word for w in words)


@BOUNDED
@given(TEXTS)
def test_text_reaches_the_voice_in_bounded_phrases(source: str) -> None:
    """What ``tts`` and ``say`` hand the engine: every phrase at most MAX_PHRASE_CHARS characters,
    every word at most MAX_WORD_LETTERS letters, the phrase's words those its spoken text says."""
    try:
        chunks = parse(source).speech_chunks()
    except MarkupError:
        return
    for text, _ in chunks:
        try:
            said = phrases(text)
        except InputError as error:
            assert "letters" in str(error) or "words" in str(error)
            continue
        for phrase in said:
            assert 0 < len(phrase.spoken) <= MAX_PHRASE_CHARS
            assert all(len(w) <= MAX_WORD_LETTERS for w in phrase.words)
            assert len(phrase.words) == len(phrase.spoken.split(" "))


def test_a_long_run_of_digits_is_read_digit_by_digit() -> None:
    assert normalize_words("9" * 5000) == ["nine"] * 5000
    assert normalize_words("1.2.3") == ["one", "point", "two", "three"]
    assert [len(p.spoken) <= MAX_PHRASE_CHARS for p in phrases("9" * 5000)] == [True] * len(
        phrases("9" * 5000)
    )
    assert all(mark not in p.words[-1] for p in phrases("a, " * 400) for mark in PAUSE_MARKS)
