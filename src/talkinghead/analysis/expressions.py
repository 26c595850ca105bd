"""The expression of every stored frame: the manifests' labels, and the smile detector's
(:mod:`talkinghead.models.smiles`) for recordings nobody labelled (``build --expressions``,
:data:`~talkinghead.analysis.settings.EXPRESSION_MODES`).

Every frame also gets the detector's smile intensity (0–1), labelled or not: a label says what the
take was meant to be, the intensity how much the lips smile. The detector learns from the labelled
takes when there are both neutral and smiling ones, and finds smiles unsupervised otherwise."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.models.smiles import LipFeatures, SmileLabels, corner_raise, detect_smiles, frame_ranges
from talkinghead.speech.timing import Timing
from talkinghead.vision.geometry import LipGeometry

AUTO = "auto"
"""``speaker.json`` ``sources[].expression`` of an utterance whose labels the detector gave."""
CHANGING = "changing"
"""``speaker.json`` ``sources[].expression`` of a take whose manifest gives ``changes``: its expression
changes while it is spoken (``frames.parquet`` holds each frame's)."""
UNLABELLED = ""
"""The per-frame label of a frame whose recording has none (before the detector or the mode decides)."""


AFTER = "_after"
"""The suffix of a take's expression shown after its speech: ``smile_after`` (the thesis' smiling
after speaking), and so for any other expression (``surprise_after``)."""


def frame_expressions(
    expression: str | None,
    timing: Timing,
    n: int,
    fps: float,
    changes: Sequence[tuple[float, str]] = (),
    frames: np.ndarray | None = None,
) -> np.ndarray:
    """Per-frame expression label: an ``X_after`` take is neutral while speaking and ``X`` after its
    last word (``smile_after``: smiling after); any other label holds throughout, up to the first of
    the take's ``changes`` (seconds on the recording's clock, the expression from then on: a frame
    shows the one its centre has passed; ``frames`` the frames' numbers in the recording, default
    ``0 … n−1``); an unlabelled recording (None) is :data:`UNLABELLED` before any change."""
    if expression is None:
        out = np.full(n, UNLABELLED, dtype=object)
    elif not expression.endswith(AFTER):
        out = np.full(n, expression, dtype=object)
    else:
        end = timing.words[-1].end if timing.words else 0.0
        t = (np.arange(n) + 0.5) / fps
        out = np.where(t >= end, expression[: -len(AFTER)], "neutral").astype(object)
    if changes:
        at = ((np.arange(n) if frames is None else np.asarray(frames, np.float64)) + 0.5) / fps
        for start, label in changes:
            out[at >= start] = label
    return out.astype(str)


def source_expression(expression: str | None, mode: str, changes: Sequence[tuple[float, str]] = ()) -> str:
    """What ``speaker.json`` says of an utterance's expression: the manifest's label, :data:`CHANGING`
    for a take with ``changes``, :data:`AUTO` where the detector labels it, ``neutral`` where nothing
    does (or every label is ignored)."""
    if mode == "neutral":
        return "neutral"
    if changes:
        return CHANGING
    if expression is None:
        return AUTO if mode == AUTO else "neutral"
    return expression


def segments_of(sources: Sequence[str], frames: np.ndarray) -> np.ndarray:
    """An id per row, new where the recording (its ``sources`` path) changes or its frame numbers do
    not follow on: the continuous stretches a smile is followed through (the parts of a long
    recording cut at its pauses are one)."""
    src = np.asarray(sources)
    fr = np.asarray(frames, np.int64)
    cut = np.r_[False, (src[1:] != src[:-1]) | (np.diff(fr) != 1)]
    return np.cumsum(cut)


@dataclass(frozen=True, eq=False)
class FrameExpressions:
    """Every row's final ``expression`` label and smile ``intensity`` (float32, 0–1), the detector's
    verdict they came from and the ``mode``."""

    expression: np.ndarray
    intensity: np.ndarray
    detected: SmileLabels
    mode: str
    auto_rows: np.ndarray
    """Rows whose label the detector gave."""

    def summary(self, utterances: np.ndarray, frames: np.ndarray) -> dict[str, Any]:
        """What ``speaker.json`` ``analysis.expressions`` keeps: the mode, the detector's method and
        thresholds, and per utterance it labelled its smiling frame ranges ``[first, last]``."""
        ranges = {}
        for u in dict.fromkeys(np.asarray(utterances)[self.auto_rows].tolist()):
            rows = self.auto_rows & (utterances == u)
            ranges[u] = [list(r) for r in frame_ranges(self.detected.smile[rows], frames[rows])]
        return {"mode": self.mode, "detector": self.detected.summary(), "detected": ranges}


def label_frames(
    given: np.ndarray,
    mode: str,
    geometry: LipGeometry,
    landmarks: np.ndarray,
    viseme: np.ndarray,
    pca: np.ndarray,
    valid: np.ndarray,
    segments: np.ndarray,
    fps: float,
    pose: np.ndarray | None = None,
) -> FrameExpressions:
    """The final labels of rows whose manifest labels are ``given`` (:data:`UNLABELLED` where none)
    under ``mode``, and every row's smile intensity, from the rows' lip ``geometry``, AAM
    ``landmarks`` ``(N, 20, 2)``, ``viseme``, ``pca`` coefficients, ``valid`` flags and head ``pose``
    ``(N, 6)`` (a turned head's frames are not judged, :func:`~talkinghead.models.smiles.frontal`)."""
    given = np.asarray(given).astype(str)
    features = LipFeatures(geometry.mouth_width, geometry.outer_height, geometry.inner_height,
                           corner_raise(landmarks), viseme, pca)  # fmt: skip
    detected = detect_smiles(features, valid, segments, fps, None if mode == "neutral" else given, pose)
    unlabelled = given == UNLABELLED
    auto_rows = unlabelled if mode == AUTO else np.zeros(len(given), bool)
    if mode == "neutral":
        expression = np.full(len(given), "neutral")
    else:
        expression = np.where(unlabelled, "neutral", given)
        expression = np.where(auto_rows & detected.smile, "smile", expression)
    return FrameExpressions(expression.astype(str), detected.intensity, detected, mode, auto_rows)
