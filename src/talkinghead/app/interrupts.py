"""How a command ends when it is told to stop: SIGINT, SIGTERM and SIGHUP alike.

Python turns SIGINT (Ctrl-C) into :class:`KeyboardInterrupt`, which unwinds the stack through every
``with`` block and ``finally``: temporary files are removed, worker pools stopped, an old database
left as it was. SIGTERM (``kill``, ``timeout``, a service manager) and SIGHUP (the terminal closed)
end a process on the spot by default, leaving its temporary files and its worker processes behind.
Inside :func:`signal_guard` all three raise :class:`Interrupted`, a ``KeyboardInterrupt``, so every
cleanup written for Ctrl-C runs for them too. The first signal wins: later ones are ignored, so a
second ``kill`` cannot cut the cleanup short (SIGKILL still ends the process). When the guarded
block ends, any child process it started that is still running is terminated and joined: a
command leaves nothing running.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
import sys
import threading
from collections.abc import Collection, Iterator
from types import FrameType

from talkinghead.processes import GRACE, end_processes

GUARDED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
"""The signals that end a command cleanly."""


class Interrupted(KeyboardInterrupt):
    """The command was stopped by the signal ``signum``."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def name(self) -> str:
        """The signal's name, e.g. ``SIGTERM``."""
        return signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal's number, as a shell reports a process ended by it."""
        return 128 + self.signum


def _raise(signum: int, frame: FrameType | None) -> None:
    for s in GUARDED:  # the first signal wins: the cleanup it starts runs to its end
        signal.signal(s, signal.SIG_IGN)
    raise Interrupted(signum)


@contextlib.contextmanager
def signal_guard() -> Iterator[None]:
    """Within the block, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted`; afterwards the
    previous handlers are back and no child process is left running. Outside the main thread
    (where signals cannot be handled) only the children are seen to."""
    main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.getsignal(s) for s in GUARDED} if main else {}
    before = {p.pid for p in multiprocessing.active_children()}
    for s in previous:
        signal.signal(s, _raise)
    try:
        yield
    finally:
        try:
            stop_children(keep=before)
        finally:
            for s, handler in previous.items():
                signal.signal(s, handler)


def quiet_finalisers() -> None:
    """After a command was stopped mid-work, drop the errors of finalisers run as the interpreter
    exits: the objects the signal cut off half made (an archive numpy was opening, a file already
    closed under it) may fail to close then, which is expected and tells the user nothing; the
    command has said it was interrupted."""
    sys.unraisablehook = _ignore


def _ignore(unraisable: object) -> None:
    return None


def stop_children(grace: float = GRACE, keep: Collection[int | None] = ()) -> None:
    """Terminate the child processes (of :mod:`multiprocessing`, pools' workers among them) still
    running but those of pid ``keep`` (there before), and wait for them: SIGTERM, then SIGKILL
    after ``grace`` seconds."""
    end_processes([p for p in multiprocessing.active_children() if p.pid not in keep], grace)
