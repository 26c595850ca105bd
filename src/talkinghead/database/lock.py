"""One build at a time per database: :func:`build_lock`, and the leftovers of builds that died.

A build of ``NAME`` works in ``.NAME.work`` and writes in ``.NAME.building-*`` beside it
(:class:`~talkinghead.database.writer.SpeakerWriter`); two at once would take each other's work
folder for a damaged one. So a build first takes an exclusive lock on ``.NAME.lock`` beside its
output (``fcntl.flock``: the kernel lets it go when the process ends, however it ends), and a second
build is refused, naming the first. Holding the lock also makes every ``.NAME.building-*`` and
``.NAME.old-*`` there a leftover of a build that was killed: no live build of ``NAME`` can own it,
so it is removed. The lock file is removed when the build ends.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

from talkinghead.errors import InputError
from talkinghead.files import RANDOM_PART, hidden_name

BUILDING = ".building-"
"""The tag of the hidden folder a database is written in (``.NAME.building-*``)."""
OLD = ".old-"
"""The tag of the hidden folder an old database is moved to while the new one replaces it."""
LEFTOVERS = (BUILDING, OLD)
"""``.NAME.<prefix>*`` folders the writer makes beside a database while it writes one."""


def lock_path(target: Path) -> Path:
    """The lock file of the database ``target``: ``.NAME.lock`` beside it."""
    return target.parent / hidden_name(target.name, ".lock")


@contextlib.contextmanager
def build_lock(target: str | os.PathLike) -> Iterator[None]:
    """Hold the build lock of the database ``target`` for the block, after removing what builds
    that died left beside it; :class:`InputError` when another build holds it."""
    t = Path(target).absolute()
    path = lock_path(t)
    fd = _acquire(path, t)
    try:
        remove_leftovers(t)
        yield
    finally:
        with contextlib.suppress(OSError):
            path.unlink()  # while held: a build waiting on this file sees it is gone (_acquire)
        os.close(fd)


def _acquire(path: Path, target: Path) -> int:
    """An open descriptor of ``path`` locked exclusively. A lock won on a file that was unlinked
    meanwhile (its holder finished) locks nothing: then it tries the new file."""
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise InputError(f"{target}: cannot create the build lock {path} ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise InputError(
                f"{target}: another build is writing this speaker database (process {holder}); "
                "wait for it to finish, or choose another output folder"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
            return fd
        os.close(fd)


def remove_leftovers(target: Path) -> None:
    """Remove the ``.NAME.building-*`` and ``.NAME.old-*`` folders beside ``target`` (call it
    holding :func:`build_lock`: then they belong to no live build)."""
    # exactly the names tempfile.mkdtemp gives (8 characters after the prefix), not those of a
    # database that merely starts like them (``spk.building-x`` is another database's name)
    name = re.compile(
        "(?:"
        + "|".join(re.escape(hidden_name(target.name, tag, room=RANDOM_PART)) for tag in LEFTOVERS)
        + rf")[a-z0-9_]{{{RANDOM_PART}}}"
    )
    for stale in target.parent.iterdir():
        if name.fullmatch(stale.name) and stale.is_dir() and not stale.is_symlink():
            shutil.rmtree(stale, ignore_errors=True)
