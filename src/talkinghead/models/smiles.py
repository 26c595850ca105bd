"""Smiles found in the lips (thesis sec. 3.2, Fig. 3.5): a per-speaker detector giving every frame a
smile label and an intensity, for recordings whose expression nobody labelled.

Speech moves the lips much more than a smile does, so a frame is judged against the speaker's own
neutral mouth *at the same viseme and lip heights*: a smile widens the mouth at equal height (Fig. 3.5)
and raises its corners towards the lip centre. The two residuals (:func:`lip_residuals`: the mouth
width and the corner raise, less what a neutral mouth of that viseme, outer and inner lip height has)
are the detector's evidence; they are averaged over :data:`SMOOTH_S` (a smile lasts seconds, a
viseme a tenth of one) and labelled in stretches (:func:`stretches`: hysteresis, none shorter than
:data:`MIN_STRETCH_S`).

* **unsupervised** (no labelled smiles): the neutral baseline is fitted robustly to every frame
  (then again without the smiles found; or to the labelled neutral frames, when there are
  :data:`MIN_UNSUPERVISED_S` of them), and each residual is measured in units of
  its spread on the neutral side (the half below the median, which smiles do not reach). A stretch
  smiles where the mean of both passes :data:`ENTER_Z` and lasts until it falls below
  :data:`LEAVE_Z`: a speaker who never smiles gets no smile. It needs :data:`MIN_UNSUPERVISED_S` of
  valid frames to know the speaker's neutral mouth; less is all neutral, and so are smiles found in
  fewer than :data:`MIN_SMILING_SHARE` of the frames.
* **self-trained** (unsupervised, then): where the unsupervised stretches hold at least
  :data:`MIN_LABELLED` frames and :data:`MIN_SMILING_SHARE` of them, they and the calm frames (score
  under :data:`CALM_Z`) train the supervised discriminant below, which then labels every frame: it
  sees the PCA of the mouth images too, and finds the milder smiles of a speaker whose broad ones
  the lips alone found.
* **supervised** (labelled neutral and smiling takes, at least :data:`MIN_LABELLED` frames each): the
  baseline is fitted to the labelled neutral frames, and a linear discriminant (shrunk LDA) of both
  residuals and the first :data:`PCA_USED` PCA coefficients scores every frame; the score is
  measured against the labelled neutral frames' spread, and the threshold (to enter and to leave a
  smile) is the one that tells the labelled frames apart best.

The intensity (0–1) is the smoothed score between the neutral centre (0) and a full smile of this
speaker (1: :data:`FULL_QUANTILE` of the smiling frames' scores). The module computes from arrays
only (no files): the build (:mod:`talkinghead.analysis.write`) hands it the features it already has.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from talkinghead.errors import InputError

SMOOTH_S = 0.5
"""Seconds of the moving mean of the per-frame evidence (a few visemes: speech averages out)."""
MIN_STRETCH_S = 0.5
"""No smile and no neutral gap between smiles is shorter than this (spread vowels, the "eight" of a
GRID sentence, pass the unsupervised threshold for up to 0.45 s)."""
ENTER_Z = 3.5
"""Unsupervised: a smile starts where the smoothed evidence passes this many neutral spreads …"""
LEAVE_Z = 2.0
"""… and lasts until it falls below this many."""
MIN_LABELLED = 50
"""Frames of each labelled expression the supervised detector needs (else unsupervised)."""
MIN_FRAMES = 50
"""Valid frames the supervised detector needs: fewer are all neutral."""
MIN_UNSUPERVISED_S = 20.0
"""Seconds of valid frames the unsupervised detector needs to know a speaker's neutral mouth at every
viseme: less is all neutral (method ``none``)."""
PCA_USED = 8
"""PCA coefficients the supervised discriminant sees besides the two residuals."""
FULL_QUANTILE = 90
"""Percentile of the smiling frames' scores that is intensity 1."""
SHRINK = 0.1
"""Shrinkage of the discriminant's within-class covariance towards its mean variance."""
MIN_SMILING_SHARE = 0.01
"""Unsupervised: stretches holding fewer than this share of the valid frames are left neutral: more
likely false alarms than a speaker's smiles (GRID s1, a man reading without expression: 0.26 % of
its 15 minutes), and too few to speak smiling with."""
FRONTAL_DEG = (20.0, 30.0)
"""Largest head pitch and yaw (degrees) at which a frame's lips are judged: beyond them the normalized
mouth is a view of a turned head (VidTIMIT fadg0's head turns, yaw 50–58°, read as smiles), so such
frames are neither evidence nor baseline, and never labelled smiling."""
REFITS = 2
"""Unsupervised: times the neutral baseline is fitted again without the smiles found."""
HUBER = 1.5
"""Robust baseline fit: residuals beyond this many spreads are down-weighted (Huber)."""
CALM_Z = 1.0
"""Self-training: frames whose unsupervised score is below this (and not in a smile found) are the
neutral side of the discriminant trained on the smiles found."""
METHODS = ("supervised", "self-trained", "unsupervised", "none")


@dataclass(frozen=True, eq=False)
class LipFeatures:
    """What the detector reads of every frame (``N`` rows): the mouth ``width``, ``outer`` and
    ``inner`` lip heights (pixels of the normalized mouth image), the ``raise`` of the mouth corners
    towards the lip centre (pixels, up positive, :func:`corner_raise`), the ``viseme`` (1–22) and the
    ``pca`` coefficients ``(N, C)``."""

    width: np.ndarray
    outer: np.ndarray
    inner: np.ndarray
    raise_: np.ndarray
    viseme: np.ndarray
    pca: np.ndarray

    def __post_init__(self) -> None:
        n = len(np.asarray(self.width))
        for name in ("width", "outer", "inner", "raise_", "viseme", "pca"):
            v = np.asarray(getattr(self, name), dtype=np.int64 if name == "viseme" else np.float64)
            if len(v) != n:
                raise InputError(f"lip features: {name} has {len(v)} rows, width {n}")
            object.__setattr__(self, name, v)
        if self.pca.ndim != 2:
            object.__setattr__(self, "pca", self.pca.reshape(n, -1))

    def __len__(self) -> int:
        return len(self.width)


def corner_raise(landmarks: np.ndarray) -> np.ndarray:
    """How far the mouth corners are above the middle of the outer lip centres, pixels ``(N,)`` (up
    positive), of the 20 AAM lip landmarks ``(N, 20, 2)`` (Fig. 2.9: corners 0 and 6, outer lip
    centres 3 and 9)."""
    lm = np.asarray(landmarks, np.float64)
    return (lm[:, 3, 1] + lm[:, 9, 1]) / 2 - (lm[:, 0, 1] + lm[:, 6, 1]) / 2


@dataclass(frozen=True, eq=False)
class SmileLabels:
    """The detector's verdict per frame: ``smile`` (bool), ``intensity`` (0–1, float32) and the
    smoothed ``score`` (neutral spreads above the neutral centre; the intensity follows it even where
    :attr:`dropped` stretches are left neutral); the ``method`` (one of
    :data:`METHODS`) and the ``enter``/``leave`` thresholds of the score it used."""

    smile: np.ndarray
    intensity: np.ndarray
    score: np.ndarray
    method: str
    enter: float
    leave: float
    dropped: int = 0
    """Unsupervised: frames of stretches found but left neutral, too few to be the speaker's smiles
    (:data:`MIN_SMILING_SHARE`)."""

    def summary(self) -> dict:
        """What a build's report keeps of it: the method, thresholds and smiling share."""
        return {"method": self.method, "enter": round(self.enter, 3), "leave": round(self.leave, 3),
                "smiling_frames": int(self.smile.sum()), "frames": len(self.smile),
                "dropped_frames": self.dropped}  # fmt: skip


def _design(f: LipFeatures) -> np.ndarray:
    """A neutral mouth's width or raise: one level per viseme, linear in both lip heights."""
    levels = [(f.viseme == v).astype(np.float64) for v in np.unique(f.viseme)]
    return np.column_stack([*levels, f.outer, f.inner])


def _spread(r: np.ndarray) -> tuple[float, float]:
    """The median of ``r`` and its spread on the lower side (1.4826 × the median distance below it)."""
    c = float(np.median(r))
    below = c - r[r < c]
    s = 1.4826 * float(np.median(below)) if len(below) else 0.0
    return c, max(s, 1e-6)


def lip_residuals(f: LipFeatures, fit: np.ndarray) -> np.ndarray:
    """``(N, 2)``: every frame's mouth width and corner raise less a neutral mouth's at its viseme and
    lip heights, the neutral mouth fitted (robustly, Huber weights) to the frames ``fit`` (bool)."""
    x = _design(f)
    out = np.zeros((len(f), 2))
    for k, y in enumerate((f.width, f.raise_)):
        weight = np.ones(int(fit.sum()))
        for _ in range(5):
            coef = np.linalg.lstsq(x[fit] * weight[:, None], y[fit] * weight, rcond=None)[0]
            r = y - x @ coef
            scale = 1.4826 * float(np.median(np.abs(r[fit]))) + 1e-9
            weight = np.sqrt(1.0 / np.maximum(1.0, np.abs(r[fit]) / (HUBER * scale)))
        out[:, k] = r
    return out


def smoothed(values: np.ndarray, valid: np.ndarray, segments: np.ndarray, frames: int) -> np.ndarray:
    """The moving mean of ``values`` over ``frames`` rows within each run of equal ``segments`` (rows of
    one continuous recording, in time order); frames without a face take their neighbours' values."""
    out = np.zeros(len(values))
    cuts = np.flatnonzero(np.diff(segments)) + 1
    for rows in np.split(np.arange(len(values)), cuts):
        ok = valid[rows]
        if not ok.any():
            continue
        filled = np.interp(rows, rows[ok], values[rows][ok])
        out[rows] = uniform_filter1d(filled, max(1, frames), mode="nearest")
    return out


def stretches(
    score: np.ndarray, segments: np.ndarray, enter: float, leave: float, shortest: int
) -> np.ndarray:
    """Smiling rows: within each segment a stretch starts where ``score`` reaches ``enter`` and ends
    where it falls below ``leave``; neutral gaps and smiles shorter than ``shortest`` rows are
    closed and dropped (in that order)."""
    out = np.zeros(len(score), bool)
    cuts = np.flatnonzero(np.diff(segments)) + 1
    for rows in np.split(np.arange(len(score)), cuts):
        on, s = False, score[rows]
        state = np.zeros(len(rows), bool)
        for i, v in enumerate(s):
            on = v >= enter if not on else v >= leave
            state[i] = on
        state = _runs_at_least(state, shortest, value=False)
        out[rows] = _runs_at_least(state, shortest, value=True)
    return out


def _runs_at_least(state: np.ndarray, shortest: int, value: bool) -> np.ndarray:
    """``state`` with its runs of ``value`` shorter than ``shortest`` flipped (inner runs only for
    gaps: a neutral start or end of a recording stays)."""
    out = state.copy()
    edges = np.flatnonzero(np.diff(np.r_[0, (state == value).astype(np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        inner = a > 0 and b < len(state)
        if b - a < shortest and (value or inner):
            out[a:b] = not value
    return out


def _lda(x: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    """Shrunk linear discriminant of the rows ``pos`` against ``neg`` of ``x`` (standardised)."""
    mu_p, mu_n = x[pos].mean(axis=0), x[neg].mean(axis=0)
    within = np.cov(np.vstack([x[pos] - mu_p, x[neg] - mu_n]).T).reshape(x.shape[1], x.shape[1])
    within = (1 - SHRINK) * within + SHRINK * np.trace(within) / len(within) * np.eye(len(within))
    return np.linalg.solve(within, mu_p - mu_n)


def _best_threshold(score: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> float:
    """The threshold of ``score`` with the best balanced accuracy between rows ``pos`` and ``neg``."""
    cands = np.unique(np.percentile(score[pos | neg], np.linspace(1, 99, 197)))
    acc = [((score[pos] >= t).mean() + (score[neg] < t).mean()) / 2 for t in cands]
    return float(cands[int(np.argmax(acc))])


def _intensity(score: np.ndarray, smile: np.ndarray) -> np.ndarray:
    full = float(np.percentile(score[smile], FULL_QUANTILE)) if smile.sum() >= 3 else 2 * ENTER_Z
    return np.clip(score / max(full, ENTER_Z), 0.0, 1.0).astype(np.float32)


def _supervised(
    f: LipFeatures, valid: np.ndarray, segments: np.ndarray, window: int, pos: np.ndarray, neg: np.ndarray
) -> tuple[np.ndarray, float]:
    """The smoothed discriminant score (labelled neutral spreads above their mean) and its threshold."""
    x = np.column_stack([lip_residuals(f, neg), f.pca[:, :PCA_USED]])
    x = (x - x[valid].mean(axis=0)) / (x[valid].std(axis=0) + 1e-9)
    raw = smoothed(x @ _lda(x, pos, neg), valid, segments, window)
    score = (raw - float(np.mean(raw[neg]))) / (float(np.std(raw[neg])) + 1e-9)
    return score, _best_threshold(score, pos, neg)


def _unsupervised(
    f: LipFeatures, valid: np.ndarray, segments: np.ndarray, window: int, base: np.ndarray
) -> np.ndarray:
    """The smoothed mean of both residuals, each in neutral spreads of the ``base`` frames, measured
    again in the spreads of its own smoothed values there."""
    res = lip_residuals(f, base)
    z = np.zeros(len(f))
    for k in range(res.shape[1]):
        c, s = _spread(res[base, k])
        z += (res[:, k] - c) / s / res.shape[1]
    score = smoothed(z, valid, segments, window)
    c, s = _spread(score[base])
    return (score - c) / s


def _found(
    f: LipFeatures,
    valid: np.ndarray,
    segments: np.ndarray,
    window: int,
    shortest: int,
    neutral: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The unsupervised score and its smiling stretches, the baseline fitted to the ``neutral`` frames
    (labelled) or to every valid one, then again without the smiles found (:data:`REFITS`)."""
    base = valid if neutral is None else neutral
    for _ in range(REFITS + 1):
        score = _unsupervised(f, valid, segments, window, base)
        smile = stretches(score, segments, ENTER_Z, LEAVE_Z, shortest)
        if neutral is not None or (valid & ~smile).sum() < MIN_FRAMES:
            break
        base = valid & ~smile
    return score, smile


def frontal(pose: np.ndarray) -> np.ndarray:
    """Frames whose head pose ``(N, 6)`` (``rx ry rz …``, radians) is within :data:`FRONTAL_DEG`."""
    deg = np.degrees(np.abs(np.asarray(pose, np.float64)[:, :2]))
    return (deg[:, 0] <= FRONTAL_DEG[0]) & (deg[:, 1] <= FRONTAL_DEG[1])


def detect_smiles(
    f: LipFeatures,
    valid: np.ndarray,
    segments: np.ndarray,
    fps: float,
    labels: np.ndarray | None = None,
    pose: np.ndarray | None = None,
) -> SmileLabels:
    """Smile label and intensity of every frame of ``f``. ``valid``: frames whose lips were found;
    ``segments``: an id per row, equal for the rows of one continuous recording (in time order);
    ``labels``: per row ``"neutral"``, ``"smile"`` or anything else (unlabelled). Supervised when the
    valid labelled rows hold :data:`MIN_LABELLED` of both, else unsupervised (module docstring).
    ``pose``: the rows' head poses ``(N, 6)``; frames of a turned head (:func:`frontal`) are judged
    as if their lips had not been found (their intensity follows their neighbours'), never smiling."""
    n = len(f)
    valid = np.asarray(valid, bool)
    segments = np.asarray(segments)
    if len(valid) != n or len(segments) != n or (labels is not None and len(labels) != n):
        raise InputError(f"detect_smiles: valid, segments and labels need {n} rows like the features")
    if pose is not None and np.shape(pose) != (n, 6):
        raise InputError(f"detect_smiles: pose must be ({n}, 6), got {np.shape(pose)}")
    turned = np.zeros(n, bool) if pose is None else ~frontal(pose)
    valid = valid & ~turned
    if fps <= 0:
        raise InputError(f"detect_smiles: fps must be positive, got {fps}")
    lab = np.full(n, "") if labels is None else np.asarray(labels).astype(str)
    pos, neg = valid & (lab == "smile"), valid & (lab == "neutral")
    window, shortest = round(SMOOTH_S * fps), max(1, round(MIN_STRETCH_S * fps))
    supervised = pos.sum() >= MIN_LABELLED and neg.sum() >= MIN_LABELLED
    if valid.sum() < (MIN_FRAMES if supervised else MIN_UNSUPERVISED_S * fps):
        zero = np.zeros(n)
        return SmileLabels(np.zeros(n, bool), zero.astype(np.float32), zero, "none", ENTER_Z, LEAVE_Z)
    if supervised:
        score, enter = _supervised(f, valid, segments, window, pos, neg)
        leave, method = enter, "supervised"  # the labels' own boundary: a gap below it only adds false smiles
    else:
        score, found = _found(
            f, valid, segments, window, shortest, neg if neg.sum() >= MIN_UNSUPERVISED_S * fps else None
        )
        enter, leave, method = ENTER_Z, LEAVE_Z, "unsupervised"
        if found[valid].mean() >= MIN_SMILING_SHARE and found.sum() >= MIN_LABELLED:
            calm = (neg | (valid & (score < CALM_Z))) & ~found
            score, enter = _supervised(f, valid, segments, window, valid & found, calm)
            leave, method = enter, "self-trained"
    smile = stretches(score, segments, enter, leave, shortest)
    intensity = _intensity(score, smile)
    dropped = 0
    smile &= ~turned
    if method != "supervised" and smile[valid].mean() < MIN_SMILING_SHARE:
        dropped, smile = int(smile.sum()), np.zeros(n, bool)
    return SmileLabels(smile, intensity, score, method, enter, leave, dropped)


def frame_ranges(smile: np.ndarray, frames: np.ndarray) -> list[tuple[int, int]]:
    """The smiling stretches as ``(first, last)`` frame numbers (inclusive) of ``frames`` (the rows'
    frame indices in their recording, consecutive within a stretch)."""
    out = []
    edges = np.flatnonzero(np.diff(np.r_[0, np.asarray(smile, np.int8), 0]))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        fr = np.asarray(frames)[a:b]
        gaps = np.flatnonzero(np.diff(fr) != 1) + 1
        out += [(int(p[0]), int(p[-1])) for p in np.split(fr, gaps)]
    return out
