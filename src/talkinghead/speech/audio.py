"""Audio I/O at the edges: decode any container with PyAV, resample, write WAV (or MP3, FLAC, AAC,
Opus by the file name, :func:`write_audio`).

Everything inside the library works on mono float32 arrays in [-1, 1] with an explicit sample rate.
"""

from __future__ import annotations

import itertools
import os
import wave
from collections.abc import Iterator
from dataclasses import dataclass
from math import gcd
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path

ALIGN_RATE = 16_000
"""Sample rate of pocketsphinx's acoustic model."""


@dataclass(frozen=True)
class Audio:
    """Mono samples (float32, [-1, 1]) at ``rate`` Hz."""

    samples: np.ndarray
    rate: int

    @property
    def duration(self) -> float:
        return len(self.samples) / self.rate

    def rms_dbfs(self) -> float:
        """Overall level in dB relative to full scale (-inf for digital silence)."""
        if len(self.samples) == 0:
            return float("-inf")
        rms = float(np.sqrt(np.mean(np.square(self.samples, dtype=np.float64))))
        return 20.0 * np.log10(rms) if rms > 0 else float("-inf")

    def to_int16(self) -> np.ndarray:
        return (np.clip(self.samples, -1.0, 1.0) * 32767.0).astype(np.int16)


def load_audio(path: str | os.PathLike, rate: int | None = ALIGN_RATE) -> Audio:
    """Decode the first audio stream of any file PyAV opens (WAV, MP4, MPEG, WebM …) to mono.

    ``rate=None`` keeps the stream's own rate. Raises :class:`InputError` naming the file when it
    is missing, is not media, or holds no audio track.
    """
    audio, _ = load_timed_audio(path, rate)
    if len(audio.samples) == 0:
        raise InputError(f"{Path(path)}: the audio track is empty")
    return audio


def load_timed_audio(path: str | os.PathLike, rate: int | None = ALIGN_RATE) -> tuple[Audio, float]:
    """:func:`load_audio` (an empty track allowed) and the time in seconds its first sample plays at
    (not 0 in browser recordings, whose sound and picture start apart)."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    p = Path(path)
    container = _open_audio(p)
    start = None
    try:
        stream = container.streams.audio[0]
        out_rate = rate or stream.rate or stream.codec_context.sample_rate
        resampler = av.AudioResampler(format="flt", layout="mono", rate=out_rate)
        parts: list[np.ndarray] = []
        try:
            for frame in container.decode(stream):
                if start is None and frame.time is not None:
                    start = float(frame.time)
                for res in resampler.resample(frame):
                    parts.append(res.to_ndarray().reshape(-1))
            for res in resampler.resample(None):
                parts.append(res.to_ndarray().reshape(-1))
        except av.error.FFmpegError as exc:
            raise InputError(f"{p}: the audio track is corrupt ({exc}); re-encode the file") from exc
    finally:
        container.close()
    samples = np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, np.float32)
    return Audio(samples=samples, rate=int(out_rate)), start or 0.0


def check_audio_input(path: str | os.PathLike) -> Path:
    """``path`` if PyAV opens it and finds an audio track (only the headers are read), else
    :class:`InputError` naming it: for a command to refuse a bad recording before any work."""
    p = Path(path)
    _open_audio(p).close()
    return p


def _open_audio(p: Path) -> Any:  # -> av.container.InputContainer with an audio stream
    """``p`` opened by PyAV, checked to hold an audio track (:class:`InputError` naming it if not)."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    if not p.exists():
        raise InputError(f"{p}: no such file; check the path")
    if p.is_dir():
        raise InputError(f"{p}: is a folder, not an audio or video file")
    try:
        container = av.open(str(p))
    except (av.error.FFmpegError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(
            f"{p}: not a readable audio or video file ({exc}); convert it to WAV or MP4"
        ) from exc
    if not container.streams.audio:
        container.close()
        raise InputError(f"{p}: has no audio track; give a file with speech (or a sidecar .wav)")
    return container


SEEK_MARGIN_S = 1.0
"""Seconds before a span's start that :func:`load_audio_span` seeks to: the decoder's first frames
after a seek (a codec's overlap and priming) fall before the span."""


def load_audio_span(
    path: str | os.PathLike, start: float, end: float | None = None, rate: int | None = ALIGN_RATE
) -> Audio:
    """The sound of ``path`` from ``start`` to ``end`` seconds (``None``: to its end) on the clock of
    :func:`load_audio` (0 at its first sample): a part of a long recording, decoded from a seek
    :data:`SEEK_MARGIN_S` before it rather than from the file's start (which, part after part,
    would decode a long file once per part). The whole recording (0 to None) is :func:`load_audio`
    itself; where seeking fails (a demuxer that overshoots, a stream that does not decode from
    the middle, frames without times) the whole track is decoded and cut. A seek finds its place
    by the frames' timestamps, so it is sample-exact where they count the samples (PCM) and within
    the timestamps' own rounding otherwise (a sample of an AAC track, tens of µs). An empty span is
    an :class:`InputError` naming the file."""
    clip = _seeked_span(Path(path), start, end, rate) if start > SEEK_MARGIN_S else None
    if clip is None:
        whole = load_audio(path, rate)
        clip = whole if start == 0 and end is None else excerpt(whole, start, end)
    if len(clip.samples) == 0:
        raise InputError(f"{Path(path)}: no sound from {start:.2f} s on; check the recording's span")
    return clip


def _seeked_span(p: Path, start: float, end: float | None, rate: int | None) -> Audio | None:
    """The span of :func:`load_audio_span` decoded from a seek before it; ``None`` where that fails."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    container = _open_audio(p)
    try:
        stream = container.streams.audio[0]
        out_rate = int(rate or stream.rate or stream.codec_context.sample_rate)
        first = next(container.decode(stream), None)
        if first is None or first.time is None or stream.time_base is None:
            return None
        origin = float(first.time)
        container.seek(int((origin + start - SEEK_MARGIN_S) / stream.time_base), stream=stream, backward=True)
        frames = container.decode(stream)
        head = next(frames, None)
        if head is None or head.time is None or float(head.time) - origin > start:
            return None
        samples, at = _resampled(itertools.chain([head], frames), out_rate, end, float(head.time) - origin)
    except av.error.FFmpegError:
        return None
    finally:
        container.close()
    return excerpt(Audio(samples, out_rate), start - at, None if end is None else end - at)


def _resampled(frames: Iterator[Any], rate: int, end: float | None, at: float) -> tuple[np.ndarray, float]:
    """Mono float32 samples at ``rate`` of decoded audio ``frames`` whose first plays at ``at`` s,
    up to ``end`` s (None: all), and the time their first sample plays at. The first input samples
    are dropped up to a time on the output's sample grid (0, 1/rate, …), so resampling from here
    lands on the same instants as resampling the whole track (no fraction of a sample apart)."""
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    downmix: Any = None
    native: list[np.ndarray] = []
    count, source = 0, 0
    for frame in frames:
        if downmix is None:
            source = int(frame.sample_rate)
            downmix = av.AudioResampler(format="flt", layout="mono", rate=source)
        for res in downmix.resample(frame):
            native.append(res.to_ndarray().reshape(-1))
            count += native[-1].size
        if end is not None and count >= (end - at + 0.1) * source:
            break
    if not native:
        return np.zeros(0, np.float32), at
    first = round(at * source)
    skip = -first % (source // gcd(source, rate))
    x = np.concatenate(native)[skip:].astype(np.float32)
    start = (first + skip) / source
    if source == rate or x.size == 0:
        return x, start
    resampler = av.AudioResampler(format="flt", layout="mono", rate=rate)
    whole = av.AudioFrame.from_ndarray(x[None, :], format="flt", layout="mono")
    whole.sample_rate = source
    out = [r.to_ndarray().reshape(-1) for f in (whole, None) for r in resampler.resample(f)]
    return np.concatenate(out).astype(np.float32) if out else np.zeros(0, np.float32), start


def resample(audio: Audio, rate: int) -> Audio:
    """Band-limited resampling (polyphase) to ``rate`` Hz."""
    if audio.rate == rate:
        return audio

    # heavy: SciPy loads only where this is computed
    from scipy.signal import resample_poly

    g = gcd(audio.rate, rate)
    out = resample_poly(audio.samples.astype(np.float64), rate // g, audio.rate // g)
    return Audio(samples=out.astype(np.float32), rate=rate)


def delayed(audio: Audio, seconds: float) -> Audio:
    """The same sound ``seconds`` later (silence in front, the end cut) or earlier (negative: the
    start cut, silence at the end); the length stays. E.g. to put a recording out of sync."""
    k = min(round(abs(seconds) * audio.rate), len(audio.samples))
    x = audio.samples
    if k == 0:
        return audio
    pad = np.zeros(k, x.dtype)
    y = np.concatenate([pad, x[: x.size - k]]) if seconds > 0 else np.concatenate([x[k:], pad])
    return Audio(y, audio.rate)


def lasting(audio: Audio, seconds: float) -> Audio:
    """The same sound lasting ``seconds``: its end cut, or silence added after it. The start stays
    where it is, so a sound that starts with its picture stays in sync with it."""
    n = max(0, round(seconds * audio.rate))
    x = audio.samples
    if n == x.size:
        return audio
    y = x[:n] if n < x.size else np.concatenate([x, np.zeros(n - x.size, x.dtype)])
    return Audio(y, audio.rate)


def excerpt(audio: Audio, start: float, end: float | None = None) -> Audio:
    """The sound from ``start`` to ``end`` seconds (``None``: to its end), on the audio's clock: one
    utterance's part of a long recording. Samples are cut at the nearest sample boundary."""
    if start < 0 or (end is not None and end < start):
        raise InputError(f"audio excerpt {start}–{end} s: give 0 <= start <= end")
    a = min(round(start * audio.rate), len(audio.samples))
    b = len(audio.samples) if end is None else min(round(end * audio.rate), len(audio.samples))
    if a == 0 and b == len(audio.samples):
        return audio
    return Audio(audio.samples[a:b], audio.rate)


def write_wav(audio: Audio, path: str | os.PathLike) -> None:
    """Write 16-bit PCM mono WAV atomically (temp file in the same folder, then rename)."""
    with atomic_path(path) as tmp, wave.open(str(tmp), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(audio.rate)
        w.writeframes(audio.to_int16().tobytes())


AUDIO_CODECS = {".wav": "pcm_s16le", ".mp3": "libmp3lame", ".flac": "flac", ".m4a": "aac", ".ogg": "libopus",
                ".opus": "libopus"}  # fmt: skip
"""The audio files :func:`write_audio` writes, by extension, and the FFmpeg encoder of each."""
OPUS_RATE = 48_000
"""Opus encodes at 48 kHz (or lower fixed rates); other rates are resampled to it."""


def check_audio_output(path: str | os.PathLike) -> Path:
    """``path`` if :func:`write_audio` can write its kind (by extension), else :class:`InputError`:
    an unknown extension is refused before any work rather than written as WAV under a wrong name."""
    p = Path(path)
    if p.suffix.lower() not in AUDIO_CODECS:
        kind = f"{p.suffix} files" if p.suffix else "files without an extension"
        raise InputError(f"{p}: cannot write audio as {kind}; name it {', '.join(AUDIO_CODECS)}")
    return p


def write_audio(audio: Audio, path: str | os.PathLike) -> None:
    """Write ``audio`` atomically as the file name says (:data:`AUDIO_CODECS`): WAV directly, the others
    encoded with PyAV's FFmpeg (MP3 at its default bit rate, FLAC lossless, AAC in MP4, Opus in Ogg)."""
    p = check_audio_output(path)
    codec = AUDIO_CODECS[p.suffix.lower()]
    if codec == "pcm_s16le":
        write_wav(audio, p)
        return
    # heavy: PyAV loads FFmpeg; only video input and output need it
    import av

    rate = OPUS_RATE if codec == "libopus" else audio.rate
    with atomic_path(p) as tmp, av.open(str(tmp), "w") as out:
        stream = out.add_stream(codec, rate=rate, layout="mono")
        frame = av.AudioFrame.from_ndarray(audio.to_int16()[None, :], format="s16", layout="mono")
        frame.sample_rate = audio.rate
        resampler = av.AudioResampler(format=stream.codec_context.format, layout="mono", rate=rate)
        for part in [*resampler.resample(frame), *resampler.resample(None)]:
            out.mux(stream.encode(part))
        out.mux(stream.encode(None))
