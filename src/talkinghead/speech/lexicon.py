"""Pronunciations: the CMU dictionary that ships with pocketsphinx, G2P for the rest.

Words missing from the dictionary get a pronunciation from espeak-ng's rules (the copy bundled
with piper), converted IPA → ARPAbet. Tokens that no reader could pronounce ("zxqvv") are refused
with an :class:`~talkinghead.errors.InputError` rather than spelled out letter by letter.
"""

from __future__ import annotations

import functools
import re
import threading
import unicodedata
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path

from talkinghead.errors import InputError
from talkinghead.speech.phones import ipa_to_arpabet

_VOWEL_LETTERS = re.compile(r"[aeiouy]")
_LETTERS = re.compile(r"[a-z']+")


def _espeak_lock() -> threading.Lock:
    """The lock piper holds around the espeak-ng C library, which is one global state per process.

    Our G2P calls the same library, so it must take the same lock (piper 1.8 keeps it in
    ``piper.voice``); a private lock would let a synthesis and a G2P lookup interleave.
    """
    # heavy: piper loads onnxruntime and its voice only for speaking
    import piper.voice

    return getattr(piper.voice, "_ESPEAK_PHONEMIZER_LOCK", _FALLBACK_LOCK)


_FALLBACK_LOCK = threading.Lock()


def cmudict_path() -> Path:
    """The CMU pronouncing dictionary bundled with pocketsphinx."""
    # heavy: pocketsphinx loads its models only for alignment or recognition
    from pocketsphinx import get_model_path

    return Path(get_model_path()) / "en-us" / "cmudict-en-us.dict"


EXTRA_VARIANTS: dict[str, tuple[tuple[str, ...], ...]] = {
    "z": (("Z", "EH", "D"),),
}
"""Pronunciations the (American) CMU dictionary lacks, added as alternates after its own: the letter
z is "zed" in British and Commonwealth English. The aligner is offered every variant and takes the
one the speaker said (without the variant, a GRID speaker's "zed" aligns as "z iy"); text
to speech keeps the first, the dictionary's."""


@dataclass(frozen=True)
class Pronunciation:
    word: str
    phones: tuple[str, ...]  # ARPAbet, no stress
    source: str  # "cmudict" or "g2p"


class _TextEntries(Mapping[str, list[tuple[str, ...]]]):
    """Word → pronunciations, stored as the dictionary's text (one variant a line) and split on access."""

    def __init__(self, raw: dict[str, str]):
        self._raw = raw

    def __getitem__(self, word: str) -> list[tuple[str, ...]]:
        return [tuple(v.split()) for v in self._raw[word].split("\n")]

    def __contains__(self, word: object) -> bool:
        return word in self._raw

    def __iter__(self) -> Iterator[str]:
        return iter(self._raw)

    def __len__(self) -> int:
        return len(self._raw)


class Lexicon:
    """Word → ARPAbet pronunciations. Read-only after construction; safe to share between threads."""

    def __init__(self, entries: Mapping[str, list[tuple[str, ...]]]):
        self._entries = entries

    @staticmethod
    @functools.lru_cache(maxsize=1)
    def default() -> Lexicon:
        """The bundled CMU dictionary, loaded once per process (its 135,000 lines are kept as text
        per word and split when a word is looked up: loading takes half the time)."""
        raw: dict[str, str] = {}
        for line in cmudict_path().read_text(encoding="utf-8").splitlines():
            word, _, phones = line.strip().partition(" ")
            phones = phones.strip()
            if not phones:
                continue
            if word.endswith(")") and "(" in word:
                word = word[: word.index("(")]
            known = raw.get(word)
            raw[word] = phones if known is None else f"{known}\n{phones}"
        for word, extra in EXTRA_VARIANTS.items():
            known = raw[word].split("\n") if word in raw else []
            raw[word] = "\n".join(known + [v for v in map(" ".join, extra) if v not in known])
        return Lexicon(_TextEntries(raw))

    def __contains__(self, word: str) -> bool:
        return word in self._entries

    def words(self) -> list[str]:
        """Every word of the dictionary, in its order."""
        return list(self._entries)

    def variants(self, word: str) -> list[tuple[str, ...]]:
        """All dictionary pronunciations of ``word`` (empty if it is not in the dictionary)."""
        return list(self._entries.get(word, []))

    def alternates(self) -> list[tuple[str, str]]:
        """The :data:`EXTRA_VARIANTS` of this lexicon as pocketsphinx dictionary entries
        (``("z(2)", "Z EH D")``): numbered after the word's other variants."""
        out = []
        for word, extra in EXTRA_VARIANTS.items():
            variants = self._entries.get(word, [])
            for v in extra:
                if v in variants:
                    out.append((f"{word}({variants.index(v) + 1})", " ".join(v)))
        return out

    def pronounce(self, word: str) -> Pronunciation:
        """The first dictionary pronunciation, else one from G2P; raises for unpronounceable tokens."""
        if word in self._entries:
            return Pronunciation(word, self._entries[word][0], "cmudict")
        plain = strip_accents(word)
        if plain in self._entries:
            return Pronunciation(word, self._entries[plain][0], "cmudict")
        check_pronounceable(word)
        return Pronunciation(word, tuple(g2p(plain)), "g2p")


def strip_accents(word: str) -> str:
    """``café`` → ``cafe``: the dictionary is ASCII."""
    return "".join(c for c in unicodedata.normalize("NFD", word) if not unicodedata.combining(c))


MAX_WORD_LETTERS = 45
"""Most letters a word may have. The longest word of the major English dictionaries has 45 letters
(pneumonoultramicroscopicsilicovolcanoconiosis; the CMU dictionary's longest has 28); a longer
"word" is a run of words without spaces or garbage, and the G2P, the aligner and the voice would
spend time and memory that grow with it (30,000 letters made piper take 6.7 GB, then crash)."""


def check_word_length(word: str) -> None:
    """Refuse a word of more than :data:`MAX_WORD_LETTERS` letters, naming its start and length."""
    if len(word) > MAX_WORD_LETTERS:
        shown = word if len(word) <= 24 else f"{word[:20]}…"
        raise InputError(
            f"cannot say {shown!r}: it has {len(word):,} letters, more than any English word "
            f"({MAX_WORD_LETTERS}); put spaces between its words or remove it"
        )


def check_pronounceable(word: str) -> None:
    """Refuse tokens that are not words: too long (:func:`check_word_length`), no vowel letter, or
    not Latin letters at all."""
    check_word_length(word)
    plain = strip_accents(word).lower()
    if not _LETTERS.fullmatch(plain):
        raise InputError(
            f"cannot pronounce {word!r}: only English words can be spoken; spell it out or remove it"
        )
    if len(plain) > 1 and not _VOWEL_LETTERS.search(plain):
        raise InputError(
            f"cannot pronounce {word!r}: it has no vowel and is not a dictionary word; "
            "write it as it is spoken (e.g. spell out letters: 'zed ex')"
        )


@functools.lru_cache(maxsize=1)
def _espeak():
    # heavy: piper loads onnxruntime and its voice only for speaking
    from piper.phonemize_espeak import EspeakPhonemizer

    return EspeakPhonemizer()


def g2p_ipa(text: str) -> str:
    """espeak-ng's IPA (en-us) for ``text``."""
    with _espeak_lock():
        sentences = _espeak().phonemize("en-us", text)
    return unicodedata.normalize("NFC", "".join("".join(s) for s in sentences))


@functools.lru_cache(maxsize=4096)
def g2p(word: str) -> list[str]:
    """ARPAbet pronunciation of one word by espeak-ng's letter-to-sound rules."""
    phones = ipa_to_arpabet(g2p_ipa(word))
    if not phones:
        raise InputError(f"cannot pronounce {word!r}: the G2P found no sounds in it")
    return phones
