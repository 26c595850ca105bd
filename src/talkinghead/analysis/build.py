"""The analysis pipeline: recordings → speaker database (thesis sec. 2.2.1, 2.3.1, 3.1, 4.1).

Stages (DESIGN.md "Data flow"); the per-utterance ones run in a process pool
(:mod:`talkinghead.analysis.stages`), and every stage's result is cached in a work folder beside the
output, so an interrupted build resumes (``resume=True``) without analysing a finished utterance again:

0. **plan** (once, :mod:`.footage`): the database's frame rate, which every stage reads every
   recording at (converting the others), and long recordings cut at their pauses into utterances,
   each a span of its file.
1. **track** (per utterance, :mod:`.track`): decode the video, MediaPipe face landmarks per frame, and
   the timing of the speech (forced alignment of the transcript, or phone recognition without one).
2. **mask** (once): the speaker's 3D mask from the landmarks of all utterances.
3. **normalize** (per utterance, :mod:`.normalize`): head pose per frame, the normalized mouth image
   with its alpha, and MediaPipe's lips mapped into the view.
4. **aam** (once, :mod:`.lips`): ~40 diverse training mouths chosen automatically, the iterative
   refinement of sec. 2.3.1.
5. **fit** (per utterance, :mod:`.lips`): the AAM fitted to every mouth image → sub-pixel lip landmarks.
6. **store** (once, :mod:`.write`): PCA, geometry, teeth/tongue, every frame's expression and smile
   intensity (:mod:`.expressions`), the phone distance matrix M (Eq. 2.2), the audio lip models,
   written atomically.

A recording that cannot be used is skipped with its reason, and the build goes on; the report
lists every skip. The work folder is removed once the database is committed.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import numpy as np

from talkinghead.analysis.cache import cache_path, check_utterance, reuse, save_utterance
from talkinghead.analysis.footage import plan_utterances
from talkinghead.analysis.lips import fit_recording, train_aam
from talkinghead.analysis.normalize import normalize_recording
from talkinghead.analysis.patterns import read_motion_tags
from talkinghead.analysis.recordings import Recording, discover
from talkinghead.analysis.settings import BuildReport, BuildSettings, Skip, check_expression_mode, digest
from talkinghead.analysis.stages import Stage, StageRun, worker_pool
from talkinghead.analysis.track import Track, load_track, save_track, track_path, track_recording
from talkinghead.analysis.write import write_database
from talkinghead.database.lock import build_lock
from talkinghead.database.writer import check_target
from talkinghead.errors import InputError
from talkinghead.files import atomic_path, disk_errors, hidden_name
from talkinghead.npz import read_npy
from talkinghead.speech.lipprior import PACKAGE_PRIOR, load_lip_prior
from talkinghead.vision.landmarks import FaceTrack
from talkinghead.vision.mask import FaceMask, build_mask

WORK_SUFFIX = ".work"
"""The work folder of a build is ``.NAME.work`` beside its output ``NAME``."""


def build_speaker(
    inputs: Iterable[str | os.PathLike],
    out: str | os.PathLike,
    *,
    settings: BuildSettings | None = None,
    workers: int = 2,
    resume: bool = False,
    progress: bool = True,
    lip_prior: str | os.PathLike | None = PACKAGE_PRIOR,
    expressions: str = "auto",
) -> BuildReport:
    """Analyse ``inputs`` (folders, manifests, videos) into the speaker database ``out``.

    ``expressions``: what every frame's expression label is
    (:data:`~talkinghead.analysis.settings.EXPRESSION_MODES`; by default the manifests' labels, and
    the smile detector's for recordings without one).

    ``lip_prior``: the speaker-independent lip model the audio lip models may adapt
    (:mod:`talkinghead.speech.lipprior`): ``"package"`` the one shipped with the package, a path
    another one (``benchmarks/lip_prior.py --write``), None none.

    One build at a time writes ``out`` (:func:`~talkinghead.database.lock.build_lock`: another one
    is refused), and what killed builds left beside it is removed first."""
    t_start = time.perf_counter()
    check_expression_mode(expressions)
    target = check_target(out)
    with build_lock(target):
        return _build(list(inputs), target, settings or BuildSettings(), workers, resume, progress, lip_prior,
                      t_start, expressions)  # fmt: skip


def _build(
    inputs: list[str | os.PathLike],
    out: Path,
    settings: BuildSettings,
    workers: int,
    resume: bool,
    progress: bool,
    lip_prior: str | os.PathLike | None,
    t_start: float,
    expressions: str,
) -> BuildReport:
    """:func:`build_speaker` holding the build lock of ``out``."""
    prior = None if lip_prior is None else load_lip_prior(lip_prior)
    recordings = discover(inputs)
    skipped: list[Skip] = []
    warnings: list[str] = []
    seconds: dict[str, float] = {}
    plan = plan_utterances(_existing(recordings, skipped))
    skipped += plan.skipped
    warnings += plan.notes
    by_id = {r.id: r for r in plan.utterances}
    # read before any work: a sidecar's mistake stops the build at once
    motion = {u: t for u, r in by_id.items() if (t := read_motion_tags(r.video, r.start, r.end)) is not None}
    work = _work_folder(out, resume)
    with worker_pool(workers) as pool:
        run = StageRun(pool, resume, progress, skipped, source=lambda uid: str(by_id[uid].video))
        with _timed(seconds, "track"):
            tracks, reused = run(_track_stage(work, by_id, settings, plan.fps, warnings.append), list(by_id))
        try:
            fps = _tracked_rate(tracks, skipped, inputs)
        except InputError:
            _drop_unused(work)
            raise
        warnings += _track_warnings(tracks)
        with _timed(seconds, "mask"):
            order = sorted(tracks)
            mask = build_mask(
                [
                    FaceTrack(points=tracks[u].points, valid=tracks[u].valid, faces=tracks[u].faces)
                    for u in order
                ]
            )
            mask_key = digest(np.asarray(mask.points).round(3).tolist())
        with _timed(seconds, "normalize"):
            paths = run(
                _normalize_stage(work, by_id, tracks, mask, mask_key, settings, warnings.append), order
            )[0]
            order = [u for u in order if u in paths]
        with _timed(seconds, "aam"):
            aam = train_aam(order, paths, settings, work, mask_key, warnings.append)
        with _timed(seconds, "fit"):
            lips = run(_fit_stage(work, paths, aam[0], mask_key, settings, warnings.append), order)[0]
            order = [u for u in order if u in lips]
    with _timed(seconds, "store"):
        spectra = {u: tracks[u].spectra for u in order if tracks[u].spectra is not None}
        frames = write_database(
            out, order, paths, lips, mask, aam, settings, fps, spectra, prior, progress, warnings,
            motion_tags=motion, expressions=expressions,
        )
    shutil.rmtree(work, ignore_errors=True)
    return BuildReport(
        path=out,
        utterances=len(order),
        frames=frames,
        skipped=tuple(skipped),
        warnings=tuple(warnings),
        seconds=time.perf_counter() - t_start,
        stage_seconds={k: round(v, 2) for k, v in seconds.items()},
        reused=reused,
    )


@contextlib.contextmanager
def _timed(seconds: dict[str, float], stage: str) -> Iterator[None]:
    t0 = time.perf_counter()
    yield
    seconds[stage] = time.perf_counter() - t0


def _drop_unused(work: Path) -> None:
    """Remove the work folder when it holds no finished result a ``--resume`` could reuse: a build
    of nothing but unusable recordings leaves nothing behind."""
    if not any(p.is_file() for p in work.rglob("*")):
        shutil.rmtree(work, ignore_errors=True)


def _work_folder(out: Path, resume: bool) -> Path:
    """The build's work folder beside ``out``: emptied unless resuming, with its stage folders."""
    work = out.parent / hidden_name(out.name, WORK_SUFFIX)
    if work.exists() and not resume:
        shutil.rmtree(work)
    with disk_errors(work):
        for sub in ("tracks", "utterances", "lips"):
            (work / sub).mkdir(parents=True, exist_ok=True)
    return work


def _existing(recordings: list[Recording], skipped: list[Skip]) -> list[Recording]:
    """The recordings whose files are there; the others are skipped with the missing file's name."""
    out = []
    for r in recordings:
        gone = (
            r.video
            if not r.video.is_file()
            else r.audio
            if r.audio is not None and not r.audio.is_file()
            else None
        )
        if gone is None:
            out.append(r)
        else:
            skipped.append(Skip(r.id, str(r.video), f"{gone}: no such file"))
    return out


def _track_stage(
    work: Path, by_id: dict[str, Recording], settings: BuildSettings, fps: float, warn: Callable[[str], None]
) -> Stage:
    def path(uid: str) -> Path:
        return track_path(work, by_id[uid], settings.av_sync, fps)

    def save(uid: str, t: Track) -> Track:
        save_track(path(uid), t)
        return t

    return Stage(
        name="track",
        work=track_recording,
        job=lambda uid: (by_id[uid], settings.av_sync, fps),
        load=lambda uid: reuse(path(uid), load_track, warn),
        save=save,
        frames=lambda uid, t: len(t.valid),
    )


def _tracked_rate(tracks: dict[str, Track], skipped: list[Skip], inputs: list) -> float:
    """The database's frame rate, which every track was read at (:mod:`.footage`); an error naming
    the inputs and the first skips when no recording could be tracked."""
    if not tracks:
        raise InputError(f"no usable recordings in {', '.join(map(str, inputs))}: " + _skips_text(skipped))
    rates = {round(t.fps, 6) for t in tracks.values()}
    if len(rates) != 1:
        raise RuntimeError(f"tracks read at several frame rates {sorted(rates)}")
    return next(iter(tracks.values())).fps


def _track_warnings(tracks: dict[str, Track]) -> list[str]:
    """What the report says of the tracked recordings: two faces, a corrected offset, frames without a face."""
    out = []
    for uid in sorted(tracks):
        t = tracks[uid]
        if (t.faces > 1).any():
            out.append(f"{uid}: two faces in {int((t.faces > 1).sum())} frames; the tracked face is used")
        if t.av_offset:
            r0, r1 = t.av_sync
            out.append(
                f"{uid}: the sound comes {abs(t.av_offset) * 1000:.0f} ms "
                f"{'after' if t.av_offset > 0 else 'before'} the mouth (lip opening vs loudness "
                f"r = {r0:.2f} as recorded, {r1:.2f} at the offset); its phone timing was moved onto the video"
            )
        if not t.valid.all():
            out.append(f"{uid}: no face in {int((~t.valid).sum())} of {len(t.valid)} frames (marked invalid)")
    return out


def _normalize_stage(
    work: Path,
    by_id: dict[str, Recording],
    tracks: dict[str, Track],
    mask: FaceMask,
    mask_key: str,
    settings: BuildSettings,
    warn: Callable[[str], None],
) -> Stage:
    folder = work / "utterances"

    def key(uid: str) -> dict:
        return {**settings.as_dict(), "mask": mask_key, "key": by_id[uid].key()}

    return Stage(
        name="normalize",
        work=normalize_recording,
        job=lambda uid: (by_id[uid], tracks[uid], mask, settings),
        load=lambda uid: reuse(cache_path(folder, by_id[uid].video, key(uid)), check_utterance, warn),
        save=lambda uid, res: save_utterance(folder, res, key(uid)),
        frames=lambda uid, p: len(tracks[uid].valid),
    )


def _fit_stage(
    work: Path,
    paths: dict[str, Path],
    aam_path: Path,
    mask_key: str,
    settings: BuildSettings,
    warn: Callable[[str], None],
) -> Stage:
    aam_key = digest(mask_key, settings.as_dict(), Path(aam_path).stat().st_size)

    def path(uid: str) -> Path:
        return work / "lips" / f"{paths[uid].stem}-{aam_key}.npy"

    def save(uid: str, lips: np.ndarray) -> np.ndarray:
        with atomic_path(path(uid)) as tmp:  # an interrupted save must not be found by --resume
            np.save(tmp, lips)
        return lips

    return Stage(
        name="fit",
        work=fit_recording,
        job=lambda uid: (paths[uid], aam_path),
        load=lambda uid: reuse(path(uid), read_npy, warn),
        save=save,
        frames=lambda uid, lips: len(lips),
        failure="AAM fit failed: ",
    )


def _skips_text(skipped: list[Skip]) -> str:
    return "; ".join(f"{s.utterance}: {s.reason}" for s in skipped[:5]) or "nothing found"
