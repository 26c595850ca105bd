"""What the speaker-independent lip model (:mod:`talkinghead.speech.lipprior`) learns from, per clip:
the sound's log-mel spectra and the lips' heights by mouth width, frame by frame.

A clip is analysed as the build's first stage does (MediaPipe landmarks of every frame; the
audio–video offset found from lip opening against loudness and corrected where it is clear,
:mod:`talkinghead.analysis.avsync`), but with no transcript and no speaker database: the heights come
from the landmarks (:func:`~talkinghead.vision.landmarks.lip_heights_by_width`), so clips of any
person, size and camera are comparable.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from talkinghead.analysis.avsync import estimate_offset
from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.npz import read_npz, write_npz
from talkinghead.speech.audio import delayed, load_audio
from talkinghead.speech.spectrum import frame_spectra
from talkinghead.vision.landmarks import LandmarkDetector, lip_heights_by_width, lip_opening
from talkinghead.vision.video import probe, read_frames


@dataclass(frozen=True, eq=False)
class ClipRows:
    """One clip's rows at its own frame rate: ``spectra`` ``(n, D)`` log-mel spectra of its frames,
    ``heights`` ``(n, 2)`` outer and inner lip height by mouth width, ``valid`` ``(n,)`` frames
    with a face, ``av_offset`` the seconds the sound came after the mouth (corrected)."""

    fps: float
    spectra: np.ndarray
    heights: np.ndarray
    valid: np.ndarray
    av_offset: float = 0.0


def clip_rows(video: str | os.PathLike, audio: str | os.PathLike | None = None) -> ClipRows:
    """The rows of ``video`` (its sound from ``audio``, else from the video itself)."""
    info = probe(video)
    with LandmarkDetector() as detector:
        track = detector.track(read_frames(video))
    n = len(track)
    if n == 0 or not track.valid.any():
        raise InputError(f"{video}: no face found in any of its {n} frames")
    sound = load_audio(audio if audio is not None else video)
    fps = float(info.fps)
    off = estimate_offset(lip_opening(track.points), track.valid, sound, fps)
    offset = off.seconds if off.found else 0.0
    spectra = frame_spectra(delayed(sound, -offset), fps, n)
    heights = lip_heights_by_width(track.points, track.valid)
    valid = track.valid & np.isfinite(heights).all(axis=1)
    return ClipRows(fps, spectra.astype(np.float32), heights, valid, offset)


def save_rows(path: str | os.PathLike, rows: ClipRows) -> None:
    """Write ``rows`` to ``path`` (``.npz``, atomically)."""
    with atomic_path(Path(path)) as tmp:
        write_npz(tmp, {"fps": np.asarray(rows.fps), "spectra": rows.spectra, "heights": rows.heights,
                        "valid": rows.valid, "av_offset": np.asarray(rows.av_offset)})  # fmt: skip


def load_rows(path: str | os.PathLike) -> ClipRows:
    """The rows :func:`save_rows` wrote."""
    a = read_npz(path, ("fps", "spectra", "heights", "valid", "av_offset"))
    return ClipRows(float(a["fps"]), a["spectra"], a["heights"], a["valid"].astype(bool),
                    float(a["av_offset"]))  # fmt: skip
