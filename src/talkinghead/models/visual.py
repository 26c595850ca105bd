"""The visual feature vectors ``U`` and weights ``k_d`` of the concatenation cost (thesis Eq. 2.3–2.4)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.phone_distance import M_COMPONENTS
from talkinghead.vision.geometry import LipGeometry
from talkinghead.vision.visibility import Visibility


@dataclass(frozen=True)
class VisualWeights:
    """Weights ``k_d`` of the visual cost (Eq. 2.4) by feature group.

    ``pca`` is the total weight of the PCA block, spread over its ``n_pca`` components in proportion
    to their eigenvalues (``k_d = pca · λ_d / Σ_{j≤n_pca} λ_j``, as the thesis prescribes); the other
    weights apply to one feature each.
    """

    pca: float = 1.0
    mouth_width: float = 1.0
    outer_height: float = 1.0
    inner_height: float = 1.0
    teeth: float = 0.5
    tongue: float = 0.5
    n_pca: int = M_COMPONENTS


@dataclass(frozen=True, eq=False)
class VisualFeatures:
    """Feature vectors ``U`` ``(N, D)`` float32, weights ``k_d`` ``(D,)`` and column ``names``.

    Columns: ``pca1 … pcaK`` (coefficients divided by ``sqrt(λ_1)``, so the first has unit variance
    and the rest keep their relative spread), ``mouth_width``, ``outer_height``, ``inner_height``
    (divided by ``length_scale``, the median mouth width in pixels: fractions of a mouth width),
    ``teeth``, ``tongue`` (0–1 as they are). ``scales`` maps a column back to its raw unit
    (``raw = U · scale``).
    """

    matrix: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    scales: np.ndarray = field(repr=False)


def visual_features(
    coefficients: np.ndarray,
    eigenvalues: np.ndarray,
    geometry: LipGeometry,
    visibility: Visibility,
    weights: VisualWeights = VisualWeights(),
    *,
    length_scale: float | None = None,
) -> VisualFeatures:
    """The articulator feature vectors of Eq. 2.3–2.4 (see :class:`VisualFeatures`, :class:`VisualWeights`).

    Pass the same ``length_scale`` (e.g. from the whole database) when computing features of a
    subset, so the units agree; by default it is the median positive mouth width of these frames.
    """
    coef = np.asarray(coefficients, dtype=np.float64)
    lam = np.asarray(eigenvalues, dtype=np.float64)
    k = min(weights.n_pca, coef.shape[1], lam.size)
    n = len(coef)
    if not (len(geometry) == len(visibility.teeth) == n):
        raise InputError(f"feature lengths differ: {n} PCA rows, {len(geometry)} geometry rows")
    if length_scale is None:
        w = geometry.mouth_width[geometry.mouth_width > 0]
        length_scale = float(np.median(w)) if w.size else 1.0
    pca_scale = float(np.sqrt(lam[0])) if lam.size and lam[0] > 0 else 1.0
    lam_k = lam[:k]
    k_pca = weights.pca * lam_k / lam_k.sum() if lam_k.sum() > 0 else np.full(k, weights.pca / max(k, 1))
    names = (
        *(f"pca{i + 1}" for i in range(k)),
        "mouth_width",
        "outer_height",
        "inner_height",
        "teeth",
        "tongue",
    )
    scales = np.array([pca_scale] * k + [length_scale] * 3 + [1.0, 1.0])
    raw = np.column_stack(
        [
            coef[:, :k],
            geometry.mouth_width,
            geometry.outer_height,
            geometry.inner_height,
            visibility.teeth,
            visibility.tongue,
        ]
    )
    kd = np.concatenate(
        [
            k_pca,
            [weights.mouth_width, weights.outer_height, weights.inner_height, weights.teeth, weights.tongue],
        ]
    )
    return VisualFeatures((raw / scales).astype(np.float32), kd, names, scales)


def visual_cost(u1: np.ndarray, u2: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``f(U_1, U_2) = Σ_d k_d |U_1^d − U_2^d|`` (Eq. 2.4), broadcasting over leading axes."""
    return np.abs(np.asarray(u1) - np.asarray(u2)) @ np.asarray(weights)
