"""How well the analysis (``talkinghead build``) recovers the synthetic actor's ground truth.

The synthetic session knows everything the analysis estimates: the head pose of every frame, the
exact phone timing (the TTS's own durations), when the face smiles and when the lips are closed.
These functions compare a speaker database built from such a session with the truth saved beside
its videos (:class:`~talkinghead.studio.synthetic.Truth`):

* :func:`pose_errors`: the angle of ``R_est · (R_true · R_0)ᵀ`` per frame, in degrees. ``R_0`` is one
  constant rotation fitted over all frames: the photo's own head orientation relative to the
  canonical frontal frame of the speaker's 3D mask (the mask is made frontal by its symmetry plane,
  the photo is not quite frontal), the only thing the analysis cannot know.
* :func:`boundary_errors`: |start time difference| of the aligner's phones and the TTS's phones that
  an edit alignment pairs with the same label (:func:`talkinghead.speech.sequence_align.align_sequences`).
* :func:`smile_recall`: the share of truly smiling frames the database labels ``smile``.
* :func:`closures`: inner-lip height of the database at the middle frame of every p/b/m and of every
  open vowel.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.speech.align import align_file
from talkinghead.speech.audio import load_audio
from talkinghead.speech.sequence_align import align_sequences
from talkinghead.speech.timing import BILABIALS, SILENCE, Timing
from talkinghead.studio.synthetic import Truth
from talkinghead.vision.landmarks import CLOSED_GAP, EYE_OUTER, track_video
from talkinghead.vision.rigid import euler_to_matrix, matrix_to_euler, rotation_angle
from talkinghead.vision.video import probe

OPEN_VOWELS = ("aa", "ae", "ay", "aw", "ao")


def _rows(speaker: Speaker, truths: Mapping[str, Truth]) -> dict[str, np.ndarray]:
    """Per utterance with a truth: the database rows of its frames, ordered by frame."""
    f = speaker.frames
    out = {}
    for name in truths:
        rows = np.flatnonzero(f.utterance == name)
        if len(rows):
            out[name] = rows[np.argsort(f.frame[rows], kind="stable")]
    if not out:
        raise InputError(f"{speaker.path}: none of the {len(truths)} synthetic takes is in the database")
    return out


def mean_rotation(rotations: np.ndarray) -> np.ndarray:
    """The rotation nearest (Frobenius) to the mean of (N, 3, 3) rotations (SVD projection)."""
    u, _, vt = np.linalg.svd(np.mean(rotations, axis=0))
    r = u @ vt
    if np.linalg.det(r) < 0:
        u[:, -1] *= -1
        r = u @ vt
    return r


@dataclass(frozen=True)
class PoseErrors:
    """Per-frame rotation error (degrees) over all valid frames, the fitted offset ``R_0`` and its
    angle, and the per-axis differences (degrees, after the offset) ``rx ry rz``."""

    errors: np.ndarray
    offset_deg: float
    axes: np.ndarray

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(self.errors**2))) if len(self.errors) else float("nan")


def pose_errors(speaker: Speaker, truths: Mapping[str, Truth]) -> PoseErrors:
    """Rotation error of the database's head poses against the truth (see the module doc)."""
    f = speaker.frames
    est, true = [], []
    for name, rows in _rows(speaker, truths).items():
        t = truths[name]
        n = min(len(rows), len(t))
        rows = rows[:n]
        ok = f.valid[rows] & np.isfinite(f.pose[rows, :3]).all(axis=1)
        est.append(euler_to_matrix(f.pose[rows[ok], :3]))
        true.append(euler_to_matrix(np.radians(t.angles[:n][ok])))
    r_est, r_true = np.concatenate(est), np.concatenate(true)
    # R_est = R_true · R_0  ⇒  R_0 = mean(R_trueᵀ · R_est)
    r0 = mean_rotation(np.einsum("nji,njk->nik", r_true, r_est))
    pred = r_true @ r0
    diff = np.einsum("nij,nkj->nik", r_est, pred)

    axes = np.degrees(matrix_to_euler(r_est)) - np.degrees(matrix_to_euler(pred))
    return PoseErrors(
        errors=np.degrees(rotation_angle(diff)),
        offset_deg=float(np.degrees(rotation_angle(r0))),
        axes=axes,
    )


def boundary_errors(found: Timing, truth: Timing) -> np.ndarray:
    """|start difference| (s) of phones of ``found`` and ``truth`` paired with the same label."""

    hyp = [p for p in found.phones if p.label != SILENCE]
    ref = [p for p in truth.phones if p.label != SILENCE]
    pairs = align_sequences([p.label for p in hyp], [p.label for p in ref])
    out = [
        abs(h.start - ref[j].start)
        for h, j in zip(hyp, pairs, strict=True)
        if j is not None and ref[j].label == h.label
    ]
    return np.asarray(out, np.float64)


def session_boundary_errors(speaker: Speaker, truths: Mapping[str, Truth]) -> np.ndarray:
    """:func:`boundary_errors` of every take with speech, pooled (seconds)."""
    out = [boundary_errors(speaker.timing(name), truths[name].timing) for name in _rows(speaker, truths)]
    return np.concatenate(out) if out else np.zeros(0)


def smile_recall(speaker: Speaker, truths: Mapping[str, Truth]) -> tuple[float, float]:
    """(share of truly smiling frames labelled ``smile``, share of truly neutral frames labelled
    ``neutral``) over all takes."""
    f = speaker.frames
    hit = tot = neutral_hit = neutral_tot = 0
    for name, rows in _rows(speaker, truths).items():
        t = truths[name]
        n = min(len(rows), len(t))
        smiling = t.expression[:n] == "smile"
        label = f.expression[rows[:n]]
        hit += int((label[smiling] == "smile").sum())
        tot += int(smiling.sum())
        neutral_hit += int((label[~smiling] == "neutral").sum())
        neutral_tot += int((~smiling).sum())
    return (hit / tot if tot else float("nan"), neutral_hit / neutral_tot if neutral_tot else float("nan"))


def closures(speaker: Speaker, truths: Mapping[str, Truth]) -> tuple[np.ndarray, np.ndarray]:
    """(inner height at every p/b/m middle, inner height at every open-vowel middle), view pixels
    of the database; middles from the exact TTS timing."""
    f = speaker.frames
    closed, opened = [], []
    for name, rows in _rows(speaker, truths).items():
        t = truths[name]
        n = min(len(rows), len(t))
        h = f.inner_height[rows[:n]]
        ok = f.valid[rows[:n]]
        for labels, out in ((BILABIALS, closed), (OPEN_VOWELS, opened)):
            i = t.timing.middle_frames(labels, t.fps, n)
            out.append(h[i[ok[i]]])
    return np.concatenate(closed), np.concatenate(opened)


# --- a talking-head video, measured --------------------------------------------------------------


@dataclass(frozen=True)
class LipSync:
    """Lip-sync measurements of a rendered talking-head video (the acceptance checks of ``say``).

    ``gap`` (N,) MediaPipe's inner-lip gap per frame over the outer eye-corner distance (scale
    free); ``energy_db`` (N,) the audio's RMS level per frame (dB, floored 60 dB under the peak);
    ``correlation`` their Pearson correlation; ``bilabial_gaps`` the gap at the middle frame of every
    p/b/m (see :func:`measure_lipsync`);
    ``closed`` whether each is below :data:`~talkinghead.vision.landmarks.CLOSED_GAP`."""

    gap: np.ndarray
    energy_db: np.ndarray
    correlation: float
    bilabial_gaps: np.ndarray
    closed: np.ndarray
    valid: float


def run_middles(frame_phones: list[str], labels: tuple[str, ...]) -> np.ndarray:
    """The middle frame of every run of consecutive frames whose phone is in ``labels``."""
    out, i = [], 0
    while i < len(frame_phones):
        j = i
        while j < len(frame_phones) and frame_phones[j] == frame_phones[i]:
            j += 1
        if frame_phones[i] in labels:
            out.append(i + (j - i) // 2)
        i = j
    return np.asarray(out, int)


def measure_lipsync(video: str, text: str, frame_phones: list[str] | None = None) -> LipSync:
    """Measure ``video`` (which says ``text``) with the project's own analysis: MediaPipe landmarks
    of every decoded frame; the p/b/m middles from ``frame_phones`` (the phone of every frame the
    video was made from, e.g. ``say --timeline``) or else from forced alignment of its audio."""

    fps = float(probe(video).fps)
    track = track_video(video)
    p = track.points[..., :2].astype(np.float64)
    eyes = np.linalg.norm(p[:, EYE_OUTER[0]] - p[:, EYE_OUTER[1]], axis=1)
    gap = np.linalg.norm(p[:, 13] - p[:, 14], axis=1) / eyes
    audio = load_audio(video)
    n = len(gap)
    hop = audio.rate / fps
    edges = np.round(np.arange(n + 1) * hop).astype(int)
    sq = np.concatenate([[0.0], np.cumsum(np.asarray(audio.samples, np.float64) ** 2)])
    edges = np.clip(edges, 0, len(audio.samples))
    power = (sq[edges[1:]] - sq[edges[:-1]]) / np.maximum(edges[1:] - edges[:-1], 1)
    db = 10 * np.log10(np.maximum(power, 1e-12))
    db = np.maximum(db, db.max() - 60.0)
    ok = track.valid & np.isfinite(gap)
    corr = float(np.corrcoef(gap[ok], db[ok])[0, 1]) if ok.sum() > 2 else float("nan")
    if frame_phones is not None:
        idx = run_middles(list(frame_phones), BILABIALS)
        idx = idx[idx < n]
    else:
        idx = align_file(video, text).middle_frames(BILABIALS, fps, n)
    bil = gap[idx]
    return LipSync(
        gap=gap,
        energy_db=db,
        correlation=corr,
        bilabial_gaps=bil,
        closed=bil < CLOSED_GAP,
        valid=float(track.valid.mean()),
    )
