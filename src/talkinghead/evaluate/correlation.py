"""Normalized cross-correlation of a synthesized and a real trajectory (thesis Eq. 2.16).

**Cross-correlation** (Eq. 2.16): the normalized (Pearson) correlation over the valid frames.
``r_h`` uses the outer lip height (Fig. 2.18: "the maximal top to bottom distance of the outer lip
contour"), ``r_pca`` the first PCA coefficient, as in the thesis. For several PCA components,
:func:`pca_correlation` takes the mean of the per-component correlations weighted by the
eigenvalues (by default: the variance of each real coefficient over the utterance), reported as
:attr:`~talkinghead.evaluate.objective.ObjectiveScores.r_pca_weighted`. A constant trajectory has no
correlation: NaN.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.series import frame_mask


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
    ok = frame_mask(valid, s.shape[0]) & np.isfinite(s).all(axis=1) & np.isfinite(r).all(axis=1)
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
        ok = frame_mask(valid, r.shape[0]) & np.isfinite(r[:, :k]).all(axis=1)
        w = r[ok, :k].var(axis=0) if ok.any() else np.ones(k)
    else:
        w = np.asarray(eigenvalues, dtype=np.float64).ravel()[:k]
        if w.size < k or (w < 0).any():
            raise InputError(f"eigenvalues must hold {k} non-negative values")
    use = np.isfinite(rk) & (w > 0)
    if not use.any():
        return math.nan
    return float((rk[use] * w[use]).sum() / w[use].sum())
