"""Where the mouths change expression (thesis sec. 3.3, Fig. 3.9–3.10): the stages of a track.

The tags give every output frame an expression (:mod:`talkinghead.synthesis.labels`); its runs are
the *stages* the selected mouths pass through, in order. A change between two expressions other than
neutral passes through a neutral stage of its own (the thesis records smiles out of and back into a
neutral face, never one expression into another). Around every change a *window* of frames may show
either side's stage: the selection (:func:`talkinghead.synthesis.mouth.search`) then chooses where the
mouths switch, at the junction whose images are most alike (the thesis saw the switches at near-closed
mouths, Fig. 3.9), and never goes back to an earlier stage, so each change switches exactly once.

:func:`expression_stages` makes the stages of a track; :func:`switch_steps` the cost of every
junction between two candidate lists: 0 within a stage, ``wsw · (1 − p_{v_i,v_j})`` (Eq. 3.1–3.2) into
the next, forbidden otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL

ANY = "*"
"""The stage of a track without expression labels: any expression the database holds."""


@dataclass(frozen=True, eq=False)
class ExpressionStages:
    """The expressions a track's mouths pass through, and where each may be shown.

    ``names`` the expression of every stage in order; ``tagged`` ``(T,)`` the stage the tags give each
    output frame; ``lo``/``hi`` ``(T,)`` the lowest and highest stage a frame may show (its own, or the
    next or last one inside a window); ``windows`` ``[start, stop)`` frames of each change of stage,
    ``boundaries`` the frame where its tag changes.
    """

    names: tuple[str, ...]
    tagged: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    boundaries: tuple[int, ...] = ()
    windows: tuple[tuple[int, int], ...] = ()

    def __len__(self) -> int:
        return len(self.tagged)

    @property
    def labels(self) -> tuple[str, ...]:
        """The tagged expression of every frame."""
        return tuple(self.names[s] for s in self.tagged.tolist())

    def allowed(self, stage: int) -> np.ndarray:
        """``(T,)`` bool: the frames that may show ``stage``."""
        return (self.lo <= stage) & (self.hi >= stage)


def expression_stages(
    labels: Sequence[str] | None,
    count: int,
    words: Sequence[tuple[int, int]] = (),
    window: int = 0,
) -> ExpressionStages:
    """The stages of ``count`` output frames tagged ``labels`` (one per frame; None: any expression).

    ``words``: the ``[start, stop)`` frames of the spoken words, in order; ``window``: how many words
    either side of a change its switch may move (0: exactly where the tag changes). A change between
    two expressions other than neutral gets a neutral stage between them, which the frame before the
    change may show even without a window.
    """
    if window < 0:
        raise InputError(f"expression window {window}: give a number of words >= 0")
    if labels is None:
        zeros = np.zeros(count, np.int64)
        return ExpressionStages((ANY,), zeros, zeros, zeros.copy())
    lab = [str(x) for x in labels]
    if len(lab) != count:
        raise InputError(f"expression has {len(lab)} labels for {count} frames; give one per frame")
    if count == 0:
        raise InputError("no frames to give expressions to")
    names: list[str] = [lab[0]]
    tagged = np.zeros(count, np.int64)
    changes: list[tuple[int, int, int]] = []  # (frame, stage before, stage after)
    for t in range(1, count):
        if lab[t] != lab[t - 1]:
            before = len(names) - 1
            if lab[t] != NEUTRAL and lab[t - 1] != NEUTRAL:
                names.append(NEUTRAL)
            names.append(lab[t])
            changes.append((t, before, len(names) - 1))
        tagged[t] = len(names) - 1
    lo, hi = tagged.copy(), tagged.copy()
    windows = []
    for b, before, after in changes:
        a, c = _window(b, words, window, count)
        if after - before > 1:
            a = min(a, b - 1)
        hi[a:b] = np.maximum(hi[a:b], after)
        lo[b:c] = np.minimum(lo[b:c], before)
        windows.append((a, c))
    return ExpressionStages(tuple(names), tagged, lo, hi, tuple(c[0] for c in changes), tuple(windows))


def _window(boundary: int, words: Sequence[tuple[int, int]], window: int, count: int) -> tuple[int, int]:
    """``[start, stop)`` frames from the start of the ``window``-th word starting before ``boundary``
    to the end of the ``window``-th word starting at or after it (clipped to the track)."""
    if window == 0 or not words:
        return boundary, boundary
    before = [s for s, _ in words if s < boundary]
    after = [e for s, e in words if s >= boundary]
    a = before[-window] if len(before) >= window else 0
    c = after[window - 1] if len(after) >= window else count
    return max(0, min(a, boundary)), min(count, max(c, boundary))


def switch_steps(
    stage_prev: np.ndarray,
    stage_next: np.ndarray,
    viseme_prev: np.ndarray,
    viseme_next: np.ndarray,
    names: Sequence[str],
    ability: Mapping[tuple[str, str], np.ndarray],
    wsw: float,
    extra: np.ndarray | None = None,
) -> np.ndarray:
    """The switching cost of every junction ``(P, Q)`` from candidates of stages ``stage_prev`` (visemes
    ``viseme_prev``, 1–22) to ``stage_next``: 0 within a stage; into the next stage ``wsw · (1 −
    p_{v_i,v_j})``, ``p`` the switching ability of that pair of expressions (``ability[(from, to)]``
    22×22, Eq. 3.1–3.2; 0 where the database has none), plus ``extra`` there (the search's
    :attr:`~talkinghead.models.weights.Weights.wsc` times the junction's concatenation cost); ``inf``
    back to an earlier stage or past the next (each change switches once, through every stage)."""
    d = stage_next[None, :] - stage_prev[:, None]
    out = np.where(d == 0, 0.0, np.inf)
    out = np.where(d == 1, 0.0 if extra is None else extra, out)
    for s in np.unique(stage_prev[np.any(d == 1, axis=1)]).tolist():
        rows = stage_prev == s
        cols = stage_next == s + 1
        p = ability.get((names[s], names[s + 1]))
        block = (
            np.full((int(rows.sum()), int(cols.sum())), wsw)
            if p is None
            else wsw * (1.0 - p[viseme_prev[rows][:, None] - 1, viseme_next[cols][None, :] - 1])
        )
        out[np.ix_(rows, cols)] += block
    return out
