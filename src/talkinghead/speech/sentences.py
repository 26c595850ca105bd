"""Text as the TTS engines get it: checked, cut into sentences, spelt out with prosodic punctuation.

The engines speak a phrase at a time (:func:`phrases`: a sentence, or a part of a long one), and
they read the text as our normaliser spells it out ("3.5%" → "three point five percent",
:func:`~talkinghead.speech.text.normalize_words`) with the punctuation that shapes prosody kept,
so engine and timing agree on the words. Every input is bounded before an engine sees it: the words
of a call (:data:`MAX_WORDS`), the letters of a word (:data:`~talkinghead.speech.lexicon.MAX_WORD_LETTERS`)
and the characters of a phrase (:data:`MAX_PHRASE_CHARS`), so memory stays bounded for any text.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass

from talkinghead.errors import InputError
from talkinghead.speech.lexicon import Lexicon, check_pronounceable, check_word_length, strip_accents
from talkinghead.speech.text import normalize_words

MAX_WORDS = 20_000
"""Most words one synthesis call accepts; longer texts should be streamed sentence by sentence."""

SENTENCE_PAUSE = 0.2
"""Seconds of silence put between sentences (piper speaks each sentence as a separate chunk)."""

MAX_SENTENCE_WORDS = 200
"""Longer sentences are cut (at a comma if possible) into sentences of their own."""

MAX_PHRASE_CHARS = 300
"""Most characters of spoken text one engine call gets (about 50 words, 15 s of speech). Piper's
memory grows with the length of what one call says (here 0.6 GB for 15 s, 1.7 GB for 58 s), so a
longer sentence, or a single token that stands for many words ("&&&&…", a long run of digits), is
said as several phrases, cut after a pause mark when one is near."""
PAUSE_MARKS = "?!.;:,"
"""The pause marks :func:`spoken_text` puts after a word."""

_SENTENCE_END = re.compile(r"[.!?…]+[\"'”’»)\]]*(?=\s)|\n[^\S\n]*\n")
_CLAUSE_END = re.compile(r"[,;:]$")
_EDGE_PUNCT = re.compile(r"^([^\w]*)(.*?)([^\w]*)$", re.DOTALL)
_DASHES = frozenset({"-", "–", "—", "--", "...", "…"})


def check_length(words: Sequence[str], what: str = "the text") -> None:
    """Refuse more than :data:`MAX_WORDS` words in one call, or a word longer than any English word
    (:func:`~talkinghead.speech.lexicon.check_word_length`): memory and latency bounds."""
    if len(words) > MAX_WORDS:
        raise InputError(
            f"{what} has {len(words):,} words, more than the {MAX_WORDS:,} one call can speak; "
            "split it and synthesize it sentence by sentence (stream it)"
        )
    for word in words:
        check_word_length(word)


@dataclass(frozen=True)
class Phrase:
    """What one engine call says: the words we expect and the text the engine reads for them."""

    words: tuple[str, ...]
    spoken: str


def phrases(text: str) -> list[Phrase]:
    """``text`` as the phrases the engine speaks one call each: its sentences (:func:`split_sentences`)
    in their spoken form (:func:`spoken_text`), each of at most :data:`MAX_PHRASE_CHARS` characters.

    A sentence that is longer is cut between words, after the last pause mark in the second half of
    the phrase if there is one; its phrases' words are then each token's own words (as the spoken
    text has them). Raises :class:`InputError` for a word too long to say (:func:`check_length`)."""
    out: list[Phrase] = []
    for sentence in split_sentences(text):
        words = normalize_words(sentence)
        if not words:
            continue
        check_length(words)
        spoken = spoken_text(sentence)
        if len(spoken) <= MAX_PHRASE_CHARS:
            out.append(Phrase(tuple(words), spoken))
        else:
            out += _cut_spoken(spoken.split(" "))
    return out


def _cut_spoken(units: list[str]) -> list[Phrase]:
    """Spoken units (a word and its pause mark) as phrases of at most :data:`MAX_PHRASE_CHARS`."""
    out: list[Phrase] = []
    current: list[str] = []
    for unit in units:
        if current and len(" ".join(current)) + 1 + len(unit) > MAX_PHRASE_CHARS:
            cut = next(
                (k for k in range(len(current), len(current) // 2, -1) if current[k - 1][-1] in PAUSE_MARKS),
                len(current),
            )
            out.append(_phrase(current[:cut]))
            current = current[cut:]
        current.append(unit)
    if current:
        out.append(_phrase(current))
    return out


def _phrase(units: list[str]) -> Phrase:
    return Phrase(tuple(u.rstrip(PAUSE_MARKS) for u in units), " ".join(units))


def check_words(words: Sequence[str]) -> None:
    """Refuse words nobody could say: those outside the CMU dictionary must look pronounceable.

    Raises :class:`InputError` naming the first bad word (e.g. "zxqvv").
    """
    lexicon = Lexicon.default()
    for word in words:
        if word not in lexicon and strip_accents(word) not in lexicon:
            check_pronounceable(word)


def split_sentences(text: str) -> list[str]:
    """Cut ``text`` after sentence-final punctuation followed by whitespace, and at blank lines.

    Cuts fall on whitespace only, so the sentences' normalised words add up to the text's.
    Sentences over :data:`MAX_SENTENCE_WORDS` whitespace tokens are cut further, after a comma
    if one is near, so a single piper call never gets an unbounded input.
    """
    pieces: list[str] = []
    start = 0
    for match in _SENTENCE_END.finditer(text):
        pieces.append(text[start : match.end()])
        start = match.end()
    pieces.append(text[start:])
    out: list[str] = []
    for piece in pieces:
        out += _cut_long(piece.strip())
    return [p for p in out if p]


def _cut_long(sentence: str) -> list[str]:
    """``sentence`` in parts of at most :data:`MAX_SENTENCE_WORDS` tokens, preferring clause ends."""
    tokens = sentence.split()
    if len(tokens) <= MAX_SENTENCE_WORDS:
        return [sentence]
    parts: list[str] = []
    while len(tokens) > MAX_SENTENCE_WORDS:
        cut = MAX_SENTENCE_WORDS
        for k in range(MAX_SENTENCE_WORDS, MAX_SENTENCE_WORDS // 2, -1):
            if _CLAUSE_END.search(tokens[k - 1]):
                cut = k
                break
        parts.append(" ".join(tokens[:cut]))
        tokens = tokens[cut:]
    parts.append(" ".join(tokens))
    return parts


def _pause_mark(punct: str) -> str:
    """The one punctuation mark worth giving the engine for a run of trailing punctuation.

    Sentence terminators beat clause marks; an ellipsis counts as a full stop (espeak-ng would
    otherwise glue the words around "..." together without any pause).
    """
    for mark in "?!":
        if mark in punct:
            return mark
    if "." in punct or "…" in punct:
        return "."
    for mark in ";:,":
        if mark in punct:
            return mark
    return ""


def spoken_text(text: str) -> str:
    """``text`` as the engines should read it: our normalised words plus prosodic punctuation.

    Each whitespace token becomes its normalised words ("$20," → "twenty dollars,", "well-known" →
    "well known") followed by at most one pause mark; dashes and ellipses standing alone become a
    comma. The engine then says exactly the words of :func:`normalize_words`, in the same order.
    """
    out: list[str] = []
    for token in text.split():
        words = normalize_words(token)
        if not words:
            if token in _DASHES or _pause_mark(token):
                mark = _pause_mark(token) or ","
                if out and not _pause_mark(out[-1][-1]):
                    out[-1] += mark
            continue
        match = _EDGE_PUNCT.match(token)
        trail = match.group(3) if match else ""
        out.append(" ".join(words) + _pause_mark(trail))
    return " ".join(out)
