"""Small media files made on the fly for tests (PyAV): videos from frames, with or without audio."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from fractions import Fraction
from pathlib import Path

import av
import numpy as np


def read_video_frames(path: Path, limit: int | None = None) -> Iterator[np.ndarray]:
    with av.open(str(path)) as c:
        for i, f in enumerate(c.decode(video=0)):
            if limit is not None and i >= limit:
                break
            yield f.to_ndarray(format="rgb24")


def read_audio(path: Path) -> tuple[np.ndarray, int]:
    with av.open(str(path)) as c:
        s = c.streams.audio[0]
        rate = s.rate
        res = av.AudioResampler(format="s16", layout="mono", rate=rate)
        parts = [r.to_ndarray().reshape(-1) for f in c.decode(s) for r in res.resample(f)]
    return np.concatenate(parts), rate


def write_video(
    path: Path,
    frames: Iterable[np.ndarray],
    fps: int = 25,
    audio: tuple[np.ndarray, int] | None = None,
) -> Path:
    """H.264 video (+ AAC audio from int16 mono samples) at ``fps``."""
    frames = list(frames)
    h, w = frames[0].shape[:2]
    with av.open(str(path), "w") as c:
        vs = c.add_stream("libx264", rate=fps)
        vs.width, vs.height, vs.pix_fmt = w - w % 2, h - h % 2, "yuv420p"
        vs.options = {"preset": "ultrafast", "crf": "18"}
        a_stream = None
        if audio is not None:
            samples, rate = audio
            a_stream = c.add_stream("aac", rate=rate)
            a_stream.layout = "mono"
        for img in frames:
            frame = av.VideoFrame.from_ndarray(
                np.ascontiguousarray(img[: vs.height, : vs.width]), format="rgb24"
            )
            for p in vs.encode(frame):
                c.mux(p)
        for p in vs.encode():
            c.mux(p)
        if a_stream is not None:
            samples = np.asarray(samples, np.int16)
            step = 1024
            for i in range(0, len(samples), step):
                chunk = samples[i : i + step]
                af = av.AudioFrame.from_ndarray(chunk.reshape(1, -1), format="s16", layout="mono")
                af.sample_rate = rate
                af.pts = i
                af.time_base = Fraction(1, rate)
                for p in a_stream.encode(af):
                    c.mux(p)
            for p in a_stream.encode():
                c.mux(p)
    return path
