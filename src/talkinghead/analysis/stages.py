"""Running one stage of the build over many utterances: the cache, the worker pool, the progress bar.

Every per-utterance stage of :func:`~talkinghead.analysis.build.build_speaker` is run by
:func:`run_stage`: utterances whose result an earlier, interrupted build left in the work folder are
taken from there (when resuming); the others are analysed in a process pool, each result saved as
soon as it comes back; a recording that fails is skipped with its reason, and the stage goes on.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import BrokenExecutor, Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import cv2
from threadpoolctl import threadpool_limits
from tqdm import tqdm

from talkinghead.analysis.settings import Skip
from talkinghead.errors import InputError
from talkinghead.processes import GRACE, end_processes

log = logging.getLogger(__name__)


def _worker_init() -> None:
    """One thread per worker for BLAS and OpenCV: the pool already uses every core, and nested
    threads only contend (the AAM fit runs much slower with multi-threaded BLAS on busy cores).
    Ctrl-C reaches the whole process group: the parent handles it and ends the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threadpool_limits(1)
    cv2.setNumThreads(1)


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor | None]:
    """A process pool of ``workers`` for the block (None for in-process work when ``workers`` <= 1).
    Leaving the block normally waits for the pool's jobs; leaving it by an exception (an interrupt,
    an error) ends the workers at once (:func:`stop_pool`): nothing will read their results."""
    if workers <= 1:
        yield None
        return
    # spawn: MediaPipe and onnxruntime hold threads that do not survive fork
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init
    )
    with stopping(pool):
        yield pool


@contextlib.contextmanager
def stopping(pool: ProcessPoolExecutor) -> Iterator[ProcessPoolExecutor]:
    """``pool`` for the block: leaving it normally waits for the pool's jobs; leaving it by an
    exception ends the workers at once (:func:`stop_pool`). Every process pool of talkinghead runs
    in one of these, so an interrupt never waits for a running job nor leaves a worker behind."""
    try:
        yield pool
    except BaseException:
        stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def stop_pool(pool: ProcessPoolExecutor, grace: float = GRACE) -> None:
    """End ``pool`` now: its queued jobs cancelled, its workers terminated (SIGTERM, SIGKILL after
    ``grace`` seconds) and joined, instead of waiting for the running jobs as ``shutdown`` does."""
    workers = list((getattr(pool, "_processes", None) or {}).values())  # no public handle before 3.14
    pool.shutdown(wait=False, cancel_futures=True)
    end_processes(workers, grace)
    pool.shutdown(wait=True)  # the pool's own thread sees its workers gone and ends


def _reason(exc: BaseException) -> InputError:
    """What a failed job tells the report: an :class:`InputError` as it is, anything else (a decoder
    or OpenCV error on a strange file) as an InputError naming it, its traceback logged."""
    if isinstance(exc, InputError):
        return exc
    log.warning("analysis failed", exc_info=exc)
    return InputError(f"analysis failed ({type(exc).__name__}: {exc})")


def run_jobs(
    pool: ProcessPoolExecutor | None, fn: Callable[..., Any], jobs: Sequence[tuple[Any, ...]]
) -> Iterator[tuple[int, Any]]:
    """(job index, result or the :class:`InputError` it failed with) as jobs finish; in-process
    without a pool. One recording's failure must not end the build; a dead worker (killed, out of
    memory) does: nothing more could be analysed."""
    if pool is None:
        for i, args in enumerate(jobs):
            try:
                yield i, fn(*args)
            except Exception as exc:  # one recording's failure is reported, the build goes on
                yield i, _reason(exc)
        return
    futures: dict[Future, int] = {pool.submit(fn, *args): i for i, args in enumerate(jobs)}
    for fut in as_completed(futures):
        try:
            yield futures[fut], fut.result()
        except BrokenExecutor:
            raise
        except Exception as exc:  # one recording's failure is reported, the build goes on
            yield futures[fut], _reason(exc)


class Progress:
    """A tqdm bar over utterances with a frame count, or nothing when disabled."""

    def __init__(self, enabled: bool, total: int, desc: str, unit: str = "utt"):
        self.bar = (
            tqdm(total=total, desc=desc, unit=unit, dynamic_ncols=True, leave=True) if enabled else None
        )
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


@dataclass(frozen=True)
class Stage:
    """One per-utterance stage: ``work(*job(uid))`` analyses an utterance (in a worker);
    ``load(uid)`` is what an earlier build left of it (``None``: nothing); ``save(uid, result)``
    keeps a new result and returns what the build goes on with; ``frames(uid, kept)`` counts its
    frames for the progress bar; a failure's reason starts with ``failure``."""

    name: str
    work: Callable[..., Any]
    job: Callable[[str], tuple[Any, ...]]
    load: Callable[[str], Any]
    save: Callable[[str, Any], Any]
    frames: Callable[[str, Any], int]
    failure: str = ""


@dataclass
class StageRun:
    """What the per-utterance stages share: the pool, whether to resume, the progress bars, where
    the skips go and how a skipped utterance's source is named."""

    pool: ProcessPoolExecutor | None
    resume: bool
    progress: bool
    skipped: list[Skip]
    source: Callable[[str], str]

    def __call__(self, stage: Stage, uids: Sequence[str]) -> tuple[dict[str, Any], int]:
        """Run ``stage`` over ``uids``: ``({uid: kept}, how many came from the work folder)``;
        failed utterances are left out and added to the skips."""
        done: dict[str, Any] = {}
        todo: list[str] = []
        for uid in uids:
            kept = stage.load(uid) if self.resume else None
            if kept is not None:
                done[uid] = kept
            else:
                todo.append(uid)
        reused = len(done)
        bar = Progress(self.progress, len(uids), stage.name)
        for uid, kept in done.items():
            bar.update(stage.frames(uid, kept))
        for i, res in run_jobs(self.pool, stage.work, [stage.job(u) for u in todo]):
            uid = todo[i]
            if isinstance(res, Exception):
                self.skipped.append(Skip(uid, self.source(uid), f"{stage.failure}{res}"))
                bar.update(0)
                continue
            done[uid] = stage.save(uid, res)
            bar.update(stage.frames(uid, done[uid]))
        bar.close()
        return done, reused
