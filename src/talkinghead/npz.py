"""Reading and writing ``.npz`` (and ``.npy``) files (models, build caches): a damaged one is a :class:`DamagedFile` naming it.

``numpy.load`` fails on a truncated or corrupted archive with whatever the zip or zlib layer raises
(``BadZipFile``, ``zlib.error``, ``EOFError``, a ``ValueError`` of a header…), and some of it only
when an array is first read. Every ``.npz`` talkinghead reads goes through :func:`read_npz`, which
reads every array at once and turns any of these into one error type, so the caller decides once
what a damaged file means: the database names itself and says to rebuild or restore it, the build
cache analyses the entry again. Every one talkinghead writes goes through :func:`write_npz`.
"""

from __future__ import annotations

import io
import os
import zipfile
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError

READ_ERRORS = (
    OSError, ValueError, EOFError, KeyError, TypeError, AttributeError, zipfile.BadZipFile, zlib.error,
    NotImplementedError,
)  # fmt: skip
"""What numpy's and zipfile's readers raise on a missing, truncated or corrupted archive."""


class DamagedFile(InputError):
    """An ``.npz`` file that is missing, truncated or corrupted, or lacks arrays it must hold."""

    def __init__(self, path: str | os.PathLike, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{path}: the file is damaged or unreadable ({reason})")


def _reason(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _missing(path: Path, names: Iterable[str], required: Iterable[str]) -> None:
    gone = sorted(set(required) - set(names))
    if gone:
        raise DamagedFile(path, f"lacks the arrays {', '.join(gone)}")


def read_npz(
    path: str | os.PathLike, names: Iterable[str] | None = None, required: Iterable[str] = ()
) -> dict[str, np.ndarray]:
    """The arrays ``names`` (all when None) of the ``.npz`` at ``path``, read now (no pickles);
    :class:`DamagedFile` when they cannot be read whole or one of ``names`` or ``required`` is not
    there."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            wanted = list(z.files) if names is None else list(names)
            _missing(p, z.files, [*wanted, *required])
            return {k: np.asarray(z[k]) for k in wanted}
    except READ_ERRORS as exc:
        raise DamagedFile(p, _reason(exc)) from None


def write_npz(path: str | os.PathLike, arrays: Mapping[str, np.ndarray], *, compressed: bool = False) -> None:
    """Write ``arrays`` as an ``.npz`` at ``path`` (the caller makes it atomic), built in memory first.
    ``numpy.savez`` leaves its zip archive open when interrupted mid-write (a SIGINT); on a file the
    caller has already closed, the archive's finaliser then prints a traceback at exit. In memory it
    finalises harmlessly, and the file is written in one call."""
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    with open(path, "wb") as f:
        f.write(buf.getbuffer())


def read_npy(path: str | os.PathLike) -> np.ndarray:
    """The array of the ``.npy`` at ``path`` (no pickles); :class:`DamagedFile` when it cannot be read."""
    try:
        return np.load(path, allow_pickle=False)
    except READ_ERRORS as exc:
        raise DamagedFile(path, _reason(exc)) from None


def check_npz(path: str | os.PathLike, required: Iterable[str] = ()) -> None:
    """The cheap check of an ``.npz`` (its zip directory, which a truncation loses, and the
    ``required`` members), without decompressing it: :class:`DamagedFile` when it fails."""
    p = Path(path)
    try:
        with zipfile.ZipFile(p) as z:
            names = [n.removesuffix(".npy") for n in z.namelist()]
    except READ_ERRORS as exc:
        raise DamagedFile(p, _reason(exc)) from None
    _missing(p, names, required)
