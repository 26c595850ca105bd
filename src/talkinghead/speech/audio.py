"""Audio I/O at the edges: decode any container with PyAV, resample, write WAV.

Everything inside the library works on mono float32 arrays in [-1, 1] with an explicit sample rate.
"""

from __future__ import annotations

import os
import wave
from dataclasses import dataclass
from math import gcd
from pathlib import Path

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
    start = None
    try:
        if not container.streams.audio:
            raise InputError(f"{p}: has no audio track; give a file with speech (or a sidecar .wav)")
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


def write_wav(audio: Audio, path: str | os.PathLike) -> None:
    """Write 16-bit PCM mono WAV atomically (temp file in the same folder, then rename)."""
    with atomic_path(path) as tmp, wave.open(str(tmp), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(audio.rate)
        w.writeframes(audio.to_int16().tobytes())
