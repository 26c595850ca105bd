"""The switching ability between neutral and smiling visemes (thesis Eq. 3.1–3.2)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.phone_distance import M_COMPONENTS

N_VISEMES = 22


@dataclass(frozen=True, eq=False)
class SwitchingMatrix:
    """Switching ability between visemes of two expressions (Eq. 3.1–3.2, Fig. 3.7).

    ``forward[i-1, j-1] = p_{v_i,v_j} = m_ij / N_{v_i}``: the share of ``source``-expression images of
    viseme ``i`` that have a ``target``-expression image of viseme ``j`` closer than ``threshold`` in
    the space of the first ``n_pca`` PCA coefficients; ``backward`` is the same from ``target`` to
    ``source``. ``source_counts``/``target_counts`` are ``N_v`` per viseme (index ``v − 1``).
    """

    forward: np.ndarray
    backward: np.ndarray
    source_counts: np.ndarray
    target_counts: np.ndarray
    threshold: float
    source: str
    target: str
    n_pca: int

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "forward": self.forward,
            "backward": self.backward,
            "source_counts": self.source_counts,
            "target_counts": self.target_counts,
            "threshold": np.array(self.threshold),
            "expressions": np.array([self.source, self.target]),
            "n_pca": np.array(self.n_pca),
        }

    @staticmethod
    def from_arrays(arrays: Any) -> SwitchingMatrix:
        try:
            src, tgt = (str(e) for e in arrays["expressions"])
            return SwitchingMatrix(
                forward=np.asarray(arrays["forward"], np.float64),
                backward=np.asarray(arrays["backward"], np.float64),
                source_counts=np.asarray(arrays["source_counts"], np.int64),
                target_counts=np.asarray(arrays["target_counts"], np.int64),
                threshold=float(arrays["threshold"]),
                source=src,
                target=tgt,
                n_pca=int(arrays["n_pca"]),
            )
        except KeyError as e:
            raise InputError(
                f"switching matrix file lacks the array {e}; rebuild the speaker database"
            ) from None


def natural_step(
    coefficients: np.ndarray, utterances: Any, frames: Any, *, n_pca: int = M_COMPONENTS
) -> float:
    """Median PCA distance between consecutive recorded frames (same utterance, frame numbers 1 apart):
    the size of a transition that is smooth by definition. The default threshold of Eq. 3.1."""
    c = np.asarray(coefficients, dtype=np.float64)[:, :n_pca]
    u = np.asarray(utterances)
    f = np.asarray(frames, dtype=np.int64)
    order = np.lexsort((f, u))
    c, u, f = c[order], u[order], f[order]
    pair = (u[1:] == u[:-1]) & (f[1:] - f[:-1] == 1)
    if not pair.any():
        raise InputError("no consecutive frames to derive the switching threshold from; give threshold=")
    return float(np.median(np.linalg.norm(c[1:][pair] - c[:-1][pair], axis=1)))


def switching_matrix(
    coefficients: np.ndarray,
    visemes: Any,
    expressions: Any,
    *,
    source: str = "neutral",
    target: str = "smile",
    threshold: float | None = None,
    utterances: Any = None,
    frames: Any = None,
    valid: Any = None,
    n_pca: int = M_COMPONENTS,
) -> SwitchingMatrix:
    """Eq. 3.1–3.2: ``p_{v_i,v_j} = m_ij / N_{v_i}`` in both directions between two expressions.

    The thesis picks the threshold by a subjective test; without ``threshold`` we use
    :func:`natural_step` over ``utterances`` and ``frames`` (a switch as smooth as a natural frame
    step). Visemes are 1–22.
    """
    c = np.asarray(coefficients, dtype=np.float64)[:, :n_pca]
    vis = np.asarray(visemes, dtype=np.int64)
    expr = np.asarray(expressions).astype(str)
    keep = np.ones(len(c), bool) if valid is None else np.asarray(valid, bool)
    if threshold is None:
        if utterances is None or frames is None:
            raise InputError("switching_matrix needs threshold= or utterances= and frames=")
        threshold = natural_step(c[keep], np.asarray(utterances)[keep], np.asarray(frames)[keep], n_pca=n_pca)
    if np.any((vis < 1) | (vis > N_VISEMES)):
        raise InputError(f"visemes must be 1–{N_VISEMES}")
    src = keep & (expr == source)
    tgt = keep & (expr == target)

    # heavy: SciPy loads only where this is computed; here: synthesis reads a database without scipy.spatial
    from scipy.spatial import cKDTree

    def ability(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        counts = np.bincount(vis[a] - 1, minlength=N_VISEMES)
        m = np.zeros((N_VISEMES, N_VISEMES))
        pts, pv = c[a], vis[a] - 1
        for j in range(N_VISEMES):
            cand = c[b & (vis == j + 1)]
            if len(cand) == 0 or len(pts) == 0:
                continue
            d, _ = cKDTree(cand).query(pts, k=1, distance_upper_bound=np.nextafter(threshold, np.inf))
            m[:, j] = np.bincount(pv[d < threshold], minlength=N_VISEMES)
        p = np.divide(m, counts[:, None], out=np.zeros_like(m), where=counts[:, None] > 0)
        return p, counts

    fwd, n_src = ability(src, tgt)
    bwd, n_tgt = ability(tgt, src)
    return SwitchingMatrix(fwd, bwd, n_src, n_tgt, float(threshold), source, target, n_pca)
