"""How much a join changes the head's speed, estimated for many pairs of candidate windows at once.

A join morphs the head along the straight line from a frame ``a`` of one window to a frame ``b`` of
the next, with Hermite ``α`` (Eq. 4.28–4.39; :func:`~talkinghead.synthesis.backdrop.join_alpha`): the
pose along the line with ``a``'s and ``b``'s speeds along it as slopes. Its frame-to-frame change of
speed ``|Δv|`` (the quantity the recorded patterns' 95th percentile bounds) is largest at one of four
places: from the speed the head came into ``a`` with to the morph's first step, at the first and the
last inner step (the cubic's second difference is linear in the step, so its extremes lie at the
ends), and from the morph's last step into ``b``'s speed. :func:`join_speed_change` gives that
maximum for the rotation and the translation of many ``(a, b)`` pairs at once, in closed form: a
selection weighs thousands of candidate joins without laying out one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from talkinghead.synthesis.transition import TRANSITION_MOST, hermite_basis

JOLT_PERCENTILE = 95.0
"""The percentile of the recorded patterns' frame-to-frame changes of speed up to which a join's
change of speed is free (the selection weighs what lies beyond it): a join may move the head as
abruptly as all but the most abrupt twentieth of recorded motion does."""
BLOCKS = (slice(0, 3), slice(3, 6))
"""The rotation (degrees) and translation (hundredths of the camera distance) of a pose in motion units."""


def _alpha_terms(steps: int) -> np.ndarray:
    """``(4, 3)``: rows the first step ``α(1/N)``, the first inner second difference, the last one,
    and the last step ``1 − α((N−1)/N)``, of ``α = h01 + c0·h10 + c1·h11`` over ``N = steps``
    intervals, as coefficients of ``(1, c0, c1)``."""
    h = np.stack(hermite_basis(np.arange(steps + 1) / steps), axis=1)  # (N + 1, 3)
    first = h[1] - h[0]
    inner_first = h[2] - 2 * h[1] + h[0]
    inner_last = h[-1] - 2 * h[-2] + h[-3]
    last = h[-1] - h[-2]
    return np.array([first, inner_first, inner_last, last])


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", x, y)


def join_speed_change(
    pa: np.ndarray,
    came: np.ndarray,
    va: np.ndarray,
    pb: np.ndarray,
    vb: np.ndarray,
    fps: float,
    frames: int = TRANSITION_MOST,
) -> np.ndarray:
    """``(M, 2)`` the largest ``|Δv|`` (rotation, translation; units per second, per frame) of a
    Hermite join over ``frames`` morphed frames from each ``a`` (pose ``pa`` ``(M, 6)``, the speed it
    came in with ``came`` and its own ``va``) into the ``b`` of the same row (pose ``pb`` ``(M, 6)``,
    speed ``vb``). ``α`` is not clipped to its overshoot here: an estimate for selection, exact where
    ``α`` stays within it."""
    steps = frames + 1
    d = pb - pa
    gap2 = np.maximum(_dot(d, d), 1e-12)
    # slopes of the pose along d per transition, over its length: c = (v·d)/‖d‖² · span
    span = steps / fps
    c0, c1 = _dot(va, d) / gap2 * span, _dot(vb, d) / gap2 * span
    first, inner_first, inner_last, last = (t[0] + t[1] * c0 + t[2] * c1 for t in _alpha_terms(steps))
    inner = np.maximum(np.abs(inner_first), np.abs(inner_last)) * fps
    out = np.empty((len(d), 2))
    for k, b in enumerate(BLOCKS):
        into = np.linalg.norm(first[:, None] * fps * d[:, b] - came[:, b], axis=1)  # came → the first step
        out_of = np.linalg.norm(vb[:, b] - last[:, None] * fps * d[:, b], axis=1)  # the last step → b's speed
        out[:, k] = np.maximum(np.maximum(into, out_of), inner * np.linalg.norm(d[:, b], axis=1))
    return out


def recorded_speed_change(speeds: Sequence[np.ndarray], percentile: float = JOLT_PERCENTILE) -> np.ndarray:
    """``(2,)`` the ``percentile`` of ``|Δv|`` (rotation, translation) between consecutive frames inside
    the recorded ``speeds`` (each ``(n, 6)``, one pattern's): how fast a recorded head changes its
    speed, what a join should stay within."""
    lengths = np.array([len(s) for s in speeds], np.int64)
    if not (lengths > 1).any():
        return np.full(2, np.inf)
    d = np.diff(np.concatenate(list(speeds)), axis=0)
    inside = np.ones(len(d), bool)
    ends = np.cumsum(lengths)[:-1] - 1
    inside[ends[(ends >= 0) & (ends < len(d))]] = False  # not from one pattern's last frame to the next's first
    d = d[inside]
    return np.array([np.percentile(np.linalg.norm(d[:, b], axis=1), percentile) for b in BLOCKS])
