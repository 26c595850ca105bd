"""One-to-one matching of synthesized events to real ones, and its rates (thesis sec. 5.1,
Eq. 5.1–5.3).

* **Closure match rate** R_closures (Eq. 5.1): the thesis divides the number of closures of the
  animated sequence by the number of closures of the real one and calls the result a *match* rate
  that is 100 % when both "have identical mouth closures in terms of timing". We count, like for
  the turning points (Eq. 5.2), only the synthesized closures matched one-to-one to a real closure:
  ``R_closures = matched / real`` (:attr:`~talkinghead.evaluate.objective.ObjectiveScores.closure_match_rate`).
  The literal count ratio ``synth / real`` is reported too
  (:attr:`~talkinghead.evaluate.objective.ObjectiveScores.closure_count_ratio`, may exceed 1).
  A synthesized closure ``[s0, s1]`` may match a real closure ``[r0, r1]`` when the intervals overlap
  after widening the real one by the tolerance, and either one interval contains the other or the
  smaller of the onset and release offsets ``min(|s0 − r0|, |s1 − r1|)`` is within the tolerance
  (so a closure shifted by more than the tolerance never matches, whatever its length).
* **Bilabial closures**: the real closures with a p, b or m within the tolerance of them (the closures
  the thesis singles out: "the timing of mouth closures is very critical … p, b and m"), and their
  match rate :attr:`~talkinghead.evaluate.objective.ObjectiveScores.closure_match_rate_bilabial`; the
  other real closures (silence, rounded vowels, w, th …) are often single frames just under the
  threshold that text cannot predict.
* **R_TP / F_TP** (Eq. 5.2–5.3): a synthesized turning point is valid when it is matched one-to-one to
  a real turning point of the same kind (peak / trough) within the tolerance.
  ``R_TP = valid / real`` and ``F_TP = (missing + additional) / real`` with ``missing = real − valid``,
  ``additional = synth − valid``. This reproduces both worked examples of the thesis (Fig. 5.2:
  23 real, 20 valid, 3 missing, 2 additional → 87 % / 22 %; Fig. 5.4: 21 real, 15 valid, 6 missing →
  71 % / 29 %).

The tolerance is in whole frames (:func:`~talkinghead.evaluate.trajectories.tolerance_frames`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from talkinghead.errors import InputError
from talkinghead.evaluate.events import Closures, TurningPoints
from talkinghead.speech.timing import BILABIALS


@dataclass(frozen=True)
class EventMatch:
    """One-to-one matching of synthesized events (closures, turning points) to real ones.

    ``real`` and ``synth`` index the matched pairs; ``offset`` is synth − real in frames (positive:
    the synthesized event is late).
    """

    real: np.ndarray
    synth: np.ndarray
    offset: np.ndarray
    n_real: int
    n_synth: int

    @property
    def n_matched(self) -> int:
        """Number of matched (valid) pairs."""
        return int(self.real.size)

    @property
    def rate(self) -> float:
        """Matched / real (Eq. 5.1 for closures, R_TP of Eq. 5.2 for turning points); NaN without real events."""
        return self.n_matched / self.n_real if self.n_real else math.nan

    @property
    def false_rate(self) -> float:
        """(missing + additional) / real (F_TP, Eq. 5.3); NaN without real events."""
        return _false_rate(self.n_matched, self.n_real, self.n_synth)


def _false_rate(matched: int, n_real: int, n_synth: int) -> float:
    if not n_real:
        return math.nan
    return ((n_real - matched) + (n_synth - matched)) / n_real


def tp_rates(matched: int, n_real: int, n_synth: int) -> tuple[float, float]:
    """``(R_TP, F_TP)`` of Eq. 5.2–5.3 from counts of valid, real and synthesized turning points."""
    if not 0 <= matched <= min(n_real, n_synth):
        raise InputError(
            f"matched ({matched}) must be between 0 and min(real, synth) = {min(n_real, n_synth)}"
        )
    return (matched / n_real if n_real else math.nan), _false_rate(matched, n_real, n_synth)


def _assign(
    candidate: np.ndarray, cost: np.ndarray, offset: np.ndarray, n_real: int, n_synth: int
) -> EventMatch:
    """Maximum-cardinality one-to-one matching among ``candidate`` pairs, ties broken by least cost."""
    none = np.zeros(0, dtype=np.int64)
    if not candidate.any():
        return EventMatch(none, none, np.zeros(0), n_real, n_synth)
    big = min(candidate.shape) * float(cost[candidate].max()) + 1.0
    r, s = linear_sum_assignment(np.where(candidate, cost, big))
    ok = candidate[r, s]
    r, s = r[ok], s[ok]
    order = np.argsort(r)
    r, s = r[order], s[order]
    return EventMatch(r.astype(np.int64), s.astype(np.int64), offset[r, s], n_real, n_synth)


def match_closures(real: Closures, synth: Closures, tolerance: int) -> EventMatch:
    """Match synthesized closures to real ones (Eq. 5.1) within ``tolerance`` frames (see module doc)."""
    rs, re_ = real.start[:, None], real.end[:, None]
    ss, se = synth.start[None, :], synth.end[None, :]
    d_start, d_end = ss - rs, se - re_
    overlap = (ss <= re_ + tolerance) & (se >= rs - tolerance)
    contains = d_start * d_end <= 0
    shifted = np.minimum(np.abs(d_start), np.abs(d_end)) <= tolerance
    offset = synth.centre[None, :] - real.centre[:, None]
    return _assign(overlap & (contains | shifted), np.abs(offset), offset, len(real), len(synth))


def bilabial_closures(closures: Closures, phones: np.ndarray | None, tolerance: int) -> np.ndarray:
    """Which ``closures`` have a p, b or m label within ``tolerance`` frames of them (all False
    without phones)."""
    flags = np.zeros(len(closures), dtype=bool)
    if phones is None or not len(closures):
        return flags
    bil = np.isin(np.asarray(phones).astype(str), BILABIALS)
    near = np.concatenate(([0], np.cumsum(bil)))  # prefix sums: p/b/m labels in [a, b]
    lo = np.clip(closures.start - tolerance, 0, bil.size)
    hi = np.clip(closures.end + tolerance + 1, 0, bil.size)
    return near[hi] - near[lo] > 0


def match_turning_points(real: TurningPoints, synth: TurningPoints, tolerance: int) -> EventMatch:
    """Match synthesized turning points to real ones of the same kind within ``tolerance`` frames
    (valid turning points of Eq. 5.2)."""
    offset = (synth.index[None, :] - real.index[:, None]).astype(np.float64)
    candidate = (real.kind[:, None] == synth.kind[None, :]) & (np.abs(offset) <= tolerance)
    return _assign(candidate, np.abs(offset), offset, len(real), len(synth))
