"""Per-speaker precomputation of the mouth unit selection (thesis sec. 2.2.2, Fig. 2.7).

:class:`SelectionIndex` holds everything per speaker that selection needs (context phones of the
target cost, Eq. 2.1; the visual feature matrix of Eq. 2.4; the candidate rows per viseme, Table 2.1),
built once with :meth:`SelectionIndex.from_speaker` or from plain arrays with
:meth:`SelectionIndex.from_arrays`; :mod:`talkinghead.synthesis.mouth` then selects per utterance.
The candidates leave out the frames of p/b/m segments whose lips never close
(:func:`unclosed_bilabials`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL
from talkinghead.models.switching import switching_matrix
from talkinghead.models.visual import visual_features
from talkinghead.models.weights import Weights
from talkinghead.speech.phones import PHONE_INDEX, PHONE_VISEME, SAPI_PHONES, VISEME_PHONES
from talkinghead.speech.timing import BILABIALS
from talkinghead.synthesis.composite import lighting_costs
from talkinghead.synthesis.costs import context_indices
from talkinghead.vision.geometry import CLOSURE_THRESHOLD

PHONE_VISEME_CODES = np.array([PHONE_VISEME[p] for p in SAPI_PHONES], dtype=np.int8)
"""``(43,)`` the viseme (Table 2.1) of every phone index (``SAPI_PHONES`` order)."""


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
    switching: Mapping[tuple[str, str], np.ndarray] = dataclasses.field(default_factory=dict)
    """The switching ability (Eq. 3.1–3.2) from one expression to another, 22×22 by viseme (index
    ``v − 1``), for the pairs the database holds (:func:`switch_abilities`); none: every switch is
    judged by the visual cost alone."""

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
        switching: Mapping[tuple[str, str], np.ndarray] | None = None,
    ) -> SelectionIndex:
        """An index from per-frame arrays (rows of one utterance contiguous, in frame order).

        ``phones`` SAPI labels (or ``M`` row indices), ``features`` ``(N, D)``, ``kd`` ``(D,)``,
        ``matrix`` the 43×43 ``M`` in ``SAPI_PHONES`` order. ``expression`` defaults to ``"neutral"``,
        ``lips_apart`` to all false (no bilabial closure cost), ``switching`` (see
        :attr:`SelectionIndex.switching`) to none.
        """
        w = weights or Weights()
        ph = phone_indices(phones, "database phones")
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
        visemes = PHONE_VISEME_CODES[ph]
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
            switching=dict(switching or {}),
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
        w = weights or speaker.meta.selection_weights()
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
            switching=switch_abilities(speaker, usable),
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


def switch_abilities(speaker: Speaker, usable: np.ndarray) -> dict[tuple[str, str], np.ndarray]:
    """The switching ability (Eq. 3.1–3.2) between neutral and every other expression of ``speaker``'s
    ``usable`` frames, both ways: the stored matrix where the database has one for the pair, else
    computed from the frames' PCA coefficients with the threshold of a natural frame step
    (:func:`~talkinghead.models.switching.natural_step`)."""
    f = speaker.frames
    present = set(np.unique(f.expression[usable]).astype(str).tolist())
    if NEUTRAL not in present:
        return {}
    stored = speaker.switching()
    out: dict[tuple[str, str], np.ndarray] = {}
    for other in sorted(present - {NEUTRAL}):
        if stored is not None and (stored.source, stored.target) == (NEUTRAL, other):
            sw = stored
        else:
            sw = switching_matrix(f.pca, f.viseme, f.expression, source=NEUTRAL, target=other,
                                  utterances=f.utterance, frames=f.frame, valid=usable)  # fmt: skip
        out[(NEUTRAL, other)] = sw.forward
        out[(other, NEUTRAL)] = sw.backward
    return out


def unclosed_bilabials(
    phones: np.ndarray, utterance: np.ndarray, closed: np.ndarray, segment: np.ndarray | None = None
) -> np.ndarray:
    """Frames of p/b/m segments none of whose frames is ``closed``. A segment is one phone of an
    utterance's timing: ``segment`` its index there (``frames.phone_seg``), so that "bob bought"
    has two b's; without it, runs of one label in one utterance.

    A bilabial is made by closing the lips; a segment that never shows them closed is a timing or
    tracking error (e.g. a phrase-initial b over a breath with the mouth open), and selected for a
    p/b/m it would show an open mouth. They are left out of the candidates,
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


def phone_indices(phones: Any, what: str) -> np.ndarray:
    """``phones`` (SAPI labels or phone indices) as ``int16`` phone indices; ``what`` names them in errors."""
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
