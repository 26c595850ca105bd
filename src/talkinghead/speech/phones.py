"""Phone set of the thesis: SAPI 5.1 American English phones and their 22 visemes (Table 2.1).

Three alphabets meet here:

* **SAPI** (lower case, ``sil`` for silence) is what the rest of talkinghead speaks: the database,
  the unit selection and every exported timing use it.
* **ARPAbet** (upper case, the CMU dictionary's, without stress digits) is what pocketsphinx aligns.
* **IPA** (espeak-ng's, which piper also uses) is what the TTS engines and the G2P produce.
"""

from __future__ import annotations

from collections.abc import Iterable

from talkinghead.errors import InputError
from talkinghead.speech.timing import SILENCE

# Table 2.1: viseme number -> SAPI phones. 43 phones (silence included) in 22 visemes.
VISEME_PHONES: dict[int, tuple[str, ...]] = {
    1: (SILENCE,),
    2: ("ae", "ax", "ah"),
    3: ("aa",),
    4: ("ao",),
    5: ("ey", "eh", "uh"),
    6: ("er",),
    7: ("iy", "y", "ih", "ix"),
    8: ("w", "uw"),
    9: ("ow",),
    10: ("aw",),
    11: ("oy",),
    12: ("ay",),
    13: ("h", "hh"),
    14: ("r",),
    15: ("l",),
    16: ("s", "z"),
    17: ("sh", "ch", "jh", "zh"),
    18: ("th", "dh"),
    19: ("f", "v"),
    20: ("d", "t", "n"),
    21: ("k", "g", "ng"),
    22: ("p", "b", "m"),
}

VISEME_ARTICULATION: dict[int, tuple[float, float, float, float]] = {
    1: (0.0, 0.0, 0.0, 0.5), 2: (0.6, 0.0, 0.3, 0.0), 3: (1.0, 0.0, 0.0, 0.0), 4: (0.7, 0.6, 0.0, 0.0),
    5: (0.5, 0.0, 0.4, 0.0), 6: (0.35, 0.5, 0.0, 0.0), 7: (0.25, 0.0, 0.8, 0.0), 8: (0.2, 1.0, 0.0, 0.0),
    9: (0.45, 0.8, 0.0, 0.0), 10: (0.8, 0.4, 0.0, 0.0), 11: (0.55, 0.6, 0.0, 0.0), 12: (0.85, 0.0, 0.3, 0.0),
    13: (0.5, 0.0, 0.0, 0.0), 14: (0.3, 0.6, 0.0, 0.0), 15: (0.4, 0.0, 0.2, 0.0), 16: (0.15, 0.0, 0.6, 0.0),
    17: (0.2, 0.6, 0.0, 0.0), 18: (0.25, 0.0, 0.3, 0.0), 19: (0.15, 0.0, 0.2, 0.8), 20: (0.3, 0.0, 0.3, 0.0),
    21: (0.35, 0.0, 0.2, 0.0), 22: (0.0, 0.0, 0.0, 1.0),
}  # fmt: skip
"""A rough visible articulation of every viseme: (jaw opening, lip rounding, lip spreading, lip
contact with the other lip or the teeth), each 0–1. A prior for a viseme a database has no frames
of, where the data-driven distance ``M`` (Eq. 2.2) knows nothing about it."""


def closest_viseme(viseme: int, present: Iterable[int]) -> int:
    """The viseme of ``present`` that looks most like ``viseme`` by :data:`VISEME_ARTICULATION`."""
    options = sorted(set(present))
    if not options:
        raise InputError("closest_viseme: no viseme to choose from")
    a = VISEME_ARTICULATION[viseme]
    return min(
        options, key=lambda u: sum((x - y) ** 2 for x, y in zip(a, VISEME_ARTICULATION[u], strict=True))
    )


PHONE_VISEME: dict[str, int] = {p: v for v, phones in VISEME_PHONES.items() for p in phones}
SAPI_PHONES: tuple[str, ...] = tuple(PHONE_VISEME)
"""The 43 SAPI phones in viseme order; index = row/column of the phone distance matrix (Eq. 2.2)."""

PHONE_INDEX: dict[str, int] = {p: i for i, p in enumerate(SAPI_PHONES)}

VOWELS: frozenset[str] = frozenset(
    ["ae", "ax", "ah", "aa", "ao", "ey", "eh", "uh", "er", "iy", "ih", "ix", "uw", "ow", "aw", "oy", "ay"]
)

# CMU / pocketsphinx ARPAbet (39 phones + SIL) -> SAPI.
ARPABET_TO_SAPI: dict[str, str] = {
    "AA": "aa", "AE": "ae", "AH": "ah", "AO": "ao", "AW": "aw", "AY": "ay", "B": "b", "CH": "ch",
    "D": "d", "DH": "dh", "EH": "eh", "ER": "er", "EY": "ey", "F": "f", "G": "g", "HH": "h",
    "IH": "ih", "IY": "iy", "JH": "jh", "K": "k", "L": "l", "M": "m", "N": "n", "NG": "ng",
    "OW": "ow", "OY": "oy", "P": "p", "R": "r", "S": "s", "SH": "sh", "T": "t", "TH": "th",
    "UH": "uh", "UW": "uw", "V": "v", "W": "w", "Y": "y", "Z": "z", "ZH": "zh", "SIL": SILENCE,
}  # fmt: skip

SAPI_TO_ARPABET: dict[str, str] = {v: k for k, v in ARPABET_TO_SAPI.items()}
SAPI_TO_ARPABET.update({"ax": "AH", "ix": "IH", "hh": "HH"})

# espeak-ng IPA (en-us) -> ARPAbet. Multi-character symbols are matched longest first.
IPA_TO_ARPABET: dict[str, str] = {
    # diphthongs and r-coloured vowels
    "eɪ": "EY", "aɪ": "AY", "aʊ": "AW", "oʊ": "OW", "əʊ": "OW", "ɔɪ": "OY",
    "ɜː": "ER", "ɜ": "ER", "ɝ": "ER", "ɚ": "ER",
    # monophthongs
    "iː": "IY", "i": "IY", "ɪ": "IH", "ᵻ": "IH", "ɨ": "IH", "e": "EH", "ɛ": "EH", "æ": "AE",
    "a": "AE", "ɐ": "AH", "ə": "AH", "ʌ": "AH", "ɑː": "AA", "ɑ": "AA", "ɒ": "AA", "ɔː": "AO",
    "ɔ": "AO", "o": "OW", "oː": "OW", "ʊ": "UH", "uː": "UW", "u": "UW", "ɵ": "OW",
    # affricates first, then consonants
    "tʃ": "CH", "dʒ": "JH", "p": "P", "b": "B", "t": "T", "d": "D", "k": "K", "ɡ": "G", "g": "G",
    "f": "F", "v": "V", "θ": "TH", "ð": "DH", "s": "S", "z": "Z", "ʃ": "SH", "ʒ": "ZH",
    "h": "HH", "ç": "HH", "x": "K", "m": "M", "n": "N", "ŋ": "NG", "l": "L", "ɫ": "L",
    "ɹ": "R", "r": "R", "ɾ": "T", "ʔ": "T", "j": "Y", "w": "W", "ʍ": "W",
}  # fmt: skip

_IPA_KEYS = sorted(IPA_TO_ARPABET, key=len, reverse=True)
IPA_STRESS = frozenset("ˈˌ")
IPA_LENGTH = frozenset("ːˑ")
IPA_IGNORED = frozenset("ʲʰ̩̯̃ˤ˞-'")
"""Diacritics that modify the phone before them without changing its viseme."""
IPA_PAUSES = frozenset(' ,.;:!?—…"()')


def viseme(phone: str) -> int:
    """Viseme number (1–22) of a SAPI phone (Table 2.1)."""
    try:
        return PHONE_VISEME[phone]
    except KeyError:
        raise InputError(f"unknown phone {phone!r}; SAPI phones are: {' '.join(SAPI_PHONES)}") from None


def arpabet_to_sapi(phone: str) -> str:
    """SAPI phone of a CMU/ARPAbet phone; stress digits (``AH0``) and case are ignored."""
    key = phone.upper().rstrip("012")
    try:
        return ARPABET_TO_SAPI[key]
    except KeyError:
        raise InputError(f"unknown ARPAbet phone {phone!r}") from None


def sapi_to_arpabet(phone: str) -> str:
    """ARPAbet phone (no stress) of a SAPI phone."""
    try:
        return SAPI_TO_ARPABET[phone]
    except KeyError:
        raise InputError(f"unknown phone {phone!r}; SAPI phones are: {' '.join(SAPI_PHONES)}") from None


def ipa_tokens(ipa: str) -> list[tuple[str, list[int]]]:
    """Split an IPA string into ARPAbet phones, remembering which input symbols made each.

    Returns ``(arpabet, indices)`` pairs; ``indices`` are positions in ``ipa``. Stress marks belong
    to the phone after them, length marks and modifier diacritics to the phone before them, and
    pauses (space, punctuation) come out as ``("SIL", [i])``. Unknown symbols raise
    :class:`InputError`, so no sound is silently lost.
    """
    out: list[tuple[str, list[int]]] = []
    pending: list[int] = []  # stress marks waiting for their phone
    i = 0
    n = len(ipa)
    while i < n:
        ch = ipa[i]
        if ch in IPA_STRESS:
            pending.append(i)
            i += 1
            continue
        if ch in IPA_LENGTH or ch in IPA_IGNORED:
            if out and out[-1][0] != "SIL":
                out[-1][1].append(i)
            else:
                pending.append(i)
            i += 1
            continue
        if ch in IPA_PAUSES:
            out.append(("SIL", [*pending, i]))
            pending = []
            i += 1
            continue
        for key in _IPA_KEYS:
            if ipa.startswith(key, i):
                out.append((IPA_TO_ARPABET[key], [*pending, *range(i, i + len(key))]))
                pending = []
                i += len(key)
                break
        else:
            raise InputError(f"IPA symbol {ch!r} (U+{ord(ch):04X}) in {ipa!r} has no English phone")
    if pending:
        if out:
            out[-1][1].extend(pending)
        else:
            out.append(("SIL", pending))
    return out


def ipa_to_arpabet(ipa: str) -> list[str]:
    """ARPAbet phones of an IPA word or phrase (pauses dropped)."""
    return [p for p, _ in ipa_tokens(ipa) if p != "SIL"]
