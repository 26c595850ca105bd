"""A recording analysed with an existing speaker database's own mask, AAM, PCA and audio lip model,
exactly as the build analyses its recordings, but not added to it: the real trajectories evaluation
and optimisation compare the synthesis with (thesis sec. 5.1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from talkinghead.analysis.normalize import normalize_recording
from talkinghead.analysis.recordings import Recording
from talkinghead.analysis.settings import BuildSettings
from talkinghead.analysis.track import Track, track_recording
from talkinghead.database.store import Speaker
from talkinghead.speech.timing import Timing
from talkinghead.vision.aam.fitting import fit_lips
from talkinghead.vision.aam.scheme import lip_layout
from talkinghead.vision.geometry import lip_geometry


@dataclass(frozen=True, eq=False)
class Analysed:
    """A recording analysed with a speaker database's own mask, AAM and PCA (not added to it):
    the real trajectories that synthesis is compared with (thesis sec. 5.1)."""

    utterance: str
    fps: float
    timing: Timing
    phone: np.ndarray  # (N,) per frame
    valid: np.ndarray  # (N,)
    mouth_width: np.ndarray
    outer_height: np.ndarray
    inner_height: np.ndarray
    pca: np.ndarray  # (N, C) in the speaker's PCA space
    landmarks: np.ndarray  # (N, 20, 2)
    heard_lips: np.ndarray | None = None  # (N, 2) outer, inner lip height predicted from its sound
    phones_recognised: bool = False  # its phones were recognised (no transcript, no timing file)


def analyse_recording(rec: Recording, speaker: Speaker) -> Analysed:
    """Run ``rec`` through the same analysis as the build, with ``speaker``'s mask, AAM, PCA and
    audio lip model (and its audio–video offset correction on or off as the build had it), its
    frames read at the database's frame rate as the build reads a recording at another rate."""
    t = track_recording(rec, bool(speaker.analysis_settings.get("av_sync", True)), speaker.fps)
    w, h = speaker.mouth_size
    settings = BuildSettings(mouth_size=(w, h), mouth_width=speaker.view_mouth_width)
    res = normalize_recording(rec, t, speaker.mask(), settings)
    model = speaker.aam()
    lips = fit_lips(model, res.mouths, res.landmarks, res.valid)
    valid = np.isfinite(lips).all(axis=(1, 2))
    lm = np.nan_to_num(lips)
    geometry = lip_geometry(lm, lip_layout())
    pca = speaker.pca().transform(res.mouths, res.alpha)
    return Analysed(
        utterance=rec.id,
        fps=t.fps,
        timing=Timing.from_dict(t.timing),
        phone=res.phone,
        valid=valid,
        mouth_width=np.asarray(geometry.mouth_width),
        outer_height=np.asarray(geometry.outer_height),
        inner_height=np.asarray(geometry.inner_height),
        pca=np.asarray(pca),
        landmarks=lm,
        heard_lips=predicted_lip_heights(rec, t, speaker),
        phones_recognised=recognised(rec),
    )


def recognised(rec: Recording) -> bool:
    """Whether ``rec``'s phones come from phone recognition (no transcript, no exact timing)."""
    return rec.text is None and rec.timing is None


def predicted_lip_heights(rec: Recording, t: Track, speaker: Speaker) -> np.ndarray | None:
    """``(N, 2)`` the outer and inner lip height of every video frame of ``rec`` predicted from its
    sound (the track's spectra, on the video's clock, at the database's frame rate as
    :func:`analyse_recording` checks) and phones by ``speaker``'s audio lip model (from the sound
    alone when its phones were recognised), or None when there is no model or no sound."""
    model = speaker.lip_model(recognised=recognised(rec))
    if model is None or t.spectra is None:
        return None
    phones = Timing.from_dict(t.timing).phones_at_frames(t.fps, len(t.valid)) if model.uses_phones else None
    return model.predict_inputs(model.inputs(t.spectra, phones))
