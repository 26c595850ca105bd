"""Which recordings of a speaker share one scene: the same clothes, hair, light and backdrop.

Head-motion windows are joined by morphing whole frames (:mod:`talkinghead.synthesis.backdrop`). That
hides a few degrees of pose, not a change of shirt: recordings of other sessions (VidTIMIT's three,
separate interviews of HDTF) must not follow each other. Recordings of one video file are one scene;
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


def scene_labels(
    videos: Sequence[str], thumbnails: np.ndarray, distance: float = SCENE_DISTANCE
) -> np.ndarray:
    """``(n,)`` int scene of each of ``n`` recordings (their source ``videos`` and :func:`thumbnail`
    of their first frames), numbered 0… in order of first appearance."""
    n = len(videos)
    if thumbnails.shape[:1] != (n,):
        raise InputError(f"scenes: {n} recordings but {thumbnails.shape[0]} thumbnails")
    flat = thumbnails.reshape(n, -1)
    # row by row: the (n, n, pixels) difference at once is gigabytes for a thousand recordings
    near = (
        np.stack([np.mean(np.abs(flat - flat[i]), axis=1) < distance for i in range(n)])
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
