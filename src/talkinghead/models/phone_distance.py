"""The phone distance matrix ``M`` of the target cost (thesis Eq. 2.1–2.2)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError

M_COMPONENTS = 12
"""``K`` of Eq. 2.2."""
BETA2 = 0.1
"""``β2`` of Eq. 2.2."""


def gamma_weights(k: int = M_COMPONENTS, beta2: float = BETA2) -> np.ndarray:
    """``γ_k = e^(β2 |k − K|)``, ``k = 1 … K`` (Eq. 2.2): the first components weigh most."""
    kk = np.arange(1, k + 1)
    return np.exp(beta2 * np.abs(kk - k))


@dataclass(frozen=True, eq=False)
class PhoneDistances:
    """The phone distance matrix ``M`` of the target cost (Eq. 2.1–2.2), rows in ``phones`` order.

    ``means`` are the average PCA weights per phone (``\\overline{PCA}_{Ph}``); for a phone with no
    frames (``counts == 0``, listed in ``missing``) they are filled from the frames of the other
    phones of its viseme (``filled_from`` = ``"viseme"``) or, when the viseme has none either, from
    all frames (``"global"``); present phones have ``""``.
    """

    phones: tuple[str, ...]
    matrix: np.ndarray
    means: np.ndarray
    counts: np.ndarray
    filled_from: tuple[str, ...]
    gamma: np.ndarray
    beta2: float

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(p for p, c in zip(self.phones, self.counts, strict=True) if c == 0)

    def distance(self, a: str, b: str) -> float:
        i, j = self.phones.index(a), self.phones.index(b)
        return float(self.matrix[i, j])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "phones": np.array(self.phones),
            "matrix": self.matrix,
            "means": self.means,
            "counts": self.counts,
            "filled_from": np.array(self.filled_from),
            "gamma": self.gamma,
            "beta2": np.array(self.beta2),
        }

    @staticmethod
    def from_arrays(arrays: Any) -> PhoneDistances:
        try:
            return PhoneDistances(
                phones=tuple(str(p) for p in arrays["phones"]),
                matrix=np.asarray(arrays["matrix"], np.float64),
                means=np.asarray(arrays["means"], np.float64),
                counts=np.asarray(arrays["counts"], np.int64),
                filled_from=tuple(str(p) for p in arrays["filled_from"]),
                gamma=np.asarray(arrays["gamma"], np.float64),
                beta2=float(arrays["beta2"]),
            )
        except KeyError as e:
            raise InputError(
                f"phone distance file lacks the array {e}; rebuild the speaker database"
            ) from None


def phone_distance_matrix(
    phones: Any,
    coefficients: np.ndarray,
    phone_set: Sequence[str],
    phone_viseme: dict[str, int],
    *,
    valid: np.ndarray | None = None,
    n_components: int = M_COMPONENTS,
    beta2: float = BETA2,
) -> PhoneDistances:
    """``M(Ph_i, Ph_j) = sqrt(Σ_k γ_k² (PCA̅_{Ph_i,k} − PCA̅_{Ph_j,k})²) / Σ_k γ_k`` (Eq. 2.2).

    ``phones`` ``(N,)`` per-frame labels, ``coefficients`` ``(N, C ≥ K)`` PCA weights, ``phone_set``
    the row order (``SAPI_PHONES``), ``phone_viseme`` phone → viseme (``PHONE_VISEME``) for filling
    missing phones. Only ``valid`` frames count. The result is symmetric with a zero diagonal. With
    fewer than ``K`` PCA components (a database of a handful of frames) all of them are used.
    """
    labels = np.asarray(phones).astype(str)
    coef = np.asarray(coefficients, dtype=np.float64)
    if coef.ndim != 2 or len(coef) != len(labels):
        raise InputError(f"{len(labels)} phone labels but PCA coefficients of shape {coef.shape}")
    n_components = min(n_components, coef.shape[1])  # a tiny database may have fewer than K
    if valid is not None:
        keep = np.asarray(valid, dtype=bool)
        labels, coef = labels[keep], coef[keep]
    if len(labels) == 0:
        raise InputError("no valid frames to compute the phone distance matrix from; check the recordings")
    coef = coef[:, :n_components]
    order = {p: i for i, p in enumerate(phone_set)}
    uniq, inverse = np.unique(labels, return_inverse=True)
    unknown = [u for u in uniq if u not in order]
    if unknown:
        raise InputError(f"unknown phone labels {unknown}; the phone set is: {' '.join(phone_set)}")
    idx = np.array([order[u] for u in uniq], dtype=np.int64)[inverse]
    n_ph = len(phone_set)
    counts = np.bincount(idx, minlength=n_ph)
    sums = np.zeros((n_ph, n_components))
    np.add.at(sums, idx, coef)
    means = np.divide(sums, counts[:, None], out=np.zeros_like(sums), where=counts[:, None] > 0)
    vis = np.array([phone_viseme[p] for p in phone_set])
    v_counts = np.bincount(vis, weights=counts, minlength=vis.max() + 1)
    v_sums = np.zeros((vis.max() + 1, n_components))
    np.add.at(v_sums, vis, sums)
    global_mean = coef.mean(axis=0)
    filled = []
    for i in range(n_ph):
        if counts[i] > 0:
            filled.append("")
        elif v_counts[vis[i]] > 0:
            means[i] = v_sums[vis[i]] / v_counts[vis[i]]
            filled.append("viseme")
        else:
            means[i] = global_mean
            filled.append("global")
    gamma = gamma_weights(n_components, beta2)
    weighted = means * gamma
    # heavy: SciPy loads only where this is computed; here: synthesis reads a database without scipy.spatial
    from scipy.spatial.distance import cdist

    matrix = cdist(weighted, weighted) / gamma.sum()
    np.fill_diagonal(matrix, 0.0)
    matrix = (matrix + matrix.T) / 2
    return PhoneDistances(tuple(phone_set), matrix, means, counts, tuple(filled), gamma, beta2)
