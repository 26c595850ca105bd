"""Objective lip-sync scores of a synthesized utterance against its real recording (thesis sec. 5.1
"Objective Evaluation", Eq. 5.1–5.3, and Eq. 2.16), and their summary over utterances.

The synthesis is driven by the phones and durations of a real recording left out of the database;
both the synthesized and the real video are analysed with the same pipeline, giving per-frame
trajectories at the video frame rate (:class:`~talkinghead.evaluate.trajectories.Trajectories`).
:func:`score_utterance` compares two such trajectories of the same utterance, frame by frame, into
:class:`ObjectiveScores`; :func:`aggregate` summarises many. All functions are pure.

The definitions (and the choices made where the thesis leaves room) are with the measures:

* timing tolerance and invalid frames: :mod:`talkinghead.evaluate.trajectories`;
* closures and turning points: :mod:`talkinghead.evaluate.events`;
* closure match rate (Eq. 5.1), bilabial closures, R_TP / F_TP (Eq. 5.2–5.3):
  :mod:`talkinghead.evaluate.matching`;
* cross-correlation r_h, r_inner, r_pca (Eq. 2.16): :mod:`talkinghead.evaluate.correlation`;
* mouth-open rate in silence, the speaking part: :mod:`talkinghead.evaluate.silence`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np

from talkinghead.errors import InputError
from talkinghead.evaluate.correlation import pca_correlation
from talkinghead.evaluate.events import TP_HYSTERESIS, TurningPoints, find_closures, find_turning_points
from talkinghead.evaluate.matching import bilabial_closures, match_closures, match_turning_points, tp_rates
from talkinghead.evaluate.silence import frame_phones, silence_open_counts, speech_span
from talkinghead.evaluate.trajectories import TOLERANCE_S, Trajectories, tolerance_frames
from talkinghead.series import check_positive, cross_correlation
from talkinghead.speech.timing import SILENCE
from talkinghead.vision.geometry import CLOSURE_THRESHOLD

PCA_COMPONENTS = 5
"""Default number of PCA components of :attr:`ObjectiveScores.r_pca_weighted`."""


@dataclass(frozen=True)
class ObjectiveScores:
    """Objective scores of one synthesized utterance against its real recording (sec. 5.1).

    Offsets are in frames, synth − real (positive: synthesized late). Rates are NaN when undefined
    (no real closure, no real turning point, no silence, constant trajectory).
    """

    fps: float
    n_frames: int
    n_valid: int
    tolerance_frames: int
    closures_real: int
    closures_synth: int
    closures_matched: int
    closure_match_rate: float  # Eq. 5.1, matched synthesized closures / real closures
    closure_count_ratio: float  # Eq. 5.1 read literally: synthesized / real closures
    closures_real_bilabial: int  # real closures with a p/b/m within the tolerance
    closures_matched_bilabial: int
    closure_match_rate_bilabial: float  # matched / real, bilabial closures only
    closure_offset_mean: float  # mean signed offset of matched closure centres
    closure_offset_max: float  # largest absolute offset of matched closure centres
    tp_real: int
    tp_synth: int
    tp_matched: int
    r_tp: float  # Eq. 5.2
    f_tp: float  # Eq. 5.3
    tp_offset_mean: float
    r_h: float  # Eq. 2.16, outer lip height
    r_inner: float  # Eq. 2.16, inner lip height
    r_pca: float  # Eq. 2.16, first PCA coefficient
    r_pca_weighted: float  # eigenvalue-weighted mean over the first PCA components
    silence_frames: int
    silence_open_synth: int
    silence_open_real: int
    silence_open_rate_synth: float
    silence_open_rate_real: float

    def to_dict(self) -> dict[str, float | int]:
        """The scores as a plain dict (JSON-ready except for NaN)."""
        return asdict(self)


def _mean(x: np.ndarray) -> float:
    return float(x.mean()) if x.size else math.nan


def score_utterance(
    synth: Trajectories,
    real: Trajectories,
    phones: Sequence[str] | np.ndarray | None,
    mouth_width: float,
    fps: float,
    *,
    closure_threshold: float = CLOSURE_THRESHOLD,
    tp_hysteresis: float = TP_HYSTERESIS,
    tolerance_s: float = TOLERANCE_S,
    tp_feature: Literal["outer", "inner"] = "outer",
    tp_speech_only: bool = True,
    pca_components: int = PCA_COMPONENTS,
    silence: str = SILENCE,
) -> ObjectiveScores:
    """All objective scores of sec. 5.1 for one utterance.

    ``synth`` and ``real`` are the trajectories of the synthesized and the real sequence (same number
    of frames at ``fps``), ``phones`` the phone label of every frame (or None: no silence rate, turning
    points counted everywhere), ``mouth_width`` the mouth width in pixels of the view (the scale of the
    closure threshold and the turning-point hysteresis). ``tp_feature`` chooses the trajectory of the
    turning points: outer lip height (Fig. 5.2 a) or inner lip height (Fig. 5.4 b).
    """
    _check_pair(synth, real, tp_feature)
    n = synth.n_frames
    mouth_width = check_positive(mouth_width, "mouth_width")
    tol = tolerance_frames(fps, tolerance_s)
    p = frame_phones(phones, n)
    valid = synth.mask & real.mask
    if not valid.any():
        raise InputError("no frame is valid in both sequences: nothing to compare")
    span = speech_span(p, silence) if (p is not None and tp_speech_only) else None
    return ObjectiveScores(
        fps=float(fps),
        n_frames=n,
        n_valid=int(valid.sum()),
        tolerance_frames=tol,
        **_closure_scores(synth, real, p, mouth_width, valid, tol, closure_threshold),
        **_turning_point_scores(synth, real, mouth_width, valid, tol, tp_hysteresis, tp_feature, span),
        **_correlation_scores(synth, real, valid, pca_components),
        **_silence_scores(synth, real, p, mouth_width, valid, closure_threshold, silence),
    )


def _check_pair(synth: Trajectories, real: Trajectories, tp_feature: str) -> None:
    """Refuse inputs :func:`score_utterance` cannot compare."""
    if not isinstance(synth, Trajectories) or not isinstance(real, Trajectories):
        raise InputError("synth and real must be Trajectories")
    if synth.n_frames != real.n_frames:
        raise InputError(
            f"the synthesized sequence has {synth.n_frames} frames but the real one {real.n_frames}: "
            "drive the synthesis with the real recording's phones and durations"
        )
    if tp_feature not in ("outer", "inner"):
        raise InputError(f"tp_feature must be 'outer' or 'inner', got {tp_feature!r}")


def _closure_scores(
    synth: Trajectories,
    real: Trajectories,
    p: np.ndarray | None,
    mouth_width: float,
    valid: np.ndarray,
    tol: int,
    closure_threshold: float,
) -> dict[str, Any]:
    """The closure fields of :class:`ObjectiveScores` (Eq. 5.1, bilabial closures, offsets)."""
    cl_real = find_closures(real.inner_height, mouth_width, threshold=closure_threshold, valid=valid)
    cl_synth = find_closures(synth.inner_height, mouth_width, threshold=closure_threshold, valid=valid)
    cm = match_closures(cl_real, cl_synth, tol)
    bil = bilabial_closures(cl_real, p, tol)
    n_bil = int(bil.sum())
    n_bil_matched = int(bil[cm.real].sum())
    return {
        "closures_real": len(cl_real),
        "closures_synth": len(cl_synth),
        "closures_matched": cm.n_matched,
        "closure_match_rate": cm.rate,
        "closure_count_ratio": len(cl_synth) / len(cl_real) if len(cl_real) else math.nan,
        "closures_real_bilabial": n_bil,
        "closures_matched_bilabial": n_bil_matched,
        "closure_match_rate_bilabial": n_bil_matched / n_bil if n_bil else math.nan,
        "closure_offset_mean": _mean(cm.offset),
        "closure_offset_max": float(np.abs(cm.offset).max()) if cm.n_matched else math.nan,
    }


def _turning_point_scores(
    synth: Trajectories,
    real: Trajectories,
    mouth_width: float,
    valid: np.ndarray,
    tol: int,
    tp_hysteresis: float,
    tp_feature: str,
    span: tuple[int, int] | None,
) -> dict[str, Any]:
    """The turning-point fields of :class:`ObjectiveScores` (Eq. 5.2–5.3), counted within ``span``
    ± the tolerance when given (the speaking part)."""

    def tps(t: Trajectories) -> TurningPoints:
        x = t.outer_height if tp_feature == "outer" else t.inner_height
        return find_turning_points(x, mouth_width, hysteresis=tp_hysteresis, valid=valid)

    tp_real, tp_synth = tps(real), tps(synth)
    if span is not None:
        lo, hi = span[0] - tol, span[1] + tol
        tp_real = tp_real.select((tp_real.index >= lo) & (tp_real.index <= hi))
        tp_synth = tp_synth.select((tp_synth.index >= lo) & (tp_synth.index <= hi))
    tm = match_turning_points(tp_real, tp_synth, tol)
    return {
        "tp_real": len(tp_real),
        "tp_synth": len(tp_synth),
        "tp_matched": tm.n_matched,
        "r_tp": tm.rate,
        "f_tp": tm.false_rate,
        "tp_offset_mean": _mean(tm.offset),
    }


def _correlation_scores(
    synth: Trajectories, real: Trajectories, valid: np.ndarray, pca_components: int
) -> dict[str, Any]:
    """The cross-correlation fields of :class:`ObjectiveScores` (Eq. 2.16)."""
    r_pca = r_pca_w = math.nan
    if synth.pca is not None and real.pca is not None:
        k = min(synth.pca.shape[1], real.pca.shape[1])
        r_pca = pca_correlation(synth.pca[:, :k], real.pca[:, :k], valid, components=1)
        r_pca_w = pca_correlation(synth.pca[:, :k], real.pca[:, :k], valid, components=pca_components)
    return {
        "r_h": cross_correlation(synth.outer_height, real.outer_height, valid),
        "r_inner": cross_correlation(synth.inner_height, real.inner_height, valid),
        "r_pca": r_pca,
        "r_pca_weighted": r_pca_w,
    }


def _silence_scores(
    synth: Trajectories,
    real: Trajectories,
    p: np.ndarray | None,
    mouth_width: float,
    valid: np.ndarray,
    closure_threshold: float,
    silence: str,
) -> dict[str, Any]:
    """The mouth-open-in-silence fields of :class:`ObjectiveScores` (all 0 / NaN without phones)."""
    if p is not None:
        kw: dict[str, Any] = {"threshold": closure_threshold, "valid": valid, "silence": silence}
        n_sil, open_synth = silence_open_counts(synth.inner_height, p, mouth_width, **kw)
        _, open_real = silence_open_counts(real.inner_height, p, mouth_width, **kw)
    else:
        n_sil = open_synth = open_real = 0
    return {
        "silence_frames": n_sil,
        "silence_open_synth": open_synth,
        "silence_open_real": open_real,
        "silence_open_rate_synth": open_synth / n_sil if n_sil else math.nan,
        "silence_open_rate_real": open_real / n_sil if n_sil else math.nan,
    }


_COUNTS = (
    "n_frames",
    "n_valid",
    "closures_real",
    "closures_synth",
    "closures_matched",
    "closures_real_bilabial",
    "closures_matched_bilabial",
    "tp_real",
    "tp_synth",
    "tp_matched",
    "silence_frames",
    "silence_open_synth",
    "silence_open_real",
)


def aggregate(scores: Sequence[ObjectiveScores]) -> dict[str, float]:
    """Summary over utterances, keyed by the :class:`ObjectiveScores` field names.

    Scores and rates (``r_h``, ``closure_match_rate``, ``r_tp`` …) are means over the utterances
    (NaNs left out; the thesis averages per utterance, sec. 5.1: "average match rate"); counts
    (``closures_real``, ``tp_matched``, ``silence_frames`` …) are totals. Pooled rates from the
    totals weight every event equally: ``pooled_closure_match_rate``, ``pooled_closure_count_ratio``,
    ``pooled_closure_match_rate_bilabial``,
    ``pooled_r_tp``, ``pooled_f_tp``, ``pooled_silence_open_rate_synth`` / ``_real``. Plus
    ``utterances``, the number of utterances, and for every mean its standard error over the
    utterances, ``<name>_se`` (sample standard deviation / √n; NaN with fewer than two): differences
    between two summaries within a few standard errors are noise.
    """
    scores = list(scores)
    if not scores:
        raise InputError("no scores to aggregate")
    out: dict[str, float] = {"utterances": float(len(scores))}
    for f in fields(ObjectiveScores):
        if f.name == "fps":
            continue
        col = np.array([getattr(s, f.name) for s in scores], dtype=np.float64)
        finite = col[np.isfinite(col)]
        if f.name in _COUNTS:
            out[f.name] = float(finite.sum())
        else:
            out[f.name] = float(finite.mean()) if finite.size else math.nan
            out[f"{f.name}_se"] = (
                float(finite.std(ddof=1) / math.sqrt(finite.size)) if finite.size > 1 else math.nan
            )

    def ratio(num: str, den: str) -> float:
        return out[num] / out[den] if out[den] else math.nan

    out["pooled_closure_match_rate"] = ratio("closures_matched", "closures_real")
    out["pooled_closure_count_ratio"] = ratio("closures_synth", "closures_real")
    out["pooled_closure_match_rate_bilabial"] = ratio("closures_matched_bilabial", "closures_real_bilabial")
    r_tp, f_tp = tp_rates(int(out["tp_matched"]), int(out["tp_real"]), int(out["tp_synth"]))
    out["pooled_r_tp"], out["pooled_f_tp"] = r_tp, f_tp
    out["pooled_silence_open_rate_synth"] = ratio("silence_open_synth", "silence_frames")
    out["pooled_silence_open_rate_real"] = ratio("silence_open_real", "silence_frames")
    return out
