"""The analysis pipeline: recordings → speaker database (thesis sec. 2.2.1, 2.3.1, 3.1, 4.1).

Stages (DESIGN.md "Data flow"); the per-utterance ones run in a process pool, and every stage's
result is cached in a work folder beside the output, so an interrupted build resumes
(``resume=True``) without analysing a finished utterance again:

1. **track** (per utterance): decode the video, MediaPipe face landmarks per frame, and the timing
   of the speech (forced alignment of the transcript, or phone recognition without one).
2. **mask** (once): the speaker's 3D mask from the landmarks of all utterances.
3. **normalize** (per utterance): head pose per frame (PnP/Procrustes against the mask, smoothed),
   the normalized mouth image with its alpha, and MediaPipe's lips mapped into the view.
4. **aam** (once): ~40 diverse training mouths chosen automatically, the iterative refinement of
   sec. 2.3.1.
5. **fit** (per utterance): the AAM fitted to every mouth image → sub-pixel lip landmarks.
6. **store** (once): PCA, geometry, teeth/tongue, the phone distance matrix M (Eq. 2.2), written
   atomically (:class:`~talkinghead.database.store.SpeakerWriter`).

A recording that cannot be used is skipped with its reason, and the build goes on; the report
lists every skip. The work folder is removed once the database is committed.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import multiprocessing
import os
import shutil
import time
import warnings
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from talkinghead import __version__
from talkinghead.database import store
from talkinghead.database.recordings import Recording, discover, read_timing
from talkinghead.errors import InputError
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.vision.region import (
    OUTLINE_MARGIN,
    SHADING_GRID,
    lip_zone,
    paste_region,
    polygon_mask,
    shading_layout,
    skin_region,
)

log = logging.getLogger(__name__)

WORK_SUFFIX = ".work"


# -- values ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BuildSettings:
    """Analysis settings; they are part of every cache key, so changing one redoes what it touches."""

    mouth_size: tuple[int, int] = (128, 96)
    mouth_width: float = 60.0  # view pixels between the corners of a closed neutral mouth
    pca_components: int = 32
    aam_training: int = 40
    aam_max_iter: int = 10
    aam_candidates: int = 4000  # frames sampled (evenly) to choose the AAM training set from
    av_sync: bool = True  # find and correct a recording's audio–video offset (database.avsync)
    outline_margin: float = OUTLINE_MARGIN  # × mouth width: a mouth image's alpha stays this far inside its face outline

    def as_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True)
class Skip:
    """A recording left out of the database, and why."""

    utterance: str
    source: str
    reason: str


@dataclass(frozen=True)
class BuildReport:
    path: Path
    utterances: int
    frames: int
    skipped: tuple[Skip, ...]
    warnings: tuple[str, ...]
    seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    reused: int = 0  # utterances whose per-utterance analysis came from the cache

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


@dataclass(frozen=True, eq=False)
class Track:
    """Stage 1 result of one recording."""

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


# -- helpers --------------------------------------------------------------------------------------


def _digest(*parts: Any) -> str:
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


def frame_expressions(expression: str, timing: Timing, n: int, fps: float) -> np.ndarray:
    """Per-frame expression label: ``smile_after`` takes are neutral while speaking, smiling after."""
    if expression != "smile_after":
        return np.full(n, expression)
    end = timing.words[-1].end if timing.words else 0.0
    t = (np.arange(n) + 0.5) / fps
    return np.where(t >= end, "smile", "neutral")


# -- stage 1: track -------------------------------------------------------------------------------


def track_recording(rec: Recording, av_sync: bool = True) -> Track:
    """Landmarks of every frame and the timing of the speech of one recording (runs in a worker).

    With ``av_sync``, a recording whose sound is clearly offset from its mouth (:mod:`avsync`) gets
    its timing moved onto the video's clock; exact timing files (``rec.timing``) are trusted as they are.
    """
    from talkinghead.database.avsync import corrected_timing, estimate_offset
    from talkinghead.speech.align import align_audio, recognize_phones
    from talkinghead.speech.audio import delayed, load_audio
    from talkinghead.speech.spectrum import frame_spectra
    from talkinghead.vision.landmarks import LandmarkDetector, lip_opening
    from talkinghead.vision.video import probe, read_frames

    info = probe(rec.video)
    with LandmarkDetector() as detector:
        track = detector.track(read_frames(rec.video))
    n = len(track)
    if n == 0:
        raise InputError(f"{rec.video}: no video frames could be decoded")
    if not track.valid.any():
        raise InputError(f"{rec.video}: no face found in any of its {n} frames")
    duration = n / info.fps
    offset, sync = 0.0, (float("nan"), float("nan"))
    spectra = None
    has_audio = rec.audio is not None or info.has_audio
    if not has_audio:
        timing = Timing(duration, (), (Segment(SILENCE, 0.0, duration),))
    else:
        audio = load_audio(rec.audio or rec.video)
        name = Path(rec.audio or rec.video).name
        if rec.timing is not None:  # exact timing given: no alignment
            timing = read_timing(rec.timing, audio.duration)
        elif rec.text is None:
            timing = recognize_phones(audio, name)
        else:
            timing = align_audio(audio, rec.text, name)
        if av_sync and rec.timing is None:
            off = estimate_offset(lip_opening(track.points), track.valid, audio, float(info.fps))
            sync = (off.r_zero, off.r_best)
            if off.found:
                timing = corrected_timing(timing, off.seconds, timing.duration)
                offset = off.seconds
        # what the audio lip model hears, on the video's clock as the timing is
        spectra = frame_spectra(delayed(audio, -offset), float(info.fps), n).astype(np.float32)
    return Track(
        utterance=rec.id,
        fps=float(info.fps),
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


def _track_path(work: Path, rec: Recording, av_sync: bool) -> Path:
    """Cache file of a recording's stage-1 result: keyed by its inputs and the code's version."""
    return work / "tracks" / f"{_digest(rec.key(), __version__, av_sync)}.npz"


def _save_track(path: Path, t: Track) -> None:
    from talkinghead.files import atomic_path

    meta = {
        "utterance": t.utterance,
        "fps": t.fps,
        "size": list(t.size),
        "timing": t.timing,
        "has_speech": t.has_speech,
        "av_offset": t.av_offset,
        "av_sync": [None if not np.isfinite(v) else v for v in t.av_sync],
    }
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        spectra = t.spectra if t.spectra is not None else np.zeros((0, 0), np.float32)
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), points=t.points, valid=t.valid, faces=t.faces,
                            spectra=spectra)  # fmt: skip


def _load_track(path: Path) -> Track | None:
    try:
        with np.load(path, allow_pickle=False) as z:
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
    except (OSError, ValueError, KeyError, EOFError):
        return None  # damaged cache: analyse again


# -- stage 3: normalize ---------------------------------------------------------------------------


def normalize_recording(
    rec: Recording, t: Track, mask: Any, settings: BuildSettings
) -> store.UtteranceResult:
    """Pose per frame, normalized mouth images and MediaPipe's lips in the view (runs in a worker)."""
    from talkinghead.vision.aam import lips_from_mediapipe
    from talkinghead.vision.landmarks import FACE_OVAL, LIPS_INNER, LIPS_OUTER, FaceTrack
    from talkinghead.vision.normalize import Normalizer, ViewSpec
    from talkinghead.vision.pose import estimate_poses
    from talkinghead.vision.video import read_frames

    w, h = settings.mouth_size
    normalizer = Normalizer(mask, ViewSpec(width=w, height=h, mouth_width=settings.mouth_width))
    track = FaceTrack(points=t.points, valid=t.valid, faces=t.faces)
    poses = estimate_poses(track, mask, t.size)
    n = len(track)
    mouths = np.zeros((n, h, w, 3), np.uint8)
    alpha = np.zeros((n, h, w), np.uint8)
    lips = np.full((n, 20, 2), np.nan, np.float32)
    valid = poses.valid & t.valid
    for i, frame in enumerate(read_frames(rec.video)):
        if i >= n:
            break
        if not valid[i]:
            continue
        pose = poses[i]
        rgb, visible = normalizer.view(frame, pose, cv2.INTER_CUBIC)
        mouths[i] = rgb
        outer = normalizer.to_view(t.points[i, LIPS_OUTER], pose)
        inner = normalizer.to_view(t.points[i, LIPS_INNER], pose)
        lips[i] = lips_from_mediapipe(outer, inner)
        # this frame's own skin: inside its own face outline, whatever the jaw does
        skin = skin_region((h, w), normalizer.to_view(t.points[i, FACE_OVAL], pose), normalizer.nose_y,
                           polygon_mask(outer, (h, w)) > 0, settings.mouth_width, margin=settings.outline_margin)  # fmt: skip
        alpha[i] = np.clip(skin * visible * 255.0 + 0.5, 0, 255).astype(np.uint8)
    timing = Timing.from_dict(t.timing)
    phones, words = timing.phones_at_frames(t.fps, n), timing.words_at_frames(t.fps, n)
    return store.UtteranceResult(
        utterance=rec.id,
        source=str(rec.video),
        expression=rec.expression,
        kind=rec.kind if t.has_speech else "conversation",
        fps=t.fps,
        time=np.arange(n) / t.fps,
        phone=phones,
        word=words,
        valid=valid,
        pose=poses.vector,
        landmarks=lips,
        mouths=mouths,
        alpha=alpha,
        timing=t.timing,
        av_offset=t.av_offset,
    )


# -- stage 5: fit ---------------------------------------------------------------------------------


def fit_recording(path: Path, aam_path: Path) -> np.ndarray:
    """AAM lip landmarks (N, 20, 2) of every valid frame of a cached utterance (runs in a worker)."""
    from talkinghead.vision.aam import AAM, fit_lips

    result = store.read_utterance(path)
    return fit_lips(AAM.load(aam_path), result.mouths, result.landmarks, result.valid)


# -- the pool -------------------------------------------------------------------------------------


def _worker_init() -> None:
    """One thread per worker for BLAS and OpenCV: the pool already uses every core, and nested
    threads only contend (the AAM fit runs 2.5× slower with multi-threaded BLAS on 2 busy cores)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    import cv2

    cv2.setNumThreads(1)


def _pool(workers: int) -> ProcessPoolExecutor | None:
    """A process pool of ``workers`` (None for in-process work when ``workers`` <= 1)."""
    if workers <= 1:
        return None
    # spawn: MediaPipe and onnxruntime hold threads that do not survive fork
    return ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
    )


def _run(
    pool: ProcessPoolExecutor | None, fn: Callable[..., Any], jobs: list[tuple[Any, ...]]
) -> Iterator[tuple[int, Any]]:
    """(job index, result or the reason it failed) as jobs finish; in-process without a pool.

    A failure of one recording must not end the build: :class:`InputError` (bad input) comes back
    as it is; anything else (a decoder or OpenCV error on a strange file) comes back as an
    InputError naming the error, with its traceback logged for a bug report.
    """

    def reason(exc: BaseException) -> InputError:
        if isinstance(exc, InputError):
            return exc
        log.warning("analysis failed", exc_info=exc)
        return InputError(f"analysis failed ({type(exc).__name__}: {exc})")

    if pool is None:
        for i, args in enumerate(jobs):
            try:
                yield i, fn(*args)
            except Exception as exc:  # one recording's failure is reported, the build goes on
                yield i, reason(exc)
        return
    futures: dict[Future, int] = {pool.submit(fn, *args): i for i, args in enumerate(jobs)}
    from concurrent.futures import BrokenExecutor, as_completed

    for fut in as_completed(futures):
        try:
            yield futures[fut], fut.result()
        except BrokenExecutor:
            raise  # a worker died (killed, out of memory): nothing more can be analysed
        except Exception as exc:  # one recording's failure is reported, the build goes on
            yield futures[fut], reason(exc)


class _Progress:
    """A tqdm bar over utterances with a frame count, or nothing when disabled."""

    def __init__(self, enabled: bool, total: int, desc: str, unit: str = "utt"):
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True, leave=True)
        self.frames = 0

    def update(self, frames: int) -> None:
        self.frames += frames
        if self.bar is not None:
            if self.frames:
                self.bar.set_postfix(frames=self.frames)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# -- the build ------------------------------------------------------------------------------------


def build_speaker(
    inputs: Iterable[str | os.PathLike],
    out: str | os.PathLike,
    *,
    settings: BuildSettings | None = None,
    workers: int = 2,
    resume: bool = False,
    progress: bool = True,
) -> BuildReport:
    """Analyse ``inputs`` (folders, manifests, videos) into the speaker database ``out``."""
    settings = settings or BuildSettings()
    t_start = time.perf_counter()
    recordings = discover(list(inputs))
    out = store.check_target(out)
    work = out.parent / f".{out.name}{WORK_SUFFIX}"
    if work.exists() and not resume:
        shutil.rmtree(work)
    for sub in ("tracks", "utterances", "lips"):
        (work / sub).mkdir(parents=True, exist_ok=True)
    sdict = settings.as_dict()
    skipped: list[Skip] = []
    warnings: list[str] = []
    stage_seconds: dict[str, float] = {}
    missing = [
        r for r in recordings if not r.video.is_file() or (r.audio is not None and not r.audio.is_file())
    ]
    for r in missing:
        gone = r.video if not r.video.is_file() else r.audio
        skipped.append(Skip(r.id, str(r.video), f"{gone}: no such file"))
    recordings = [r for r in recordings if r not in missing]
    by_id = {r.id: r for r in recordings}
    reused = 0

    with _pool(workers) or contextlib.nullcontext() as pool:
        # stage 1: track
        t0 = time.perf_counter()
        tracks: dict[str, Track] = {}
        todo: list[Recording] = []
        for r in recordings:
            cached = _load_track(_track_path(work, r, settings.av_sync)) if resume else None
            if cached is not None:
                tracks[r.id] = cached
            else:
                todo.append(r)
        reused = len(tracks)
        bar = _Progress(progress, len(recordings), "track")
        for t in tracks.values():
            bar.update(len(t.valid))
        for i, res in _run(pool, track_recording, [(r, settings.av_sync) for r in todo]):
            r = todo[i]
            if isinstance(res, Exception):
                skipped.append(Skip(r.id, str(r.video), str(res)))
                bar.update(0)
                continue
            _save_track(_track_path(work, r, settings.av_sync), res)
            tracks[r.id] = res
            bar.update(len(res.valid))
        bar.close()
        stage_seconds["track"] = time.perf_counter() - t0

        # one frame rate: the most common one among recordings with speech
        if not tracks:
            raise InputError(
                f"no usable recordings in {', '.join(map(str, inputs))}: " + _skips_text(skipped)
            )
        rates = Counter(round(t.fps, 3) for t in tracks.values() if t.has_speech) or Counter(
            round(t.fps, 3) for t in tracks.values()
        )
        fps = rates.most_common(1)[0][0]
        for uid in sorted(tracks):
            t = tracks[uid]
            if abs(t.fps - fps) > 1e-3:
                skipped.append(
                    Skip(
                        uid,
                        str(by_id[uid].video),
                        f"recorded at {t.fps:g} fps, the database is {fps:g} fps (mixed frame rates); convert it",
                    )
                )
                del tracks[uid]
            elif (t.faces > 1).any():
                warnings.append(
                    f"{uid}: two faces in {int((t.faces > 1).sum())} frames; the tracked face is used"
                )
            if uid in tracks and t.av_offset:
                r0, r1 = t.av_sync
                warnings.append(
                    f"{uid}: the sound comes {abs(t.av_offset) * 1000:.0f} ms "
                    f"{'after' if t.av_offset > 0 else 'before'} the mouth (lip opening vs loudness "
                    f"r = {r0:.2f} as recorded, {r1:.2f} at the offset); its phone timing was moved onto the video"
                )
            if uid in tracks and not t.valid.all():
                warnings.append(
                    f"{uid}: no face in {int((~t.valid).sum())} of {len(t.valid)} frames (marked invalid)"
                )

        # stage 2: mask
        t0 = time.perf_counter()
        from talkinghead.vision.landmarks import FaceTrack
        from talkinghead.vision.pose import build_mask

        order = sorted(tracks)
        mask = build_mask(
            [FaceTrack(points=tracks[u].points, valid=tracks[u].valid, faces=tracks[u].faces) for u in order]
        )
        mask_digest = _digest(np.asarray(mask.points).round(3).tolist())
        stage_seconds["mask"] = time.perf_counter() - t0

        # stage 3: normalize
        t0 = time.perf_counter()
        norm_settings = {**sdict, "mask": mask_digest}
        utt_paths: dict[str, Path] = {}
        todo3 = []
        for uid in order:
            r = by_id[uid]
            p = store.cache_path(work / "utterances", r.video, {**norm_settings, "key": r.key()})
            if resume and p.is_file():
                utt_paths[uid] = p
            else:
                todo3.append(uid)
        bar = _Progress(progress, len(order), "normalize")
        for uid in utt_paths:
            bar.update(len(tracks[uid].valid))
        jobs = [(by_id[u], tracks[u], mask, settings) for u in todo3]
        for i, res in _run(pool, normalize_recording, jobs):
            uid = todo3[i]
            if isinstance(res, Exception):
                skipped.append(Skip(uid, str(by_id[uid].video), str(res)))
            else:
                utt_paths[uid] = store.save_utterance(
                    work / "utterances", res, {**norm_settings, "key": by_id[uid].key()}
                )
            bar.update(len(tracks[uid].valid))
        bar.close()
        order = [u for u in order if u in utt_paths]
        stage_seconds["normalize"] = time.perf_counter() - t0

        # stage 4: AAM training set and refinement
        t0 = time.perf_counter()
        aam_path, refinement_info = _train_aam(order, utt_paths, settings, work, mask_digest)
        stage_seconds["aam"] = time.perf_counter() - t0

        # stage 5: fit every mouth
        t0 = time.perf_counter()
        aam_digest = _digest(mask_digest, sdict, Path(aam_path).stat().st_size)
        lips: dict[str, np.ndarray] = {}
        todo5 = []
        for uid in order:
            p = work / "lips" / f"{utt_paths[uid].stem}-{aam_digest}.npy"
            if resume and p.is_file():
                lips[uid] = np.load(p)
            else:
                todo5.append(uid)
        bar = _Progress(progress, len(order), "fit")
        for uid in lips:
            bar.update(len(lips[uid]))
        for i, res in _run(pool, fit_recording, [(utt_paths[u], aam_path) for u in todo5]):
            uid = todo5[i]
            if isinstance(res, Exception):
                skipped.append(Skip(uid, str(by_id[uid].video), f"AAM fit failed: {res}"))
            else:
                np.save(work / "lips" / f"{utt_paths[uid].stem}-{aam_digest}.npy", res)
                lips[uid] = res
            bar.update(len(res) if not isinstance(res, Exception) else 0)
        bar.close()
        order = [u for u in order if u in lips]
        stage_seconds["fit"] = time.perf_counter() - t0

    # stage 6: store
    t0 = time.perf_counter()
    spectra = {u: tracks[u].spectra for u in order if tracks[u].spectra is not None}
    frames = _write(
        out,
        order,
        utt_paths,
        lips,
        mask,
        aam_path,
        settings,
        fps,
        refinement_info,
        progress,
        spectra,
        warnings,
    )
    stage_seconds["store"] = time.perf_counter() - t0
    shutil.rmtree(work, ignore_errors=True)
    return BuildReport(
        path=out,
        utterances=len(order),
        frames=frames,
        skipped=tuple(skipped),
        warnings=tuple(warnings),
        seconds=time.perf_counter() - t_start,
        stage_seconds={k: round(v, 2) for k, v in stage_seconds.items()},
        reused=reused,
    )


def _skips_text(skipped: list[Skip]) -> str:
    return "; ".join(f"{s.utterance}: {s.reason}" for s in skipped[:5]) or "nothing found"


def _train_aam(
    order: list[str], utt_paths: dict[str, Path], settings: BuildSettings, work: Path, mask_digest: str
) -> tuple[Path, dict[str, Any]]:
    """Choose the training mouths from an even sample of all valid frames and refine the AAM."""
    from talkinghead.vision.aam import refine, select_training_images, selection_features

    aam_path = work / f"aam-{_digest(mask_digest, settings.as_dict(), order)}.npz"
    info_path = aam_path.with_suffix(".json")
    if aam_path.is_file() and info_path.is_file():
        return aam_path, json.loads(info_path.read_text())
    counts = []
    for uid in order:
        with np.load(utt_paths[uid], allow_pickle=False) as z:
            v = z["valid"] & np.isfinite(z["landmarks"]).all(axis=(1, 2))
            counts.append(np.flatnonzero(v))
    total = sum(len(c) for c in counts)
    if total < 3:
        raise InputError("too few frames with a face to train the lip model (AAM); check the recordings")
    step = max(1, total // settings.aam_candidates)
    images, shapes = [], []
    k = 0
    for uid, idx in zip(order, counts, strict=True):
        take = [i for j, i in enumerate(idx) if (k + j) % step == 0]
        k += len(idx)
        if take:
            with np.load(utt_paths[uid], allow_pickle=False) as z:
                images.append(z["mouths"][take])
                shapes.append(z["landmarks"][take])
    images_a = np.concatenate(images)
    shapes_a = np.concatenate(shapes)
    chosen = select_training_images(selection_features(images_a, shapes_a), k=settings.aam_training)
    ref = refine(images_a[chosen], shapes_a[chosen], max_iter=settings.aam_max_iter)
    ref.model.save(aam_path)
    info = {
        "training_images": len(chosen),
        "iterations": len(ref.corrections),
        "converged": bool(ref.converged),
        "corrections": np.asarray(ref.corrections).round(4).tolist(),
    }
    info_path.write_text(json.dumps(info))
    return aam_path, info


def lip_layout():
    """The AAM's 20-point scheme (vision.aam) as chains for the feature functions: outer contour
    0 (left corner) → 1–5 (lower) → 6 (right corner) → 7–11 (upper); inner 12 → 13–15 → 16 → 17–19."""
    from talkinghead.vision.features import LipLayout

    return LipLayout(
        outer_upper=np.array([0, 11, 10, 9, 8, 7, 6]),
        outer_lower=np.array([0, 1, 2, 3, 4, 5, 6]),
        inner_upper=np.array([12, 19, 18, 17, 16]),
        inner_lower=np.array([12, 13, 14, 15, 16]),
        corners=np.array([0, 6]),
    )


PCA_BOX_MARGIN = 6
"""View pixels around the lips' bounding box that the mouth PCA sees (cheek and chin stay out)."""


def lip_box(
    landmarks: np.ndarray, size: tuple[int, int], margin: int = PCA_BOX_MARGIN, even: int = 2
) -> tuple[int, int, int, int]:
    """Bounding box ``(x0, y0, x1, y1)`` of all lip landmarks ``(N, 20, 2)`` plus ``margin``,
    inside the ``size = (w, h)`` image, sides divisible by ``even`` (the PCA's downsampling)."""
    w, h = size
    if len(landmarks) == 0:
        return 0, 0, w, h
    pts = landmarks.reshape(-1, 2)
    x0, y0 = np.floor(np.percentile(pts, 0.5, axis=0)).astype(int) - margin
    x1, y1 = np.ceil(np.percentile(pts, 99.5, axis=0)).astype(int) + margin
    x0, y0 = max(0, int(x0)), max(0, int(y0))
    x1, y1 = min(w, int(x1)), min(h, int(y1))
    x1 -= (x1 - x0) % even
    y1 -= (y1 - y0) % even
    return x0, y0, x1, y1


def _lips_found(order: list[str], lips: dict[str, np.ndarray]) -> np.ndarray:
    """Rows whose AAM lips were found (finite before NaNs were zeroed), in database order."""
    return np.concatenate([np.isfinite(lips[u]).all(axis=(1, 2)) for u in order])


def fit_audio_lip_model(
    order: list[str],
    phones: list[np.ndarray],
    spectra: dict[str, np.ndarray],
    heights: np.ndarray,
    valid: np.ndarray,
    fps: float,
    progress: Callable[[], None] | None = None,
) -> dict[str, dict[str, np.ndarray]] | list[str]:
    """The audio lip models (:mod:`talkinghead.speech.lipmodel`) of a database whose rows are the
    utterances ``order`` (``phones[i]`` the phone of each of its frames, in order), fitted on the
    utterances with sound (``spectra[u]``: :attr:`Track.spectra`, heard on the video's clock) to
    ``heights`` ``(N, 2)``, the measured outer and inner lip height of every row: the model that
    hears sound and visemes (``store.LIP_MODEL``) and the one that hears the sound alone
    (``store.LIP_SOUND_MODEL``). Returns each one's arrays plus ``held_out`` ``(N, 2)``, every row
    predicted without its fold (NaN for utterances without speech) and ``held_out_r``, the
    correlation of the held-out outer heights with the measured ones on the rows it learnt from; or
    the warnings saying why there is none. ``progress()`` is called after each network is trained
    (:data:`~talkinghead.speech.lipmodel.FOLDS` per model)."""
    from talkinghead.speech.lipmodel import MIN_HELD_OUT_R, fit_lip_model, frame_inputs, held_out_correlations

    lengths = [len(p) for p in phones]
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(int)
    spoken = [i for i, uid in enumerate(order) if uid in spectra]
    inputs = [spectra[order[i]] for i in spoken]
    targets = [heights[starts[i] : starts[i + 1]] for i in spoken]
    masks = [valid[starts[i] : starts[i + 1]] for i in spoken]
    if not inputs:
        return ["no audio lip model: no recording with speech"]
    with_phones = [frame_inputs(x, [str(p) for p in phones[i]]) for x, i in zip(inputs, spoken, strict=True)]
    out: dict[str, dict[str, np.ndarray]] = {}
    warnings: list[str] = []
    for name, uses_phones, data in (
        (store.LIP_MODEL, True, with_phones),
        (store.LIP_SOUND_MODEL, False, inputs),
    ):
        what = "audio lip model" if uses_phones else "sound-only lip model (for speech without a transcript)"
        try:
            model, held_out = fit_lip_model(
                data, targets, masks, fps, uses_phones=uses_phones, progress=progress
            )
        except InputError as exc:
            warnings.append(f"no {what}: {exc}; selection driven by recorded speech will use the phones only")
            break
        rows_out = np.full((int(starts[-1]), heights.shape[1]), np.nan, np.float32)
        for k, i in enumerate(spoken):
            rows_out[starts[i] : starts[i + 1]] = held_out[k]
        r = float(held_out_correlations(held_out, targets, masks)[0])  # outer height
        if not r >= MIN_HELD_OUT_R:
            warnings.append(
                f"no {what}: its held-out predictions correlate with the measured lip heights by "
                f"r = {r:.3f} only (< {MIN_HELD_OUT_R}); selection driven by recorded speech will use the phones only"
            )
            continue
        out[name] = {**model.to_arrays(), "held_out": rows_out, "held_out_r": np.array(r)}
    return out or warnings


def _write(
    out: Path,
    order: list[str],
    utt_paths: dict[str, Path],
    lips: dict[str, np.ndarray],
    mask: Any,
    aam_path: Path,
    settings: BuildSettings,
    fps: float,
    refinement_info: dict[str, Any],
    progress: bool,
    spectra: dict[str, np.ndarray],
    warnings: list[str],
) -> int:
    """Stage 6: features over the whole database and the audio lip model, written atomically."""
    from dataclasses import replace

    from talkinghead.speech.lipmodel import FOLDS, lip_heights
    from talkinghead.vision.features import fit_mouth_pca, lip_geometry, teeth_tongue

    analysis = {"talkinghead_version": __version__, "settings": settings.as_dict(), "aam": refinement_info}
    layout = lip_layout()
    with store.SpeakerWriter(out, fps=fps, mouth_size=settings.mouth_size, analysis=analysis) as writer:
        bar = _Progress(progress, len(order), "store")
        all_lips, init_lips, all_phones, all_valid = [], [], [], []
        spans: dict[str, slice] = {}
        for uid in order:
            res = store.read_utterance(utt_paths[uid])
            init_lips.append(res.landmarks)
            all_phones.append(res.phone)
            expr = frame_expressions(res.expression, res.timing_value(), len(res), res.fps)
            lm = lips[uid]
            valid = res.valid & np.isfinite(lm).all(axis=(1, 2))
            lm = np.nan_to_num(lm)
            spans[uid] = writer.add_utterance(replace(res, valid=valid, landmarks=lm), expressions=expr)
            all_valid.append(valid)
            all_lips.append(lm)
            bar.update(len(res))
        bar.close()
        landmarks = np.concatenate(all_lips)
        box = lip_box(landmarks[_lips_found(order, lips)], settings.mouth_size)
        pca = fit_mouth_pca(writer.images, writer.alpha, n_components=settings.pca_components, box=box)
        coeffs = pca.transform(writer.images, writer.alpha)
        geometry = lip_geometry(landmarks, layout)
        visibility = teeth_tongue(
            writer.images, landmarks, layout, alphas=writer.alpha, inner_height=geometry.inner_height
        )
        writer.set_pca(pca)
        writer.set_features(pca=coeffs, geometry=geometry, visibility=visibility, landmarks=landmarks)
        writer.add_model("shading", _shading(writer, spans, np.concatenate(all_valid), landmarks, mask, settings))
        bar = _Progress(progress and bool(spectra), 2 * FOLDS, "lip models", unit="net")
        lip_model = fit_audio_lip_model(
            order,
            all_phones,
            spectra,
            lip_heights(geometry),
            np.concatenate(all_valid),
            fps,
            progress=lambda: bar.update(0),
        )
        bar.close()
        if isinstance(lip_model, list):
            warnings.extend(lip_model)
        else:
            for name, arrays in lip_model.items():
                writer.add_model(name, arrays)
        with np.load(aam_path, allow_pickle=False) as z:
            writer.add_model("aam", {k: z[k] for k in z.files})
        # MediaPipe's lips in the view: the "manual" landmarks of the AAM study (sec. 2.3.1)
        writer.add_model("lips_mediapipe", {"landmarks": np.concatenate(init_lips).astype(np.float32)})
        writer.add_model(
            "mask3d",
            {
                "points": np.asarray(mask.points),
                "rigid": np.asarray(mask.rigid),
                "frames": np.asarray(mask.frames),
                "mouth_width": np.asarray(mask.mouth_width),
            },
        )
        writer.commit()
        return len(landmarks)


SHADING_SAMPLES = 8
"""Frames per utterance (evenly spread) whose shading layout is averaged into the utterance's."""


def _shading(
    writer: store.SpeakerWriter,
    rows: dict[str, slice],
    valid: np.ndarray,
    landmarks: np.ndarray,
    mask: Any,
    settings: BuildSettings,
) -> dict[str, np.ndarray]:
    """The ``shading`` model: every utterance's mean shading layout (vision.region.shading_layout)
    over the skin of the renderer's pasting region, from a few of its frames: tells which recordings
    share a lighting (synthesis.composite.lighting_costs)."""
    from talkinghead.vision.normalize import Normalizer, ViewSpec

    w, h = settings.mouth_size
    normalizer = Normalizer(mask, ViewSpec(width=w, height=h, mouth_width=settings.mouth_width))
    zone = lip_zone(landmarks[valid], (h, w))
    skin = paste_region(normalizer, zone) * ~zone
    shared = getattr(writer.alpha, "ndim", 0) == 2
    layouts = np.full((len(rows), SHADING_GRID[0] * SHADING_GRID[1] * 3), np.nan, np.float32)
    for k, span in enumerate(rows.values()):
        seen = np.arange(span.start, span.stop)[valid[span]]
        if len(seen) == 0:
            continue
        pick = seen[np.linspace(0, len(seen) - 1, min(SHADING_SAMPLES, len(seen))).round().astype(int)]
        images = np.asarray(writer.images.oindex[pick])
        alphas = np.broadcast_to(writer.alpha, images.shape[:3]) if shared else np.asarray(writer.alpha.oindex[pick])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a cell no sampled frame shows: NaN
            layouts[k] = np.nanmean(shading_layout(images, alphas, skin), axis=0)
    return {"utterances": np.array(list(rows)), "layout": layouts}


# -- analysing a recording with an existing speaker's models -------------------------------------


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


def analyse_recording(rec: Recording, speaker: store.Speaker) -> Analysed:
    """Run ``rec`` through the same analysis as the build, with ``speaker``'s mask, AAM, PCA and
    audio lip model (and its audio–video offset correction on or off as the build had it)."""
    from talkinghead.vision.aam import AAM, fit_lips
    from talkinghead.vision.features import lip_geometry

    t = track_recording(rec, av_sync=bool(speaker.analysis_settings.get("av_sync", True)))
    if abs(t.fps - speaker.fps) > 1e-3:
        raise InputError(
            f"{rec.video}: recorded at {t.fps:g} fps, the speaker database is {speaker.fps:g} fps"
        )
    w, h = speaker.mouth_size
    settings = BuildSettings(mouth_size=(w, h), mouth_width=speaker.view_mouth_width)
    res = normalize_recording(rec, t, speaker.mask(), settings)
    model = AAM.load(speaker.path / store.MODELS / "aam.npz")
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


def predicted_lip_heights(rec: Recording, t: Track, speaker: store.Speaker) -> np.ndarray | None:
    """``(N, 2)`` the outer and inner lip height of every video frame of ``rec`` predicted from its
    sound (the track's spectra, on the video's clock, at the database's frame rate as
    :func:`analyse_recording` checks) and phones by ``speaker``'s audio lip model (from the sound
    alone when its phones were recognised), or None when there is no model or no sound."""
    from talkinghead.speech.lipmodel import frame_inputs

    model = speaker.lip_model(recognised=recognised(rec))
    if model is None or t.spectra is None:
        return None
    phones = Timing.from_dict(t.timing).phones_at_frames(t.fps, len(t.valid)) if model.uses_phones else None
    return model.predict_inputs(frame_inputs(t.spectra, phones))
