"""Ending child processes: what a stopped command and a stopped worker pool both do."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

GRACE = 5.0
"""Seconds a process is given to end after SIGTERM before it is killed."""


def end_processes(processes: Iterable[Any], grace: float = GRACE) -> None:
    """Terminate ``processes`` (``multiprocessing`` processes) and wait for them: SIGTERM to all,
    then SIGKILL to any still alive after ``grace`` seconds."""
    processes = list(processes)
    for p in processes:
        p.terminate()
    for p in processes:
        p.join(grace)
        if p.is_alive():
            p.kill()
            p.join()
