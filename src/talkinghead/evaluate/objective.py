"""Objective lip-sync metrics (thesis sec. 5.1 "Objective Evaluation", Eq. 5.1–5.3, and Eq. 2.16).

The synthesis is driven by the phones and durations of a real recording left out of the database;
both the synthesized and the real video are analysed with the same pipeline, giving per-frame
trajectories at the video frame rate (:class:`Trajectories`). Everything here compares two such
trajectories of the same utterance, frame by frame; all functions are pure.

Definitions (and the choices made where the thesis leaves room):

* **Closure** (sec. 5.1, "whether the inner lips are touched"): a run of frames whose inner lip height
  is below ``closure_threshold · mouth_width`` (default 2.5 % of the mouth width in pixels of the
  view, so the measure does not depend on the image size). Closures are counted everywhere, also
  in silence.
* **Closure match rate** R_closures (Eq. 5.1): the thesis divides the number of closures of the
  animated sequence by the number of closures of the real one and calls the result a *match* rate
  that is 100 % when both "have identical mouth closures in terms of timing". We count, like for
  the turning points (Eq. 5.2), only the synthesized closures matched one-to-one to a real closure:
  ``R_closures = matched / real`` (:attr:`ObjectiveScores.closure_match_rate`). The literal count
  ratio ``synth / real`` is reported too (:attr:`ObjectiveScores.closure_count_ratio`, may exceed 1).
  A synthesized closure ``[s0, s1]`` may match a real closure ``[r0, r1]`` when the intervals overlap
  after widening the real one by the tolerance, and either one interval contains the other or the
  smaller of the onset and release offsets ``min(|s0 − r0|, |s1 − r1|)`` is within the tolerance
  (so a closure shifted by more than the tolerance never matches, whatever its length).
* **Bilabial closures**: the real closures with a p, b or m within the tolerance of them (the closures
  the thesis singles out: "the timing of mouth closures is very critical … p, b and m"), and their
  match rate :attr:`ObjectiveScores.closure_match_rate_bilabial`; the other real closures (silence,
  rounded vowels, w, th …) are often single frames just under the threshold that text cannot predict.
* **Turning points** (sec. 5.1): the peaks and troughs of a lip-height trajectory. Noise is removed by
  the thesis' amplitude hysteresis: a succeeding peak and trough must differ by at least 2 pixels
  at a mouth width of ~123 pixels (Fig. 5.6), i.e. ``tp_hysteresis = 2 / 123`` of the mouth width.
  A flat run counts as one sample placed at its centre frame; the first and last frames are never
  turning points. Like the thesis (Fig. 5.2: "in the speaking part") only turning points from the
  first to the last non-silent frame (± the tolerance) are counted by :func:`score_utterance`.
* **R_TP / F_TP** (Eq. 5.2–5.3): a synthesized turning point is valid when it is matched one-to-one to
  a real turning point of the same kind (peak / trough) within the tolerance.
  ``R_TP = valid / real`` and ``F_TP = (missing + additional) / real`` with ``missing = real − valid``,
  ``additional = synth − valid``. This reproduces both worked examples of the thesis (Fig. 5.2:
  23 real, 20 valid, 3 missing, 2 additional → 87 % / 22 %; Fig. 5.4: 21 real, 15 valid, 6 missing →
  71 % / 29 %).
* **Tolerance**: ±1 frame at 25 fps, i.e. ``tolerance_s = 0.04`` s, scaled with the frame rate:
  ``floor(tolerance_s · fps)`` frames (2 frames at 50 fps, the thesis' observed maximal closure
  offset "40 ms at 50 Hz").
* **Cross-correlation** (Eq. 2.16): the normalized (Pearson) correlation over the valid frames.
  ``r_h`` uses the outer lip height (Fig. 2.18: "the maximal top to bottom distance of the outer lip
  contour"), ``r_pca`` the first PCA coefficient, as in the thesis. For several PCA components,
  :func:`pca_correlation` takes the mean of the per-component correlations weighted by the
  eigenvalues (by default: the variance of each real coefficient over the utterance), reported as
  :attr:`ObjectiveScores.r_pca_weighted`. A constant trajectory has no correlation: NaN.
* **Invalid frames** (face not found, non-finite values): excluded from correlations and silence
  counts; for closures and turning points they are linearly interpolated from their valid
  neighbours, and turning points that fall on an invalid frame are dropped. A frame is valid only if
  it is valid in *both* sequences.
* **Mouth-open rate in silence**: the share of valid frames labelled silence (``sil``) whose inner lip
  height is at or above the closure threshold (Fig. 2.18 discusses a real mouth open in silence
  against a closed synthesized one); reported for both sequences.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any, Literal

import numpy as np
from scipy.optimize import linear_sum_assignment

from talkinghead.errors import InputError
from talkinghead.speech.timing import BILABIALS, SILENCE
from talkinghead.vision.features import CLOSURE_THRESHOLD

TP_HYSTERESIS = 2.0 / 123.0
"""Default turning-point hysteresis: 2 pixels at a 123-pixel-wide mouth (sec. 5.1, Fig. 5.6)."""
TOLERANCE_S = 0.04
"""Default timing tolerance in seconds: ±1 frame at 25 fps."""
PCA_COMPONENTS = 5
"""Default number of PCA components of :attr:`ObjectiveScores.r_pca_weighted`."""


# --------------------------------------------------------------------------- inputs


def _as_1d(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D per-frame trajectory, got shape {a.shape}")
    if a.size == 0:
        raise InputError(f"{name} is empty: give at least one frame")
    return a


def _check_positive(value: float, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return v


def _mask(valid: Any, n: int, name: str = "valid") -> np.ndarray:
    if valid is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(valid)
    if m.shape != (n,):
        raise InputError(f"{name} must have one entry per frame ({n}), got shape {m.shape}")
    return m.astype(bool)


@dataclass(frozen=True)
class Trajectories:
    """Per-frame mouth parameters of one sequence at the video frame rate.

    ``inner_height`` and ``outer_height`` are lip heights in pixels of the normalized mouth image
    (``inner_height`` is 0 at a closure), ``pca`` the PCA coefficients ``(N, K)`` (optional) and
    ``valid`` marks frames where the face was found (optional, default all valid).
    """

    inner_height: np.ndarray
    outer_height: np.ndarray
    pca: np.ndarray | None = None
    valid: np.ndarray | None = None

    def __post_init__(self) -> None:
        inner = _as_1d(self.inner_height, "inner_height")
        outer = _as_1d(self.outer_height, "outer_height")
        if outer.shape != inner.shape:
            raise InputError(
                f"outer_height has {outer.size} frames but inner_height has {inner.size}: "
                "give one value per frame for both"
            )
        object.__setattr__(self, "inner_height", inner)
        object.__setattr__(self, "outer_height", outer)
        if self.pca is not None:
            pca = np.asarray(self.pca, dtype=np.float64)
            if pca.ndim == 1:
                pca = pca[:, None]
            if pca.ndim != 2 or pca.shape[0] != inner.size or pca.shape[1] == 0:
                raise InputError(
                    f"pca must be (frames, components) with {inner.size} frames, got shape {pca.shape}"
                )
            object.__setattr__(self, "pca", pca)
        object.__setattr__(self, "valid", _mask(self.valid, inner.size))

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.inner_height.size)

    @property
    def mask(self) -> np.ndarray:
        """Frames that are valid and have finite lip heights."""
        assert self.valid is not None
        return self.valid & np.isfinite(self.inner_height) & np.isfinite(self.outer_height)


def trajectories_from_columns(table: Mapping[str, Any]) -> Trajectories:
    """Build :class:`Trajectories` from columns named like ``frames.parquet`` (DESIGN.md).

    ``table`` maps ``inner_height``, ``outer_height`` and optionally ``pca`` (one list of floats per
    frame) and ``valid`` to per-frame columns (a dict of arrays or a pandas DataFrame).
    """
    for key in ("inner_height", "outer_height"):
        if key not in table:
            raise InputError(f"the trajectory table has no column {key!r}")
    pca = None
    if "pca" in table:
        rows = [np.asarray(r, dtype=np.float64) for r in table["pca"]]
        if rows:
            if len({r.shape for r in rows}) != 1:
                raise InputError("the 'pca' column must hold the same number of coefficients in every frame")
            pca = np.stack(rows)
    valid = np.asarray(table["valid"], dtype=bool) if "valid" in table else None
    return Trajectories(
        inner_height=np.asarray(table["inner_height"], dtype=np.float64),
        outer_height=np.asarray(table["outer_height"], dtype=np.float64),
        pca=pca,
        valid=valid,
    )


def tolerance_frames(fps: float, tolerance_s: float = TOLERANCE_S) -> int:
    """The timing tolerance in whole frames: ``floor(tolerance_s · fps)`` (±1 frame at 25 fps)."""
    fps = _check_positive(fps, "fps")
    if not math.isfinite(tolerance_s) or tolerance_s < 0:
        raise InputError(f"tolerance_s must be >= 0 seconds, got {tolerance_s!r}")
    return math.floor(tolerance_s * fps + 1e-9)


def fill_invalid(x: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    """Linearly interpolate the invalid (or non-finite) frames of ``x`` from their valid neighbours."""
    ok = np.isfinite(x) & _mask(valid, x.size)
    if not ok.any():
        raise InputError("the trajectory has no valid frame")
    if ok.all():
        return x
    t = np.arange(x.size)
    return np.interp(t, t[ok], x[ok])


# --------------------------------------------------------------------------- closures


@dataclass(frozen=True)
class Closures:
    """Mouth closures: runs of frames ``start[i] … end[i]`` (inclusive) with the inner lips touching."""

    start: np.ndarray
    end: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)

    @property
    def centre(self) -> np.ndarray:
        """Centre frame of every closure (may be a half frame)."""
        return (self.start + self.end) / 2.0


def find_closures(
    inner_height: Any,
    mouth_width: float,
    *,
    threshold: float = CLOSURE_THRESHOLD,
    valid: Any = None,
    min_frames: int = 1,
) -> Closures:
    """Closures (sec. 5.1): runs of at least ``min_frames`` frames with inner lip height below
    ``threshold · mouth_width``. Invalid frames are interpolated from their neighbours first."""
    x = fill_invalid(_as_1d(inner_height, "inner_height"), valid)
    level = threshold * _check_positive(mouth_width, "mouth_width")
    closed = (x < level).astype(np.int8)
    edges = np.diff(np.concatenate(([0], closed, [0])))
    start = np.flatnonzero(edges == 1)
    end = np.flatnonzero(edges == -1) - 1
    keep = end - start + 1 >= max(1, int(min_frames))
    return Closures(start=start[keep], end=end[keep])


# --------------------------------------------------------------------------- turning points


@dataclass(frozen=True)
class TurningPoints:
    """Turning points of a trajectory: frame ``index``, ``kind`` (+1 peak, −1 trough) and ``value``."""

    index: np.ndarray
    kind: np.ndarray
    value: np.ndarray

    def __len__(self) -> int:
        return int(self.index.size)

    def select(self, keep: np.ndarray) -> TurningPoints:
        """The turning points where the boolean ``keep`` is true."""
        return TurningPoints(index=self.index[keep], kind=self.kind[keep], value=self.value[keep])


def find_turning_points(
    trajectory: Any,
    mouth_width: float,
    *,
    hysteresis: float = TP_HYSTERESIS,
    valid: Any = None,
) -> TurningPoints:
    """Peaks and troughs of a lip-height trajectory (sec. 5.1) with amplitude hysteresis.

    A succeeding peak and trough must differ by at least ``hysteresis · mouth_width`` (the thesis:
    2 pixels); smaller wiggles are noise. A flat run is one sample at its centre frame; the first and
    last runs are never turning points, nor is an extremum not followed by a large enough reversal.
    """
    y = _as_1d(trajectory, "trajectory")
    valid_mask = None if valid is None else _mask(valid, y.size)
    y = fill_invalid(y, valid_mask)
    delta = hysteresis * _check_positive(mouth_width, "mouth_width")
    empty = TurningPoints(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int8), np.zeros(0))
    # Flat runs → one sample at the run's centre.
    new_run = np.concatenate(([True], y[1:] != y[:-1]))
    starts = np.flatnonzero(new_run)
    ends = np.concatenate((starts[1:] - 1, [y.size - 1]))
    v = y[starts]
    pos = (starts + ends) // 2
    if v.size < 3:
        return empty
    slope = np.sign(np.diff(v))
    cand = np.concatenate(([0], np.flatnonzero(slope[:-1] != slope[1:]) + 1, [v.size - 1]))
    cv = v[cand]
    # Zig-zag with hysteresis over the alternating local extrema.
    found: list[tuple[int, int]] = []
    hi = lo = 0
    direction = 0  # 0: not yet known, -1: falling (tracking a trough), +1: rising (tracking a peak)
    for k in range(1, cand.size):
        val = cv[k]
        if direction == 0:
            hi = k if val > cv[hi] else hi
            lo = k if val < cv[lo] else lo
            if cv[hi] - cv[lo] >= delta:
                if hi < lo:
                    if hi > 0:
                        found.append((hi, 1))
                    direction = -1
                else:
                    if lo > 0:
                        found.append((lo, -1))
                    direction = 1
        elif direction < 0:
            if val < cv[lo]:
                lo = k
            elif val - cv[lo] >= delta:
                found.append((lo, -1))
                hi, direction = k, 1
        else:
            if val > cv[hi]:
                hi = k
            elif cv[hi] - val >= delta:
                found.append((hi, 1))
                lo, direction = k, -1
    if not found:
        return empty
    at = np.array([f[0] for f in found])
    index = pos[cand[at]]
    tp = TurningPoints(
        index=index.astype(np.int64), kind=np.array([f[1] for f in found], dtype=np.int8), value=cv[at]
    )
    return tp if valid_mask is None else tp.select(valid_mask[index])


# --------------------------------------------------------------------------- matching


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


# --------------------------------------------------------------------------- correlation


def cross_correlation(a: Any, b: Any, valid: Any = None) -> float:
    """Normalized cross-correlation r of Eq. 2.16 between two trajectories over the valid frames.

    NaN when fewer than two frames are valid or one trajectory is constant there.
    """
    x, y = _as_1d(a, "a"), _as_1d(b, "b")
    if x.shape != y.shape:
        raise InputError(
            f"the trajectories have {x.size} and {y.size} frames: compare sequences of equal length"
        )
    ok = _mask(valid, x.size) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return math.nan
    dx, dy = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
    den = math.sqrt(float(dx @ dx)) * math.sqrt(float(dy @ dy))
    return min(1.0, max(-1.0, float(dx @ dy) / den)) if den > 0 else math.nan


def _as_pca(x: Any, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.size == 0:
        raise InputError(f"{name} must be a non-empty (frames, components) array, got shape {a.shape}")
    return a


def pca_correlations(synth_pca: Any, real_pca: Any, valid: Any = None) -> np.ndarray:
    """Eq. 2.16 for every PCA component: r_pca,k between synthesized and real coefficient k."""
    s, r = _as_pca(synth_pca, "synth_pca"), _as_pca(real_pca, "real_pca")
    if s.shape != r.shape:
        raise InputError(f"the PCA trajectories have shapes {s.shape} and {r.shape}: they must be equal")
    ok = _mask(valid, s.shape[0]) & np.isfinite(s).all(axis=1) & np.isfinite(r).all(axis=1)
    if ok.sum() < 2:
        return np.full(s.shape[1], np.nan)
    ds, dr = s[ok] - s[ok].mean(axis=0), r[ok] - r[ok].mean(axis=0)
    den = np.sqrt((ds * ds).sum(axis=0)) * np.sqrt((dr * dr).sum(axis=0))
    num = (ds * dr).sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, np.clip(num / np.where(den > 0, den, 1.0), -1.0, 1.0), np.nan)


def pca_correlation(
    synth_pca: Any, real_pca: Any, valid: Any = None, *, components: int = 1, eigenvalues: Any = None
) -> float:
    """r_pca (Eq. 2.16): with ``components=1`` the correlation of the first PCA coefficient (the thesis);
    with more, the mean of the per-component correlations of the first ``components`` coefficients
    weighted by ``eigenvalues`` (default: the variance of each real coefficient over the valid
    frames). Components without a correlation (constant) are left out; NaN if none is left."""
    if int(components) < 1:
        raise InputError(f"components must be >= 1, got {components!r}")
    s, r = _as_pca(synth_pca, "synth_pca"), _as_pca(real_pca, "real_pca")
    k = min(int(components), s.shape[1])
    rk = pca_correlations(s[:, :k], r[:, :k], valid)
    if eigenvalues is None:
        ok = _mask(valid, r.shape[0]) & np.isfinite(r[:, :k]).all(axis=1)
        w = r[ok, :k].var(axis=0) if ok.any() else np.ones(k)
    else:
        w = np.asarray(eigenvalues, dtype=np.float64).ravel()[:k]
        if w.size < k or (w < 0).any():
            raise InputError(f"eigenvalues must hold {k} non-negative values")
    use = np.isfinite(rk) & (w > 0)
    if not use.any():
        return math.nan
    return float((rk[use] * w[use]).sum() / w[use].sum())


# --------------------------------------------------------------------------- silence


def _phones(phones: Any, n: int) -> np.ndarray | None:
    if phones is None:
        return None
    p = np.asarray(phones, dtype=object)
    if p.shape != (n,):
        raise InputError(f"phones must hold one label per frame ({n}), got shape {p.shape}")
    return p


def silence_open_counts(
    inner_height: Any,
    phones: Any,
    mouth_width: float,
    *,
    threshold: float = CLOSURE_THRESHOLD,
    valid: Any = None,
    silence: str = SILENCE,
) -> tuple[int, int]:
    """``(silent frames, open silent frames)``: valid frames labelled ``silence`` and those among
    them whose inner lip height is at or above the closure threshold."""
    x = _as_1d(inner_height, "inner_height")
    p = _phones(phones, x.size)
    assert p is not None
    sil = (p == silence) & _mask(valid, x.size) & np.isfinite(x)
    level = threshold * _check_positive(mouth_width, "mouth_width")
    return int(sil.sum()), int((sil & (x >= level)).sum())


def silence_open_rate(inner_height: Any, phones: Any, mouth_width: float, **kwargs: Any) -> float:
    """Share of silent frames with an open mouth (see :func:`silence_open_counts`); NaN without silence."""
    n, n_open = silence_open_counts(inner_height, phones, mouth_width, **kwargs)
    return n_open / n if n else math.nan


def speech_span(phones: Any, silence: str = SILENCE) -> tuple[int, int] | None:
    """First and last frame not labelled ``silence`` (the "speaking part"), or None if all silent."""
    p = np.asarray(phones, dtype=object).ravel()
    speech = np.flatnonzero(p != silence)
    return (int(speech[0]), int(speech[-1])) if speech.size else None


# --------------------------------------------------------------------------- scores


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
    if not isinstance(synth, Trajectories) or not isinstance(real, Trajectories):
        raise InputError("synth and real must be Trajectories")
    if synth.n_frames != real.n_frames:
        raise InputError(
            f"the synthesized sequence has {synth.n_frames} frames but the real one {real.n_frames}: "
            "drive the synthesis with the real recording's phones and durations"
        )
    if tp_feature not in ("outer", "inner"):
        raise InputError(f"tp_feature must be 'outer' or 'inner', got {tp_feature!r}")
    n = synth.n_frames
    mouth_width = _check_positive(mouth_width, "mouth_width")
    tol = tolerance_frames(fps, tolerance_s)
    p = _phones(phones, n)
    valid = synth.mask & real.mask
    if not valid.any():
        raise InputError("no frame is valid in both sequences: nothing to compare")

    cl_real = find_closures(real.inner_height, mouth_width, threshold=closure_threshold, valid=valid)
    cl_synth = find_closures(synth.inner_height, mouth_width, threshold=closure_threshold, valid=valid)
    cm = match_closures(cl_real, cl_synth, tol)
    bil = bilabial_closures(cl_real, p, tol)
    n_bil = int(bil.sum())
    n_bil_matched = int(bil[cm.real].sum())

    def tps(t: Trajectories) -> TurningPoints:
        x = t.outer_height if tp_feature == "outer" else t.inner_height
        return find_turning_points(x, mouth_width, hysteresis=tp_hysteresis, valid=valid)

    tp_real, tp_synth = tps(real), tps(synth)
    span = speech_span(p, silence) if (p is not None and tp_speech_only) else None
    if span is not None:
        lo, hi = span[0] - tol, span[1] + tol
        tp_real = tp_real.select((tp_real.index >= lo) & (tp_real.index <= hi))
        tp_synth = tp_synth.select((tp_synth.index >= lo) & (tp_synth.index <= hi))
    tm = match_turning_points(tp_real, tp_synth, tol)

    r_pca = r_pca_w = math.nan
    if synth.pca is not None and real.pca is not None:
        k = min(synth.pca.shape[1], real.pca.shape[1])
        r_pca = pca_correlation(synth.pca[:, :k], real.pca[:, :k], valid, components=1)
        r_pca_w = pca_correlation(synth.pca[:, :k], real.pca[:, :k], valid, components=pca_components)

    if p is not None:
        kw: dict[str, Any] = {"threshold": closure_threshold, "valid": valid, "silence": silence}
        n_sil, open_synth = silence_open_counts(synth.inner_height, p, mouth_width, **kw)
        _, open_real = silence_open_counts(real.inner_height, p, mouth_width, **kw)
    else:
        n_sil = open_synth = open_real = 0

    return ObjectiveScores(
        fps=float(fps),
        n_frames=n,
        n_valid=int(valid.sum()),
        tolerance_frames=tol,
        closures_real=len(cl_real),
        closures_synth=len(cl_synth),
        closures_matched=cm.n_matched,
        closure_match_rate=cm.rate,
        closure_count_ratio=len(cl_synth) / len(cl_real) if len(cl_real) else math.nan,
        closures_real_bilabial=n_bil,
        closures_matched_bilabial=n_bil_matched,
        closure_match_rate_bilabial=n_bil_matched / n_bil if n_bil else math.nan,
        closure_offset_mean=_mean(cm.offset),
        closure_offset_max=float(np.abs(cm.offset).max()) if cm.n_matched else math.nan,
        tp_real=len(tp_real),
        tp_synth=len(tp_synth),
        tp_matched=tm.n_matched,
        r_tp=tm.rate,
        f_tp=tm.false_rate,
        tp_offset_mean=_mean(tm.offset),
        r_h=cross_correlation(synth.outer_height, real.outer_height, valid),
        r_inner=cross_correlation(synth.inner_height, real.inner_height, valid),
        r_pca=r_pca,
        r_pca_weighted=r_pca_w,
        silence_frames=n_sil,
        silence_open_synth=open_synth,
        silence_open_real=open_real,
        silence_open_rate_synth=open_synth / n_sil if n_sil else math.nan,
        silence_open_rate_real=open_real / n_sil if n_sil else math.nan,
    )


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
    utterances, ``<name>_se`` (sample standard deviation / √n; NaN with fewer than two): on 32 GRID
    clips a closure match of 0.92 carries about ±0.02, so differences of that size are noise.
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
