"""Validated numbers: every numeric option of every command, checked by one rule before any work.

A number a user gives must be a finite number of the option's kind (a whole number where only whole
numbers make sense) within the option's documented range (:class:`Range`). ``nan``, ``inf`` and
``1e400`` are refused as well as ``-3`` workers or 60000 frames a second: a value outside the range
would otherwise surface late, as a traceback or a misleading message, after some work was done (a
WAV written, then a crash on an infinite frame rate). The CLI uses the :class:`Range` itself as the
argparse ``type`` (argparse then names the option and exits with code 2) and :meth:`Range.help` to
show the range in ``--help``; the application layer calls :meth:`Range.check` on values a library
caller passes, so the server and the CLI refuse the same numbers with the same words.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

from talkinghead.errors import InputError


@dataclass(frozen=True)
class Range:
    """The numbers an option accepts: of ``kind`` (int or float), finite, from ``low`` to ``high``
    (both included). ``unit`` names what is counted, for the messages ("frames per second"; may be empty)."""

    kind: type
    low: float
    high: float
    unit: str

    def text(self) -> str:
        """The range as the messages and ``--help`` say it: ``1 to 120 frames per second``."""
        return f"{_shown(self.low)} to {_shown(self.high)} {self.unit}".rstrip()

    def help(self, text: str) -> str:
        """``text`` (an option's help) with the range added."""
        return f"{text} ({self.text()})"

    def check(self, value: object, name: str) -> int | float:
        """``value`` as this range's kind; raises :class:`InputError` naming ``name`` (e.g. ``--fps``)
        when it is not a finite number of that kind within the range."""
        try:
            return self._checked(value)
        except ValueError as exc:
            raise InputError(f"{name} {value!r}: {exc}") from None

    def parse(self, text: str) -> int | float:
        """The number written as ``text``; raises ``ValueError`` saying what is wrong with it."""
        return self._checked(text)

    def __call__(self, text: str) -> int | float:
        """The range as an argparse ``type``: the parsed number, or an ``ArgumentTypeError`` argparse
        reports against the option's name (exit code 2, no traceback)."""
        try:
            return self._checked(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None

    def _checked(self, value: object) -> int | float:
        number = _number(value, whole=self.kind is int)
        if not self.low <= number <= self.high:
            raise ValueError(f"out of range; give {self.text()}")
        return number


def _number(value: object, *, whole: bool) -> int | float:
    """``value`` (a string or a number) as an int (``whole``) or a finite float."""
    if isinstance(value, bool):
        raise ValueError("is not a number")
    if whole:
        if isinstance(value, int):
            return value
        if isinstance(value, float) and value.is_integer():
            return int(value)
        try:
            return int(str(value).strip())
        except ValueError:
            raise ValueError("is not a whole number; give digits only, e.g. 4") from None
    try:
        number = float(value) if isinstance(value, int | float | str) else math.nan
    except (ValueError, OverflowError):
        raise ValueError("is not a number; give digits, e.g. 25 or 29.97") from None
    if not math.isfinite(number):
        raise ValueError("is not a finite number; give digits, e.g. 25 or 29.97")
    return number


def _shown(bound: float) -> str:
    return f"{int(bound):,}" if float(bound).is_integer() else f"{bound:g}"


FPS = Range(float, 1, 120, "frames per second")
"""A video or timing frame rate: recordings are 25–60 fps; above 120 the phone of a frame is
finer than the timing itself (10 ms) and a video's size explodes."""
WORKERS = Range(int, 1, 64, "worker processes")
"""Worker processes of ``build`` and ``optimize`` (each holds a few hundred MB)."""
MOUTH_SIDE = Range(int, 16, 1024, "pixels")
"""Width or height of the normalised mouth images of ``build --mouth-size``."""
POPULATION = Range(int, 4, 10_000, "individuals")
"""NSGA-II individuals per generation (fewer than 4 leave it nothing to select among)."""
GENERATIONS = Range(int, 1, 10_000, "generations")
DATABASE_SENTENCES = Range(int, 0, 100_000, "sentences")
"""Database sentences ``optimize`` adds to its training set (0: only ``--train``)."""
SEED = Range(int, 0, 2**32 - 1, "")
"""numpy's seeds are 32-bit."""
PLAN_SENTENCES = Range(int, 1, 217, "sentences")
"""Sentences of a ``studio plan``: at most the prompt corpus holds (``tests/test_bad_inputs.py`` keeps
this equal to ``len(talkinghead.studio.corpus.SENTENCES)``, which is too heavy to import here)."""
PORT = Range(int, 1, 65_535, "")
SWITCH_THRESHOLD = Range(float, 0.001, 1000, "PCA units")
EXPRESSION_WINDOW = Range(int, 0, 20, "words")
"""``report-expressions --threshold``: the PCA distance below which a neutral and a smiling mouth are
switchable (Eq. 3.1); the default speaker's is about 1."""
