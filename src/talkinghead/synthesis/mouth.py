"""Mouth unit selection (thesis sec. 2.2.2, Fig. 2.7; expressions sec. 3.3).

For every output frame (one SAPI phone each, the phone track at the video frame rate) the candidates
are the valid database frames of the phone's viseme (Table 2.1) — of the requested expression when
one is given. They are ranked by the target cost (Eq. 2.1, with the extra terms of
:mod:`talkinghead.synthesis.targets`) and the ``K`` best kept (:func:`candidate_lists`); a Viterbi
search (:func:`talkinghead.synthesis.viterbi.viterbi`, :func:`search`) then minimises the path cost
(Eq. 2.6–2.7) with the concatenation cost (Eq. 2.3) of the visual cost (Eq. 2.4) and the skip cost
(Eq. 2.5).

Between a frame and the next recorded frame of the same utterance the concatenation cost is 0
(``g_s = 0`` by Eq. 2.5, and ``f`` is taken as 0 too: the transition is the recording itself, "there
are no concatenation costs in the mouth image segment", sec. 2.3.2); elsewhere ``f`` is Eq. 2.4.

:func:`select_mouths` and :func:`select_for_timing` select per utterance from a
:class:`~talkinghead.synthesis.index.SelectionIndex` (built once per speaker) or a speaker database.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL
from talkinghead.models.weights import Weights
from talkinghead.speech.phones import closest_viseme
from talkinghead.speech.timing import Timing
from talkinghead.synthesis.costs import (
    context_indices,
    pair_target_costs,
    skip_costs,
    target_costs,
    visual_costs,
)
from talkinghead.synthesis.expressive import ANY, ExpressionStages, expression_stages, switch_steps
from talkinghead.synthesis.index import PHONE_VISEME_CODES, SelectionIndex, phone_indices
from talkinghead.synthesis.targets import FeatureTarget, TargetTerms, bilabial_holds
from talkinghead.synthesis.viterbi import viterbi

log = logging.getLogger(__name__)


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
    stages: ExpressionStages | None = None
    """The expression stages the track was selected through (:mod:`talkinghead.synthesis.expressive`)."""
    stage: np.ndarray | None = None
    """``(T,)`` the stage every selected mouth was chosen from."""
    switching: np.ndarray | None = None
    """``(T−1,)`` the switching cost of every junction (0 but where the mouths change expression)."""

    def __len__(self) -> int:
        return len(self.rows)

    @property
    def expressions(self) -> tuple[str, ...]:
        """The expression every selected mouth was chosen as (``"*"``: any)."""
        if self.stages is None or self.stage is None:
            return ("*",) * len(self.rows)
        return tuple(self.stages.names[s] for s in self.stage.tolist())

    @property
    def switches(self) -> np.ndarray:
        """The output frames where the mouths change expression (the first frame of each new stage)."""
        if self.stage is None:
            return np.zeros(0, np.int64)
        return np.flatnonzero(np.diff(self.stage) != 0) + 1

    @property
    def segment_lengths(self) -> np.ndarray:
        return self.segments[:, 1] - self.segments[:, 0]

    @property
    def mean_segment_length(self) -> float:
        """``SL_avg = (1/L) Σ_l SL_l`` (Eq. 2.13)."""
        return float(np.mean(self.segment_lengths))


def select_mouths(
    speaker_or_index: Speaker | SelectionIndex,
    phone_track: Sequence[str],
    weights: Weights | None = None,
    expression: Sequence[str] | ExpressionStages | None = None,
    feature_target: FeatureTarget | None = None,
    pinned: np.ndarray | None = None,
) -> Selection:
    """Select one database mouth per output frame for ``phone_track`` (one SAPI phone per frame).

    ``weights`` default to the index's (the speaker's ``speaker.json``); ``expression`` (one label per
    frame, e.g. ``"smile"``, or the :class:`~talkinghead.synthesis.expressive.ExpressionStages` of a
    track with windows around its changes) restricts each frame's candidates to mouths of its
    expression (sec. 3.3): an expression the database has no frames of is an :class:`InputError`
    naming those it has (but ``neutral``, the untagged default, then takes any). Inside a window the
    candidates of both sides compete, and the search switches once, where the expression cost
    (:attr:`Weights.wex`), the switching cost (:attr:`Weights.wsw`, Eq. 3.1–3.2) and the
    concatenation cost together are least. A viseme without candidates falls back to the one that looks most alike
    (:func:`~talkinghead.speech.phones.closest_viseme`; ``M`` knows nothing of a phone without
    frames), reported in :attr:`Selection.fallbacks`. Building a :class:`SelectionIndex` once and passing it is much faster than a ``Speaker``.
    ``feature_target`` (:class:`FeatureTarget`) adds a cost in feature space to the target cost.
    ``pinned`` ``(T,)``: the database row a frame must show (``-1``: free), e.g. a smile pattern's
    (:mod:`talkinghead.synthesis.smiles`); the search joins the free frames to them.

    The same as :func:`search` of :func:`candidate_lists`; call those two to search one phone track
    with many weights of the path cost (the optimiser), which leave the candidates unchanged.
    """
    index = _as_index(speaker_or_index, weights)
    w = weights or index.weights
    return search(index, candidate_lists(index, phone_track, w, expression, feature_target, pinned), w)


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
    stage: tuple[np.ndarray, ...] = ()
    """Per output frame the expression stage of every candidate."""
    stages: ExpressionStages | None = None

    def __len__(self) -> int:
        return len(self.rows)


def candidate_lists(
    speaker_or_index: Speaker | SelectionIndex,
    phone_track: Sequence[str],
    weights: Weights | None = None,
    expression: Sequence[str] | ExpressionStages | None = None,
    feature_target: FeatureTarget | None = None,
    pinned: np.ndarray | None = None,
) -> Candidates:
    """The candidates of every output frame of ``phone_track`` (see :func:`select_mouths`)."""
    index = _as_index(speaker_or_index, weights)
    w = weights or index.weights
    if not isinstance(w, Weights):
        raise InputError(f"weights must be a Weights, got {type(w).__name__}")
    if not index.candidates:
        raise InputError("the speaker database has no valid frames to select mouths from; rebuild it")
    track = phone_indices(phone_track, "phone track")
    t_count = len(track)
    if t_count == 0:
        raise InputError("the phone track is empty: give at least one phone per output frame")
    stages = expression if isinstance(expression, ExpressionStages) else expression_stages(expression, t_count)
    if len(stages) != t_count:
        raise InputError(f"expression stages of {len(stages)} frames for a track of {t_count}")
    codes = stage_codes(index, stages.names)
    pin = np.full(t_count, -1, np.int64) if pinned is None else np.asarray(pinned, np.int64)
    if pin.shape != (t_count,) or (pin >= len(index)).any():
        raise InputError(f"pinned rows: give {t_count} database rows (or -1) of the {len(index)} there are")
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
    extra = TargetTerms(feature_target, bilabial_holds(track), index.lips_apart, w.wbc, index.row_cost)

    # per stage, group its frames by viseme and score each group at once (Eq. 2.1), the K best kept
    visemes = PHONE_VISEME_CODES[track]
    parts: list[list[tuple[np.ndarray, np.ndarray, int]]] = [[] for _ in range(t_count)]
    fallbacks: list[tuple[int, int]] = []
    used_viseme = visemes.astype(np.int8).copy()
    for t in np.flatnonzero(pin >= 0).tolist():
        parts[t].append((pin[t : t + 1], np.zeros(1), int(stages.tagged[t])))
    for s, code in enumerate(codes):
        frames_s = np.flatnonzero(stages.allowed(s) & (pin < 0))
        for vis in np.unique(visemes[frames_s]).tolist():
            at = frames_s[visemes[frames_s] == vis]
            pool, used = _pool(index, vis, code, track[at])
            if used != vis:
                fallbacks.append((vis, used))
                used_viseme[at] = used
            tc = target_costs(tctx[at], index.context[pool], index.matrix, v)
            extra.add(tc, at, pool)
            best, best_cost = _k_best(tc, w.candidates)
            for j, i in enumerate(at):
                parts[i].append((pool[best[j]], best_cost[j], s))

    if w.successors:
        _add_successors(index, parts, tctx, used_viseme, codes, v, w.successors, extra, pin < 0)

    return Candidates(
        rows=tuple(np.concatenate([p[0] for p in ps]) for ps in parts),
        cost=tuple(np.concatenate([p[1] for p in ps]) for ps in parts),
        fallbacks=tuple(sorted(set(fallbacks))),
        key=w.candidate_key(index.fps),
        concatenation=1.0 if feature_target is None else float(feature_target.concatenation),
        stage=tuple(np.concatenate([np.full(len(p[0]), p[2], np.int64) for p in ps]) for ps in parts),
        stages=stages,
    )


def _k_best(tc: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Per row of ``tc`` ``(Q, C)`` the columns of the ``k`` smallest costs, cheapest first, and their costs."""
    if tc.shape[1] > k:
        part = np.argpartition(tc, k - 1, axis=1)[:, :k]
        part_cost = np.take_along_axis(tc, part, axis=1)
    else:
        part = np.broadcast_to(np.arange(tc.shape[1]), tc.shape)
        part_cost = tc
    order = np.argsort(part_cost, axis=1, kind="stable")
    return np.take_along_axis(part, order, axis=1), np.take_along_axis(part_cost, order, axis=1)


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
    cand_rows, t_count = candidates.rows, len(candidates)
    feats = [index.features[r] for r in cand_rows]
    utts = [index.utterance[r] for r in cand_rows]
    frames = [index.frame[r] for r in cand_rows]
    table = w.skip_table()
    kd = index.kd
    stages = candidates.stages
    staged = stages is not None and len(stages.names) > 1
    cand_cost = list(candidates.cost)
    if staged:
        assert stages is not None
        vis = [PHONE_VISEME_CODES[index.phone[r]].astype(np.int64) for r in cand_rows]
        names = np.array(stages.names)
        tagged = names[stages.tagged]
        for t in range(t_count):  # the expression cost: a mouth of the other side of a change
            cand_cost[t] = cand_cost[t] + w.wex * (names[candidates.stage[t]] != tagged[t])

    def step(t: int) -> tuple[np.ndarray, ...]:
        g = skip_costs(utts[t], frames[t], utts[t + 1], frames[t + 1], table)  # Eq. 2.5
        f = visual_costs(feats[t], feats[t + 1], kd)  # Eq. 2.4
        f[g == 0.0] = 0.0  # the next recorded frame: no concatenation (sec. 2.3.2)
        if not staged:
            return f, g
        assert stages is not None
        sw = switch_steps(candidates.stage[t], candidates.stage[t + 1], vis[t], vis[t + 1],
                          stages.names, index.switching, w.wsw, w.wsc * (w.wccf * f + w.wccg * g))  # fmt: skip
        return f, g, sw

    terms = w.path_terms(candidates.concatenation)
    result = viterbi(cand_cost, step, terms)
    rows = np.array([cand_rows[t][result.path[t]] for t in range(t_count)], dtype=np.int64)
    stage = (
        np.array([candidates.stage[t][result.path[t]] for t in range(t_count)], dtype=np.int64)
        if candidates.stage
        else None
    )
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
        stages=stages,
        stage=stage,
        switching=result.c4_steps,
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


ANY_CODE = 999
"""The expression code of a stage that takes any expression."""


def stage_codes(index: SelectionIndex, names: Sequence[str]) -> list[int]:
    """The database's expression code of every stage name (:data:`ANY_CODE` for ``"*"``, and for
    ``neutral`` where the database has no neutral frames); another expression the database has no
    frames of is an :class:`InputError` naming those it has."""
    lookup = {e: i for i, e in enumerate(index.expression_names)}
    codes = []
    for name in names:
        code = lookup.get(name)
        if code is None and name not in (ANY, NEUTRAL):
            raise InputError(f'expression "{name}": the speaker database has no frames of it (it has: '
                             f"{', '.join(index.expression_names)}); use one of those or build the "
                             "database from recordings with it")  # fmt: skip
        if code is None and name == NEUTRAL:
            log.info("the speaker database has no neutral frames (it has: %s); neutral speech takes any",
                     ", ".join(index.expression_names))  # fmt: skip
        codes.append(ANY_CODE if code is None else code)
    return codes


def _pool(index: SelectionIndex, vis: int, expr: int, targets: np.ndarray) -> tuple[np.ndarray, int]:
    """Candidate rows of viseme ``vis`` (and expression code ``expr``, :data:`ANY_CODE` = any) and the
    viseme used."""
    used = vis if vis in index.candidates else closest_viseme(vis, index.candidates)
    pool = index.candidates[used]
    if expr != ANY_CODE:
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
    parts: list[list[tuple[np.ndarray, np.ndarray, int]]],
    tctx: np.ndarray,
    visemes: np.ndarray,
    codes: Sequence[int],
    v: np.ndarray,
    limit: int,
    extra: TargetTerms,
    free: np.ndarray,
) -> None:
    """Extend each ``free`` frame's candidates (in place) by the next recorded frames of the previous frame's
    candidates that are valid, of the frame's viseme, of a stage's expression, and not yet listed; at
    most ``limit`` per frame and stage, lowest target cost (Eq. 2.1 with the ``extra`` terms) first.
    A stage takes the successors of its own candidates and of those of the stage before: where a
    recording changes expression while it is spoken, the selection can switch as it was recorded."""
    count = len(index)
    vis_of = PHONE_VISEME_CODES[index.phone]
    for t in np.flatnonzero(free[1:]) + 1:
        listed = {s: rows for rows, _, s in parts[t]}
        for s, rows in listed.items():
            prev = [r for r, _, ps in parts[t - 1] if ps in (s, s - 1)]
            if not prev:
                continue
            succ = np.concatenate(prev) + 1
            succ = succ[succ < count]
            keep = (index.utterance[succ] == index.utterance[succ - 1]) & index.valid[succ]
            keep &= vis_of[succ] == visemes[t]
            if codes[s] != ANY_CODE:
                keep &= index.expression[succ] == codes[s]
            succ = np.setdiff1d(succ[keep], rows, assume_unique=False)
            if not succ.size:
                continue
            tc = pair_target_costs(tctx[t], index.context[succ], index.matrix, v)
            extra.add(tc[None, :], np.array([t]), succ)
            if succ.size > limit:
                best = np.argsort(tc, kind="stable")[:limit]
                succ, tc = succ[best], tc[best]
            parts[t].append((succ, tc, s))


def _segments(consecutive: np.ndarray) -> np.ndarray:
    """``[start, stop)`` of the runs of output frames joined by natural transitions."""
    cuts = np.flatnonzero(~consecutive) + 1
    starts = np.r_[0, cuts]
    stops = np.r_[cuts, len(consecutive) + 1]
    return np.column_stack([starts, stops]).astype(np.int64)
