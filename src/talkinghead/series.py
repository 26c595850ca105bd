"""Per-frame series (trajectories over the frames of a video): their input checks and the normalized
cross-correlation of two of them (thesis Eq. 2.16), shared by the analysis (a recording's audio–video
offset) and the evaluation (synthesized against real trajectories)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from talkinghead.errors import InputError


def as_1d(x: Any, name: str) -> np.ndarray:
    """``x`` as a float 1-D per-frame trajectory of at least one frame (else :class:`InputError`)."""
    a = np.asarray(x, dtype=np.float64)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D per-frame trajectory, got shape {a.shape}")
    if a.size == 0:
        raise InputError(f"{name} is empty: give at least one frame")
    return a


def check_positive(value: float, name: str) -> float:
    """``value`` as a float, which must be finite and positive (else :class:`InputError`)."""
    v = float(value)
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return v


def frame_mask(valid: Any, n: int, name: str = "valid") -> np.ndarray:
    """The boolean per-frame mask ``valid`` of ``n`` frames (all true when ``valid`` is None)."""
    if valid is None:
        return np.ones(n, dtype=bool)
    m = np.asarray(valid)
    if m.shape != (n,):
        raise InputError(f"{name} must have one entry per frame ({n}), got shape {m.shape}")
    return m.astype(bool)


def cross_correlation(a: Any, b: Any, valid: Any = None) -> float:
    """Normalized cross-correlation r of Eq. 2.16 between two trajectories over the valid frames.

    NaN when fewer than two frames are valid or one trajectory is constant there.
    """
    x, y = as_1d(a, "a"), as_1d(b, "b")
    if x.shape != y.shape:
        raise InputError(
            f"the trajectories have {x.size} and {y.size} frames: compare sequences of equal length"
        )
    ok = frame_mask(valid, x.size) & np.isfinite(x) & np.isfinite(y)
    if ok.sum() < 2:
        return math.nan
    dx, dy = x[ok] - x[ok].mean(), y[ok] - y[ok].mean()
    den = math.sqrt(float(dx @ dx)) * math.sqrt(float(dy @ dy))
    return min(1.0, max(-1.0, float(dx @ dy) / den)) if den > 0 else math.nan


def true_runs(mask: Any) -> list[tuple[int, int]]:
    """``[start, stop)`` of every run of consecutive true values of the 1-D ``mask``."""
    v = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(v.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))
