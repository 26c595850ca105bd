"""Writing the talking head to a video file: H.264 + AAC in MP4 (PyAV, in process), atomically.

Audio and video start together at 0; the video has exactly as many frames as the audio needs at
the frame rate, so they stay in sync to within one frame by construction.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.speech.audio import Audio, resample

AUDIO_RATE = 44_100


def write_video(
    path: str | os.PathLike,
    frames: Iterable[np.ndarray],
    fps: float,
    audio: Audio | None = None,
    *,
    preset: str = "veryfast",
    crf: int = 20,
) -> int:
    """Encode ``frames`` (H×W×3 uint8 RGB) at ``fps`` with ``audio`` into ``path``; returns the frame count.

    The file appears only when complete (written to a temporary file beside it, then renamed)."""
    import av

    p = Path(path)
    if p.suffix.lower() not in (".mp4", ".mov", ".mkv", ".m4v"):
        raise InputError(f"{p}: give an .mp4 (or .mov/.mkv) output file name")
    count = 0
    with atomic_path(p) as tmp:
        container = av.open(str(tmp), "w", format="mp4" if p.suffix.lower() in (".mp4", ".m4v") else None)
        try:
            vs = None
            a_stream = None
            rate = Fraction(fps).limit_denominator(1001)
            if audio is not None:
                a_stream = container.add_stream("aac", rate=AUDIO_RATE)
                a_stream.layout = "mono"
            for img in frames:
                if vs is None:
                    h, w = img.shape[:2]
                    vs = container.add_stream("libx264", rate=rate)
                    vs.width, vs.height, vs.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
                    vs.options = {"preset": preset, "crf": str(crf)}
                frame = av.VideoFrame.from_ndarray(
                    np.ascontiguousarray(img[: vs.height, : vs.width]), format="rgb24"
                )
                frame.pts = count
                frame.time_base = 1 / rate
                for packet in vs.encode(frame):
                    container.mux(packet)
                count += 1
            if vs is None:
                raise InputError(f"{p}: nothing to write (no video frames)")
            for packet in vs.encode():
                container.mux(packet)
            if a_stream is not None and audio is not None:
                _encode_audio(container, a_stream, resample(audio, AUDIO_RATE))
        finally:
            container.close()
    return count


def _encode_audio(container, stream, audio: Audio) -> None:
    import av

    samples = np.clip(audio.samples, -1.0, 1.0).astype(np.float32)
    step = 1024
    for i in range(0, len(samples), step):
        chunk = samples[i : i + step]
        if len(chunk) < step:
            chunk = np.pad(chunk, (0, step - len(chunk)))
        frame = av.AudioFrame.from_ndarray(chunk.reshape(1, -1), format="fltp", layout="mono")
        frame.sample_rate = audio.rate
        frame.pts = i
        frame.time_base = Fraction(1, audio.rate)
        for packet in stream.encode(frame):
            container.mux(packet)
    for packet in stream.encode():
        container.mux(packet)
