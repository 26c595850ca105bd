"""``evaluate`` and ``optimize``: objective lip-sync scores against real recordings (thesis sec. 5.1),
and Pareto-optimised selection weights (sec. 2.3.2)."""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from talkinghead.database.store import open_speaker
from talkinghead.evaluate.compare import evaluate
from talkinghead.models.weights import Weights
from talkinghead.optimize.run import optimize_speaker
from talkinghead.synthesis.shape import DEFAULT_BOUNDS


def evaluate_speaker(
    speaker: str | os.PathLike,
    recordings: Sequence[str | os.PathLike],
    *,
    weights: Weights | None = None,
    plots: Path | None = None,
    composite: bool = True,
    progress: Callable[[str], None] | None = None,
    shape_corrected: bool = True,
) -> dict[str, Any]:
    """The sec. 5.1 comparison of the database at ``speaker`` with ``recordings`` left out of it
    (the unit selection's mouths shape-corrected as ``say`` corrects them, unless
    ``shape_corrected`` is off)."""
    return evaluate(
        open_speaker(speaker),
        recordings,
        weights=weights,
        plots=plots,
        progress=progress,
        composite=composite,
        shape=DEFAULT_BOUNDS if shape_corrected else None,
    )


def optimize(
    speaker: str | os.PathLike, train: Sequence[str], output: str | os.PathLike, **options: Any
) -> dict[str, Any]:
    """Pareto-optimise the database's selection weights into the weights file ``output``
    (the options of :func:`~talkinghead.optimize.run.optimize_speaker`)."""
    return optimize_speaker(speaker, train, output, **options)
