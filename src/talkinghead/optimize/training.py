"""The training (and test) sentences of the optimisation: real recordings left out of the database.

Thesis sec. 2.3.2: "the training set includes several recorded original sentences (as ground truth)
which are not included in the database". Each recording is analysed once, up front, with the
database's own models (:func:`talkinghead.analysis.recording.analyse_recording`, as
:mod:`talkinghead.evaluate.compare` does): its phone per video frame (from its own audio and
alignment) drives the selection, its measured trajectories are the ground truth of Eq. 2.16.
Recordings that are part of the database are refused (:func:`compare.check_left_out`): they would
leak. Analyses are cached per recording in a folder (the optimiser's work folder), so a resumed run
does not analyse again.

A handful of left-out sentences gives a noisy estimate of how well a set of weights does (the thesis
used 30). :func:`database_sentences` adds sentences of the database itself, each *held out by
leave-one-utterance-out*: its own utterance is removed from the candidates when it is selected for
(:attr:`LeftOut.exclude`), so it is scored exactly like a recording left out of the database, with
the trajectories the build measured as ground truth.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from talkinghead import __version__
from talkinghead.analysis.cache import cache_path
from talkinghead.analysis.recording import analyse_recording
from talkinghead.analysis.recordings import Recording, discover
from talkinghead.analysis.stages import stopping
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.evaluate.compare import check_left_out, real_trajectory
from talkinghead.evaluate.trajectories import Trajectories
from talkinghead.files import atomic_path
from talkinghead.npz import write_npz

log = logging.getLogger(__name__)

CACHE_VERSION = 2


@dataclass(frozen=True, eq=False)
class LeftOut:
    """One analysed recording: ``phones`` the SAPI phone of each video frame (its own alignment),
    ``real`` its measured trajectories (lip heights, PCA coefficients in the database's space);
    ``exclude`` names the database utterance to leave out when selecting for it (a database sentence
    held out, :func:`database_sentences`), None for a recording outside the database;
    ``heard_lips`` ``(n, 2)`` the outer and inner lip height of each frame predicted from its sound
    and phones by the database's audio lip model (None without one: the selection then sees the
    phones only; from the sound alone when ``phones_recognised``: no transcript)."""

    name: str
    fps: float
    phones: tuple[str, ...]
    real: Trajectories
    exclude: str | None = None
    heard_lips: np.ndarray | None = None
    phones_recognised: bool = False

    def __len__(self) -> int:
        return len(self.phones)


def speaker_identity(speaker: Speaker) -> str:
    """A short stable identity of a database (path, creation time, frame count) for cache keys."""
    text = f"{os.path.realpath(speaker.path)}|{speaker.meta.created}|{speaker.meta.frames}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _cache_file(folder: Path, rec: Recording, identity: str) -> Path:
    settings = {"left_out": CACHE_VERSION, "version": __version__, "speaker": identity, "key": rec.key()}
    return cache_path(folder, rec.video, settings)


def _save(path: Path, item: LeftOut) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    r = item.real
    assert r.valid is not None
    arrays = {
        "meta": np.array(json.dumps({"name": item.name, "fps": item.fps, "recognised": item.phones_recognised})),
        "phones": np.array(item.phones, dtype=str),
        "inner": r.inner_height,
        "outer": r.outer_height,
        "pca": r.pca if r.pca is not None else np.zeros((len(item), 0)),
        "valid": r.valid,
        "heard_lips": item.heard_lips if item.heard_lips is not None else np.zeros((0, 2)),
    }
    with atomic_path(path) as tmp:
        write_npz(tmp, arrays)


def _load(path: Path) -> LeftOut | None:
    """A cached analysis, or None when missing or damaged (then it is analysed again)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            pca = z["pca"]
            real = Trajectories(z["inner"], z["outer"], pca if pca.shape[1] else None, z["valid"])
            phones = tuple(str(p) for p in z["phones"])
            heard = z["heard_lips"] if len(z["heard_lips"]) == len(phones) else None
            return LeftOut(str(meta["name"]), float(meta["fps"]), phones, real, heard_lips=heard,
                           phones_recognised=bool(meta["recognised"]))  # fmt: skip
    except (OSError, ValueError, KeyError, InputError) as exc:
        log.warning("%s: damaged analysis cache (%s); analysing again", path, exc)
        return None


def analyse_left_out(rec: Recording, speaker: Speaker) -> LeftOut:
    """Analyse one recording with the database's models (raises :class:`InputError` when it cannot)."""

    a = analyse_recording(rec, speaker)
    n = len(a.valid)
    phones = a.timing.phones_at_frames(a.fps, n)
    return LeftOut(
        rec.id,
        float(a.fps),
        tuple(str(p) for p in phones),
        real_trajectory(a),
        heard_lips=a.heard_lips,
        phones_recognised=a.phones_recognised,
    )


_WORKER_SPEAKER: Speaker | None = None


def _init_worker(path: str) -> None:
    global _WORKER_SPEAKER

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles an interrupt
    _WORKER_SPEAKER = open_speaker(path)


def _analyse_in_worker(rec: Recording) -> LeftOut | str:
    assert _WORKER_SPEAKER is not None
    try:
        return analyse_left_out(rec, _WORKER_SPEAKER)
    except InputError as exc:
        return str(exc)


def load_left_out(
    speaker: Speaker,
    inputs: Sequence[str | os.PathLike],
    *,
    cache: Path | None = None,
    workers: int = 1,
    what: str = "training",
    progress: Callable[[str], None] | None = None,
) -> tuple[list[LeftOut], list[str]]:
    """Analyse the recordings named by ``inputs`` (folders, manifests, videos) for the optimiser.

    Returns the analysed recordings (in the order given) and the skipped ones with their reasons.
    Refuses an empty set, recordings that are part of the database and a set of which none could be
    analysed (:class:`InputError`).
    """
    if not inputs:
        raise InputError(f"no {what} recordings given: name recordings left out of the speaker database")
    recordings = discover(list(inputs))
    if not recordings:
        raise InputError(f"the {what} set is empty: {', '.join(map(str, inputs))} hold no videos")
    check_left_out(speaker, recordings)
    identity = speaker_identity(speaker)
    results: dict[str, LeftOut | str] = {}
    todo: list[Recording] = []
    for rec in recordings:
        cached = _load(_cache_file(cache, rec, identity)) if cache is not None else None
        if cached is not None:
            results[rec.id] = cached
        else:
            todo.append(rec)

    def done(rec: Recording, item: LeftOut | str) -> None:
        results[rec.id] = item
        if progress:
            progress(rec.id)
        if cache is not None and isinstance(item, LeftOut):
            _save(_cache_file(cache, rec, identity), item)

    if workers > 1 and len(todo) > 1:
        pool = ProcessPoolExecutor(
            max_workers=min(workers, len(todo)), initializer=_init_worker, initargs=(str(speaker.path),)
        )
        with stopping(pool):
            for rec, item in zip(todo, pool.map(_analyse_in_worker, todo), strict=True):
                done(rec, item)
    else:
        for rec in todo:
            try:
                item: LeftOut | str = analyse_left_out(rec, speaker)
            except InputError as exc:
                item = str(exc)
            done(rec, item)
    analysed = [r for r in (results[rec.id] for rec in recordings) if isinstance(r, LeftOut)]
    skipped = [f"{rec.id}: {results[rec.id]}" for rec in recordings if isinstance(results[rec.id], str)]
    if not analysed:
        raise InputError(f"none of the {what} recordings could be analysed: " + "; ".join(skipped[:5]))
    return analysed, skipped


def database_sentences(speaker: Speaker, count: int | None = None) -> list[LeftOut]:
    """``count`` speech utterances of the database (evenly spaced in name order; None: all), each to
    be selected for with its own utterance left out: their phone tracks from the build's alignment,
    their trajectories (lip heights, PCA) as the build measured them, their lip heights predicted from
    the sound by the audio lip model fitted without them (:meth:`Speaker.held_out_lip_heights`)."""
    if count is not None and count <= 0:
        return []
    f = speaker.frames
    names = [u for u in sorted(set(f.utterance[f.kind == "speech"].tolist()))
             if np.any(f.phone[f.utterance == u] != "sil")]  # fmt: skip
    if not names:
        raise InputError(f"{speaker.path}: the database has no speech utterances to hold out")
    picks = [
        names[i]
        for i in np.unique(
            np.linspace(0, len(names) - 1, len(names) if count is None else min(count, len(names)))
            .round()
            .astype(int)
        )
    ]
    heard = speaker.held_out_lip_heights()
    out = []
    for name in picks:
        rows = np.flatnonzero(f.utterance == name)
        rows = rows[np.argsort(f.frame[rows], kind="stable")]
        real = Trajectories(f.inner_height[rows], f.outer_height[rows], f.pca[rows], f.valid[rows])
        audio = None if heard is None or not np.isfinite(heard[rows]).all() else heard[rows]
        phones = tuple(str(p) for p in f.phone[rows])
        out.append(LeftOut(f"db:{name}", float(speaker.fps), phones, real, name, audio))
    return out
