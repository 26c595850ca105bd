"""The 20 lip landmarks of the AAM (thesis Fig. 2.9) and what is measured from them.

Landmark scheme (Fig. 2.9), image coordinates (x right, y down), "left" = smaller x:

====== =====================================================================================
index  point
====== =====================================================================================
0      left mouth corner (outer contour; anatomical landmark)
1–2    outer lower lip, left half at ⅓ and ⅔ of its arc length
3      outer lower lip centre (mathematical landmark: lowest point of the outer lip)
4–5    outer lower lip, right half at ⅓ and ⅔
6      right mouth corner (outer contour)
7–8    outer upper lip, right half at ⅓ and ⅔ (from the corner towards the centre)
9      outer upper lip centre (between the peaks of the cupid's bow)
10–11  outer upper lip, left half at ⅓ and ⅔
12     left inner corner (where the lips part)
13     inner lower lip, left half at ½
14     inner lower lip centre
15     inner lower lip, right half at ½
16     right inner corner
17     inner upper lip, right half at ½
18     inner upper lip centre
19     inner upper lip, left half at ½
====== =====================================================================================

Both contours run from their left corner along the lower lip to the right corner and back along the upper
lip, like the MediaPipe contours they are taken from (``lips_from_mediapipe``). The mouth corners are the
outer ones (0, 6); the inner corners (12, 16) are separate points, close to them. Coordinates are OpenCV's:
the centre of pixel column i is x = i (MediaPipe's normalized x·W is half a pixel more: subtract 0.5).
"""

from __future__ import annotations

import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.geometry import LipLayout

N_POINTS = 20


OUTER = np.arange(12)


INNER = np.arange(12, 20)


LEFT_CORNER, RIGHT_CORNER = 0, 6


OUTER_LOWER_MID, OUTER_UPPER_MID = 3, 9


INNER_LEFT, INNER_RIGHT = 12, 16


INNER_LOWER_MID, INNER_UPPER_MID = 14, 18


ROT90 = np.array([[0.0, 1.0], [-1.0, 0.0]])  # v @ ROT90 = (-v_y, v_x): v turned by +90° (image axes)


def _resample(chains: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at the given fractions of the arc length of polylines ``chains`` (B, n, 2) → (B, k, 2)."""
    seg = np.linalg.norm(np.diff(chains, axis=1), axis=2)  # (B, n-1)
    cum = np.concatenate([np.zeros((len(chains), 1)), np.cumsum(seg, axis=1)], axis=1)
    target = cum[:, -1:] * fractions[None, :]  # (B, k)
    idx = np.clip((cum[:, None, 1:-1] <= target[:, :, None]).sum(axis=2), 0, seg.shape[1] - 1)
    start = np.take_along_axis(cum, idx, axis=1)
    length = np.maximum(np.take_along_axis(seg, idx, axis=1), 1e-12)
    t = np.clip((target - start) / length, 0.0, 1.0)[..., None]
    p0 = np.take_along_axis(chains, idx[..., None], axis=1)
    p1 = np.take_along_axis(chains, idx[..., None] + 1, axis=1)
    return p0 + t * (p1 - p0)


def _ring(contour: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """A 20-point MediaPipe lip contour (B, 20, 2) → corner, half-lip samples, centre, … (one lip ring)."""
    halves = [
        contour[:, 0:6],  # left corner → lower centre
        contour[:, 5:11],  # lower centre → right corner
        contour[:, 10:16],  # right corner → upper centre
        np.concatenate([contour[:, 15:20], contour[:, :1]], axis=1),  # upper centre → left corner
    ]
    parts = []
    for half in halves:
        parts += [half[:, :1], _resample(half, fractions)]
    return np.concatenate(parts, axis=1)


def lips_from_mediapipe(outer20: np.ndarray, inner20: np.ndarray) -> np.ndarray:
    """The 20 AAM lip landmarks (Fig. 2.9 scheme, see module docstring) from MediaPipe's lip contours.

    ``outer20`` and ``inner20`` are (…, 20, 2): FaceMesh points 61, 146, 91, 181, 84, 17, 314, 405, 321,
    375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185 (outer) and 78, 95, 88, 178, 87, 14, 317, 402, 318,
    324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191 (inner), in that order. Corners and lip centres are
    kept; the other points are resampled at equal arc length on each half lip. Returns (…, 20, 2).
    """
    outer = np.asarray(outer20, float)
    inner = np.asarray(inner20, float)
    if outer.shape[-2:] != (20, 2) or inner.shape != outer.shape:
        raise InputError(
            f"lips_from_mediapipe: expected two (..., 20, 2) contours, got {outer.shape}, {inner.shape}"
        )
    lead = outer.shape[:-2]
    o = _ring(outer.reshape(-1, 20, 2), np.array([1 / 3, 2 / 3]))
    i = _ring(inner.reshape(-1, 20, 2), np.array([0.5]))
    return np.concatenate([o, i], axis=1).reshape(*lead, N_POINTS, 2)


def mouth_measures(landmarks: np.ndarray) -> np.ndarray:
    """Mouth width, outer lip height and inner lip height in pixels (…, 3) from landmarks (…, 20, 2).

    Width is the corner distance (0–6); heights are measured along the normal of the corner line, between
    the lip centres (3–9 outer, 14–18 inner); the inner height is clipped at 0, so a closure reads 0.
    """
    lm = np.asarray(landmarks, float)
    axis = lm[..., RIGHT_CORNER, :] - lm[..., LEFT_CORNER, :]
    width = np.linalg.norm(axis, axis=-1)
    normal = (axis @ ROT90) / np.maximum(width, 1e-12)[..., None]  # points down (towards the chin)
    outer = np.einsum("...k,...k->...", lm[..., OUTER_LOWER_MID, :] - lm[..., OUTER_UPPER_MID, :], normal)
    inner = np.einsum("...k,...k->...", lm[..., INNER_LOWER_MID, :] - lm[..., INNER_UPPER_MID, :], normal)
    return np.stack([width, outer, np.maximum(inner, 0.0)], axis=-1)


def zipper(a: list[int], ta: np.ndarray, b: list[int], tb: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangle strip between two polylines a, b with monotone parameters ta, tb (same start and end);
    degenerate triangles (a repeated vertex) are dropped."""
    tris = []
    i = j = 0
    while i < len(a) - 1 or j < len(b) - 1:
        if j == len(b) - 1 or (i < len(a) - 1 and ta[i + 1] <= tb[j + 1]):
            tris.append((a[i], a[i + 1], b[j]))
            i += 1
        else:
            tris.append((a[i], b[j + 1], b[j]))
            j += 1
    return [t for t in tris if len(set(t)) == 3]


def lip_triangles() -> np.ndarray:
    """Fixed triangulation (n_tri, 3) of the 20 landmarks and 12 margin points (indices 20–31).

    Three bands: margin ring ↔ outer contour (skin), outer ↔ inner contour (lips), inner lower ↔ inner
    upper lip (mouth opening: teeth, tongue; zero area when the mouth is closed).
    """
    outer = [*range(12), 0]
    margin = [*range(20, 32), 20]
    inner = [*range(12, 20), 12]
    t12 = np.arange(13) / 12
    t8 = np.arange(9) / 8
    tris = zipper(margin, t12, outer, t12)
    tris += zipper(outer, t12, inner, t8)
    lower = [12, 13, 14, 15, 16]
    upper = [12, 19, 18, 17, 16]
    tris += zipper(lower, np.arange(5) / 4, upper, np.arange(5) / 4 + 1e-9)
    return np.array(tris, np.intp)


INNER_UPPER_COLS = np.array([19, 18, 17])  # inner upper lip, left → right (pairs with INNER_LOWER_COLS)


INNER_LOWER_COLS = np.array([13, 14, 15])


def inner_gaps(landmarks: np.ndarray) -> np.ndarray:
    """Gap (…, 3) between the inner lips at their three column pairs (19–13, 18–14, 17–15), in pixels.

    Measured along the normal of the corner line (0 → 6, pointing down), so positive when the lower inner
    point is below the upper one; the inner height of ``mouth_measures`` is the centre column, clipped at 0.
    """
    lm = np.asarray(landmarks, float)
    axis = lm[..., RIGHT_CORNER, :] - lm[..., LEFT_CORNER, :]
    normal = (axis @ ROT90) / np.maximum(np.linalg.norm(axis, axis=-1), 1e-12)[..., None]
    d = lm[..., INNER_LOWER_COLS, :] - lm[..., INNER_UPPER_COLS, :]
    return np.einsum("...ck,...k->...c", d, normal)


def lip_layout() -> LipLayout:
    """The scheme as chains for the lip-geometry functions (:mod:`talkinghead.vision.geometry`): outer
    contour 0 (left corner) → 1–5 (lower) → 6 (right corner) → 7–11 (upper); inner 12 → 13–15 → 16 → 17–19."""
    return LipLayout(
        outer_upper=np.array([0, 11, 10, 9, 8, 7, 6]),
        outer_lower=np.array([0, 1, 2, 3, 4, 5, 6]),
        inner_upper=np.array([12, 19, 18, 17, 16]),
        inner_lower=np.array([12, 13, 14, 15, 16]),
        corners=np.array([0, 6]),
    )
