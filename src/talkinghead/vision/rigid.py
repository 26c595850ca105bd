"""Rigid and similarity transforms of 3D points: Euler angles and rotation matrices (the pose
convention of :mod:`talkinghead.vision.pose`), rotation angles, least-squares similarity fits.
"""

from __future__ import annotations

import numpy as np


def euler_to_matrix(angles: np.ndarray) -> np.ndarray:
    """(…, 3) Euler angles rx, ry, rz (rad) → (…, 3, 3) rotation matrices ``Rz · Ry · Rx``."""
    a = np.asarray(angles, np.float64)
    cx, cy, cz = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sx, sy, sz = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    m = np.empty((*a.shape[:-1], 3, 3))
    m[..., 0, 0] = cz * cy
    m[..., 0, 1] = cz * sy * sx - sz * cx
    m[..., 0, 2] = cz * sy * cx + sz * sx
    m[..., 1, 0] = sz * cy
    m[..., 1, 1] = sz * sy * sx + cz * cx
    m[..., 1, 2] = sz * sy * cx - cz * sx
    m[..., 2, 0] = -sy
    m[..., 2, 1] = cy * sx
    m[..., 2, 2] = cy * cx
    return m


def matrix_to_euler(m: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices → (…, 3) Euler angles rx, ry, rz (inverse of
    :func:`euler_to_matrix`; unique for |ry| < 90°, which head poses are)."""
    m = np.asarray(m, np.float64)
    rx = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    ry = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    rz = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    return np.stack([rx, ry, rz], axis=-1)


def rotation_angle(m: np.ndarray) -> np.ndarray:
    """(…, 3, 3) → (…,) rotation angle (rad) of each matrix, i.e. how far from frontal."""
    tr = np.trace(np.asarray(m), axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def similarity_fit(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ≈ s R src + t`` per frame (Umeyama 1991), batched.

    ``src`` (K, 3), ``dst`` (N, K, 3) → scale (N,), rotation (N, 3, 3), translation (N, 3).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    mu_s = src.mean(axis=0)
    mu_d = dst.mean(axis=1)
    a = src - mu_s
    b = dst - mu_d[:, None, :]
    cov = np.einsum("nki,kj->nij", b, a) / len(a)
    u, sig, vt = np.linalg.svd(cov)
    corr = np.ones((len(dst), 3))
    corr[:, 2] = np.sign(np.linalg.det(u @ vt))  # a rotation, never a reflection
    rot = u @ (corr[:, :, None] * vt)
    scale = np.sum(sig * corr, axis=1) / np.mean(np.sum(a * a, axis=1))
    trans = mu_d - scale[:, None] * (rot @ mu_s)
    return scale, rot, trans


def _skew(v: np.ndarray) -> np.ndarray:
    """(…, 3) → (…, 3, 3) cross-product matrices [v]×."""
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def _rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors → (N, 3, 3) matrices (Rodrigues' formula)."""
    th = np.linalg.norm(w, axis=-1)[:, None, None]
    k = _skew(w / np.maximum(th[:, 0], 1e-12))
    return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)


def fit_frames(
    src: np.ndarray, dst: np.ndarray, iterations: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weak-perspective pose of every frame, ``x ≈ s R[:2] P + t``, for mask points ``src`` (K, 3)
    and frame landmarks ``dst`` (N, K, 3): scaled orthographic PnP.

    The 3D similarity fit of MediaPipe's 3D points (:func:`similarity_fit`) starts it; Gauss–Newton
    on the 2D reprojection error alone finishes it (MediaPipe measures image positions; its depth is
    a guess, biased by several pixels). Plain least squares: robust re-weighting makes poses jumpy on
    turned heads, where many points have similar, larger residuals
    (``benchmarks/normalize_stability.py``). Returns scale (N,), rotation (N, 3, 3) and image
    translation (N, 2).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    s, r, t3 = similarity_fit(src, dst)
    t = t3[:, :2]
    x = dst[..., :2]
    n, k = x.shape[:2]
    eye2 = np.broadcast_to(np.eye(2), (n, k, 2, 2))
    for _ in range(iterations):
        q = np.einsum("nij,kj->nki", r, src)  # rotated mask points (N, K, 3)
        res = (s[:, None, None] * q[..., :2] + t[:, None, :] - x).reshape(n, 2 * k)
        # d(R P) for R ← exp([ω]×) R is ω × (R P) = −[R P]× ω
        j_rot = -s[:, None, None, None] * _skew(q)[..., :2, :]
        jac = np.concatenate([j_rot, q[..., :2, None], eye2], axis=-1).reshape(n, 2 * k, 6)
        h = np.einsum("nki,nkj->nij", jac, jac) + 1e-9 * np.eye(6)
        g = np.einsum("nki,nk->ni", jac, res)
        step = -np.linalg.solve(h, g[..., None])[..., 0]
        r = _rotvec_to_matrix(step[:, :3]) @ r
        s = s + step[:, 3]
        t = t + step[:, 4:]
    return s, r, t
