"""``report-expressions``: a speaker database's neutral against its smiling mouths (thesis sec. 3.2).

Its frames and switching matrix (Eq. 3.1–3.2; computed anew with ``threshold``) are measured and
plotted by :mod:`talkinghead.evaluate.expressions`. The folder gets ``expression_geometry.png``
(Fig. 3.5), ``expression_scatter.png`` (Fig. 3.4, 3.6), ``expression_switching.png`` (Fig. 3.7–3.8)
and ``expressions.json`` (the numbers and the threshold); like ``plot-motion``'s it must be new or
empty, and appears complete or not at all (written as a hidden folder beside it and renamed at the end).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from talkinghead.app.numbers import SWITCH_THRESHOLD
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.evaluate.expressions import (
    ExpressionReport,
    expression_report,
    plot_geometry,
    plot_scatter,
    plot_switching,
    report_json,
)
from talkinghead.files import atomic_folder, check_new_folder, write_text_atomic
from talkinghead.studio.default import open_default_speaker

FILES = ("expression_geometry.png", "expression_scatter.png", "expression_switching.png", "expressions.json")
"""What the folder holds afterwards."""


@dataclass(frozen=True)
class ExpressionFiles:
    """The ``files`` written into ``folder``, the ``report`` they show and its ``numbers`` (the JSON)."""

    folder: Path
    files: tuple[Path, ...]
    report: ExpressionReport
    numbers: dict


def report_expressions(
    folder: Path,
    *,
    speaker: Path | None = None,
    threshold: float | None = None,
    notify: Callable[[str], None] | None = None,
) -> ExpressionFiles:
    """Report the expressions of ``speaker`` (None: the built-in default speaker) into ``folder``; a
    database with one expression only is an :class:`InputError` naming the one missing."""
    if threshold is not None:
        threshold = float(SWITCH_THRESHOLD.check(threshold, "--threshold"))
    check_new_folder(folder)
    db: Speaker = open_default_speaker(notify=notify) if speaker is None else open_speaker(speaker)
    try:
        report = expression_report(db.frames, db.switching(), threshold)
    except InputError as exc:
        raise InputError(f"{db.path}: {exc}") from None
    numbers = {"speaker": str(db.path), **report_json(report)}
    return ExpressionFiles(folder, _write(folder, report, numbers), report, numbers)


def _write(folder: Path, report: ExpressionReport, numbers: dict) -> tuple[Path, ...]:
    """The plots and their numbers into ``folder``, whole or not at all."""
    with atomic_folder(folder) as tmp:
        plot_geometry(tmp / FILES[0], report)
        plot_scatter(tmp / FILES[1], report)
        plot_switching(tmp / FILES[2], report)
        write_text_atomic(tmp / FILES[3], json.dumps(numbers, indent=1) + "\n")
    return tuple(folder / f for f in FILES)
