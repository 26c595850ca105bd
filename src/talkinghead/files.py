"""Writing outputs safely: a file appears complete or not at all.

Every output goes to a temporary file beside its destination and is renamed into place only once
it is complete, so an error or an interrupt never leaves a half-written file behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from talkinghead.errors import InputError


def check_output_path(path: str | os.PathLike) -> Path:
    """Refuse an output path whose folder is missing or read-only, before any work is done."""
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{p}: is a folder; give a file name for the output")
    parent = p.parent
    if not parent.is_dir():
        raise InputError(f"{p}: the folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{p}: the folder {parent} is not writable; choose another output path")
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write to; renamed to ``path`` when the block ends without error.

    The file gets the permissions a plain ``open(path, "w")`` would give it (those of the file it
    replaces, or 0666 less the umask), not the private 0600 of a temporary file.
    """
    p = check_output_path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".part" + p.suffix, dir=p.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        if tmp_path.is_file():
            os.chmod(tmp_path, p.stat().st_mode & 0o7777 if p.is_file() else _new_file_mode())
        os.replace(tmp_path, p)
    finally:
        tmp_path.unlink(missing_ok=True)


def umask() -> int:
    """The process' file-mode creation mask (read without changing it for good)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_file_mode() -> int:
    """0666 less the umask: the mode ``open()`` gives a new file."""
    return 0o666 & ~umask()


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def jsonl_rows(path: Path, what: str = "one JSON object per line") -> Iterator[tuple[str, object]]:
    """``(where, value)`` for every non-blank line of the JSON-lines file ``path`` (``where`` is
    ``path:line`` for error messages); a line that is not JSON, or a file that is not UTF-8 text,
    raises :class:`InputError` naming it (``what`` says what a line should hold)."""
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError:
        raise InputError(f"{path}: is not UTF-8 text; {what}") from None
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        where = f"{path}:{n}"
        try:
            yield where, json.loads(line)
        except json.JSONDecodeError as exc:
            raise InputError(f"{where}: not valid JSON ({exc.msg}); {what}") from None
