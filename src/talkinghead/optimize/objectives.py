"""What one individual (a set of unit-selection weights) scores on the training sentences.

The FIDM of thesis sec. 2.3.2 — the three objectives of the Pareto optimisation — over the mouth
sequences ``p_1 … p_N`` that the unit selection (:func:`talkinghead.synthesis.mouth.select_mouths`)
picks for the training sentences, each driven by its own phone track:

* average target cost ``TC_avg = (1/N) Σ_i TC_{p_i}`` (Eq. 2.12; lip synchronisation, minimised).
  ``TC_{p_i}`` (Eq. 2.1) is always measured with the *reference* context — the ``n`` and ``β1`` the
  index was built with (the speaker's weights) — not with the individual's own: when ``n`` or ``β1``
  are searched, a shorter or flatter context would otherwise lower the measured target cost without
  selecting better mouths;
* average segment length ``SL_avg = (1/L) Σ_l SL_l`` (Eq. 2.13; smoothness, maximised), a segment
  being a run of consecutive recorded frames;
* average visual difference at the joints ``VC_avg = (1/(L−1)) Σ_i f_pca(i, i+1)`` (Eq. 2.14), where
  ``f_pca`` is the Euclidean distance of the PCA coefficients of the two mouths (Eq. 2.15), 0 inside
  a segment (minimised). All stored PCA coefficients of the database are used.

Over several sentences the sums are pooled: ``N`` is the number of frames of all sentences, ``L`` the
number of their segments, ``L − 1`` becomes the number of joints (``Σ (L_s − 1)``).

Beside them, the similarity with the real sequences that chooses the point on the Pareto front
(Fig. 2.17, :attr:`Evaluation.similarity`): r_pca (first PCA coefficient) and r_h (outer lip height)
of Eq. 2.16, with the closure match (Eq. 5.1) as a bound on the choice, computed exactly as ``talkinghead evaluate`` does
(:func:`talkinghead.evaluate.objective.score_utterance`, averaged over the sentences with
:func:`~talkinghead.evaluate.objective.aggregate`), with the turning-point rates (Eq. 5.2–5.3) for the
report. Everything here is pure.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from talkinghead.evaluate import objective
from talkinghead.evaluate.compare import shown_trajectory
from talkinghead.models.weights import Weights
from talkinghead.optimize.training import LeftOut
from talkinghead.speech.lipmodel import lip_heights
from talkinghead.speech.phones import PHONE_INDEX
from talkinghead.synthesis.costs import context_indices
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.mouth import Candidates, Selection, candidate_lists, search
from talkinghead.synthesis.targets import heard_target

OBJECTIVES = ("tc_avg", "sl_avg", "vc_avg")
"""The FIDM objectives (Eq. 2.12, 2.13, 2.14), in the order of :attr:`Evaluation.minimised`."""


@dataclass(frozen=True, eq=False)
class TrainingData:
    """Everything an evaluation needs, picklable (sent once to every worker process).

    ``index`` the speaker's selection index; ``inner_height``, ``outer_height`` ``(N,)`` and ``pca``
    ``(N, C)`` the database's per-row features (the trajectories of a selection); ``sentences`` the
    analysed left-out recordings; ``mouth_width`` the closed-mouth width of the view (the scale of the
    closure threshold and the turning-point hysteresis, as in ``evaluate``); ``linked`` ``(N,)`` which
    rows are followed by their next recorded frame (:func:`~talkinghead.synthesis.morph.linked_rows`:
    the morphs of the rendered sequence continue on them; None holds the rows).
    """

    index: SelectionIndex
    inner_height: np.ndarray
    outer_height: np.ndarray
    pca: np.ndarray
    sentences: tuple[LeftOut, ...]
    mouth_width: float
    linked: np.ndarray | None = None
    _candidates: dict[int, Candidates] = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def frames(self) -> int:
        return sum(len(s) for s in self.sentences)

    @functools.cached_property
    def target_contexts(self) -> tuple[np.ndarray, ...]:
        """Every sentence's output-frame contexts ``(T, 2n+1)`` at the index's ``n`` (Eq. 2.1)."""
        out = []
        for s in self.sentences:
            track = np.array([PHONE_INDEX[p] for p in s.phones], dtype=np.int16)
            out.append(context_indices(track, np.zeros(len(track), np.int8), self.index.n))
        return tuple(out)

    @functools.cached_property
    def sentence_indexes(self) -> tuple[SelectionIndex, ...]:
        """The index each sentence is selected from: :attr:`index`, or for a held-out database
        sentence (:attr:`LeftOut.exclude`) the same index without the candidates of its utterance."""
        out = []
        for s in self.sentences:
            if s.exclude is None:
                out.append(self.index)
                continue
            if s.exclude not in self.index.utterance_names:
                raise ValueError(f"{s.exclude}: not an utterance of the database")
            code = self.index.utterance_names.index(s.exclude)
            keep = {v: r[self.index.utterance[r] != code] for v, r in self.index.candidates.items()}
            out.append(dataclasses.replace(self.index, candidates={v: r for v, r in keep.items() if r.size}))
        return tuple(out)

    @functools.cached_property
    def lip_heights(self) -> np.ndarray:
        """``(N, 2)`` the database's lip heights in the audio lip model's order (the audio target's side)."""
        return lip_heights(self)

    def candidates(self, k: int, weights: Weights) -> Candidates:
        """Sentence ``k``'s candidate lists for ``weights`` (:func:`~talkinghead.synthesis.mouth.candidate_lists`,
        with the audio target of its sound, :func:`~talkinghead.synthesis.targets.audio_target`, as ``evaluate``).

        Kept while what they depend on stays (:meth:`Weights.candidate_key`): individuals that differ
        only in the path-cost weights — the default search — share them, which makes a default run
        several times faster with the same result (``benchmarks/optimize_grid.py``). One set per
        sentence, in this process (a worker's own copy).
        """
        cached = self._candidates.get(k)
        if cached is None or cached.key != weights.candidate_key(self.index.fps):
            sentence = self.sentences[k]
            heard = heard_target(
                self.lip_heights, sentence.heard_lips, self.mouth_width, weights, sentence.phones_recognised
            )
            cached = candidate_lists(self.sentence_indexes[k], sentence.phones, weights, feature_target=heard)
            self._candidates[k] = cached
        return cached

    def reference_target_costs(self, k: int, rows: np.ndarray) -> np.ndarray:
        """``TC`` (Eq. 2.1) of the database ``rows`` selected for sentence ``k`` ``(T,)``, with the
        index's context length and the context weights ``v_t = e^(β1|t|)`` of its weights."""
        v = self.index.weights.context_weights(self.index.n)
        m = self.index.matrix[self.target_contexts[k], self.index.context[np.asarray(rows)]]
        return m @ (v / v.sum())


@dataclass(frozen=True)
class Fidm:
    """The FIDM values (Eq. 2.12–2.14) of a set of selections, with the counts they pool."""

    tc_avg: float
    sl_avg: float
    vc_avg: float
    frames: int
    segments: int
    joints: int


def joint_distances(selection: Selection, pca: np.ndarray) -> np.ndarray:
    """``f_pca(i, i+1)`` (Eq. 2.15) at every junction of ``selection`` ``(T−1,)``; 0 between
    consecutive recorded frames (inside a segment)."""
    rows = selection.rows
    d = np.linalg.norm(pca[rows[1:]].astype(np.float64) - pca[rows[:-1]], axis=1)
    d[selection.skip == 0.0] = 0.0  # g_s = 0 exactly for the next recorded frame (Eq. 2.5)
    return d


def fidm(
    selections: Sequence[Selection], pca: np.ndarray, target_costs: Sequence[np.ndarray] | None = None
) -> Fidm:
    """Eq. 2.12–2.15 pooled over the selections of all training sentences.

    ``target_costs`` (one ``(T,)`` array per selection) replace the selections' own ``TC`` in
    Eq. 2.12 (see the module doc: the reference target cost).
    """
    if not selections:
        raise ValueError("fidm needs at least one selection")
    frames = sum(len(s) for s in selections)
    segments = sum(len(s.segments) for s in selections)
    joints = segments - len(selections)
    tcs = [s.target_cost for s in selections] if target_costs is None else target_costs
    tc = sum(float(np.sum(c)) for c in tcs) / frames
    vc_sum = sum(float(np.sum(joint_distances(s, pca))) for s in selections)
    return Fidm(
        tc_avg=tc,
        sl_avg=frames / segments,
        vc_avg=vc_sum / joints if joints else 0.0,
        frames=frames,
        segments=segments,
        joints=joints,
    )


@dataclass(frozen=True)
class Evaluation:
    """One individual's FIDM (Eq. 2.12–2.14) and its similarity with the real sequences (Eq. 2.16,
    5.1–5.3; means over the sentences as in ``evaluate``; NaN when undefined)."""

    tc_avg: float
    sl_avg: float
    vc_avg: float
    r_pca: float
    r_h: float
    closure_match_rate: float
    r_tp: float
    f_tp: float
    seconds: float = 0.0

    @property
    def minimised(self) -> np.ndarray:
        """The objective vector as minimised by NSGA-II: ``(TC_avg, −SL_avg, VC_avg)``."""
        return np.array([self.tc_avg, -self.sl_avg, self.vc_avg], dtype=np.float64)

    @property
    def similarity(self) -> float:
        """The similarity that ranks the points of the Pareto front: the mean of r_pca and r_h
        (Eq. 2.16; the thesis picks "the point on the Pareto-front with maximal similarity (r_pca,
        r_h)", Fig. 2.17). Closures are not traded against it: they bound the choice
        (:func:`~talkinghead.optimize.pareto.choose`). An undefined correlation ranks last.
        """
        if not (math.isfinite(self.r_pca) and math.isfinite(self.r_h)):
            return -math.inf
        return float(np.mean([self.r_pca, self.r_h]))

    def to_dict(self) -> dict[str, float | None]:
        out: dict[str, float | None] = {}
        for k, v in asdict(self).items():
            out[k] = v if math.isfinite(v) else None
        s = self.similarity
        out["similarity"] = s if math.isfinite(s) else None
        return out

    @staticmethod
    def from_dict(d: dict) -> Evaluation:
        keys = ("tc_avg", "sl_avg", "vc_avg", "r_pca", "r_h", "closure_match_rate", "r_tp", "f_tp", "seconds")
        return Evaluation(**{k: math.nan if d.get(k) is None else float(d[k]) for k in keys})


def select_all(data: TrainingData, weights: Weights) -> list[Selection]:
    """The unit selection for every training sentence, driven by its own phone track (a held-out
    database sentence from the index without its own utterance)."""
    return [search(ix, data.candidates(k, weights), weights) for k, ix in enumerate(data.sentence_indexes)]


def sentence_scores(data: TrainingData, selections: Sequence[Selection]) -> list[objective.ObjectiveScores]:
    """Every sentence's scores (Eq. 2.16, 5.1–5.3) against its real sequence, as ``evaluate`` scores it."""
    scores = []
    for sentence, sel in zip(data.sentences, selections, strict=True):
        synth = shown_trajectory(sel, data.inner_height, data.outer_height, data.pca, data.linked)
        scores.append(
            objective.score_utterance(synth, sentence.real, sentence.phones, data.mouth_width, sentence.fps)
        )
    return scores


def evaluate_weights(data: TrainingData, weights: Weights) -> Evaluation:
    """Select for all training sentences with ``weights``; their FIDM and similarity."""
    return evaluate_sentences(data, weights)[0]


def evaluate_sentences(data: TrainingData, weights: Weights) -> tuple[Evaluation, np.ndarray]:
    """:func:`evaluate_weights`, and from the same selections every sentence's similarity ``(S,)``:
    the mean of its r_pca and r_h (:attr:`Evaluation.similarity` per sentence; NaN where undefined)."""
    t0 = time.perf_counter()
    selections = select_all(data, weights)
    tcs = [data.reference_target_costs(k, s.rows) for k, s in enumerate(selections)]
    f = fidm(selections, data.pca, tcs)
    scores = sentence_scores(data, selections)
    s = objective.aggregate(scores)
    per_sentence = np.array([(x.r_pca + x.r_h) / 2 for x in scores], dtype=np.float64)
    evaluation = Evaluation(
        tc_avg=f.tc_avg,
        sl_avg=f.sl_avg,
        vc_avg=f.vc_avg,
        r_pca=s["r_pca"],
        r_h=s["r_h"],
        closure_match_rate=s["closure_match_rate"],
        r_tp=s["r_tp"],
        f_tp=s["f_tp"],
        seconds=time.perf_counter() - t0,
    )
    return evaluation, per_sentence
