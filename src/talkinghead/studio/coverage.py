"""Phone and viseme-pair coverage of a prompt corpus, measured against English itself.

A recording session is only as good as the mouth shapes it captures: unit selection needs every
SAPI phone and, because of coarticulation, every transition between two visemes (Table 2.1) that a
text can ask for. "Occurs in English" is computed, not assumed: every pair inside any pronunciation
of the CMU dictionary bundled with pocketsphinx, every pair across a word boundary (the last phone of
some word followed by the first phone of some word) and the pairs with silence at phrase edges.
The corpus' own phones come from the project's lexicon (CMU dictionary, G2P for the rest), the same
front end the aligner uses, so what is counted is what the build will label.
"""

from __future__ import annotations

import functools
import itertools
import math
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from talkinghead.speech.lexicon import Lexicon, cmudict_path
from talkinghead.speech.phones import (
    ARPABET_TO_SAPI,
    PHONE_VISEME,
    SAPI_PHONES,
    VISEME_PHONES,
    arpabet_to_sapi,
)
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import SILENCE

VisemePair = tuple[int, int]
SIL_VISEME = PHONE_VISEME[SILENCE]
_PHRASE_BREAK = re.compile(r"[,;:.!?()\u2014]+")
_DICT_WORD = re.compile(r"[a-z][a-z']*")


def phrases(sentence: str) -> list[list[str]]:
    """The spoken words of ``sentence`` split at punctuation, where a reader may pause."""
    out = []
    for chunk in _PHRASE_BREAK.split(sentence):
        words = normalize_words(chunk)
        if words:
            out.append(words)
    return out


def sentence_phones(sentence: str, lexicon: Lexicon | None = None) -> list[str]:
    """SAPI phones of a sentence as the build will label them, ``sil`` at each phrase edge."""
    lex = lexicon or Lexicon.default()
    phones = [SILENCE]
    for words in phrases(sentence):
        for w in words:
            phones += [arpabet_to_sapi(p) for p in lex.pronounce(w).phones]
        phones.append(SILENCE)
    return phones


def viseme_pairs(phones: Sequence[str]) -> list[VisemePair]:
    """Consecutive viseme pairs of a phone sequence (silence to silence is not a transition)."""
    vis = [PHONE_VISEME[p] for p in phones]
    return [(a, b) for a, b in itertools.pairwise(vis) if not (a == b == SIL_VISEME)]


MIN_RATE = 1e-6
"""A viseme pair "occurs in English" when running text has it at least once per million words."""


@dataclass(frozen=True)
class EnglishInventory:
    """What English text asks of a talking head: its phones and its viseme pairs, with their rates.

    ``pair_rates`` are expected occurrences per word of running text; ``pairs`` are those at or
    above ``min_rate``.
    """

    phones: frozenset[str]
    pair_rates: dict[VisemePair, float]
    min_rate: float

    @property
    def pairs(self) -> frozenset[VisemePair]:
        return frozenset(p for p, r in self.pair_rates.items() if r >= self.min_rate)


def _sapi(pron: Iterable[str]) -> list[str]:
    return [ARPABET_TO_SAPI[p.rstrip("012")] for p in pron]


def inventory_of(
    prons: Iterable[tuple[Sequence[str], float]], min_rate: float = MIN_RATE
) -> EnglishInventory:
    """Phones and viseme-pair rates of weighted ARPAbet pronunciations (weight = word frequency).

    Within a word every consecutive pair counts with the word's frequency. Across a word boundary
    the last phone of one word meets the first phone of the next; their rate is the product of the
    word-final and word-initial viseme frequencies (words taken as independent). Every word may also
    begin or end at a pause, so silence pairs get the word-initial/final frequencies.
    """
    phones: set[str] = {SILENCE}
    rates: Counter[VisemePair] = Counter()
    firsts: Counter[int] = Counter()
    lasts: Counter[int] = Counter()
    total = 0.0
    for pron, weight in prons:
        sapi = _sapi(pron)
        if not sapi or weight <= 0:
            continue
        total += weight
        phones.update(sapi)
        for pair in viseme_pairs(sapi):
            rates[pair] += weight
        firsts[PHONE_VISEME[sapi[0]]] += weight
        lasts[PHONE_VISEME[sapi[-1]]] += weight
    if total <= 0:
        raise ValueError("no weighted pronunciations to build an inventory from")
    out: dict[VisemePair, float] = {p: r / total for p, r in rates.items()}
    for a, fa in lasts.items():
        for b, fb in firsts.items():
            out[(a, b)] = out.get((a, b), 0.0) + fa * fb / total**2
    for v, f in firsts.items():
        out[(SIL_VISEME, v)] = out.get((SIL_VISEME, v), 0.0) + f / total
    for v, f in lasts.items():
        out[(v, SIL_VISEME)] = out.get((v, SIL_VISEME), 0.0) + f / total
    return EnglishInventory(frozenset(phones), out, min_rate)


def word_frequencies(words: Iterable[str]) -> dict[str, float]:
    """Unigram probabilities of ``words`` from pocketsphinx's bundled US-English language model.

    Words the model does not know (mostly rare names of the dictionary) are left out: they are
    not what a talking head is asked to say.
    """
    # heavy: pocketsphinx loads its models only for alignment or recognition
    from pocketsphinx import NGramModel

    lm = NGramModel.readfile(str(cmudict_path().parent / "en-us.lm.bin"))
    scale = math.log(1.0001)  # pocketsphinx's default log base
    out = {}
    for w in words:
        lp = lm.prob([w])
        if lp > _LM_UNKNOWN:
            out[w] = math.exp(lp * scale)
    return out


_LM_UNKNOWN = -(1 << 28)


@functools.lru_cache(maxsize=4)
def english(min_rate: float = MIN_RATE) -> EnglishInventory:
    """The inventory of English: CMU dictionary pronunciations weighted by word frequency.

    A word's frequency is shared equally between its pronunciation variants.
    """
    lex = Lexicon.default()
    freq = word_frequencies(w for w in lex.words() if _DICT_WORD.fullmatch(w))
    weighted = (
        (pron, f / len(prons)) for w, f in freq.items() for prons in (lex.variants(w),) for pron in prons
    )
    return inventory_of(weighted, min_rate)


@dataclass(frozen=True)
class Coverage:
    """How much of English a set of sentences covers (phones and viseme pairs, with counts)."""

    sentences: int
    phone_counts: dict[str, int]
    pair_counts: dict[VisemePair, int]
    english_phones: frozenset[str]
    english_pairs: frozenset[VisemePair]

    @property
    def missing_phones(self) -> list[str]:
        """English phones the sentences never use, in SAPI order."""
        return [p for p in SAPI_PHONES if p in self.english_phones and p not in self.phone_counts]

    @property
    def missing_pairs(self) -> list[VisemePair]:
        """English viseme pairs the sentences never use, sorted."""
        return sorted(self.english_pairs - set(self.pair_counts))

    @property
    def unused_phones(self) -> list[str]:
        """SAPI phones no English pronunciation produces through the project's phone mapping."""
        return [p for p in SAPI_PHONES if p not in self.english_phones]

    def to_dict(self) -> dict:
        """A JSON-ready summary (pairs written ``"a-b"`` with viseme numbers)."""
        covered_pairs = len(self.english_pairs & set(self.pair_counts))
        return {
            "sentences": self.sentences,
            "phones_total": len(SAPI_PHONES),
            "phones_in_english": len(self.english_phones),
            "phones_covered": len(set(self.phone_counts) & self.english_phones),
            "missing_phones": self.missing_phones,
            "phones_not_in_english": self.unused_phones,
            "viseme_pairs_in_english": len(self.english_pairs),
            "viseme_pairs_covered": covered_pairs,
            "viseme_pair_coverage": round(covered_pairs / max(1, len(self.english_pairs)), 4),
            "missing_viseme_pairs": [f"{a}-{b}" for a, b in self.missing_pairs],
            "phone_counts": {p: self.phone_counts[p] for p in SAPI_PHONES if p in self.phone_counts},
            "rarest_pairs": [
                {"pair": f"{a}-{b}", "count": n}
                for (a, b), n in sorted(self.pair_counts.items(), key=lambda kv: (kv[1], kv[0]))[:10]
            ],
        }


def measure(sentences: Sequence[str], lexicon: Lexicon | None = None) -> Coverage:
    """Coverage of ``sentences`` against :func:`english`."""
    lex = lexicon or Lexicon.default()
    phones: Counter[str] = Counter()
    pairs: Counter[VisemePair] = Counter()
    for s in sentences:
        seq = sentence_phones(s, lex)
        phones.update(p for p in seq if p != SILENCE)
        pairs.update(viseme_pairs(seq))
    phones[SILENCE] = len(sentences)
    eng = english()
    return Coverage(len(sentences), dict(phones), dict(pairs), eng.phones, eng.pairs)


def viseme_label(v: int) -> str:
    """A viseme by its phones, e.g. ``22 (p b m)``."""
    return f"{v} ({' '.join(VISEME_PHONES[v])})"


def report(cov: Coverage) -> str:
    """Coverage as text for people: figures first, then what is missing."""
    d = cov.to_dict()
    lines = [
        f"sentences: {d['sentences']}",
        f"phones: {d['phones_covered']} of the {d['phones_in_english']} that English text produces "
        f"({d['phones_total']} SAPI phones; {', '.join(d['phones_not_in_english'])} are never produced by "
        "the CMU dictionary through the phone mapping)",
        f"viseme pairs: {d['viseme_pairs_covered']} of the {d['viseme_pairs_in_english']} that occur in English "
        f"(at least once per {round(1 / english().min_rate):,} words) = {100 * d['viseme_pair_coverage']:.1f} %",
    ]
    if cov.missing_phones:
        lines.append("missing phones: " + " ".join(cov.missing_phones))
    if cov.missing_pairs:
        lines.append(f"missing viseme pairs ({len(cov.missing_pairs)}):")
        rates = english().pair_rates
        for a, b in cov.missing_pairs:
            lines.append(
                f"  {viseme_label(a)} → {viseme_label(b)}  ({rates[(a, b)] * 1e6:.1f} per million words)"
            )
    return "\n".join(lines) + "\n"
