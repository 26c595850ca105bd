"""Unit-selection costs of the mouth synthesis (thesis sec. 2.2.2, Eq. 2.1–2.7).

* Target cost ``TC(i, u)`` (Eq. 2.1): the ``v``-weighted mean of the phone distances
  ``M(T_{i+t}, P_{u+t})`` (Eq. 2.2) over a context of ``±n`` frames, ``v_t = e^(β1 |t|)``.
  :func:`context_indices` precomputes every database frame's context phones ``(N, 2n+1)`` once;
  :func:`target_costs` scores all candidates of many output frames at once.
* Skip cost ``g_s`` (Eq. 2.5): 0 when the candidate is the next recorded frame of the same
  utterance, else ``w_i = e^(β3 i)`` growing with the jump, ``w_p`` across utterances.
* Visual cost ``f`` (Eq. 2.4): ``Σ_d k_d |U_1^d − U_2^d|`` over the feature vectors of
  :func:`talkinghead.vision.features.visual_features`.
* Concatenation cost ``CC = wccf · f + wccg · g_s`` (Eq. 2.3); path cost
  ``PC = wtc · C1 + wcc · wccf · C2 + wcc · wccg · C3`` (Eq. 2.6–2.7).

Arrays are numpy; functions are pure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.phones import PHONE_INDEX
from talkinghead.speech.timing import SILENCE
from talkinghead.vision.features import VisualWeights

SIL_INDEX = PHONE_INDEX[SILENCE]
"""Row of ``sil`` in ``M``: the padding of contexts beyond an utterance's ends."""
REFERENCE_FPS = 25.0
"""Frame rate at which the thesis' context length ``n = 5`` holds (``n = 10`` at 50 Hz)."""
REFERENCE_CONTEXT = 5


@dataclass(frozen=True)
class Weights:
    """Weights and parameters of the unit selection (Eq. 2.1–2.7).

    The thesis fixes ``β1 = −0.3`` and ``n = 5`` at 25 fps (Eq. 2.1), ``β3 = 0.6`` and ``p = 5``
    (Eq. 2.5). It gives **no numbers** for ``wtc``, ``wcc``, ``wccf`` and ``wccg`` (they are found by
    Pareto optimisation, sec. 2.3.2) nor for the number of candidates. The defaults here were chosen
    on the GRID s1 dev set (``benchmarks/unit_selection.py``, 300 train utterances as database) for
    the scale of our costs: ``M`` is about 0.18 on average, ``f`` about 0.5 between unrelated frames
    and ``g_s`` up to ``e^(0.6·5) ≈ 20``, so the skip cost gets a small weight: ``wccg`` 0.01–0.05
    all gave r_h ≈ 0.86–0.88; 0 halves the segment length (≈ 2.3 frames); ``wtc = wcc = wccf = 1``.
    ``K = 40``: 20 loses sync, 100–200 are slower and no better. ``candidates`` (``K``) is how many
    candidates with the smallest target cost are kept per frame before the Viterbi search;
    ``successors`` (not in the thesis; 0 turns it off) adds up to that many more: the next recorded
    frames of the previous output frame's candidates, when they are valid frames of the right viseme
    (best target cost first). Without them, ties in the target cost (long silences, where thousands
    of frames have ``TC = 0``) make the pruned lists of neighbouring frames unrelated, and segments
    break for no reason.

    ``context`` is ``n``; ``None`` scales the thesis' value with the frame rate
    (:meth:`context_length`: 5 at 25 fps, 10 at 50 fps).
    """

    wtc: float = 1.0
    wcc: float = 1.0
    wccf: float = 1.0
    wccg: float = 0.02
    beta1: float = -0.3
    beta3: float = 0.6
    skip_p: int = 5
    context: int | None = None
    candidates: int = 40
    successors: int = 40
    visual: VisualWeights = field(default_factory=VisualWeights)
    """``k_d`` of the visual cost; used when an index is built (it fixes the feature matrix)."""
    wat: float = 0.3
    """Weight of the audio target (not in the thesis): when recorded speech drives the selection and
    the database has an audio lip model (:mod:`talkinghead.speech.lipmodel`), ``wat · ½ Σ_k |ĥ_t^k −
    h_u^k| / (0.1 · mouth width)`` over the outer and inner lip height is added to the target cost,
    ``ĥ_t`` the heights heard in the recording, ``h_u`` the candidate's
    (:func:`~talkinghead.synthesis.mouth.audio_target`). 0 turns it off. Chosen with
    :attr:`heard_concatenation` on the 300 sentences of the GRID s1 train database, each held out
    (lip model of networks; ``wat`` / ``heard_concatenation`` 0.2 / 1, 0.2 / 0.5, 0.3 / 0.7: closure
    match 0.899 / 0.902 / 0.899, R_TP 0.838 / 0.844 / 0.852, F_TP 0.332 / 0.322 / 0.310, r_h 0.915 /
    0.918 / 0.918)."""
    heard_concatenation: float = 0.7
    """Factor of ``wcc`` in the path cost (Eq. 2.7) when the audio target of transcribed speech is in
    the target cost (not in the thesis): following the heard lips needs shorter segments than the
    phones alone. Text, which has no audio target, keeps the full ``wcc`` (with 0.7, GRID dev selected
    from the phones alone lost closures: 0.925 → 0.886, at p/b/m 0.983 → 0.937), and so does speech
    whose phones were recognised (:meth:`concatenation_factor`; GRID dev without transcripts, 1 / 0.7:
    closure match 0.814 / 0.805, at p/b/m 0.911 / 0.875, r_h 0.907 / 0.905)."""
    wat_recognised: float = 0.5
    """``wat`` for speech whose phones were recognised (no transcript), with the sound-only lip model:
    the phones are less reliable, the sound counts more. Chosen on GRID s1 dev driven by recognised
    phones (0 / 0.2 / 0.5 / 1.2: r_h 0.746 / 0.861 / 0.874 / 0.874, closure match 0.716 / 0.759 /
    0.760 / 0.726)."""

    wbc: float = 1.0
    """Weight of the bilabial closure (not in the thesis): added to the target cost of a candidate whose
    lips are apart (inner lip height at or above the closure threshold) for an output frame that
    must show them closed: a p, b or m frame other than the release, the last frame of a bilabial
    held over two or more frames (:func:`~talkinghead.synthesis.mouth.bilabial_holds`). "The timing of
    mouth closures is very critical … p, b and m" (sec. 2.3.2), and the target cost of Eq. 2.1 sees
    phone labels only: a p/b/m frame of the database may show the lips opening for the next sound.
    With 1 the closed frames win whenever the database has some of that context; 0 turns it off.
    HDTF Obama (3 clips, each held out in turn, recognised phones, ``benchmarks/evaluate_grid.py
    --others``): p/b/m closures matched 0.31 → 0.73, all closures 0.18 → 0.31, r_h 0.600 → 0.608,
    but r_pca 0.264 → 0.216 (0.5 / 3: p/b/m 0.67 / 0.75). GRID s1, whose p/b/m frames are nearly all
    closed, hardly changes: dev the same closures, R_TP and F_TP; without transcripts closure match
    0.814 → 0.826 (p/b/m 0.911 → 0.964), F_TP 0.447 → 0.458; the 300 train sentences, each held out,
    closure match 0.899 → 0.901, F_TP 0.310 → 0.308, r_h 0.918 → 0.918."""

    wlc: float = 10.0
    """Weight of the lighting match (not in the thesis): a candidate from a recording lit otherwise
    than the background it is pasted on costs ``wlc · max(0, d − 0.06)`` more, ``d`` the difference of
    their shading layouts (:func:`~talkinghead.synthesis.composite.lighting_costs`): a gain can match
    the overall light of a mouth, not a side light's highlights and shadows. Recordings of one session
    differ by less than 0.06, so it changes nothing there; HDTF's Obama sessions differ by 0.15 (1 = the
    bilabial closure's weight). Takes effect when an index is built for a background; 0 turns it off."""

    def __post_init__(self) -> None:
        for name in ("wtc", "wcc", "wccf", "wccg", "wat", "wat_recognised", "heard_concatenation", "wbc", "wlc"):
            value = getattr(self, name)
            if not _real(value) or not 0.0 <= value <= 1e6:
                raise InputError(f"unit-selection weight {name}={value!r}: give a number in [0, 1e6]")
        if self.wtc == 0 and (self.wcc == 0 or self.wccf + self.wccg == 0):
            raise InputError("unit-selection weights are all zero: give wtc > 0 or wcc > 0")
        if not _real(self.beta1) or not -10.0 <= self.beta1 <= 0.0:
            raise InputError(
                f"beta1={self.beta1!r}: give a number in [-10, 0] (context weights must not grow)"
            )
        if not _real(self.beta3) or not 0.0 < self.beta3 <= 10.0:
            raise InputError(f"beta3={self.beta3!r}: give a number in (0, 10] (longer skips cost more)")
        if not _integer(self.skip_p) or not 1 <= self.skip_p <= 100:
            raise InputError(f"skip_p={self.skip_p!r}: give an integer in [1, 100]")
        if self.context is not None and (not _integer(self.context) or not 0 <= self.context <= 100):
            raise InputError(f"context={self.context!r}: give an integer in [0, 100] or null (from fps)")
        if not _integer(self.candidates) or not 1 <= self.candidates <= 100_000:
            raise InputError(f"candidates={self.candidates!r}: give an integer in [1, 100000]")
        if not _integer(self.successors) or not 0 <= self.successors <= 100_000:
            raise InputError(f"successors={self.successors!r}: give an integer in [0, 100000]")
        if not isinstance(self.visual, VisualWeights):
            raise InputError(f"visual weights must be VisualWeights, got {type(self.visual).__name__}")

    def context_length(self, fps: float) -> int:
        """``n`` of Eq. 2.1: :attr:`context`, or ``round(5 · fps / 25)`` (thesis: 5 at 25 Hz, 10 at 50 Hz)."""
        if self.context is not None:
            return int(self.context)
        if not _real(fps) or fps <= 0:
            raise InputError(f"fps={fps!r}: give a positive frame rate")
        return max(1, round(REFERENCE_CONTEXT * fps / REFERENCE_FPS))

    def context_weights(self, n: int) -> np.ndarray:
        """``v_t = e^(β1 |t|)``, ``t = −n … n`` (Eq. 2.1), shape ``(2n+1,)``."""
        return np.exp(self.beta1 * np.abs(np.arange(-n, n + 1, dtype=np.float64)))

    def skip_table(self) -> np.ndarray:
        """``g_s`` by jump ``min(|Δf|, p)`` within an utterance (Eq. 2.5): ``[w_1, w_1, w_2, …, w_p]``.

        Index 0 (the same frame again) costs ``w_1``; index 1 is a *backward* step of one frame, also
        ``w_1`` (a forward step costs 0 and is handled by :func:`skip_costs`); ``i ≥ 2`` costs ``w_i``.
        """
        w = np.exp(self.beta3 * np.arange(1, self.skip_p + 1, dtype=np.float64))
        return np.concatenate([[w[0]], w])

    def candidate_key(self, fps: float) -> tuple[int, float, int, int, float, float, float]:
        """What the candidate lists of a phone track depend on: ``(n, β1, K, successors, wat,
        wat_recognised, wbc)``."""
        return (
            self.context_length(fps),
            float(self.beta1),
            int(self.candidates),
            int(self.successors),
            float(self.wat),
            float(self.wat_recognised),
            float(self.wbc),
        )

    def audio_weight(self, recognised: bool) -> float:
        """The audio target's weight: :attr:`wat_recognised` for recognised phones, else :attr:`wat`."""
        return self.wat_recognised if recognised else self.wat

    @property
    def terms(self) -> tuple[float, float, float]:
        """Factors of C1, C2, C3 in the path cost (Eq. 2.7): ``(wtc, wcc·wccf, wcc·wccg)``."""
        return self.path_terms()

    def path_terms(self, concatenation: float = 1.0) -> tuple[float, float, float]:
        """:attr:`terms` with ``wcc`` times ``concatenation`` (a feature target's factor)."""
        wcc = self.wcc * concatenation
        return (self.wtc, wcc * self.wccf, wcc * self.wccg)

    def concatenation_factor(self, recognised: bool) -> float:
        """The factor of ``wcc`` while the audio target follows the heard lips: :attr:`heard_concatenation`
        for transcribed speech, 1 for recognised phones (their selection leans on the sound already,
        through :attr:`wat_recognised`; a weaker concatenation cost lost p/b/m closures there)."""
        return 1.0 if recognised else self.heard_concatenation

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "visual"}
        out["visual"] = {f.name: getattr(self.visual, f.name) for f in fields(self.visual)}
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> Weights:
        """Weights from a mapping (unknown keys are errors); ``visual`` may be a mapping of
        :class:`VisualWeights` fields."""
        _check_fields(data, Weights, "unit-selection weights")
        kw = dict(data)
        if "visual" in kw and not isinstance(kw["visual"], VisualWeights):
            kw["visual"] = _visual_weights(kw["visual"])
        return Weights(**kw)

    @staticmethod
    def from_meta(meta: Mapping[str, Any]) -> Weights:
        """The weights stored in a speaker's ``speaker.json`` (``meta["weights"]``), defaults otherwise.

        Accepted layouts: ``{"unit_selection": {...}, "visual": {...}}`` or the fields of
        :class:`Weights` directly in ``weights``; other keys of ``weights`` (other stages' settings)
        are ignored.
        """
        stored = meta.get("weights") or {}
        if not isinstance(stored, Mapping):
            raise InputError(f"speaker.json weights must be an object, got {type(stored).__name__}")
        known = {f.name for f in fields(Weights)}
        data = {k: v for k, v in stored.items() if k in known}
        us = stored.get("unit_selection")
        if us is not None:
            if not isinstance(us, Mapping):
                raise InputError("speaker.json weights.unit_selection must be an object")
            data.update(us)
        return Weights.from_dict(data)


def _real(x: Any) -> bool:
    return (
        isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool) and math.isfinite(x)
    )


def _integer(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _check_fields(data: Any, cls: type, what: str) -> None:
    """``data`` must be a mapping whose keys are fields of the dataclass ``cls``."""
    if not isinstance(data, Mapping):
        raise InputError(f"{what} must be an object, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"unknown {what} {unknown}; known: {', '.join(sorted(known))}")


def _visual_weights(data: Any) -> VisualWeights:
    _check_fields(data, VisualWeights, "visual weights")
    for k, v in data.items():
        ok = _integer(v) and v >= 1 if k == "n_pca" else _real(v) and v >= 0
        if not ok:
            raise InputError(f"visual weight {k}={v!r}: give a non-negative number (n_pca: an integer ≥ 1)")
    return VisualWeights(**data)


# --------------------------------------------------------------------------------------------------
# target cost (Eq. 2.1)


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


# --------------------------------------------------------------------------------------------------
# concatenation cost (Eq. 2.3–2.5)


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

    Same as :func:`talkinghead.vision.features.visual_cost` on broadcast rows.
    """
    a = np.asarray(u_prev)
    b = np.asarray(u_next)
    return np.abs(a[:, None, :] - b[None, :, :]) @ np.asarray(kd, dtype=a.dtype)


def concatenation_costs(visual: np.ndarray, skip: np.ndarray, weights: Weights) -> np.ndarray:
    """``CC = wccf · f + wccg · g_s`` (Eq. 2.3)."""
    return weights.wccf * np.asarray(visual) + weights.wccg * np.asarray(skip)
