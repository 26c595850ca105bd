"""Text normalisation for speech: what a reader would say, as lower-case dictionary words.

Numbers become words ("2" → "two", "1999" → "nineteen ninety-nine" as a year, "3.5" → "three point
five", "21st" → "twenty-first"), symbols their names ("&" → "and", "%" → "percent"), hyphenated
compounds split, and punctuation goes. The aligner and the TTS engines see the same words.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from num2words import num2words

_SYMBOLS = {"&": " and ", "%": " percent ", "+": " plus ", "@": " at ", "=": " equals ", "#": " number "}
_CURRENCY = {"$": "dollars", "€": "euros", "£": "pounds"}
_ABBREVIATIONS = {
    "dr": "doctor", "mr": "mister", "mrs": "missus", "ms": "miz", "prof": "professor", "st": "saint",
    "jr": "junior", "sr": "senior", "vs": "versus", "etc": "et cetera", "approx": "approximately",
    "no": "number", "e.g": "for example", "i.e": "that is",
}  # fmt: skip
"""Abbreviations written with a full stop ("Dr.") and what a reader says for them."""
_ABBREVIATION = re.compile(
    r"\b(" + "|".join(re.escape(a) for a in sorted(_ABBREVIATIONS, key=len, reverse=True)) + r")\.(?=\s|$)",
    re.IGNORECASE,
)
_ORDINAL = re.compile(r"^([0-9]+)(st|nd|rd|th)$", re.IGNORECASE)
_YEAR = re.compile(r"^(1[1-9]|20)[0-9][0-9]$")
_NUMBER = re.compile(r"^[0-9]+(?:[.,][0-9]+)*$")
_TOKEN = re.compile(r"[$€£]?[0-9]+(?:[.,][0-9]+)*(?:st|nd|rd|th|s)?|[A-Za-zÀ-ÖØ-öø-ÿ]+(?:['’][A-Za-z]+)*|\S")
_WORDLIKE = re.compile(r"[a-z]+(?:'[a-z]+)*")


@dataclass(frozen=True)
class NormalizedWord:
    """A spoken word and the written token it came from (one token may give several words)."""

    word: str
    token: str


MAX_NUMBER_DIGITS = 21
"""Whole numbers of more digits are read digit by digit, as readers read card and serial numbers
("sextillions" is where people stop; num2words overflows past 66 digits and Python refuses to
convert more than 4,300)."""


def _cardinal(digits: str, to: str = "cardinal") -> list[str]:
    """The words of a run of digits: as a number, or digit by digit when it is longer than
    :data:`MAX_NUMBER_DIGITS` (then an ordinal ends with the ordinal of its last digit)."""
    if len(digits.lstrip("0")) <= MAX_NUMBER_DIGITS:
        return _split(num2words(int(digits), to=to))
    return [_DIGITS[d] for d in digits[:-1]] + _split(num2words(int(digits[-1]), to=to))


_DIGITS = {str(d): num2words(d) for d in range(10)}
"""The ten digits and their words. Numbers are runs of these ASCII digits only: ``str.isdigit`` and
the regular expressions' ``\\d`` also take "¹" or "٣", which ``int`` then refuses or misreads."""


def _ascii_digits(text: str) -> bool:
    return bool(text) and all(c in _DIGITS for c in text)


def number_words(token: str) -> list[str]:
    """Spoken words of a numeric token ("1,000" → one thousand; "1999" → nineteen ninety-nine)."""
    m = _ORDINAL.match(token)
    if m:
        return _cardinal(m.group(1), "ordinal")
    plural = token.endswith("s") and _ascii_digits(token[:-1])
    core = token[:-1] if plural else token
    if _YEAR.match(core) and not core.endswith("00"):
        words = _cardinal(core, "year")
    elif "," in core and re.fullmatch(r"[0-9]{1,3}(,[0-9]{3})+", core):
        words = _cardinal(core.replace(",", ""))
    elif "." in core or "," in core:
        whole, _, frac = core.replace(",", ".").partition(".")
        words = _cardinal(whole) + ["point"] + [_DIGITS[d] for d in frac if d in _DIGITS]
    else:
        words = _cardinal(core)
    if plural and words:
        last = words[-1]
        words[-1] = last[:-1] + "ies" if last.endswith("y") else last + "s"
    return words


def _split(spoken: str) -> list[str]:
    return [w for w in re.split(r"[\s\-,]+", spoken.lower()) if w]


def _expand_abbreviation(m: re.Match[str]) -> str:
    word = m.group(1)
    if word.lower() == "no" and not re.match(r"\s*[0-9]", m.string[m.end() :]):
        return m.group(0)  # "no." ends a sentence unless a number follows
    return _ABBREVIATIONS[word.lower()]


def normalize(text: str) -> list[NormalizedWord]:
    """The words a speaker says for ``text``, in order, lower case, without punctuation."""
    for sym, name in _SYMBOLS.items():
        text = text.replace(sym, name)
    text = text.replace("’", "'").replace("‘", "'")
    text = _ABBREVIATION.sub(_expand_abbreviation, text)
    text = re.sub(r"(?<=[A-Za-z])-(?=[A-Za-z0-9])|(?<=[0-9])-(?=[A-Za-z])", " ", text)
    out: list[NormalizedWord] = []
    for token in _TOKEN.findall(text):
        if token[0] in _CURRENCY:
            whole, _, cents = token[1:].partition(".")
            words = number_words(whole) if _NUMBER.match(whole) else []
            words.append(_CURRENCY[token[0]])
            if _ascii_digits(cents) and int(cents) > 0:
                words += ["and", *number_words(cents), "cents"]
            out += [NormalizedWord(w, token) for w in words]
        elif token[0] in _DIGITS:
            out += [NormalizedWord(w, token) for w in number_words(token)]
        else:
            word = token.lower().strip("'")
            if _WORDLIKE.fullmatch(word) or (word and word[0].isalpha()):
                out.append(NormalizedWord(word, token))
    return out


def normalize_words(text: str) -> list[str]:
    """Just the spoken words of :func:`normalize`."""
    return [w.word for w in normalize(text)]
