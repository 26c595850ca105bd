"""Stage 1 of the build, per recording: face landmarks of every frame and the timing of its speech
(forced alignment of the transcript, or phone recognition without one), with the recording's
audio–video offset corrected (:mod:`talkinghead.analysis.avsync`), and what the audio lip model hears."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from talkinghead import __version__
from talkinghead.analysis.avsync import corrected_timing, estimate_offset
from talkinghead.analysis.recordings import Recording, read_timing, sound_for_video
from talkinghead.analysis.settings import digest
from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.npz import DamagedFile, read_npz, write_npz
from talkinghead.speech.align import align_audio, recognize_phones
from talkinghead.speech.audio import delayed, load_audio_span
from talkinghead.speech.spectrum import frame_spectra
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.vision.landmarks import LandmarkDetector, lip_opening
from talkinghead.vision.video import probe, read_frames_at


@dataclass(frozen=True, eq=False)
class Track:
    """Stage 1 result of one recording: its span's frames at ``fps`` (the database's rate), and its
    timing on the video's clock from the span's start (0 at its first frame)."""

    utterance: str
    fps: float
    size: tuple[int, int]  # (width, height)
    points: np.ndarray  # (N, 478, 3) float32
    valid: np.ndarray  # (N,) bool
    faces: np.ndarray  # (N,) int8
    timing: dict  # Timing.to_dict(), on the video's clock
    has_speech: bool
    av_offset: float = 0.0  # s the sound came after the mouth (timing moved by it); 0: in sync
    av_sync: tuple[float, float] = (float("nan"), float("nan"))  # lip–loudness r at no lag, at the offset
    spectra: np.ndarray | None = (
        None  # (N, D) float32 log-mel per video frame (the lip model's input); None: no sound
    )


def track_recording(rec: Recording, av_sync: bool = True, fps: float | None = None) -> Track:
    """Landmarks of every frame and the timing of the speech of one recording (runs in a worker),
    over its span, at the database's frame rate ``fps`` (None: the video's own; frames by
    presentation time, :func:`~talkinghead.vision.video.read_frames_at`).

    With ``av_sync``, a recording whose sound is clearly offset from its mouth (:mod:`talkinghead.analysis.avsync`) gets
    its timing moved onto the video's clock; exact timing files (``rec.timing``) are trusted as they are.
    """
    info = probe(rec.video)
    rate = float(fps or info.fps)
    with LandmarkDetector() as detector:
        track = detector.track(read_frames_at(rec.video, rate, rec.start, rec.end))
    n = len(track)
    if n == 0:
        raise InputError(f"{rec.video}: no video frames could be decoded")
    if not track.valid.any():
        raise InputError(f"{rec.video}: no face found in any of its {n} frames")
    duration = n / rate
    offset, sync = 0.0, (float("nan"), float("nan"))
    spectra = None
    has_audio = rec.audio is not None or info.has_audio
    if not has_audio:
        timing = Timing(duration, (), (Segment(SILENCE, 0.0, duration),))
    else:
        audio = load_audio_span(rec.audio or rec.video, rec.start, rec.end)
        if rec.audio is not None:  # a separate sound file: fitted to the video's length, or skipped
            audio = sound_for_video(audio, duration, rec.audio, rec.video)
        name = Path(rec.audio or rec.video).name
        if rec.timing is not None:  # exact timing given: no alignment
            timing = read_timing(rec.timing, audio.duration)
        elif rec.text is None:
            timing = recognize_phones(audio, name)
        else:
            timing = align_audio(audio, rec.text, name)
        if av_sync and rec.timing is None:
            off = estimate_offset(lip_opening(track.points), track.valid, audio, rate)
            sync = (off.r_zero, off.r_best)
            if off.found:
                timing = corrected_timing(timing, off.seconds, timing.duration)
                offset = off.seconds
        # what the audio lip model hears, on the video's clock as the timing is
        spectra = frame_spectra(delayed(audio, -offset), rate, n).astype(np.float32)
    return Track(
        utterance=rec.id,
        fps=rate,
        size=(info.width, info.height),
        points=track.points.astype(np.float32),
        valid=track.valid,
        faces=track.faces,
        timing=timing.to_dict(),
        has_speech=has_audio,
        av_offset=offset,
        av_sync=sync,
        spectra=spectra,
    )


def track_path(work: Path, rec: Recording, av_sync: bool, fps: float) -> Path:
    """Cache file of a recording's stage-1 result: keyed by its inputs, the frame rate it is read
    at and the code's version."""
    return work / "tracks" / f"{digest(rec.key(), __version__, av_sync, round(fps, 6))}.npz"


def save_track(path: Path, t: Track) -> None:
    """Keep a stage-1 result in the work folder (atomically)."""
    meta = {
        "utterance": t.utterance,
        "fps": t.fps,
        "size": list(t.size),
        "timing": t.timing,
        "has_speech": t.has_speech,
        "av_offset": t.av_offset,
        "av_sync": [None if not np.isfinite(v) else v for v in t.av_sync],
    }
    spectra = t.spectra if t.spectra is not None else np.zeros((0, 0), np.float32)
    with atomic_path(path) as tmp:
        write_npz(tmp, {"meta": np.array(json.dumps(meta)), "points": t.points, "valid": t.valid, "faces": t.faces,
                        "spectra": spectra}, compressed=True)  # fmt: skip


def load_track(path: Path) -> Track:
    """A stage-1 result an earlier build kept; :class:`~talkinghead.npz.DamagedFile` when it is
    damaged (the build analyses the recording again)."""
    z = read_npz(path, ("meta", "points", "valid", "faces", "spectra"))
    try:
        meta = json.loads(str(z["meta"]))
        return Track(
            utterance=meta["utterance"],
            fps=meta["fps"],
            size=tuple(meta["size"]),
            points=z["points"],
            valid=z["valid"],
            faces=z["faces"],
            timing=meta["timing"],
            has_speech=meta["has_speech"],
            av_offset=float(meta["av_offset"]),
            av_sync=tuple(float("nan") if v is None else float(v) for v in meta["av_sync"]),
            spectra=z["spectra"] if z["spectra"].size else None,
        )
    except (ValueError, KeyError, TypeError) as e:
        raise DamagedFile(path, f"its header is damaged ({type(e).__name__}: {e})") from None
