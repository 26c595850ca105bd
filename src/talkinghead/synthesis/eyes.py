"""How open a background frame's eyes are, for choosing where head-motion joins begin and end.

A morph from open eyes into closed ones (a blink, a look down) closes them slowly over the join, which
is seen as drowsiness, not as a blink, and the face tracker reads the half-closed lids as a turn of
the head. So joins begin and end on frames whose eyes are open (:data:`EYES_OPEN`) where they can:
the selection of windows (:mod:`talkinghead.synthesis.headmotion`) and the layout of each join
(:mod:`talkinghead.synthesis.backdrop`) ask the same question.
"""

from __future__ import annotations

import numpy as np

EYES_OPEN = 0.7
"""A join begins and ends on frames whose eyes are at least this open against the speaker's typical
frame, where it can."""


def eyes_against_typical(eyes: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A database's :meth:`~talkinghead.database.store.Speaker.background_eyes` over their median: 1 for
    the speaker's typical frame, toward 0 in a blink (NaN where unknown)."""
    seen = np.concatenate([e[np.isfinite(e)] for e in eyes.values()] or [np.zeros(0)])
    typical = float(np.median(seen)) if len(seen) else float("nan")
    if not typical > 0:
        return {u: np.full(len(e), np.nan) for u, e in eyes.items()}
    return {u: e / typical for u, e in eyes.items()}


def eyes_open(openness: np.ndarray | float) -> np.ndarray:
    """Whether eyes of this openness (:func:`eyes_against_typical`) are open enough to join at; NaN
    (not known) counts as open."""
    return ~(np.asarray(openness, np.float64) < EYES_OPEN)
