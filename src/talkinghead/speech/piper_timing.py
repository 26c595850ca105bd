"""Piper's phoneme spans (symbols and the samples they lasted) turned into phone and word timing.

Piper's VITS model decides how many audio samples each phoneme symbol gets, so no second pass is
needed: :func:`spans_to_timing` makes SAPI phones of the spans, sharing out the samples of symbols
that are no phone (blanks, spaces) by :class:`TimingRules` (chosen by measurement,
:data:`DEFAULT_RULES`), and :func:`label_words` names the word groups with our normalised words.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from talkinghead.errors import InputError
from talkinghead.speech.lexicon import Lexicon
from talkinghead.speech.phones import arpabet_to_sapi, ipa_tokens
from talkinghead.speech.sequence_align import align_sequences
from talkinghead.speech.timing import Segment, Timing
from talkinghead.speech.utterance import merge_silences

PAUSE_SYMBOL = "_"
"""Marks inserted silence in a span list (piper's padding symbol, never one of its phonemes)."""

BOS, EOS = "^", "$"
"""Piper's sentence-start and sentence-end symbols (each chunk's spans begin and end with them)."""
_BOUNDARIES = frozenset({BOS, EOS, PAUSE_SYMBOL})


@dataclass(frozen=True)
class TimingRules:
    """How piper's durations of symbols that are no phone of their own are shared out.

    ``blank_to_next``: piper puts a blank (pad) id after every symbol, and the model gives it
    samples like any other id; this fraction of each blank goes to the symbol after it, the rest to
    the one before. ``space_to_next``: the same for a space between two words (see
    :func:`space_shares`); ``space_silence`` keeps such spaces as ``sil`` instead. The defaults
    were chosen with ``benchmarks/tts_roundtrip.py``; see :data:`DEFAULT_RULES`.
    """

    blank_to_next: float = 1.0
    space_to_next: float = 0.75
    space_silence: bool = False

    def __post_init__(self) -> None:
        for name in ("blank_to_next", "space_to_next"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be within [0, 1], not {getattr(self, name)}")


DEFAULT_RULES = TimingRules()
"""Chosen with ``benchmarks/tts_roundtrip.py`` (``timing_rules``), which compares piper's timing with
pocketsphinx' forced alignment of the same audio; figures in benchmarks/RESULTS.md.

Piper's own grouping (each symbol with the blank after it) makes phones start late; giving each
symbol the blank before it (``blank_to_next`` 1) removes nearly all of that bias. A space between
words then belongs mostly to the next word's onset (``space_to_next`` 0.75); keeping it as silence
is worse for words. The aligner is no ground truth (10 ms frames, 30 ms minimum phones): this is
agreement with it, the same reference that times recorded speech elsewhere in talkinghead.
"""


@dataclass(frozen=True)
class PhonemeSpan:
    """One piper phoneme symbol (or ``^``/``$``/:data:`PAUSE_SYMBOL`) and the samples it lasted."""

    symbol: str
    samples: float


def space_shares(rules: TimingRules = DEFAULT_RULES) -> tuple[float, float, float]:
    """Fractions of a word-joining space's duration given to (previous phone, silence, next phone).

    Piper gives the space symbol between two words its own duration (≈ 45 ms), but in fluent
    speech there is no silence there: the space marks coarticulation between the words, so its
    time belongs to the neighbouring phones, by default mostly to the next word's first phone
    (measured, see :data:`DEFAULT_RULES`). Spaces next to punctuation or sentence edges are real
    pauses and always become silence (decided in :func:`spans_to_timing`, not here).
    """
    if rules.space_silence:
        return 0.0, 1.0, 0.0
    return 1.0 - rules.space_to_next, 0.0, rules.space_to_next


@dataclass(frozen=True)
class _Piece:
    """An ARPAbet phone or a pause (``SIL``) with its sample count; ``kind`` is phone/space/pause."""

    label: str
    samples: float
    kind: str


def _pieces(spans: Sequence[PhonemeSpan]) -> list[_Piece]:
    """Group piper's symbol spans into phones (via :func:`ipa_tokens`) and pauses.

    Each phone gets the summed samples of the symbols :func:`ipa_tokens` assigns to it, so a stress
    mark's time goes to the vowel after it and a length mark's to the vowel before it. Sentence
    edges (``^``, ``$``) and inserted pauses are pauses; so is punctuation. Raises
    :class:`InputError` for an IPA symbol without an English phone.
    """
    out: list[_Piece] = []
    run: list[PhonemeSpan] = []

    def flush() -> None:
        if not run:
            return
        ipa = "".join(s.symbol for s in run)
        owner = [k for k, s in enumerate(run) for _ in s.symbol]
        claimed = [False] * len(run)
        for label, indices in ipa_tokens(ipa):
            samples = 0.0
            for i in indices:
                if not claimed[owner[i]]:
                    claimed[owner[i]] = True
                    samples += run[owner[i]].samples
            kind = "phone" if label != "SIL" else "space" if ipa[indices[-1]] == " " else "pause"
            out.append(_Piece(label, samples, kind))
        run.clear()

    for span in spans:
        if span.symbol in _BOUNDARIES:
            flush()
            out.append(_Piece("SIL", span.samples, "pause"))
        else:
            run.append(span)
    flush()
    return out


def spans_to_timing(
    spans: Sequence[PhonemeSpan], rate: int, words: Sequence[str], rules: TimingRules = DEFAULT_RULES
) -> Timing:
    """The :class:`Timing` of piper's phoneme spans, words labelled with ``words``.

    Phones come from :func:`_pieces`; a space between two phones is shared out by
    :func:`space_shares` (``rules``), any other space or punctuation becomes ``sil``. Word groups
    are the phone runs between spaces and pauses; :func:`label_words` names them. Phones are
    SAPI, adjacent silences merged, and cover ``[0, total samples / rate)`` exactly.
    """
    prev_share, sil_share, next_share = space_shares(rules)
    pieces = _pieces(spans)
    items: list[tuple[str, float]] = []  # (ARPAbet or SIL, samples)
    groups: list[list[int]] = []  # indices into items of each word group's phones
    carry = 0.0
    in_word = False
    for k, piece in enumerate(pieces):
        if piece.kind == "phone":
            if not in_word:
                groups.append([])
                in_word = True
            groups[-1].append(len(items))
            items.append((piece.label, piece.samples + carry))
            carry = 0.0
            continue
        in_word = False
        joining = (
            piece.kind == "space"
            and 0 < k < len(pieces) - 1
            and pieces[k - 1].kind == "phone"
            and pieces[k + 1].kind == "phone"
        )
        if joining:
            label, samples = items[-1]
            items[-1] = (label, samples + prev_share * piece.samples)
            if sil_share > 0:
                items.append(("SIL", sil_share * piece.samples))
            carry = next_share * piece.samples
        else:
            items.append(("SIL", piece.samples))
    segments: list[Segment] = []
    position = 0.0
    for label, samples in items:
        segments.append(Segment(arpabet_to_sapi(label), position / rate, (position + samples) / rate))
        position += samples
    duration = sum(s.samples for s in spans) / rate
    phones = merge_silences(segments, duration)
    word_segments = label_words([[segments[i] for i in g] for g in groups], words)
    return Timing(duration=duration, words=word_segments, phones=phones)


def label_words(groups: Sequence[Sequence[Segment]], words: Sequence[str]) -> tuple[Segment, ...]:
    """Name piper's word groups (lists of timed SAPI phones) with our normalised ``words``.

    When the counts match, group *k* is word *k*. espeak-ng often glues words together ("in the"
    → "ɪnðə", "of the" → "ʌvðə"), so otherwise the piper phones are aligned to the
    words' dictionary pronunciations (weighted edit distance) and every word spans the piper phones
    paired with it. This best effort always returns one segment per word, in order and without
    overlaps; a word none of whose phones found a partner gets an empty segment where it would
    be. Phone timings are never affected, only where word boundaries fall inside a group.
    """
    if not words:
        return ()
    if not groups:
        return tuple(Segment(w, 0.0, 0.0) for w in words)
    if len(groups) == len(words):
        return tuple(Segment(w, g[0].start, g[-1].end) for w, g in zip(words, groups, strict=True))
    hyp = [p for g in groups for p in g]
    ref: list[str] = []
    ref_word: list[int] = []
    lexicon = Lexicon.default()
    for k, word in enumerate(words):
        for phone in _pronunciation(lexicon, word):
            ref.append(phone)
            ref_word.append(k)
    pairs = align_sequences([p.label for p in hyp], ref)
    owner: list[int | None] = [ref_word[j] if j is not None else None for j in pairs]
    if all(o is None for o in owner):
        owner = [i * len(words) // len(hyp) for i in range(len(hyp))]
    first = next(o for o in owner if o is not None)
    filled: list[int] = []
    for o in owner:
        filled.append(o if o is not None else (filled[-1] if filled else first))
    spans: dict[int, tuple[float, float]] = {}
    for phone, k in zip(hyp, filled, strict=True):
        start, _ = spans.get(k, (phone.start, phone.end))
        spans[k] = (start, phone.end)
    out: list[Segment] = []
    for k, word in enumerate(words):
        if k in spans:
            out.append(Segment(word, *spans[k]))
        else:
            at = out[-1].end if out else hyp[0].start
            out.append(Segment(word, at, at))
    return tuple(out)


def _pronunciation(lexicon: Lexicon, word: str) -> list[str]:
    """SAPI phones of ``word`` by the dictionary (or G2P); empty if it cannot be pronounced."""
    try:
        return [arpabet_to_sapi(p) for p in lexicon.pronounce(word).phones]
    except InputError:
        return []
