"""A generic, vectorised Viterbi search over ``T`` frames × ``K_t`` candidates (sec. 2.2.2, Eq. 2.6–2.7).

The path cost is ``PC = a1 · C1 + a2 · C2 + a3 · C3`` (Eq. 2.7 with ``a = (wtc, wcc·wccf, wcc·wccg)``):
``C1`` sums the target costs of the chosen candidates, ``C2`` and ``C3`` the two transition terms
(visual and skip cost) of the chosen junctions. Transitions come per step from a callback (or from
precomputed blocks), so memory stays ``O(K²)`` however long the sequence is; only the ``(T, K)``
back-pointers are kept.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError

Transition = Callable[[int], tuple[np.ndarray, ...]]
"""``step(t) -> (c2, c3)`` or ``(c2, c3, c4)``: blocks ``(K_t, K_{t+1})`` of the transition terms from
frame ``t`` to ``t + 1``; ``c4`` (optional) is added as it is, unweighted, and ``inf`` there forbids
a junction (the expression stages of :mod:`talkinghead.synthesis.expressive`)."""


@dataclass(frozen=True, eq=False)
class ViterbiResult:
    """The best path and its cost terms.

    ``path`` ``(T,)`` candidate index per frame; ``target`` ``(T,)`` its target costs; ``c2_steps``,
    ``c3_steps`` ``(T−1,)`` the transition terms of its junctions; ``c1 c2 c3`` their sums (Eq. 2.7)
    and ``cost`` the weighted total ``PC`` (with the unweighted ``c4_steps`` of its junctions, zeros
    where the steps gave none).
    """

    path: np.ndarray
    target: np.ndarray
    c2_steps: np.ndarray
    c3_steps: np.ndarray
    c1: float
    c2: float
    c3: float
    cost: float
    c4_steps: np.ndarray | None = None


def viterbi(
    target: Sequence[np.ndarray] | np.ndarray,
    transition: Transition | tuple[np.ndarray, np.ndarray],
    factors: tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> ViterbiResult:
    """Minimum-cost path ``PC = a1·C1 + a2·C2 + a3·C3`` (Eq. 2.6–2.7) through a trellis.

    ``target``: per frame the target costs of its candidates (a ``(T, K)`` array or ``T`` arrays of
    lengths ``K_t ≥ 1``). ``transition``: a callback ``step(t) -> (c2, c3)`` with blocks
    ``(K_t, K_{t+1})``, or a pair of precomputed arrays ``(T−1, K, K)``. ``factors`` are
    ``(a1, a2, a3)``. Ties go to the lowest candidate index.
    """
    costs = [np.asarray(c, dtype=np.float64) for c in target]
    n = len(costs)
    if n == 0:
        raise InputError("viterbi: no frames to search")
    if any(c.ndim != 1 or c.size == 0 for c in costs):
        raise InputError("viterbi: every frame needs a 1-D array of at least one candidate cost")
    a1, a2, a3 = (float(x) for x in factors)
    step = _as_callback(transition, n)
    acc = a1 * costs[0]
    back: list[np.ndarray] = []
    kept2: list[np.ndarray] = []  # c2, c3 of each candidate's best incoming junction
    kept3: list[np.ndarray] = []
    kept4: list[np.ndarray] = []
    for t in range(n - 1):
        c2, c3, *more = step(t)
        shape = (costs[t].size, costs[t + 1].size)
        if c2.shape != shape or c3.shape != shape or any(c.shape != shape for c in more):
            raise InputError(
                f"viterbi: transition blocks at step {t} have shapes {[c.shape for c in (c2, c3, *more)]}; "
                f"expected {shape}"
            )
        total = np.multiply(c2, a2, dtype=np.float64)  # float64 whatever the blocks' dtype
        if a3:
            total += a3 * c3
        if more:
            total += more[0]
        total += acc[:, None]
        best = np.argmin(total, axis=0)
        cols = np.arange(total.shape[1])
        acc = total[best, cols] + a1 * costs[t + 1]
        back.append(best)
        kept2.append(c2[best, cols])
        kept3.append(c3[best, cols])
        kept4.append(more[0][best, cols] if more else np.zeros(len(cols)))
    path = np.empty(n, dtype=np.int64)
    path[-1] = int(np.argmin(acc))
    if not np.isfinite(acc[path[-1]]):
        raise InputError("viterbi: the transition blocks forbid every path; allow at least one junction per step")
    for t in range(n - 2, -1, -1):
        path[t] = back[t][path[t + 1]]
    chosen = np.array([costs[t][path[t]] for t in range(n)])
    c2s = np.array([kept2[t][path[t + 1]] for t in range(n - 1)], dtype=np.float64)
    c3s = np.array([kept3[t][path[t + 1]] for t in range(n - 1)], dtype=np.float64)
    c4s = np.array([kept4[t][path[t + 1]] for t in range(n - 1)], dtype=np.float64)
    c1, c2_sum, c3_sum = float(chosen.sum()), float(c2s.sum()), float(c3s.sum())
    return ViterbiResult(path, chosen, c2s, c3s, c1, c2_sum, c3_sum, float(acc[path[-1]]), c4s)


def _as_callback(transition: Transition | tuple[np.ndarray, np.ndarray], n: int) -> Transition:
    if callable(transition):
        return transition
    try:
        c2_all, c3_all = (np.asarray(x, dtype=np.float64) for x in transition)
    except (TypeError, ValueError):
        raise InputError("viterbi: transition must be a callback or a pair of (T−1, K, K) arrays") from None
    if c2_all.shape != c3_all.shape or c2_all.ndim != 3 or len(c2_all) != n - 1:
        raise InputError(
            f"viterbi: precomputed transitions must both be (T−1, K, K) with T−1 = {n - 1}, "
            f"got {c2_all.shape} and {c3_all.shape}"
        )
    return lambda t: (c2_all[t], c3_all[t])
