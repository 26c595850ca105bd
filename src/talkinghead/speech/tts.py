"""Text to speech with word and phone timing: the entry points the rest of talkinghead uses.

:func:`speak` adds the markup on top of the engines: it parses the tags (:mod:`talkinghead.markup`),
checks every word before anything is synthesised (:func:`check_script`) and honours ``<break>`` /
``<head_motion_break/>`` pauses; :func:`speech_parts` yields the speech part by part, for a caller
that renders one part while the next is spoken. Every engine (:func:`get_engine`: piper's "joe"
voice by default, or espeak-ng) returns a :class:`Speech` in SAPI phones whose words are exactly
our normaliser's words (:func:`~talkinghead.speech.text.normalize_words`), so the rest of
talkinghead never cares which engine spoke.

The parts: :mod:`~talkinghead.speech.sentences` (text checks, sentences, spoken form),
:mod:`~talkinghead.speech.engines` (piper and espeak-ng), :mod:`~talkinghead.speech.piper_chunks`
and :mod:`~talkinghead.speech.piper_timing` (piper's own durations made timing),
:mod:`~talkinghead.speech.utterance` (the :class:`Speech` value, silences and joins).
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Protocol

from talkinghead.errors import InputError
from talkinghead.markup import Script, parse
from talkinghead.speech.engines import EspeakEngine, PiperEngine
from talkinghead.speech.lexicon import Lexicon
from talkinghead.speech.sentences import SENTENCE_PAUSE, check_length, check_words, split_sentences
from talkinghead.speech.text import normalize_words
from talkinghead.speech.utterance import Speech, concatenate, silence

DEFAULT_VOICE = "joe"
VOICES = ("joe", "espeak")
"""Accepted ``voice`` names, default first."""


class TTSEngine(Protocol):
    """A text-to-speech engine: plain text (no tags) in, :class:`Speech` at ``sample_rate`` out."""

    name: str
    sample_rate: int

    def synthesize(self, text: str) -> Speech:
        """Speak ``text``; the timing's words are ``normalize_words(text)``."""
        ...


@functools.lru_cache(maxsize=len(VOICES))
def _engine(name: str) -> TTSEngine:
    """The one engine of each name per process (so piper's voice is loaded once)."""
    if name == "espeak":
        return EspeakEngine()
    return PiperEngine()


def get_engine(name: str = DEFAULT_VOICE) -> TTSEngine:
    """The engine for a ``--voice`` name: "joe" (piper, default) or "espeak"."""
    key = name.strip().lower()
    if key not in VOICES:
        raise InputError(f"unknown voice {name!r}; choose one of: {', '.join(VOICES)}")
    return _engine(key)


def preload(voice: str = DEFAULT_VOICE) -> Future[None]:
    """Start loading ``voice`` (for piper: its ONNX session) and the pronunciation lexicon in a
    background thread, for a caller with other work to do first (``say`` opens the speaker
    meanwhile). ``result()`` waits until both are loaded and raises what loading raised (an
    unknown voice: :class:`InputError`)."""

    def load() -> None:
        engine = get_engine(voice)
        if isinstance(engine, PiperEngine):
            engine.voice()
        Lexicon.default()

    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="talkinghead-voice")
    try:
        return pool.submit(load)
    finally:
        pool.shutdown(wait=False)


def speech_parts(
    script: Script, engine: TTSEngine, max_words: int | None = None, first_words: int | None = None
) -> Iterator[Speech]:
    """Speak a parsed markup script part by part, each part as soon as it is ready.

    The script is cut at its pauses (``<break>`` tags, :meth:`Script.speech_chunks`); with
    ``max_words`` a chunk is cut further between sentences into parts of at most that many words
    (a longer sentence is a part of its own), with :data:`SENTENCE_PAUSE` of silence ending each
    part but the chunk's last, so the parts played one after another sound exactly like the whole.
    ``first_words`` bounds the first part (when smaller), and the bound doubles from part to part up
    to ``max_words``: a caller that renders each part while the next is spoken starts early and is
    soon kept busy. A chunk's pause ends its last part (a pause without words before it is a part
    of its own). Memory stays bounded by the part, whatever the length of the text."""
    rate, name = engine.sample_rate, engine.name
    limit = max_words if first_words is None else min(first_words, max_words or first_words)
    for text, pause in script.speech_chunks():
        groups: list[str] = []
        if normalize_words(text):
            groups, limit = _sentence_groups(text, max_words, limit)
        for k, group in enumerate(groups):
            speech = engine.synthesize(group)
            gap = pause if k == len(groups) - 1 else SENTENCE_PAUSE
            yield concatenate([speech, silence(gap, rate, name)], rate, name) if gap > 0 else speech
        if not groups and pause > 0:
            yield silence(pause, rate, name)


def _sentence_groups(text: str, max_words: int | None, limit: int | None) -> tuple[list[str], int | None]:
    """``text`` as consecutive runs of whole sentences: the first of at most ``limit`` words, each
    next one's bound doubled, up to ``max_words`` (None: no bound; once the bound is None the rest is
    one run). Returns the runs and the bound of the run after them."""
    if limit is None:
        return [text], None
    sentences = split_sentences(text)
    groups: list[str] = []
    current: list[str] = []
    count = 0
    for k, sentence in enumerate(sentences):
        n = len(normalize_words(sentence))
        if current and count + n > limit:
            groups.append(" ".join(current))
            current, count, limit = [], 0, _grown(limit, max_words)
            if limit is None:
                return [*groups, " ".join(sentences[k:])], None
        current.append(sentence)
        count += n
    if current:
        groups.append(" ".join(current))
        limit = _grown(limit, max_words)
    return groups, limit


def _grown(limit: int, max_words: int | None) -> int | None:
    """The next part's bound: twice ``limit``, at most ``max_words`` (None once past the first part
    when there is no ``max_words``: the rest is one part)."""
    return None if max_words is None else max(min(2 * limit, max_words), 1)


def synthesize_script(script: Script, engine: TTSEngine) -> Speech:
    """Speak a parsed markup script, pausing after each chunk as its ``<break>`` tags say."""
    parts = list(speech_parts(script, engine))
    return concatenate(parts, engine.sample_rate, engine.name)


def speak(source: str, voice: str = DEFAULT_VOICE, engine: TTSEngine | None = None) -> Speech:
    """Speak tagged text (see :mod:`talkinghead.markup`) with ``voice`` (or ``engine``: :func:`speak_script`)."""
    return speak_script(parse(source), voice, engine)


def speak_script(script: Script, voice: str = DEFAULT_VOICE, engine: TTSEngine | None = None) -> Speech:
    """Speak a parsed script with ``voice``, the process's shared engine of it (:func:`get_engine`), or
    with ``engine`` when given: piper's speech varies with its noise, which goes on from one call of an
    engine to the next, so what must come out the same in any process speaks with an engine of its own.

    Every word is checked first (unknown voice, empty text, more than :data:`~talkinghead.speech.sentences.MAX_WORDS` words or
    an unpronounceable word raise :class:`InputError`), so nothing is synthesised in vain.
    """
    engine = engine or get_engine(voice)
    check_length(check_script(script))
    return synthesize_script(script, engine)


def check_script(script: Script) -> list[str]:
    """The spoken words of ``script``, after refusing a script without words or with a word nobody
    could say (:func:`check_words`); nothing is synthesised before this passes."""
    words = [w for text, _ in script.speech_chunks() for w in normalize_words(text)]
    if not words:
        raise InputError("the text has no words to speak; give some text")
    check_words(words)
    return words


__all__ = [
    "DEFAULT_VOICE",
    "VOICES",
    "Speech",
    "TTSEngine",
    "check_script",
    "get_engine",
    "preload",
    "speak",
    "speak_script",
    "speech_parts",
    "synthesize_script",
]
