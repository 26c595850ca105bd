"""Mouth unit selection (thesis sec. 2.2.2, Fig. 2.7; expressions sec. 3.3).

For every output frame (one SAPI phone each, the phone track at the video frame rate) the candidates
are the valid database frames of the phone's viseme (Table 2.1) — of the requested expression when
one is given. They are ranked by the target cost (Eq. 2.1) and the ``K`` best kept; a Viterbi search
(:func:`talkinghead.synthesis.viterbi.viterbi`) then minimises the path cost (Eq. 2.6–2.7) with the
concatenation cost (Eq. 2.3) of the visual cost (Eq. 2.4) and the skip cost (Eq. 2.5).

Not in the thesis, the target cost has two more terms: the audio target of recorded speech
(:class:`FeatureTarget`, :func:`audio_target`) and the bilabial closure (:attr:`Weights.wbc`,
:func:`bilabial_holds`): a p, b or m frame that must show closed lips costs more with a candidate
whose lips are apart.

Between a frame and the next recorded frame of the same utterance the concatenation cost is 0
(``g_s = 0`` by Eq. 2.5, and ``f`` is taken as 0 too: the transition is the recording itself, "there
are no concatenation costs in the mouth image segment", sec. 2.3.2); elsewhere ``f`` is Eq. 2.4.

:class:`SelectionIndex` holds everything per speaker that selection needs (context phones, feature
matrix, candidate rows per viseme), built once with :meth:`SelectionIndex.from_speaker` or from plain
arrays with :meth:`SelectionIndex.from_arrays`; :func:`select_mouths` and :func:`select_for_timing`
then select per utterance.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.speech.phones import PHONE_INDEX, PHONE_VISEME, SAPI_PHONES, VISEME_PHONES, closest_viseme
from talkinghead.speech.timing import BILABIALS, Timing
from talkinghead.synthesis.composite import lighting_costs
from talkinghead.synthesis.costs import (
    Weights,
    context_indices,
    pair_target_costs,
    skip_costs,
    target_costs,
    visual_costs,
)
from talkinghead.synthesis.viterbi import viterbi
from talkinghead.vision.features import CLOSURE_THRESHOLD, visual_features

log = logging.getLogger(__name__)

_PHONE_VISEME_ARR = np.array([PHONE_VISEME[p] for p in SAPI_PHONES], dtype=np.int8)
_BILABIAL_ARR = np.isin(np.array(SAPI_PHONES), BILABIALS)


@dataclass(frozen=True, eq=False)
class SelectionIndex:
    """Per-speaker precomputation of the unit selection (one row per database frame, ``N`` rows).

    ``phone`` ``(N,)`` rows of ``M``; ``utterance`` ``(N,)`` integer codes (names in
    ``utterance_names``); ``frame`` ``(N,)`` frame numbers in the recordings; ``valid`` ``(N,)``;
    ``expression`` ``(N,)`` codes into ``expression_names``; ``context`` ``(N, 2n+1)`` context phone
    indices (Eq. 2.1, ``sil`` beyond the utterance ends); ``features`` ``(N, D)`` visual feature
    vectors ``U`` with weights ``kd`` ``(D,)`` (Eq. 2.4); ``matrix`` ``M`` (43×43, Eq. 2.2);
    ``candidates[v]`` the valid rows of viseme ``v`` (1–22; missing when the database has none);
    ``weights`` the speaker's default :class:`Weights`; ``lips_apart`` ``(N,)`` whether a row's inner
    lips are apart (at or above the closure threshold; all false when not known), for the bilabial
    closure (:attr:`Weights.wbc`).
    """

    fps: float
    n: int
    phone: np.ndarray
    utterance: np.ndarray
    utterance_names: tuple[str, ...]
    frame: np.ndarray
    valid: np.ndarray
    expression: np.ndarray
    expression_names: tuple[str, ...]
    context: np.ndarray
    features: np.ndarray
    kd: np.ndarray
    matrix: np.ndarray
    candidates: dict[int, np.ndarray]
    weights: Weights
    lips_apart: np.ndarray
    row_cost: np.ndarray | None = None
    """``(N,)`` a cost added to the target cost of every row (the lighting match), or ``None``."""

    def __len__(self) -> int:
        return len(self.phone)

    @staticmethod
    def from_arrays(
        phones: Sequence[str] | np.ndarray,
        utterance: Sequence[str] | np.ndarray,
        frame: Sequence[int] | np.ndarray,
        features: np.ndarray,
        kd: np.ndarray,
        matrix: np.ndarray,
        fps: float,
        *,
        valid: np.ndarray | None = None,
        expression: Sequence[str] | np.ndarray | None = None,
        weights: Weights | None = None,
        lips_apart: np.ndarray | None = None,
    ) -> SelectionIndex:
        """An index from per-frame arrays (rows of one utterance contiguous, in frame order).

        ``phones`` SAPI labels (or ``M`` row indices), ``features`` ``(N, D)``, ``kd`` ``(D,)``,
        ``matrix`` the 43×43 ``M`` in ``SAPI_PHONES`` order. ``expression`` defaults to ``"neutral"``,
        ``lips_apart`` to all false (no bilabial closure cost).
        """
        w = weights or Weights()
        ph = _phone_indices(phones, "database phones")
        count = len(ph)
        utt_labels = np.asarray(utterance).astype(str)
        fr = np.asarray(frame, dtype=np.int32)
        feats = np.ascontiguousarray(features, dtype=np.float32)
        kd_arr = np.asarray(kd, dtype=np.float32)
        m = np.asarray(matrix, dtype=np.float64)
        ok = np.ones(count, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
        expr = np.full(count, "neutral") if expression is None else np.asarray(expression).astype(str)
        apart = np.zeros(count, dtype=bool) if lips_apart is None else np.asarray(lips_apart, dtype=bool)
        if not (len(utt_labels) == len(fr) == len(feats) == len(ok) == len(expr) == len(apart) == count):
            raise InputError(
                f"SelectionIndex: per-frame arrays differ in length: phones {count}, utterance "
                f"{len(utt_labels)}, frame {len(fr)}, features {len(feats)}, valid {len(ok)}, "
                f"expression {len(expr)}, lips_apart {len(apart)}"
            )
        if feats.ndim != 2 or kd_arr.shape != (feats.shape[1],):
            raise InputError(f"SelectionIndex: features {feats.shape} and weights kd {kd_arr.shape} disagree")
        if m.shape != (len(SAPI_PHONES), len(SAPI_PHONES)):
            raise InputError(
                f"SelectionIndex: M must be {len(SAPI_PHONES)}×{len(SAPI_PHONES)}, got {m.shape}"
            )
        if not np.all(np.isfinite(feats)):
            raise InputError("SelectionIndex: the feature matrix holds NaN or infinite values")
        names, codes = np.unique(utt_labels, return_inverse=True)
        enames, ecodes = np.unique(expr, return_inverse=True)
        n = w.context_length(fps)
        visemes = _PHONE_VISEME_ARR[ph]
        cands = {int(v): np.flatnonzero(ok & (visemes == v)) for v in range(1, len(VISEME_PHONES) + 1)}
        return SelectionIndex(
            fps=float(fps),
            n=n,
            phone=ph,
            utterance=codes.astype(np.int32),
            utterance_names=tuple(str(x) for x in names),
            frame=fr,
            valid=ok,
            expression=ecodes.astype(np.int16),
            expression_names=tuple(str(x) for x in enames),
            context=context_indices(ph, codes, n),
            features=feats,
            kd=kd_arr,
            matrix=m,
            candidates={v: r for v, r in cands.items() if r.size},
            weights=w,
            lips_apart=apart,
        )

    @staticmethod
    def from_speaker(
        speaker: Speaker, weights: Weights | None = None, *, background: str | None = None
    ) -> SelectionIndex:
        """The index of an opened speaker database; ``weights`` default to its ``speaker.json``'s.

        Candidates are its valid frames, less the frames of p/b/m segments in which the lips never
        close (:func:`unclosed_bilabials`). ``background``: the utterance whose recording the mouths
        will be pasted onto; rows of recordings lit otherwise then cost more
        (:func:`~talkinghead.synthesis.composite.lighting_costs`, :attr:`Weights.wlc`)."""
        w = weights or Weights.from_meta(speaker.meta)
        f = speaker.frames
        vf = visual_features(f.pca, speaker.pca().eigenvalues, f.geometry, f.visibility, w.visual)
        closed = f.inner_height < CLOSURE_THRESHOLD * speaker.view_mouth_width
        usable = f.valid & ~unclosed_bilabials(f.phone, f.utterance, f.valid & closed, f.phone_seg)
        return SelectionIndex.from_arrays(
            f.phone,
            f.utterance,
            f.frame,
            vf.matrix,
            vf.weights,
            speaker.phone_distance().matrix,
            speaker.fps,
            valid=usable,
            expression=f.expression,
            weights=w,
            lips_apart=~closed,
        ).with_row_cost(None if background is None else lighting_costs(speaker, background, w.wlc))

    def with_row_cost(self, cost: np.ndarray | None) -> SelectionIndex:
        """The same index with ``cost`` ``(N,)`` (finite, ≥ 0) added to every row's target cost."""
        if cost is None:
            return self if self.row_cost is None else dataclasses.replace(self, row_cost=None)
        c = np.asarray(cost, dtype=np.float64)
        if c.shape != (len(self),) or not np.isfinite(c).all() or (c < 0).any():
            raise InputError(f"row cost: expected {len(self)} finite costs >= 0, got shape {c.shape}")
        return dataclasses.replace(self, row_cost=c if c.any() else None)

    def with_context(self, n: int) -> SelectionIndex:
        """The same index with context length ``n`` (recomputes the ``(N, 2n+1)`` contexts)."""
        if n == self.n:
            return self
        return dataclasses.replace(self, n=n, context=context_indices(self.phone, self.utterance, n))


def unclosed_bilabials(
    phones: np.ndarray, utterance: np.ndarray, closed: np.ndarray, segment: np.ndarray | None = None
) -> np.ndarray:
    """Frames of p/b/m segments none of whose frames is ``closed``. A segment is one phone of an
    utterance's timing: ``segment`` its index there (``frames.phone_seg``), so that "bob bought"
    has two b's; without it, runs of one label in one utterance.

    A bilabial is made by closing the lips; a segment that never shows them closed is a timing or
    tracking error (on GRID s1 train 11 of 414, e.g. a phrase-initial b over a breath with the mouth
    open), and selected for a p/b/m it would show an open mouth. They are left out of the candidates,
    unless every bilabial segment of the database is like that (then the measurement is at fault, not
    a few segments, and nothing is left out).
    """
    ph = np.asarray(phones).astype(str)
    utt = np.asarray(utterance)
    ok = np.asarray(closed, dtype=bool)
    if ph.size == 0:
        return np.zeros(0, dtype=bool)
    new = (ph[1:] != ph[:-1]) | (utt[1:] != utt[:-1])
    if segment is not None:
        new |= np.asarray(segment)[1:] != np.asarray(segment)[:-1]
    seg = np.cumsum(np.r_[True, new]) - 1
    seg_closed = np.zeros(int(seg[-1]) + 1, dtype=bool)
    np.logical_or.at(seg_closed, seg, ok)
    bilabial = np.isin(ph, BILABIALS)
    out = bilabial & ~seg_closed[seg]
    return out if (bilabial & ~out).any() else np.zeros_like(out)


def bilabial_holds(phone_track: Sequence[str] | np.ndarray) -> np.ndarray:
    """``(T,)`` bool: the output frames of ``phone_track`` (SAPI labels or phone indices) that must show
    the lips closed: every p, b or m frame but the release, the last frame of a run of two or more
    bilabial frames (where the lips part for the next sound). A bilabial of one frame is held: at 25
    fps it is the only frame that can show the closure. See :attr:`Weights.wbc`."""
    track = _phone_indices(phone_track, "phone track")
    bilabial = _BILABIAL_ARR[track]
    after = np.r_[bilabial[1:], False]
    before = np.r_[False, bilabial[:-1]]
    return bilabial & (after | ~before)


@dataclass(frozen=True, eq=False)
class Selection:
    """The selected mouth sequence of ``T`` output frames.

    ``rows`` ``(T,)`` database rows; ``target_cost`` ``(T,)`` their TC (Eq. 2.1); per junction
    ``(T−1,)``: ``visual`` ``f`` (Eq. 2.4, 0 inside a recorded segment), ``skip`` ``g_s`` (Eq. 2.5),
    ``concatenation`` ``CC`` (Eq. 2.3). ``c1 c2 c3`` and ``cost`` as Eq. 2.7. ``segments`` ``(L, 2)``
    ``[start, stop)`` output frames of each run of consecutive recorded frames. ``fallbacks``: the
    ``(wanted, used)`` visemes substituted because the database had no candidate.
    """

    rows: np.ndarray
    target_cost: np.ndarray
    visual: np.ndarray
    skip: np.ndarray
    concatenation: np.ndarray
    c1: float
    c2: float
    c3: float
    cost: float
    segments: np.ndarray
    weights: Weights
    fallbacks: tuple[tuple[int, int], ...] = ()

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def segment_lengths(self) -> np.ndarray:
        return self.segments[:, 1] - self.segments[:, 0]

    @property
    def mean_segment_length(self) -> float:
        """``SL_avg = (1/L) Σ_l SL_l`` (Eq. 2.13)."""
        return float(np.mean(self.segment_lengths))


@dataclass(frozen=True, eq=False)
class FeatureTarget:
    """A target in feature space, added to the target cost (not in the thesis).

    ``database`` ``(N, D)`` one feature vector per database row, ``target`` ``(T, D)`` the wanted
    vector of every output frame, ``weight`` the factor of their mean absolute difference
    ``w · (1/D) Σ_d |target_t^d − database_u^d|``, added to ``TC(t, u)`` (Eq. 2.1) before the
    candidates are pruned. With the real trajectories of a recording as the target it gives the
    oracle bound of an evaluation: how close any selection from the same viseme classes can come.
    ``concatenation`` multiplies ``wcc`` in the search of a selection with this target
    (:attr:`Weights.heard_concatenation` for the heard lips of transcribed speech).
    """

    database: np.ndarray
    target: np.ndarray
    weight: float
    concatenation: float = 1.0

    def __post_init__(self) -> None:
        db = np.asarray(self.database, dtype=np.float64)
        tg = np.asarray(self.target, dtype=np.float64)
        if db.ndim != 2 or tg.ndim != 2 or db.shape[1] != tg.shape[1]:
            raise InputError(
                f"FeatureTarget: database {db.shape} and target {tg.shape} must be (N, D) and (T, D)"
            )
        if not (np.isfinite(db).all() and np.isfinite(tg).all()):
            raise InputError("FeatureTarget: features must be finite (fill invalid frames first)")
        if not np.isfinite(self.weight) or self.weight < 0:
            raise InputError(f"FeatureTarget: weight={self.weight!r}: give a number >= 0")
        if not np.isfinite(self.concatenation) or self.concatenation < 0:
            raise InputError(f"FeatureTarget: concatenation={self.concatenation!r}: give a number >= 0")
        object.__setattr__(self, "database", db)
        object.__setattr__(self, "target", tg)

    def costs(self, frames: np.ndarray, rows: np.ndarray, chunk: int = 64) -> np.ndarray:
        """``(len(frames), len(rows))`` extra target costs of those output frames × database rows."""
        out = np.empty((len(frames), len(rows)))
        db = self.database[rows]
        for i in range(0, len(frames), chunk):  # bounded (chunk, C, D) temporaries
            tg = self.target[frames[i : i + chunk]]
            out[i : i + chunk] = np.abs(tg[:, None, :] - db[None, :, :]).mean(axis=2)
        return self.weight * out


AUDIO_TARGET_SCALE = 0.1
"""The audio target's unit: this fraction of the view's mouth width (6 px of lip height at the default 60 px)."""


def audio_target(
    heights: np.ndarray,
    predicted: np.ndarray | None,
    mouth_width: float,
    weight: float,
    concatenation: float = 1.0,
) -> FeatureTarget | None:
    """The audio target of a selection (not in the thesis): ``wat · ½ Σ_k |ĥ_t^k − h_u^k| / (0.1 ·
    mouth width)`` added to ``TC(t, u)``, ``ĥ_t`` the outer and inner lip height of output frame
    ``t`` predicted from its sound and phones (:meth:`talkinghead.speech.lipmodel.LipModel.predict`),
    ``h_u`` database row ``u``'s measured ones (``heights`` ``(N, 2)``; rows without lips count as 0:
    they are no candidates). None when there is no prediction or ``weight`` is 0: the selection then
    sees the phones only. ``concatenation``: the factor of ``wcc`` while following the heard lips
    (:meth:`Weights.concatenation_factor`)."""
    if predicted is None or weight == 0:
        return None
    scale = AUDIO_TARGET_SCALE * float(mouth_width)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"audio target: mouth width {mouth_width!r} must be > 0")
    db = np.where(np.isfinite(heights), heights, 0.0) / scale
    wanted = np.asarray(predicted, dtype=np.float64) / scale
    if not np.isfinite(wanted).all():
        raise InputError("audio target: the predicted lip heights must be finite")
    return FeatureTarget(db, wanted, weight, concatenation)


def heard_target(
    heights: np.ndarray,
    predicted: np.ndarray | None,
    mouth_width: float,
    weights: Weights,
    recognised: bool = False,
) -> FeatureTarget | None:
    """:func:`audio_target` with the weight and concatenation factor ``weights`` give recorded
    speech: transcribed (:attr:`Weights.wat`, :attr:`Weights.heard_concatenation`) or with
    ``recognised`` phones (:attr:`Weights.wat_recognised`, factor 1)."""
    return audio_target(
        heights,
        predicted,
        mouth_width,
        weights.audio_weight(recognised),
        weights.concatenation_factor(recognised),
    )


def select_mouths(
    speaker_or_index: Speaker | SelectionIndex,
    phone_track: Sequence[str],
    weights: Weights | None = None,
    expression: Sequence[str] | None = None,
    feature_target: FeatureTarget | None = None,
) -> Selection:
    """Select one database mouth per output frame for ``phone_track`` (one SAPI phone per frame).

    ``weights`` default to the index's (the speaker's ``speaker.json``); ``expression`` (one label per
    frame, e.g. ``"smile"``) restricts the candidates to frames of that expression where the database
    has them. A viseme without candidates falls back to the one that looks most alike
    (:func:`~talkinghead.speech.phones.closest_viseme`; ``M`` knows nothing of a phone without
    frames), reported in :attr:`Selection.fallbacks`. Building a :class:`SelectionIndex` once and passing it is much faster than a ``Speaker``.
    ``feature_target`` (:class:`FeatureTarget`) adds a cost in feature space to the target cost.

    The same as :func:`search` of :func:`candidate_lists`; call those two to search one phone track
    with many weights of the path cost (the optimiser), which leave the candidates unchanged.
    """
    index = _as_index(speaker_or_index, weights)
    w = weights or index.weights
    return search(index, candidate_lists(index, phone_track, w, expression, feature_target), w)


@dataclass(frozen=True, eq=False)
class Candidates:
    """The candidate lists of one phone track: per output frame the database ``rows`` and their
    target costs ``cost`` (Eq. 2.1, pruned to the ``K`` best plus successors), the viseme
    ``fallbacks``, and ``key`` (:meth:`Weights.candidate_key`): the weights they were made with.

    They depend on the track, the context (``n``, ``β1``), ``K``, the successors, the expression, a
    feature target and the bilabial closure (``wbc``), not on the weights of the path cost (``wtc wcc
    wccf wccg``) nor on ``β3``, ``p``.
    """

    rows: tuple[np.ndarray, ...]
    cost: tuple[np.ndarray, ...]
    fallbacks: tuple[tuple[int, int], ...]
    key: tuple[int, float, int, int, float, float, float]
    concatenation: float = 1.0
    """The feature target's factor of ``wcc`` (:attr:`FeatureTarget.concatenation`; 1 without one),
    applied by the search."""

    def __len__(self) -> int:
        return len(self.rows)


def candidate_lists(
    speaker_or_index: Speaker | SelectionIndex,
    phone_track: Sequence[str],
    weights: Weights | None = None,
    expression: Sequence[str] | None = None,
    feature_target: FeatureTarget | None = None,
) -> Candidates:
    """The candidates of every output frame of ``phone_track`` (see :func:`select_mouths`)."""
    index = _as_index(speaker_or_index, weights)
    w = weights or index.weights
    if not isinstance(w, Weights):
        raise InputError(f"weights must be a Weights, got {type(w).__name__}")
    if not index.candidates:
        raise InputError("the speaker database has no valid frames to select mouths from; rebuild it")
    track = _phone_indices(phone_track, "phone track")
    t_count = len(track)
    if t_count == 0:
        raise InputError("the phone track is empty: give at least one phone per output frame")
    expr_codes = _expression_codes(index, expression, t_count)
    if feature_target is not None and (
        len(feature_target.database) != len(index) or len(feature_target.target) != t_count
    ):
        raise InputError(
            f"feature target: {len(feature_target.database)} database rows and {len(feature_target.target)} "
            f"target frames, for {len(index)} rows and {t_count} frames"
        )
    index = index.with_context(w.context_length(index.fps))
    tctx = context_indices(track, np.zeros(t_count, np.int8), index.n)
    v = w.context_weights(index.n)
    extra = _TargetTerms(feature_target, bilabial_holds(track), index.lips_apart, w.wbc, index.row_cost)

    # candidate lists: group output frames by (viseme, expression), score each group at once (Eq. 2.1)
    visemes = _PHONE_VISEME_ARR[track]
    keys = visemes.astype(np.int64) * 1000 + expr_codes
    cand_rows: list[np.ndarray] = [np.empty(0, np.int64)] * t_count
    cand_cost: list[np.ndarray] = [np.empty(0)] * t_count
    fallbacks: list[tuple[int, int]] = []
    used_viseme = visemes.astype(np.int8).copy()
    k_best = w.candidates
    for key in np.unique(keys):
        at = np.flatnonzero(keys == key)
        vis = int(key // 1000)
        pool, used = _pool(index, vis, int(key % 1000), track[at])
        if used != vis:
            fallbacks.append((vis, used))
            used_viseme[at] = used
        tc = target_costs(tctx[at], index.context[pool], index.matrix, v)
        extra.add(tc, at, pool)
        if pool.size > k_best:
            part = np.argpartition(tc, k_best - 1, axis=1)[:, :k_best]
            part_cost = np.take_along_axis(tc, part, axis=1)
        else:
            part = np.broadcast_to(np.arange(pool.size), tc.shape)
            part_cost = tc
        order = np.argsort(part_cost, axis=1, kind="stable")
        best = np.take_along_axis(part, order, axis=1)
        best_cost = np.take_along_axis(part_cost, order, axis=1)
        for j, i in enumerate(at):
            cand_rows[i] = pool[best[j]]
            cand_cost[i] = best_cost[j]

    if w.successors:
        _add_successors(index, cand_rows, cand_cost, tctx, used_viseme, expr_codes, v, w.successors, extra)

    return Candidates(
        rows=tuple(cand_rows),
        cost=tuple(cand_cost),
        fallbacks=tuple(sorted(set(fallbacks))),
        key=w.candidate_key(index.fps),
        concatenation=1.0 if feature_target is None else float(feature_target.concatenation),
    )


def search(index: SelectionIndex, candidates: Candidates, weights: Weights | None = None) -> Selection:
    """The Viterbi search (Eq. 2.6–2.7) through ``candidates`` (:func:`candidate_lists` of the same
    index) with the path-cost weights of ``weights`` (default: the index's)."""
    w = weights or index.weights
    if not isinstance(candidates, Candidates) or not isinstance(w, Weights):
        raise InputError("search needs Candidates and Weights")
    if candidates.key != w.candidate_key(index.fps):
        raise InputError(
            f"the candidates were made with context/β1/K/successors/wat {candidates.key}, the weights have "
            f"{w.candidate_key(index.fps)}: make them again with candidate_lists"
        )
    cand_rows, cand_cost, t_count = candidates.rows, candidates.cost, len(candidates)
    feats = [index.features[r] for r in cand_rows]
    utts = [index.utterance[r] for r in cand_rows]
    frames = [index.frame[r] for r in cand_rows]
    table = w.skip_table()
    kd = index.kd

    def step(t: int) -> tuple[np.ndarray, np.ndarray]:
        g = skip_costs(utts[t], frames[t], utts[t + 1], frames[t + 1], table)  # Eq. 2.5
        f = visual_costs(feats[t], feats[t + 1], kd)  # Eq. 2.4
        f[g == 0.0] = 0.0  # the next recorded frame: no concatenation (sec. 2.3.2)
        return f, g

    terms = w.path_terms(candidates.concatenation)
    result = viterbi(cand_cost, step, terms)
    rows = np.array([cand_rows[t][result.path[t]] for t in range(t_count)], dtype=np.int64)
    return Selection(
        rows=rows,
        target_cost=result.target,
        visual=result.c2_steps,
        skip=result.c3_steps,
        concatenation=w.wccf * result.c2_steps + w.wccg * result.c3_steps,  # Eq. 2.3
        c1=result.c1,
        c2=result.c2,
        c3=result.c3,
        cost=result.cost,
        segments=_segments(result.c3_steps == 0.0),
        weights=w,
        fallbacks=candidates.fallbacks,
    )


def _as_index(speaker_or_index: Speaker | SelectionIndex, weights: Weights | None) -> SelectionIndex:
    index = (
        SelectionIndex.from_speaker(speaker_or_index, weights)
        if isinstance(speaker_or_index, Speaker)
        else speaker_or_index
    )
    if not isinstance(index, SelectionIndex):
        raise InputError(f"select_mouths needs a Speaker or a SelectionIndex, got {type(index).__name__}")
    return index


def select_for_timing(
    index: SelectionIndex | Speaker,
    timing: Timing,
    fps: float | None = None,
    weights: Weights | None = None,
    expression: Sequence[str] | None = None,
) -> Selection:
    """:func:`select_mouths` for the phone track of ``timing`` at ``fps`` (default: the database's)."""
    rate = fps if fps is not None else index.fps
    if not isinstance(timing, Timing):
        raise InputError(f"select_for_timing needs a Timing, got {type(timing).__name__}")
    if not rate or rate <= 0:
        raise InputError(f"fps={rate!r}: give a positive frame rate")
    return select_mouths(index, timing.phones_at_frames(rate), weights, expression)


# --------------------------------------------------------------------------------------------------


def _phone_indices(phones: Any, what: str) -> np.ndarray:
    arr = np.asarray(phones)
    if arr.ndim != 1:
        raise InputError(f"{what} must be a flat sequence of phones, got shape {arr.shape}")
    if arr.size and np.issubdtype(arr.dtype, np.integer):
        if arr.min() < 0 or arr.max() >= len(SAPI_PHONES):
            raise InputError(f"{what}: phone indices must be in [0, {len(SAPI_PHONES)})")
        return arr.astype(np.int16)
    labels = arr.astype(str)
    uniq, inv = np.unique(labels, return_inverse=True)
    unknown = [str(u) for u in uniq if u not in PHONE_INDEX]
    if unknown:
        raise InputError(f"{what}: unknown phones {unknown}; the SAPI phone set is: {' '.join(SAPI_PHONES)}")
    return np.array([PHONE_INDEX[u] for u in uniq], dtype=np.int16)[inv].reshape(-1)


def _expression_codes(index: SelectionIndex, expression: Sequence[str] | None, count: int) -> np.ndarray:
    """Per output frame the expression code, ``999`` for "any"."""
    if expression is None:
        return np.full(count, 999, dtype=np.int64)
    labels = np.asarray(expression).astype(str)
    if labels.shape != (count,):
        raise InputError(f"expression has {labels.size} labels for {count} frames; give one per frame")
    lookup = {e: i for i, e in enumerate(index.expression_names)}
    codes = np.empty(count, dtype=np.int64)
    for label in np.unique(labels):
        code = lookup.get(str(label))
        if code is None:
            log.warning(
                "the speaker database has no %r frames (it has: %s); using any expression",
                str(label),
                ", ".join(index.expression_names),
            )
            code = 999
        codes[labels == label] = code
    return codes


def _pool(index: SelectionIndex, vis: int, expr: int, targets: np.ndarray) -> tuple[np.ndarray, int]:
    """Candidate rows of viseme ``vis`` (and expression code ``expr``, 999 = any) and the viseme used."""
    used = vis if vis in index.candidates else closest_viseme(vis, index.candidates)
    pool = index.candidates[used]
    if expr != 999:
        sub = pool[index.expression[pool] == expr]
        if sub.size:
            return sub, used
        log.warning(
            "the speaker database has no %r frames of viseme %d; using other expressions",
            index.expression_names[expr],
            used,
        )
    return pool, used


def _add_successors(
    index: SelectionIndex,
    cand_rows: list[np.ndarray],
    cand_cost: list[np.ndarray],
    tctx: np.ndarray,
    visemes: np.ndarray,
    expr_codes: np.ndarray,
    v: np.ndarray,
    limit: int,
    extra: _TargetTerms,
) -> None:
    """Extend each frame's candidates (in place) by the next recorded frames of the previous frame's
    candidates that are valid, of the frame's viseme (and expression), and not yet listed; at most
    ``limit`` per frame, lowest target cost (Eq. 2.1 with the ``extra`` terms) first."""
    count = len(index)
    vis_of = _PHONE_VISEME_ARR[index.phone]
    for t in range(1, len(cand_rows)):
        succ = cand_rows[t - 1] + 1
        succ = succ[succ < count]
        keep = (index.utterance[succ] == index.utterance[succ - 1]) & index.valid[succ]
        keep &= vis_of[succ] == visemes[t]
        if expr_codes[t] != 999:
            keep &= index.expression[succ] == expr_codes[t]
        succ = succ[keep]
        succ = np.setdiff1d(succ, cand_rows[t], assume_unique=False)
        if not succ.size:
            continue
        tc = pair_target_costs(tctx[t], index.context[succ], index.matrix, v)
        extra.add(tc[None, :], np.array([t]), succ)
        if succ.size > limit:
            best = np.argsort(tc, kind="stable")[:limit]
            succ, tc = succ[best], tc[best]
        cand_rows[t] = np.concatenate([cand_rows[t], succ])
        cand_cost[t] = np.concatenate([cand_cost[t], tc])


@dataclass(frozen=True)
class _TargetTerms:
    """The terms added to the target cost of Eq. 2.1 (not in the thesis): a feature target (the audio
    target), the bilabial closure, ``wbc`` for a candidate whose lips are apart (``lips_apart``
    per database row) in an output frame that ``holds`` one (:func:`bilabial_holds`), and the index's
    cost per row (the lighting match)."""

    feature_target: FeatureTarget | None
    holds: np.ndarray
    lips_apart: np.ndarray
    wbc: float
    row_cost: np.ndarray | None = None

    def add(self, tc: np.ndarray, frames: np.ndarray, rows: np.ndarray) -> None:
        """Add the terms (in place) to ``tc`` ``(len(frames), len(rows))``, the target costs of those
        output frames × database rows."""
        if self.feature_target is not None:
            tc += self.feature_target.costs(frames, rows)
        if self.row_cost is not None:
            tc += self.row_cost[rows][None, :]
        held = self.holds[frames]
        if self.wbc and held.any():
            apart = self.lips_apart[rows]
            if apart.any():
                tc[np.ix_(held, apart)] += self.wbc


def _segments(consecutive: np.ndarray) -> np.ndarray:
    """``[start, stop)`` of the runs of output frames joined by natural transitions."""
    cuts = np.flatnonzero(~consecutive) + 1
    starts = np.r_[0, cuts]
    stops = np.r_[cuts, len(consecutive) + 1]
    return np.column_stack([starts, stops]).astype(np.int64)
