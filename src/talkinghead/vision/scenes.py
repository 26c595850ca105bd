"""Which recordings of a speaker share one scene: the same clothes, hair, light and backdrop.

Head-motion windows are joined by morphing whole frames (:mod:`talkinghead.synthesis.backdrop`). That
hides a few degrees of pose, not a change of shirt: recordings of other sessions (VidTIMIT's three,
separate interviews of HDTF) must not follow each other. The build labels every recording's scene
(``patterns.parquet``'s ``scene``). Recordings of one video file are one scene;
others join a scene where a blurred thumbnail of their first frame differs from one of its
recordings' by less than :data:`SCENE_DISTANCE` (single linkage). Measured on the shared data: the
sessions of VidTIMIT fadg0 lie 11–14 grey levels apart and its takes of one session 1–8; HDTF's
interviews 44–79 (their spans within one file up to 29, joined by their file).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from talkinghead.errors import InputError

SCENE_DISTANCE = 9.0
"""Mean absolute difference (grey levels, 0–255) of two thumbnails below which recordings are one scene."""
THUMBNAIL = (32, 24)
"""``(width, height)`` of a frame's thumbnail."""
BLUR = 3.0
"""Gaussian sigma (pixels of the frame) before a frame is reduced, so pose and noise weigh little."""


def thumbnail(frame: np.ndarray) -> np.ndarray:
    """``(24, 32, 3)`` float32 of an RGB uint8 frame: blurred, reduced."""
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise InputError(f"thumbnail: expected an (H, W, 3) uint8 frame, got {frame.shape} {frame.dtype}")
    small = cv2.resize(cv2.GaussianBlur(frame, (0, 0), BLUR), THUMBNAIL, interpolation=cv2.INTER_AREA)
    return small.astype(np.float32)


def scenes_of(videos: Sequence[str], first_frames: Sequence[np.ndarray]) -> np.ndarray:
    """``(n,)`` the scene of each recording (:func:`scene_labels`), from its source video and its first
    frame (RGB uint8); empty for none."""
    if not first_frames:
        return np.zeros(0, np.int64)
    return scene_labels(videos, np.stack([thumbnail(f) for f in first_frames]))


def scene_labels(
    videos: Sequence[str], thumbnails: np.ndarray, distance: float = SCENE_DISTANCE
) -> np.ndarray:
    """``(n,)`` int scene of each of ``n`` recordings (their source ``videos`` and :func:`thumbnail`
    of their first frames), numbered 0… in order of first appearance."""
    n = len(videos)
    if thumbnails.shape[:1] != (n,):
        raise InputError(f"scenes: {n} recordings but {thumbnails.shape[0]} thumbnails")
    flat = thumbnails.reshape(n, -1).astype(np.float32)
    near = (
        np.stack([np.mean(np.abs(flat - row), axis=1) < distance for row in flat])
        if n
        else np.zeros((0, 0), bool)
    )
    near |= np.asarray(videos, dtype=object)[:, None] == np.asarray(videos, dtype=object)[None, :]
    labels = np.full(n, -1, np.int64)
    scene = 0
    for i in range(n):
        if labels[i] >= 0:
            continue
        todo = [i]
        labels[i] = scene
        while todo:
            k = todo.pop()
            for j in np.flatnonzero(near[k] & (labels < 0)):
                labels[j] = scene
                todo.append(int(j))
        scene += 1
    return labels
