"""Video input at the edge: probe a file and decode its frames to RGB arrays with PyAV.

Everything downstream works on ``H×W×3`` ``uint8`` RGB frames; this module is the only place that
knows about containers and codecs. Every failure caused by the file itself (missing, not a video,
no video stream, damaged stream) is an :class:`~talkinghead.errors.InputError` naming the file.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.errors import InputError


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds, read from its headers (no full decode).

    ``frames`` is an estimate: the container's frame count when it has one, else duration × fps
    (MPEG-1 program streams such as GRID's carry no count).
    """

    path: Path
    fps: float
    width: int
    height: int
    frames: int
    has_audio: bool

    @property
    def duration(self) -> float:
        """Estimated length in seconds."""
        return self.frames / self.fps if self.fps > 0 else 0.0


def _checked_path(path: str | os.PathLike) -> Path:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such video file; check the path")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not a video file; give one video (MP4, MPG, WebM …)")
    return p


def _open(p: Path):  # -> av.container.InputContainer (PyAV is imported lazily)
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    try:
        container = av.open(str(p))
    except (av.error.FFmpegError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"{p}: not a readable video file ({exc}); convert it to MP4 (H.264)") from exc
    if not container.streams.video:
        container.close()
        raise InputError(f"{p}: has no video stream; give a recording with picture, not audio only")
    return container


def probe(path: str | os.PathLike) -> VideoInfo:
    """Read the headers of ``path``: frame rate, size, a frame count estimate, audio presence."""
    p = _checked_path(path)
    container = _open(p)
    try:
        stream = container.streams.video[0]
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        fps = float(rate) if rate else 0.0
        if fps <= 0:
            raise InputError(f"{p}: the video stream has no frame rate; re-encode it with a fixed rate")
        frames = int(stream.frames or 0)
        if frames <= 0:
            if stream.duration is not None and stream.time_base is not None:
                seconds = float(stream.duration * stream.time_base)
            elif container.duration is not None:
                seconds = container.duration / 1_000_000  # container duration is in µs (AV_TIME_BASE)
            else:
                seconds = 0.0
            frames = round(seconds * fps)
        width, height = int(stream.codec_context.width), int(stream.codec_context.height)
        if width <= 0 or height <= 0:
            raise InputError(f"{p}: the video stream has no picture size; the file is damaged")
        return VideoInfo(
            path=p,
            fps=fps,
            width=width,
            height=height,
            frames=frames,
            has_audio=bool(container.streams.audio),
        )
    finally:
        container.close()


def read_frames(path: str | os.PathLike, *, strict: bool = False) -> Iterator[np.ndarray]:
    """Decode the first video stream of ``path`` frame by frame as ``H×W×3`` uint8 RGB arrays.

    Decoding is threaded (FFmpeg frame/slice threads). The file is closed when the iterator is
    exhausted or closed (``itertools.islice`` and ``break`` are fine). A decode error in the middle of
    the stream, or a stream with no decodable frame, raises :class:`InputError`.

    By default FFmpeg conceals small bitstream damage, as players do (one GRID s1 training clip has
    such a glitch and decodes to 75 clean-looking frames). ``strict=True`` makes any detected
    damage an error (FFmpeg ``err_detect=explode``), e.g. to vet new recordings.
    """
    p = _checked_path(path)
    n = 0
    for frame in _decoded(p, strict):
        n += 1
        yield frame.to_ndarray(format="rgb24")
    if n == 0:
        raise InputError(f"{p}: the video stream holds no decodable frame; the file is damaged")


def read_timed_frames(path: str | os.PathLike) -> Iterator[tuple[float, np.ndarray]]:
    """Like :func:`read_frames`, each frame with its presentation time in seconds (frames without a
    timestamp are skipped; no frame at all is not an error): for variable-rate recordings."""
    for frame in _decoded(_checked_path(path), False):
        if frame.time is not None:
            yield float(frame.time), frame.to_ndarray(format="rgb24")


def _decoded(p: Path, strict: bool) -> Iterator[Any]:
    """PyAV's decoded frames of the first video stream of ``p`` (threaded; closed at the end)."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    container = _open(p)
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        if strict:
            stream.codec_context.options = {"err_detect": "explode"}
        n = 0
        try:
            for frame in container.decode(stream):
                n += 1
                yield frame
        except av.error.FFmpegError as exc:
            raise InputError(
                f"{p}: the video stream is corrupt after frame {n} ({exc}); re-encode or re-record it"
            ) from exc
    finally:
        container.close()
