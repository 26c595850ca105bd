"""``weights.json``: the optimised unit-selection weights, and writing them into a speaker database.

Schema (format version 1)::

    {"format": "talkinghead-weights", "format_version": 1,
     "unit_selection": {fields of talkinghead.models.weights.Weights, "visual": {...}},
     ...}                                  # everything else is a report, ignored when reading

:func:`read_weights` checks the schema and every value's range (through :class:`Weights`), naming
the file in the error, so a hand-edited file with a weight out of range is refused before any work.
:func:`apply_to_speaker` writes the weights into a database's ``speaker.json`` (``weights.unit_selection``,
which :meth:`~talkinghead.database.meta.SpeakerMeta.selection_weights` reads and the :class:`~talkinghead.synthesis.pipeline.Synthesizer`
uses by default), atomically and without touching anything else in it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from talkinghead.database.meta import read_meta, write_meta
from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.models.weights import Weights

FORMAT = "talkinghead-weights"
FORMAT_VERSION = 1


def weights_document(weights: Weights, report: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON object of a weights file: the schema keys, then ``report`` (any JSON-ready data)."""
    doc: dict[str, Any] = {"format": FORMAT, "format_version": FORMAT_VERSION}
    doc["unit_selection"] = weights.to_dict()
    for k, v in (report or {}).items():
        if k not in doc:
            doc[k] = v
    return doc


def write_weights(path: str | os.PathLike, weights: Weights, report: Mapping[str, Any] | None = None) -> None:
    """Write a weights file atomically."""
    text = json.dumps(weights_document(weights, report), indent=1, allow_nan=False) + "\n"
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def parse_weights(doc: Any, where: str = "weights file") -> Weights:
    """The :class:`Weights` of a weights document (checked: schema and ranges)."""
    if not isinstance(doc, Mapping):
        raise InputError(f"{where}: must hold a JSON object, got {type(doc).__name__}")
    if doc.get("format") != FORMAT:
        raise InputError(
            f'{where}: not a talkinghead weights file ("format" is {doc.get("format")!r}, '
            f"expected {FORMAT!r}); write one with `talkinghead optimize`"
        )
    if doc.get("format_version") != FORMAT_VERSION:
        raise InputError(
            f"{where}: format_version {doc.get('format_version')!r}; this talkinghead reads {FORMAT_VERSION}"
        )
    us = doc.get("unit_selection")
    if not isinstance(us, Mapping):
        raise InputError(f'{where}: "unit_selection" must be an object of unit-selection weights')
    try:
        return Weights.from_dict(us)
    except TypeError as exc:  # e.g. a visual weight given as a list
        raise InputError(f"{where}: {exc}") from None
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def read_weights(path: str | os.PathLike) -> Weights:
    """Read and check a weights file (:class:`InputError` naming the file and the bad value)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such weights file; write one with `talkinghead optimize -o {p.name}`")
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: not readable JSON ({exc}); fix or regenerate it") from None
    return parse_weights(doc, str(p))


def apply_to_speaker(speaker_dir: str | os.PathLike, weights: Weights) -> Path:
    """Store ``weights`` in ``speaker_dir/speaker.json`` as ``weights.unit_selection`` (atomically).

    The visual weights ``k_d`` stay where the build put them (``weights.visual``: they fix the feature
    matrix of the selection index); everything else in ``speaker.json`` is left as it is.
    """
    return write_meta(speaker_dir, read_meta(speaker_dir).with_selection_weights(weights))
