"""A command's standard output and error when their reader goes away (``talkinghead info | head -1``).

Python ignores SIGPIPE, so a write to a pipe nobody reads any more raises :class:`BrokenPipeError`
wherever the command happens to print. That is not an error of the command: the reader has all it
wanted. :func:`reader_gone` tells such an error from a broken pipe elsewhere (a bug, which must
still show), and :func:`quiet_exit` ends the command without a message or the interpreter's own
complaint at exit, with the status of a process ended by SIGPIPE, as other Unix tools end.
"""

from __future__ import annotations

import os
import select
import signal
import sys

EXIT_CODE = 128 + signal.SIGPIPE
"""The exit code after the output's reader went away: what a shell reports for a process ended by SIGPIPE."""


def _closed(fd: int) -> bool:
    """Whether the pipe (or socket) ``fd`` writes to has no reader any more."""
    try:
        poll = select.poll()
        poll.register(fd, select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poll.poll(0))
    except (OSError, ValueError):
        return False


def reader_gone(exc: BaseException) -> bool:
    """Whether ``exc`` is a broken pipe of standard output or standard error."""
    if not isinstance(exc, BrokenPipeError):
        return False
    return any(_closed(fd) for fd in (1, 2))


def quiet_exit() -> int:
    """Point both standard streams at the null device (so nothing more is written to the closed
    pipe, not even by the interpreter's flush at exit) and return :data:`EXIT_CODE`."""
    null = os.open(os.devnull, os.O_WRONLY)
    for stream in (sys.stdout, sys.stderr):
        try:
            os.dup2(null, stream.fileno())
        except (OSError, ValueError, AttributeError):
            continue
    os.close(null)
    return EXIT_CODE
