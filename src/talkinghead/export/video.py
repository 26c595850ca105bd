"""Writing the talking head to a video file: H.264 + AAC in MP4 (or VP9 + Opus in WebM, for browsers
that play no H.264), with PyAV in process, atomically.

Audio and video start together at 0; the video has exactly as many frames as the audio needs at
the frame rate, so they stay in sync to within one frame by construction.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import os
import platform
import queue
import threading
from collections.abc import Iterable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.speech.audio import Audio, resample

AUDIO_RATE = 44_100
"""Sample rate of the sound track when the audio's own rate is not one AAC has."""
AAC_RATES = frozenset({8_000, 11_025, 12_000, 16_000, 22_050, 24_000, 32_000, 44_100, 48_000})
"""Sample rates AAC encodes as they are (the TTS's 22,050 Hz is kept: no resampling, no scipy import)."""
AAC_FRAME = 1024
"""Samples per AAC frame."""
CRF = 18
"""libx264's constant rate factor of the videos written: a mouth pasted from one recording is
resampled twice and then compressed a second time, so it is encoded finer than the usual 20–23,
which visibly soften the mouth. Chosen with ``benchmarks/composite.py`` (sharpness); figures in
benchmarks/RESULTS.md."""
PRESET = "faster"
"""libx264's preset: ``faster`` keeps more of the pasted mouth's fine detail through the second
generation than ``veryfast`` (andrew: sharpness 0.84 of the recorded mouths against 0.80) for about
1.4 ms more CPU per 360 × 288 frame, in the encoder's own thread. Figures in benchmarks/RESULTS.md."""
X264_PARAMS = "aq-mode=0"
"""No adaptive quantisation: it moves the quantiser of each block with its texture, and the texture of
a pasted mouth changes from frame to frame where the recorded face's does not, so the skin around it
was coded a little differently every frame (the seam's colour flickered: VidTIMIT 1.19× the
recording's, 1.14× without it; files of the same size)."""
X264_AVX512 = 1 << 16
"""x264's flag of its AVX-512 code (``X264_CPU_AVX512`` in x264.h, on x86), left out by :func:`x264_params`."""
OPUS_RATE = 48_000
"""Sample rate of a WebM's Opus sound track (the rate Opus works at inside)."""
OPUS_FRAME = 960
"""Samples per Opus frame at :data:`OPUS_RATE` (20 ms)."""
VP9_OPTIONS = {"deadline": "realtime", "cpu-used": "8", "row-mt": "1", "crf": "30", "b": "0"}
"""libvpx-vp9 in constant quality (``b`` 0) at its fastest setting: about as fast as the H.264 encoder here."""
WEBM = (".webm",)
QUEUE_FRAMES = 8
"""Frames (and audio pieces) waiting for the encoder thread at most: the bound on its memory."""


@functools.cache
def x264_params() -> str:
    """:data:`X264_PARAMS`, and where libx264 would use its AVX-512 code, ``asm`` set to the instruction sets it
    detects but that one: so that the same frames make the same file, run after run.

    Its AVX-512 code for the MB-tree (with B-frames; here at widths of 320, 336 and 360 pixels, not 256 or 384)
    reads memory it never wrote, and the rate control follows what it read: the same frames were encoded
    differently whenever the heap held something else there (``say`` on the default speaker, 320 × 352, gave
    frames differing by ~1.4 grey levels from one run to the next, as thread timing left the heap; under
    ``MALLOC_PERTURB_`` every value gave another file; with ``mbtree=0`` or ``bframes=0`` one file). Its AVX2 code
    gives the file of the frames alone, of the same size and PSNR (the seam flicker of ``mbtree=0`` is higher).
    Reads the flags from the libx264 FFmpeg loaded (``import av`` first), through its own ``x264_cpu_detect``;
    elsewhere (another CPU, no libx264 found) the parameters as they are."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return X264_PARAMS
    lib = _loaded_x264()
    if lib is None:
        return X264_PARAMS
    detect = lib.x264_cpu_detect
    detect.restype, detect.argtypes = ctypes.c_uint32, []
    cpu = int(detect())
    return f"{X264_PARAMS}:asm={cpu & ~X264_AVX512}" if cpu & X264_AVX512 else X264_PARAMS


def _loaded_x264() -> ctypes.CDLL | None:
    """The libx264 loaded in this process (Linux: named in ``/proc/self/maps``), None when there is none."""
    try:
        with open("/proc/self/maps") as fh:
            paths = {part[5].strip() for part in (line.split(None, 5) for line in fh) if len(part) == 6}
    except OSError:
        return None
    for path in sorted(p for p in paths if os.path.basename(p).startswith("libx264")):
        with contextlib.suppress(OSError):
            lib = ctypes.CDLL(path)
            if hasattr(lib, "x264_cpu_detect"):
                return lib
    return None


class VideoWriter:
    """An H.264 + AAC video written frame by frame and audio piece by piece, with bounded memory.

    Use as a context manager: the file appears at ``path`` only when the block ends without an
    exception (written to a temporary file beside it, then renamed); on an error nothing is left.
    Audio pieces are played one after another from time 0, like the frames, so a caller that gives
    each piece of audio with exactly its frames' duration keeps the two in sync however long the
    video runs. Audio given before the first frame waits for it (the streams are created with the
    first frame, when the picture size is known).

    Encoding runs in a thread of its own (PyAV releases the interpreter while libx264 and the colour
    conversion work), fed through a queue of at most :data:`QUEUE_FRAMES` items, so the caller renders
    the next frames meanwhile; an error of the encoder is raised by the next call or at the end."""

    def __init__(
        self,
        path: str | os.PathLike,
        fps: float,
        *,
        audio: bool = True,
        preset: str = PRESET,
        crf: int = CRF,
    ) -> None:
        self.path = Path(path)
        if self.path.suffix.lower() not in (".mp4", ".mov", ".mkv", ".m4v", *WEBM):
            raise InputError(f"{self.path}: give an .mp4 (or .mov/.mkv/.webm) output file name")
        self._webm = self.path.suffix.lower() in WEBM
        self.rate = Fraction(fps).limit_denominator(1001)
        self.frames = 0
        self._want_audio = audio
        self._options = {"preset": preset, "crf": str(crf)}  # and x264_params(), once PyAV is loaded
        self._container: Any = None
        self._video: Any = None
        self._audio: Any = None
        self._rate: int | None = None  # of the sound track: the first audio's, if AAC has it
        self._pending: list[np.ndarray] = []  # audio at the track's rate, not yet encoded
        self._carry = np.zeros(0, np.float32)  # samples short of a whole AAC frame
        self._samples = 0  # audio samples encoded so far
        self._stack = contextlib.ExitStack()
        self._queue: queue.Queue[tuple[str, np.ndarray] | None] = queue.Queue(QUEUE_FRAMES)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self._encoded = 0  # frames the encoder has taken (their pts)
        self._abort = False  # the caller failed: the queued items are dropped, not encoded

    def __enter__(self) -> VideoWriter:
        # heavy: PyAV loads FFmpeg; only video input and output need it
        import av

        fmt = "mp4" if self.path.suffix.lower() in (".mp4", ".m4v") else "webm" if self._webm else None
        try:
            tmp = self._stack.enter_context(atomic_path(self.path))
            self._container = av.open(str(tmp), "w", format=fmt)
            self._thread = threading.Thread(target=self._encode_loop, name="talkinghead-encoder", daemon=True)
            self._thread.start()
        except BaseException as exc:  # an error or an interrupt: drop the temporary file, keep the error
            self._stack.__exit__(type(exc), exc, exc.__traceback__)
            raise
        return self

    def __exit__(self, kind: Any, error: Any, trace: Any) -> None:
        self._abort = error is not None
        self._stop()
        if error is None:
            try:
                self._raise_encoder_error()
                self._finish()
            except BaseException as exc:  # the file is incomplete: drop it, then raise
                self._close_dropped()
                if not self._stack.__exit__(type(exc), exc, exc.__traceback__):
                    raise
                return
            self._container.close()
        else:
            self._close_dropped()
        self._stack.__exit__(kind, error, trace)

    def _close_dropped(self) -> None:
        """Close a container whose file is thrown away: an error closing it (the full disk that
        ended the writing fails the close too) must not hide the error that ended it."""
        with contextlib.suppress(Exception):
            self._container.close()

    def add_frame(self, img: np.ndarray) -> None:
        """Encode one H×W×3 uint8 RGB frame (the first fixes the picture size); a copy is queued,
        so the caller may reuse ``img``."""
        frame = np.asarray(img)
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise InputError(f"{self.path}: a frame must be H×W×3 uint8 RGB, got {frame.shape} {frame.dtype}")
        self._put("frame", frame.copy())
        self.frames += 1

    def add_audio(self, audio: Audio) -> None:
        """Append ``audio`` (any rate; resampled) to the sound track."""
        if not self._want_audio:
            raise InputError(f"{self.path}: this video was opened without audio")
        if self._rate is None:
            self._rate = OPUS_RATE if self._webm else audio.rate if audio.rate in AAC_RATES else AUDIO_RATE
        if audio.rate != self._rate:
            audio = resample(audio, self._rate)
        self._put("audio", np.clip(audio.samples, -1.0, 1.0).astype(np.float32))

    # ---------------------------------------------------------------------------- encoder thread

    def _put(self, kind: str, data: np.ndarray) -> None:
        self._raise_encoder_error()
        if self._thread is None:
            raise InputError(f"{self.path}: use the VideoWriter in a with block")
        while True:  # a put that cannot wait forever on an encoder that died
            try:
                self._queue.put((kind, data), timeout=0.5)
                return
            except queue.Full:
                self._raise_encoder_error()

    def _raise_encoder_error(self) -> None:
        if self._error is not None:
            raise self._error

    def _stop(self) -> None:
        """End the encoder thread after the queued items (or at once after its error)."""
        if self._thread is None:
            return
        while self._thread.is_alive():
            try:
                self._queue.put(None, timeout=0.5)
                break
            except queue.Full:
                continue
        self._thread.join()
        self._thread = None

    def _encode_loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is not None or self._abort:
                continue  # drain: the caller raises the error
            try:
                kind, data = item
                if kind == "frame":
                    self._encode_frame(data)
                else:
                    self._pending.append(data)
                    if self._audio is not None:
                        self._encode_pending()
            except BaseException as exc:  # handed to the caller's thread, raised there
                self._error = exc

    def _encode_frame(self, img: np.ndarray) -> None:
        # heavy: PyAV loads FFmpeg; only video input and output need it
        import av

        if self._video is None:
            self._open_streams(img.shape[0], img.shape[1])
        vs = self._video
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(img[: vs.height, : vs.width]), format="rgb24")
        frame.pts = self._encoded
        frame.time_base = 1 / self.rate
        for packet in vs.encode(frame):
            self._container.mux(packet)
        self._encoded += 1

    def _open_streams(self, height: int, width: int) -> None:
        vs = self._container.add_stream("libvpx-vp9" if self._webm else "libx264", rate=self.rate)
        vs.width, vs.height, vs.pix_fmt = width - width % 2, height - height % 2, "yuv420p"
        vs.options = VP9_OPTIONS if self._webm else {**self._options, "x264-params": x264_params()}
        self._video = vs
        if self._want_audio:
            if self._rate is None:  # audio comes after the first frame: the default rate
                self._rate = OPUS_RATE if self._webm else AUDIO_RATE
            self._audio = self._container.add_stream("libopus" if self._webm else "aac", rate=self._rate)
            self._audio.layout = "mono"
            self._encode_pending()

    def _encode_pending(self, flush: bool = False) -> None:
        # heavy: PyAV loads FFmpeg; only video input and output need it
        import av

        data = np.concatenate([self._carry, *self._pending]) if self._pending else self._carry
        self._pending = []
        size = OPUS_FRAME if self._webm else AAC_FRAME
        if flush and self._webm and len(data) % size:  # Opus takes whole frames only: pad the last with silence
            data = np.concatenate([data, np.zeros(size - len(data) % size, np.float32)])
        whole = len(data) if flush else len(data) - len(data) % size  # the last frame may be short
        for i in range(0, whole, size):
            chunk = data[i : min(i + size, whole)]
            frame = av.AudioFrame.from_ndarray(chunk.reshape(1, -1), format="fltp", layout="mono")
            frame.sample_rate = self._audio.rate
            frame.pts = self._samples
            frame.time_base = Fraction(1, self._audio.rate)
            self._samples += len(chunk)
            for packet in self._audio.encode(frame):
                self._container.mux(packet)
        self._carry = data[whole:]

    def _finish(self) -> None:
        if self._video is None:
            raise InputError(f"{self.path}: nothing to write (no video frames)")
        for packet in self._video.encode():
            self._container.mux(packet)
        if self._audio is not None:
            self._encode_pending(flush=True)
            for packet in self._audio.encode():
                self._container.mux(packet)


def write_video(
    path: str | os.PathLike,
    frames: Iterable[np.ndarray],
    fps: float,
    audio: Audio | None = None,
    *,
    preset: str = PRESET,
    crf: int = CRF,
) -> int:
    """Encode ``frames`` (H×W×3 uint8 RGB) at ``fps`` with ``audio`` into ``path``; returns the frame count.

    The file appears only when complete (written to a temporary file beside it, then renamed)."""
    with VideoWriter(path, fps, audio=audio is not None, preset=preset, crf=crf) as out:
        if audio is not None:
            out.add_audio(audio)
        for img in frames:
            out.add_frame(img)
    return out.frames
