"""The terms of the target cost that are not in the thesis, added to ``TC`` of Eq. 2.1.

* The audio target of recorded speech (:class:`FeatureTarget`, :func:`audio_target`,
  :func:`heard_target`): the lip heights heard in the sound, as a target in feature space.
* The bilabial closure (:attr:`Weights.wbc`, :func:`bilabial_holds`): a p, b or m frame that must
  show closed lips costs more with a candidate whose lips are apart.
* The index's cost per row (the lighting match,
  :meth:`~talkinghead.synthesis.index.SelectionIndex.with_row_cost`).

:class:`TargetTerms` adds them to the target costs of the candidates
(:func:`talkinghead.synthesis.mouth.candidate_lists`) before these are pruned.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.weights import Weights
from talkinghead.speech.phones import SAPI_PHONES
from talkinghead.speech.timing import BILABIALS
from talkinghead.synthesis.index import phone_indices

_BILABIAL_ARR = np.isin(np.array(SAPI_PHONES), BILABIALS)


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


def bilabial_holds(phone_track: Sequence[str] | np.ndarray) -> np.ndarray:
    """``(T,)`` bool: the output frames of ``phone_track`` (SAPI labels or phone indices) that must show
    the lips closed: every p, b or m frame but the release, the last frame of a run of two or more
    bilabial frames (where the lips part for the next sound). A bilabial of one frame is held: at 25
    fps it is the only frame that can show the closure. See :attr:`Weights.wbc`."""
    track = phone_indices(phone_track, "phone track")
    bilabial = _BILABIAL_ARR[track]
    after = np.r_[bilabial[1:], False]
    before = np.r_[False, bilabial[:-1]]
    return bilabial & (after | ~before)


@dataclass(frozen=True)
class TargetTerms:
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
