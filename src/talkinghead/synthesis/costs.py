"""Unit-selection costs of the mouth synthesis (thesis sec. 2.2.2, Eq. 2.1–2.7).

* Target cost ``TC(i, u)`` (Eq. 2.1): the ``v``-weighted mean of the phone distances
  ``M(T_{i+t}, P_{u+t})`` (Eq. 2.2) over a context of ``±n`` frames, ``v_t = e^(β1 |t|)``.
  :func:`context_indices` precomputes every database frame's context phones ``(N, 2n+1)`` once;
  :func:`target_costs` scores all candidates of many output frames at once.
* Skip cost ``g_s`` (Eq. 2.5): 0 when the candidate is the next recorded frame of the same
  utterance, else ``w_i = e^(β3 i)`` growing with the jump, ``w_p`` across utterances.
* Visual cost ``f`` (Eq. 2.4): ``Σ_d k_d |U_1^d − U_2^d|`` over the feature vectors of
  :func:`talkinghead.models.visual.visual_features`.
* Concatenation cost ``CC = wccf · f + wccg · g_s`` (Eq. 2.3); path cost
  ``PC = wtc · C1 + wcc · wccf · C2 + wcc · wccg · C3`` (Eq. 2.6–2.7).

Arrays are numpy; functions are pure.
"""

from __future__ import annotations

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.weights import Weights
from talkinghead.speech.phones import PHONE_INDEX
from talkinghead.speech.timing import SILENCE

SIL_INDEX = PHONE_INDEX[SILENCE]
"""Row of ``sil`` in ``M``: the padding of contexts beyond an utterance's ends."""


def context_indices(phones: np.ndarray, utterance: np.ndarray, n: int) -> np.ndarray:
    """Phone indices of every frame's context ``P_{u−n} … P_{u+n}`` (Eq. 2.1), shape ``(N, 2n+1)``.

    ``phones`` ``(N,)`` are rows of ``M`` (``PHONE_INDEX``), ``utterance`` ``(N,)`` any labels; rows of
    one utterance must be contiguous and in frame order. Beyond an utterance's ends the context is
    ``sil``. Works equally for an output phone track (one utterance).
    """
    ph = np.asarray(phones, dtype=np.int16)
    utt = np.asarray(utterance)
    if ph.ndim != 1 or utt.shape != ph.shape:
        raise InputError(f"context_indices: phones {ph.shape} and utterance {utt.shape} must be (N,)")
    if n < 0:
        raise InputError(f"context length n={n}: must be ≥ 0")
    count = len(ph)
    padded = np.concatenate([np.full(n, SIL_INDEX, np.int16), ph, np.full(n, SIL_INDEX, np.int16)])
    new = np.ones(count, dtype=bool)
    if count > 1:
        new[1:] = utt[1:] != utt[:-1]
    start = np.maximum.accumulate(np.where(new, np.arange(count), 0))  # first row of each row's utterance
    stop = np.empty(count, dtype=np.int64)  # one past its last row
    ends = np.flatnonzero(np.r_[new[1:], True]) + 1
    stop[:] = np.repeat(ends, np.diff(np.r_[0, ends]))
    out = np.empty((count, 2 * n + 1), dtype=np.int16)
    rows = np.arange(count)
    for j, t in enumerate(range(-n, n + 1)):
        src = rows + t
        inside = (src >= start) & (src < stop)
        out[:, j] = np.where(inside, padded[src + n], SIL_INDEX)
    return out


def pair_target_costs(
    target_context: np.ndarray, candidate_context: np.ndarray, matrix: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """``TC`` (Eq. 2.1) of one output frame's context ``(2n+1,)`` against candidates ``(C, 2n+1)``, ``(C,)``."""
    m = np.asarray(matrix)
    w = np.asarray(v, dtype=np.float64) / float(np.sum(v))
    return m[np.asarray(target_context)[None, :], np.asarray(candidate_context)] @ w


def target_costs(
    target_context: np.ndarray, candidate_context: np.ndarray, matrix: np.ndarray, v: np.ndarray
) -> np.ndarray:
    """``TC(i, u) = Σ_t v_t M(T_{i+t}, P_{u+t}) / Σ_t v_t`` (Eq. 2.1) for all pairs, shape ``(Q, C)``.

    ``target_context`` ``(Q, 2n+1)`` phone indices of ``Q`` output frames' contexts,
    ``candidate_context`` ``(C, 2n+1)`` those of ``C`` candidate frames, ``matrix`` ``M`` (Eq. 2.2),
    ``v`` ``(2n+1,)`` context weights (:meth:`Weights.context_weights`).
    """
    tq = np.asarray(target_context)
    cc = np.asarray(candidate_context)
    m = np.asarray(matrix)
    w = np.asarray(v, dtype=np.float64) / float(np.sum(v))
    out = np.zeros((len(tq), len(cc)), dtype=np.float64)
    for j in range(tq.shape[1]):  # 2n+1 gathers of (Q, C)
        out += w[j] * m[tq[:, j][:, None], cc[:, j][None, :]]
    return out


def skip_costs(
    utt_prev: np.ndarray,
    frame_prev: np.ndarray,
    utt_next: np.ndarray,
    frame_next: np.ndarray,
    table: np.ndarray,
) -> np.ndarray:
    """``g_s(u_1, u_2)`` (Eq. 2.5) for all pairs of previous (``u_2``) × next (``u_1``) candidates.

    ``utt_*`` are integer utterance codes, ``frame_*`` frame numbers in the recording; ``table`` is
    :meth:`Weights.skip_table`. 0 when ``u_1`` is the frame right after ``u_2`` in the same
    utterance; ``w_p`` (the last entry of ``table``) across utterances. Shape ``(P, Q)``.
    """
    d = np.asarray(frame_next, dtype=np.int64)[None, :] - np.asarray(frame_prev, dtype=np.int64)[:, None]
    same = np.asarray(utt_prev)[:, None] == np.asarray(utt_next)[None, :]
    p = len(table) - 1
    g = np.asarray(table)[np.minimum(np.abs(d), p)]
    g[~same] = table[p]
    g[same & (d == 1)] = 0.0
    return g


def visual_costs(u_prev: np.ndarray, u_next: np.ndarray, kd: np.ndarray) -> np.ndarray:
    """``f(U_1, U_2) = Σ_d k_d |U_1^d − U_2^d|`` (Eq. 2.4) for all pairs, shape ``(P, Q)``.

    Same as :func:`talkinghead.models.visual.visual_cost` on broadcast rows.
    """
    a = np.asarray(u_prev)
    b = np.asarray(u_next)
    return np.abs(a[:, None, :] - b[None, :, :]) @ np.asarray(kd, dtype=a.dtype)


def concatenation_costs(visual: np.ndarray, skip: np.ndarray, weights: Weights) -> np.ndarray:
    """``CC = wccf · f + wccg · g_s`` (Eq. 2.3)."""
    return weights.wccf * np.asarray(visual) + weights.wccg * np.asarray(skip)
