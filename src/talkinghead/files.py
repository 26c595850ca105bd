"""Writing outputs safely: a file appears complete or not at all.

Every output goes to a temporary file beside its destination and is renamed into place only once
it is complete, so an error or an interrupt never leaves a half-written file behind. Whatever is
kept beside an output (a temporary file, a build's work folder) has a short hidden name
(:func:`hidden_name`), so any name legal for the output is legal for it too. A write the disk
refuses (full, read-only, a file-size limit) is an :class:`InputError` naming the path
(:func:`disk_errors`), not a traceback.
"""

from __future__ import annotations

import contextlib
import errno
import gc
import hashlib
import json
import os
import secrets
import shutil
import sys
import traceback
from collections.abc import Iterator
from pathlib import Path

from talkinghead.errors import InputError

NAME_MAX = 255
"""Bytes a file name may have (Linux, macOS), when the file system does not say."""
RANDOM_PART = 8
"""Characters of the random part of a temporary name (:func:`atomic_path`, :mod:`tempfile`)."""
SHORT_NAME = 40
"""Characters of a long name kept in the hidden names beside it (a digest of the whole follows)."""
DISK_ADVICE = {
    errno.ENOSPC: "the disk is full; free some space or write elsewhere",
    errno.EDQUOT: "the disk quota is used up; free some space or write elsewhere",
    errno.EFBIG: "the file passes the size limit of this disk or of this process (ulimit -f); write elsewhere",
    errno.EROFS: "the disk is read-only; write elsewhere",
    errno.ENAMETOOLONG: "the name is too long for this disk; choose a shorter one",
}
"""The write errors a user causes or can fix, with what to do about each."""


def name_max(folder: str | os.PathLike) -> int:
    """The longest file name (bytes) the file system of ``folder`` allows."""
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return NAME_MAX


def hidden_name(name: str, tag: str, room: int = 0) -> str:
    """``.NAME`` + ``tag``: the hidden name of something kept beside ``NAME``, leaving ``room``
    bytes for a random part. When that passes :data:`NAME_MAX` bytes, ``NAME`` is cut to
    :data:`SHORT_NAME` characters and a digest of the whole is added, so the name stays unique to
    ``NAME`` (a work folder must be found again by ``--resume``) and legal whatever ``NAME`` is."""
    full = f".{name}{tag}"
    if len(os.fsencode(full)) + room <= NAME_MAX:
        return full
    digest = hashlib.sha1(os.fsencode(name)).hexdigest()[:12]
    return f".{name[:SHORT_NAME]}~{digest}{tag}"


def disk_error(exc: BaseException, path: str | os.PathLike) -> InputError | None:
    """The :class:`InputError` that a write error ``exc`` the user can fix (:data:`DISK_ADVICE`)
    becomes, naming the file the error names or else ``path`` (a hidden temporary file is never
    named: it is gone when the message is read); None for any other error."""
    if not isinstance(exc, OSError) or exc.errno not in DISK_ADVICE:
        return None
    named = os.fsdecode(exc.filename) if isinstance(exc.filename, str | bytes) else ""
    where = named if named and not os.path.basename(named).startswith(".") else os.fspath(path)
    return InputError(f"{where}: {os.strerror(exc.errno)}: {DISK_ADVICE[exc.errno]}")


@contextlib.contextmanager
def disk_errors(path: str | os.PathLike) -> Iterator[None]:
    """Within the block, a write error :func:`disk_error` knows becomes an InputError naming ``path``."""
    try:
        yield
    except OSError as exc:
        raise_disk_error(exc, path)
        raise


def raise_disk_error(exc: BaseException, path: str | os.PathLike) -> None:
    """Raise the :func:`disk_error` of ``exc`` (naming ``path``), its writers released, when it is
    one the user can fix; return otherwise."""
    error = disk_error(exc, path)
    if error is not None:
        release_writers(exc)
        raise error from exc


def release_writers(exc: BaseException) -> None:
    """Free what the finished frames of ``exc``'s traceback still hold, now and quietly: a writer
    its library left open when the disk failed (numpy's zip writer of an ``.npz``) would otherwise
    try to finish its file when it is collected at exit, fail on the same full disk, and print a
    second, confusing traceback after the message that explains the error."""
    chain: list[BaseException] = []
    link: BaseException | None = exc
    while link is not None and link not in chain:  # the errors raised while handling it hold frames too
        chain.append(link)
        link = link.__context__
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        for e in chain:
            traceback.clear_frames(e.__traceback__)
        gc.collect()
    finally:
        sys.unraisablehook = hook


def check_output_path(path: str | os.PathLike) -> Path:
    """Refuse an output path whose folder is missing or read-only, that is a folder, or whose name
    is longer than its file system allows, before any work is done."""
    p = Path(path)
    parent = p.parent
    if not parent.is_dir():
        raise InputError(f"{p}: the folder {parent} does not exist; create it first")
    limit = name_max(parent)
    if len(os.fsencode(p.name)) > limit:
        raise InputError(f"{p}: the file name is longer than {limit} bytes; choose a shorter one")
    if p.is_dir():
        raise InputError(f"{p}: is a folder; give a file name for the output")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{p}: the folder {parent} is not writable; choose another output path")
    return p


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """A temporary path to write to; renamed to ``path`` when the block ends without error.

    The file gets the permissions a plain ``open(path, "w")`` would give it (those of the file it
    replaces, or 0666 less the umask), not the private 0600 of a temporary file. A write error the
    user can fix (a full disk …) is an :class:`InputError` naming ``path``.
    """
    p = check_output_path(path)
    suffix = ".part" + (p.suffix if len(p.suffix) <= SHORT_NAME else "")  # the suffix tells the format
    prefix = hidden_name(p.name, ".", room=RANDOM_PART + len(os.fsencode(suffix)))
    tmp_path: Path | None = None
    with disk_errors(p):
        try:
            while tmp_path is None:
                # the name is known before the file exists: an interrupt at any point leaves nothing
                tmp_path = p.parent / f"{prefix}{secrets.token_hex(RANDOM_PART // 2)}{suffix}"
                try:
                    os.close(os.open(tmp_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
                except FileExistsError:  # another writer's: try another name
                    tmp_path = None
            yield tmp_path
            if tmp_path.is_file():
                os.chmod(tmp_path, p.stat().st_mode & 0o7777 if p.is_file() else _new_file_mode())
            os.replace(tmp_path, p)
        finally:
            if tmp_path is not None:
                tmp_path.unlink(missing_ok=True)


def umask() -> int:
    """The process' file-mode creation mask (read without changing it for good)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_file_mode() -> int:
    """0666 less the umask: the mode ``open()`` gives a new file."""
    return 0o666 & ~umask()


def check_new_folder(folder: str | os.PathLike) -> None:
    """Refuse an output folder that is a file, is not empty, or whose parent is missing or not
    writable (before a command does any work; :func:`atomic_folder` then fills it)."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder}: is a file; give a new folder for the plots")
    if folder.is_dir() and any(folder.iterdir()):
        raise InputError(f"{folder}: is not empty; give a new or empty folder for the plots")
    parent = folder.absolute().parent
    if not parent.is_dir():
        raise InputError(f"{folder}: the folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK) or (folder.is_dir() and not os.access(folder, os.W_OK)):
        raise InputError(f"{folder}: {parent} is not writable; choose another folder for the plots")


@contextlib.contextmanager
def atomic_folder(folder: str | os.PathLike) -> Iterator[Path]:
    """A hidden folder beside ``folder`` (new or empty, :func:`check_new_folder`) to write into; when
    the block ends without an error it becomes ``folder``, else it is removed: the folder appears
    whole or not at all. A full or read-only disk is an error naming ``folder``."""
    folder = Path(folder)
    tmp = folder.absolute().parent / hidden_name(folder.name, ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    with disk_errors(folder):
        try:
            tmp.mkdir()
            yield tmp
            if folder.is_dir():
                folder.rmdir()  # empty, checked before the work
            os.replace(tmp, folder)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)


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
