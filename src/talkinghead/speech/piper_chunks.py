"""Piper's output per sentence: audio chunks with the samples of each symbol, assembled into speech.

:func:`read_chunk` keeps each symbol's own samples apart from those of the blank after it (the
blank belongs to the next symbol); :func:`assemble` is pure and cheap, so the expensive rendering
is done once and can be assembled under any :class:`~talkinghead.speech.piper_timing.TimingRules`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio
from talkinghead.speech.edges import anchor_stops
from talkinghead.speech.piper_timing import (
    BOS,
    DEFAULT_RULES,
    EOS,
    PAUSE_SYMBOL,
    PhonemeSpan,
    TimingRules,
    spans_to_timing,
)
from talkinghead.speech.sentences import SENTENCE_PAUSE
from talkinghead.speech.timing import Timing
from talkinghead.speech.utterance import Speech, aligned_timing, concatenate, silence


@dataclass(frozen=True)
class PiperChunk:
    """One audio chunk piper produced, with the samples piper's model gave each symbol.

    ``symbols`` are ``^``, the phoneme symbols the voice knows, ``$``; ``own[k]`` is the samples of
    symbol *k*'s ids and ``blank[k]`` those of the blank id after it (0 after ``$``). Both are
    ``None`` when the model gave no durations.
    """

    samples: np.ndarray
    symbols: tuple[str, ...]
    own: tuple[int, ...] | None
    blank: tuple[int, ...] | None

    def spans(self, rules: TimingRules = DEFAULT_RULES) -> tuple[PhonemeSpan, ...] | None:
        """Symbol spans with the blanks shared out by ``rules``; totals equal the chunk's length."""
        if self.own is None or self.blank is None:
            return None
        share = rules.blank_to_next
        out: list[PhonemeSpan] = []
        for k, symbol in enumerate(self.symbols):
            before = self.blank[k - 1] if k else 0
            out.append(PhonemeSpan(symbol, self.own[k] + share * before + (1 - share) * self.blank[k]))
        return _fit_spans(out, len(self.samples))


@dataclass(frozen=True)
class PiperSentence:
    """A sentence of our text: the words we expect, the text piper was given, and what it returned."""

    words: tuple[str, ...]
    text: str
    chunks: tuple[PiperChunk, ...]


def _fit_spans(spans: Sequence[PhonemeSpan], n_samples: int) -> tuple[PhonemeSpan, ...]:
    """Spans whose sample counts add up to ``n_samples``: any difference is taken from the end."""
    out = list(spans)
    delta = n_samples - sum(s.samples for s in out)
    k = len(out) - 1
    while abs(delta) > 1e-9 and k >= 0:
        take = max(delta, -out[k].samples)
        out[k] = PhonemeSpan(out[k].symbol, out[k].samples + take)
        delta -= take
        k -= 1
    return tuple(out)


def read_chunk(chunk: Any, id_map: dict[str, list[int]]) -> PiperChunk:
    """Our :class:`PiperChunk` of a piper ``AudioChunk``: its samples and per-symbol durations.

    The durations come from ``phoneme_id_samples`` (samples per id), split into each symbol's own
    ids and the blank after it, because piper's ``phoneme_alignments`` lump the two together while
    the blank belongs to the next symbol (:data:`DEFAULT_RULES`). A phoneme missing from the
    voice's id map got no id and made no sound, so it is skipped. If the ids do not line up,
    piper's lumped alignments are used; without any durations ``own`` is ``None``.
    """
    samples = np.asarray(chunk.audio_float_array, np.float32).reshape(-1)
    ids = list(chunk.phoneme_ids or [])
    id_samples = chunk.phoneme_id_samples
    pad = list(id_map.get(PAUSE_SYMBOL, []))
    symbols: list[str] = []
    own: list[int] = []
    blank: list[int] = []
    position = 0
    lined_up = id_samples is not None and len(id_samples) == len(ids)
    for symbol in [BOS, *chunk.phonemes, EOS]:
        if not lined_up:
            break
        mine = list(id_map.get(symbol, []))
        if not mine:
            continue
        after = pad if symbol != EOS else []
        if ids[position : position + len(mine) + len(after)] != mine + after:
            lined_up = False
            break
        symbols.append(symbol)
        own.append(int(sum(id_samples[position : position + len(mine)])))
        position += len(mine)
        blank.append(int(sum(id_samples[position : position + len(after)])))
        position += len(after)
    if lined_up and position == len(ids):
        return PiperChunk(samples, tuple(symbols), tuple(own), tuple(blank))
    if chunk.phoneme_alignments:
        aligned = chunk.phoneme_alignments
        return PiperChunk(
            samples,
            tuple(a.phoneme for a in aligned),
            tuple(int(a.num_samples) for a in aligned),
            tuple(0 for _ in aligned),
        )
    return PiperChunk(samples, tuple(chunk.phonemes), None, None)


def sentence_spans(
    sentence: PiperSentence, rate: int, rules: TimingRules = DEFAULT_RULES
) -> tuple[PhonemeSpan, ...] | None:
    """All spans of a sentence's chunks with :data:`SENTENCE_PAUSE` between chunks (None: no durations)."""
    pause = PhonemeSpan(PAUSE_SYMBOL, round(SENTENCE_PAUSE * rate))
    out: list[PhonemeSpan] = []
    for k, chunk in enumerate(sentence.chunks):
        spans = chunk.spans(rules)
        if spans is None:
            return None
        if k:
            out.append(pause)
        out += spans
    return tuple(out)


def sentence_audio(sentence: PiperSentence, rate: int) -> np.ndarray:
    """A sentence's chunks' samples with :data:`SENTENCE_PAUSE` of silence between chunks."""
    gap = np.zeros(round(SENTENCE_PAUSE * rate), np.float32)
    parts: list[np.ndarray] = []
    for k, chunk in enumerate(sentence.chunks):
        if k:
            parts.append(gap)
        parts.append(chunk.samples)
    return np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, np.float32)


def assemble(
    sentences: Sequence[PiperSentence], rate: int, engine: str, rules: TimingRules = DEFAULT_RULES
) -> Speech:
    """Piper's sentences as one :class:`Speech`, :data:`SENTENCE_PAUSE` apart.

    Each sentence's timing comes from its spans (:func:`spans_to_timing`). A sentence without
    durations, or with an IPA symbol that has no English phone, is force-aligned instead. Then
    phrase-initial stops get their closure before the burst, as aligned recordings do
    (:func:`~talkinghead.speech.edges.anchor_stops`): piper leaves it in the pause.
    """
    parts: list[Speech] = []
    for k, sentence in enumerate(sentences):
        if k:
            parts.append(silence(SENTENCE_PAUSE, rate, engine))
        audio = Audio(sentence_audio(sentence, rate), rate)
        spans = sentence_spans(sentence, rate, rules)
        timing: Timing | None = None
        if spans is not None:
            try:
                timing = spans_to_timing(spans, rate, sentence.words, rules)
            except InputError:
                timing = None  # an espeak-ng symbol we cannot map: let the aligner time it
        if timing is None:
            timing = aligned_timing(audio, sentence.words)
        parts.append(Speech(audio, timing, engine))
    speech = concatenate(parts, rate, engine)
    return Speech(speech.audio, anchor_stops(speech.timing, speech.audio), engine)
