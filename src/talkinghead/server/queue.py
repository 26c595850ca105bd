"""The bounded render queue: renders are CPU-bound, so they run in a few worker threads, and at most a
fixed number of requests are admitted at once (rendering or waiting); one more is refused at once
(:class:`Busy`, a 503 with ``Retry-After``) instead of making everyone wait longer."""

from __future__ import annotations

import asyncio
import math
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")


class Busy(Exception):
    """Every slot of the queue is taken; ``retry_after`` is a guess of the seconds until one frees."""

    def __init__(self, retry_after: int) -> None:
        super().__init__(f"busy: try again in {retry_after} s")
        self.retry_after = retry_after


class RenderQueue:
    """``workers`` threads run the jobs; ``capacity`` jobs (≥ ``workers``) are admitted at once."""

    def __init__(self, workers: int = 1, capacity: int = 4) -> None:
        if workers < 1 or capacity < workers:
            raise ValueError(f"need 1 <= workers <= capacity, got {workers} workers, capacity {capacity}")
        self.workers = workers
        self.capacity = capacity
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="talkinghead-render")
        self._lock = threading.Lock()
        self._admitted = 0
        self._running = 0
        self._seconds = 5.0  # a job's duration, smoothed (first guess: a short sentence)

    def status(self) -> dict[str, int]:
        with self._lock:
            return {"running": self._running, "waiting": self._admitted - self._running,
                    "capacity": self.capacity, "workers": self.workers}  # fmt: skip

    def retry_after(self) -> int:
        """Seconds until a slot is likely free: the jobs ahead, each as long as the recent ones."""
        with self._lock:
            ahead = max(self._admitted - self.workers + 1, 1)
            return max(1, math.ceil(self._seconds * ahead / self.workers))

    def submit(self, job: Callable[..., T], *args: Any) -> Future[T]:
        """Start ``job(*args)`` in a worker, or raise :class:`Busy` when every slot is taken."""
        with self._lock:
            full = self._admitted >= self.capacity
            if not full:
                self._admitted += 1
        if full:
            raise Busy(self.retry_after())
        try:
            return self._pool.submit(self._timed, job, *args)
        except BaseException:
            self._release(None)
            raise

    async def run(self, job: Callable[..., T], *args: Any, cancelled: Callable[[], None] | None = None) -> T:
        """:meth:`submit`, awaited. A caller that goes away (the client hung up) leaves the job to finish
        in its slot (a thread cannot be stopped), then ``cancelled()`` is called to clean up after it."""
        future = self.submit(job, *args)
        try:
            return await asyncio.wrap_future(future)
        except asyncio.CancelledError:
            if cancelled is not None:
                future.add_done_callback(lambda _: cancelled())
            raise

    def _timed(self, job: Callable[..., T], *args: Any) -> T:
        with self._lock:
            self._running += 1
        start = time.perf_counter()
        try:
            return job(*args)
        finally:
            self._release(time.perf_counter() - start)

    def _release(self, seconds: float | None) -> None:
        with self._lock:
            self._admitted -= 1
            if seconds is not None:
                self._running -= 1
                self._seconds = 0.7 * self._seconds + 0.3 * seconds

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
