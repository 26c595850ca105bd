"""Video input at the edge: probe a file and decode its frames to RGB arrays with PyAV.

Everything downstream works on ``H×W×3`` ``uint8`` RGB frames; this module is the only place that
knows about containers and codecs. Every failure caused by the file itself (missing, not a video,
no video stream, damaged stream) is an :class:`~talkinghead.errors.InputError` naming the file.

A recording's frames are read on a clock of the reader's choosing (:func:`read_frames_at`): by
presentation time, so footage at 25 or 30 fps, or at a variable rate, becomes frames at one rate.
"""

from __future__ import annotations

import itertools
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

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
    """Read the headers of ``path``: frame rate, size, a frame count estimate, audio presence.

    ``fps`` is the stream's average rate (frames over duration): for a variable-rate recording
    (a browser's or a phone's), its mean rate, not a clock its frames sit on; read its frames by
    presentation time (:func:`read_frames_at`)."""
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
        if width * height > MAX_FRAME_PIXELS:
            raise InputError(
                f"{p}: its frames are {width}×{height}, larger than the 7680×4320 (8K) talkinghead reads; "
                "scale it down, e.g. ffmpeg -i IN -vf scale=1920:-2 OUT.mp4"
            )
        _check_complete(p, container, stream, fps)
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


MAX_FRAME_PIXELS = 7680 * 4320
"""Largest frame :func:`probe` accepts (8K UHD; one RGB frame is then 100 MB): a header claiming more is a
damaged or hostile file, and decoding it would take memory without bound."""
TRUNCATION_TOLERANCE = 0.25
"""Seconds (plus one frame) the video data may end before the duration its container states."""


def _check_complete(p: Path, container: Any, stream: Any, fps: float) -> None:
    """Refuse a file whose video data ends before the duration its container states: a copy cut
    short whose index is at the front (an MP4 with ``faststart``) opens and decodes normally, then
    simply stops, so a recording of 20 s would be used for the 7.8 s that are there. The packets of
    the last second are read (demuxed, not decoded: a few milliseconds); a container that states no
    duration (a browser's WebM) cannot be checked, and one that cannot seek is left to the decoder."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    if stream.duration is None or stream.time_base is None:
        return
    stated = float(stream.duration * stream.time_base)
    start = float(stream.start_time * stream.time_base) if stream.start_time is not None else 0.0
    try:
        container.seek(int((start + stated - 1.0) / stream.time_base), stream=stream, backward=True)
    except av.error.FFmpegError:
        return
    last = -math.inf
    try:
        for packet in container.demux(stream):
            if packet.pts is not None:
                last = max(last, float((packet.pts + (packet.duration or 0)) * stream.time_base) - start)
    except av.error.FFmpegError:
        pass  # the data ends in damage: judged by what was read before it
    if last < stated - TRUNCATION_TOLERANCE - 1.0 / fps:
        ends = f"ends before {stated - 1.0:.1f} s" if last == -math.inf else f"ends at {last:.1f} s"
        raise InputError(
            f"{p}: the file is cut short: its header says {stated:.1f} s of video but its data {ends}; "
            "copy the whole file again or re-encode it"
        )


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


def read_frames_at(
    path: str | os.PathLike, fps: float, start: float = 0.0, end: float | None = None
) -> Iterator[np.ndarray]:
    """The frames of ``path`` on the clock ``start + k / fps`` (seconds on the file's clock, whose 0
    is its first frame), up to ``end`` (``None``: the end of the video), as ``H×W×3`` uint8 RGB.

    Frame ``k`` is the decoded frame presented nearest to its time (:func:`nearest_in_time`), so a
    recording at another frame rate, or at a variable one, comes out at ``fps``, and one at ``fps``
    comes out as it was recorded, frame for frame. Nearest, not the last frame before: it puts the
    picture at most half a recorded frame from its time and does not delay it against the sound.
    Every reader of a recording's frames (analysis, backgrounds at render time) goes through here,
    so the same ``(fps, start)`` always gives the same frames. A span that starts late is decoded
    from the keyframe before ``start − SEEK_MARGIN`` (from the first frame when seeking overshoots).
    No frame in the span raises :class:`InputError`.
    """
    p = _checked_path(path)
    if not fps > 0:
        raise InputError(f"{p}: cannot read frames at {fps} fps; give a positive frame rate")
    n = 0
    shown: tuple[Any, np.ndarray] | None = None
    for frame in nearest_in_time(_presented(p, start), fps, start, end):
        again = shown is not None and shown[0] is frame  # the same recorded frame (a lower rate)
        rgb = shown[1].copy() if again and shown is not None else frame.to_ndarray(format="rgb24")
        shown = (frame, rgb)
        n += 1
        yield rgb
    if n == 0 and start <= 0 and end is None:
        raise InputError(f"{p}: the video stream holds no decodable frame; the file is damaged")
    if n == 0:
        until = "its end" if end is None else f"{end:.2f} s"
        raise InputError(f"{p}: no video frame from {start:.2f} s to {until}; check the recording's span")


T = TypeVar("T")
TIE_SECONDS = 1e-6
"""Presentation times this close count as equal (rounding of time bases), e.g. a sample time
exactly between two recorded frames."""
SEEK_MARGIN = 1.0
"""Seconds before a span's start that its decoding seeks to (then decodes from the keyframe there)."""


def nearest_in_time(
    timed: Iterable[tuple[float, T]], fps: float, start: float = 0.0, end: float | None = None
) -> Iterator[T]:
    """Items with increasing presentation times (s) resampled to the clock ``start + k / fps``:
    each sample time takes the item presented nearest to it (of two equally near, the earlier one).

    The video an item stream shows lasts from its first time to its last time plus the interval
    before that (a single item: one output frame); an output frame ``[x, x + 1/fps)`` is made while
    more than half of it lies within the video and before ``end``. So a stream at ``fps`` whose
    times sit on the clock yields every item once, whatever the rounding of its time base, and a
    span ``[start, end)`` on the clock yields ``round((end − start) · fps)`` items.
    """
    step = 1.0 / fps
    limit = math.inf if end is None else end
    k = 0
    prev: tuple[float, T] | None = None
    interval = step
    for t, item in timed:
        if prev is not None:
            interval = t - prev[0]
            middle = (prev[0] + t) / 2.0
            while (x := start + k * step) <= middle + TIE_SECONDS and x + step / 2 < limit:
                yield prev[1]
                k += 1
            if start + k * step + step / 2 >= limit:
                return
        prev = (t, item)
    if prev is not None:
        stop = min(limit, prev[0] + interval)
        while start + k * step + step / 2 < stop:
            yield prev[1]
            k += 1


def _presented(p: Path, start: float) -> Iterator[tuple[float, Any]]:
    """PyAV's decoded frames of ``p`` with their presentation times on the file's clock (0 at its
    first frame), from the keyframe before ``start − SEEK_MARGIN``. A frame without a timestamp is
    put one nominal frame after the previous one; one not after its predecessor is dropped (it
    could never be shown)."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    container = _open(p)
    last = -math.inf
    try:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        step = 1.0 / float(rate) if rate else 0.04
        first = next(container.decode(stream), None)
        if first is None:
            return
        origin = float(first.time) if first.time is not None else 0.0
        frames = _seeked(container, stream, origin, start - SEEK_MARGIN)
        if frames is None:
            frames = itertools.chain([first], container.decode(stream))
        for frame in frames:
            t = float(frame.time) - origin if frame.time is not None else last + step
            if t > last:
                last = t
                yield t, frame
    except av.error.FFmpegError as exc:
        raise InputError(
            f"{p}: the video stream is corrupt after {max(last, 0.0):.2f} s ({exc}); re-encode or re-record it"
        ) from exc
    finally:
        container.close()


def _seeked(container: Any, stream: Any, origin: float, seconds: float) -> Iterator[Any] | None:
    """Decoded frames from the keyframe at or before ``seconds`` on the file's clock (from the
    first frame again when the demuxer overshoots), ``None`` when there is nothing to skip."""
    if seconds <= 0 or stream.time_base is None:
        return None
    container.seek(int((origin + seconds) / stream.time_base), stream=stream, backward=True)
    frames = container.decode(stream)
    head = next(frames, None)
    if head is None or head.time is None or float(head.time) - origin > seconds:
        container.seek(0, stream=stream, backward=True)
        return container.decode(stream)
    return itertools.chain([head], frames)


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
