"""Inputs several commands share: a text given inline, from a file or on standard input, and a
weights file."""

from __future__ import annotations

import sys
from pathlib import Path

from talkinghead.errors import InputError
from talkinghead.models.weights import Weights
from talkinghead.optimize.weightsfile import read_weights


def read_text(text: str | None, text_file: str | None, what: str = "text") -> str:
    """The text given inline, from a UTF-8 file, or from standard input (``-``)."""
    if text_file is not None:
        p = Path(text_file)
        if not p.is_file():
            raise InputError(f"{p}: no such text file; check the path")
        try:
            return p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(f"{p}: is not UTF-8 text ({exc}); save it as UTF-8") from exc
    if text == "-":
        return sys.stdin.read()
    if text is None:
        raise InputError(f"no {what} given; pass it as an argument or with --text-file")
    return text


def weights_file(path: str | None) -> Weights | None:
    """The unit-selection weights of a ``--weights FILE`` (checked), or None: the speaker's."""
    return None if path is None else read_weights(path)
