"""A browser take (MediaRecorder WebM or MP4, variable frame rate) to the MP4 that ``build`` expects.

Browsers record at whatever rate the camera delivers, with timestamps that wander; a session's
takes are saved at one constant rate, so a database built from them needs no conversion (``build``
would read another rate by presentation time, :mod:`talkinghead.analysis.footage`). The take is
resampled in time — each output frame shows the last camera frame at or before its time — and
written as H.264 + AAC at a fixed rate, with the sound trimmed or padded to exactly the video's
length, atomically (:func:`~talkinghead.export.video.write_video`).
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError
from talkinghead.export.video import write_video
from talkinghead.speech.audio import Audio, load_timed_audio
from talkinghead.vision.video import read_timed_frames

FPS = 25.0
"""Frame rate of every saved take (GRID's and the default speaker's)."""
SILENT_PEAK = 10 ** (-60 / 20)
"""A take whose loudest sample stays below −60 dBFS recorded no sound (muted or missing microphone)."""
MIN_SECONDS = 0.5


@dataclass(frozen=True)
class SavedTake:
    """What was written: frames at ``fps``, seconds, the picture size and the sound level."""

    path: Path
    frames: int
    fps: float
    width: int
    height: int
    peak_dbfs: float

    @property
    def seconds(self) -> float:
        return self.frames / self.fps


def _open(src: Path):
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    try:
        return av.open(str(src))
    except (av.error.FFmpegError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"the upload is not a readable video ({exc}); record the take again") from exc


def _decode_audio(src: Path) -> tuple[Audio, float]:
    """The take's sound (mono, the stream's rate) and the time its first sample plays at."""
    container = _open(src)
    try:
        if not container.streams.video:
            raise InputError("the take has no picture: the camera sent nothing; check it and record again")
        if not container.streams.audio:
            raise InputError(
                "the take has no sound track: the microphone sent nothing; check that it is connected "
                "and allowed for this page, then record the take again"
            )
    finally:
        container.close()
    try:
        return load_timed_audio(src, rate=None)
    except InputError as exc:
        raise InputError(f"the take's sound is damaged ({exc}); record the take again") from exc


def _timed_frames(src: Path) -> Iterator[tuple[float, np.ndarray]]:
    """Decoded camera frames (RGB) with their presentation times in seconds."""
    try:
        yield from read_timed_frames(src)
    except InputError as exc:
        raise InputError(f"the take's picture is damaged ({exc}); record the take again") from exc


def constant_rate(
    frames: Iterator[tuple[float, np.ndarray]], fps: float, origin: float
) -> Iterator[np.ndarray]:
    """Resample timed frames to ``fps`` from ``origin``: each output frame shows the last frame at or
    before its time (the first frame also covers any time before it)."""
    current: np.ndarray | None = None
    k = 0
    for t, img in frames:
        if current is None:
            current = img
        while origin + k / fps < t:
            yield current
            k += 1
        current = img
    if current is not None:
        yield current


def fit_length(audio: Audio, offset: float, seconds: float) -> Audio:
    """``audio`` starting ``offset`` seconds late, padded or cut to exactly ``seconds``."""
    lead = np.zeros(max(0, round(offset * audio.rate)), np.float32)
    samples = np.concatenate([lead, audio.samples])
    n = round(seconds * audio.rate)
    samples = samples[:n] if len(samples) >= n else np.pad(samples, (0, n - len(samples)))
    return Audio(samples.astype(np.float32), audio.rate)


def _video_span(src: Path) -> tuple[float, float] | None:
    """Times of the first and last camera frame, from the packets (no decoding)."""
    container = _open(src)
    try:
        stream = container.streams.video[0]
        times = [
            float(pkt.pts * pkt.time_base)
            for pkt in container.demux(stream)
            if pkt.pts is not None and pkt.time_base is not None and pkt.size > 0
        ]
    finally:
        container.close()
    return (min(times), max(times)) if times else None


def exactly(frames: Iterator[np.ndarray], n: int) -> Iterator[np.ndarray]:
    """The first ``n`` frames, the last one repeated if there are fewer."""
    last = None
    for last in itertools.islice(frames, n):
        yield last
        n -= 1
    if last is not None:
        yield from itertools.repeat(last, n)


def convert_take(src: str | Path, dst: str | Path, fps: float = FPS) -> SavedTake:
    """Convert an uploaded take to a constant-rate H.264 + AAC MP4 at ``dst`` (atomically).

    Refused with :class:`InputError` (nothing written): not a video, no picture, no sound track,
    silent sound, shorter than half a second.
    """
    src, dst = Path(src), Path(dst)
    audio, audio_start = _decode_audio(src)
    peak = float(np.max(np.abs(audio.samples))) if len(audio.samples) else 0.0
    if peak < SILENT_PEAK:
        raise InputError(
            "the take's sound is silent (the microphone is muted, or another input is selected); "
            "check the microphone and record the take again"
        )
    span = _video_span(src)
    if span is None:
        raise InputError("the take holds no picture; record it again")
    origin = min(span[0], audio_start)
    n = round((span[1] - origin) * fps) + 1
    if n < MIN_SECONDS * fps:
        raise InputError(f"the take is only {n / fps:.2f} s long; record it again")
    timed = _timed_frames(src)  # decoded once: the first frame gives the size, then all are written
    first = next(timed, None)
    if first is None:
        raise InputError("the take holds no decodable picture; record it again")
    height, width = first[1].shape[:2]
    frames = exactly(constant_rate(itertools.chain([first], timed), fps, origin), n)
    count = write_video(dst, frames, fps, fit_length(audio, audio_start - origin, n / fps))
    return SavedTake(dst, count, fps, width - width % 2, height - height % 2, 20 * float(np.log10(peak)))
