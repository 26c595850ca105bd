"""Head poses as motion (thesis sec. 4.1): comparable units, the pose distance (Eq. 4.1), speed and
acceleration (Eq. 4.2–4.13).

Rotations in degrees, translations in hundredths of the speaker's median distance to the camera
(``tz``), so that one degree and one hundredth (5 mm at half a metre) weigh alike (``w_rt = 1`` in
Eq. 4.1) whatever the camera's scale. Used to cut head-motion patterns
(:mod:`talkinghead.analysis.patterns`) and to join them (:mod:`talkinghead.synthesis.headmotion`).
"""

from __future__ import annotations

import numpy as np

from talkinghead.errors import InputError


def pose_units(poses: np.ndarray, distance: float) -> np.ndarray:
    """``poses`` ``(F, 6)`` as degrees and hundredths of ``distance`` (the median ``tz``)."""
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 6:
        raise InputError(f"head poses: expected (frames, 6), got {p.shape}")
    if not np.isfinite(distance) or distance <= 0:
        raise InputError(f"head poses: the distance to the camera must be positive, got {distance}")
    return np.column_stack([np.degrees(p[:, :3]), p[:, 3:] * (100.0 / distance)])


def pose_distance(a: np.ndarray, b: np.ndarray, w_rt: float = 1.0) -> np.ndarray:
    """Eq. 4.1: ``w_rt·‖R_a − R_b‖ + ‖T_a − T_b‖`` of poses in :func:`pose_units` (broadcasting
    ``(..., 6)`` arrays)."""
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return w_rt * np.linalg.norm(d[..., :3], axis=-1) + np.linalg.norm(d[..., 3:], axis=-1)


def motion(poses: np.ndarray, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration ``(F, 6)`` of each pose parameter (Eq. 4.2–4.13): forward differences
    over ``Δt = 1 / fps``, the last frame's repeated (a sequence of one frame stands still)."""
    p = np.asarray(poses, dtype=np.float64)
    if len(p) < 2:
        return np.zeros_like(p), np.zeros_like(p)
    v = np.diff(p, axis=0) * fps
    v = np.vstack([v, v[-1:]])
    a = np.diff(v, axis=0) * fps
    a = np.vstack([a, a[-1:]])
    return v, a
