"""A command's paths checked together, before any work: no output may overwrite another output, an
input, or a file of a speaker database.

Every output is written atomically (:mod:`talkinghead.files`), so two outputs of one name leave
only the last (JSON where the video was), an output over an input destroys the input, and an output
over a file of a speaker database (its ``speaker.json``, ``models/`` …) breaks the database. A
folder a command *replaces* (``build -o``: the new database is swapped in whole) must not hold an
input either. Paths are compared as the file system sees them: resolved (``..``, a symbolic link to
the file or to a folder on its way) and, for files that exist, by device and inode (hard links).
A file of one's own beside a database's files (``optimize -o spk/weights.json``) is allowed.
"""

from __future__ import annotations

import os
from collections.abc import Collection, Sequence
from pathlib import Path

from talkinghead.database.layout import (
    BACKGROUND_POSES,
    FRAMES,
    MODELS,
    MOUTHS,
    PATTERNS,
    REPORT,
    SPEAKER_JSON,
    TIMINGS,
)
from talkinghead.errors import InputError

DATABASE_ENTRIES = frozenset(
    {
        SPEAKER_JSON,
        FRAMES,
        TIMINGS,
        MOUTHS,
        MODELS,
        Path(BACKGROUND_POSES).parts[0],
        PATTERNS,
        REPORT,
    }
)
"""The top-level entries of a speaker database: nothing inside them is ever an output."""

Labelled = Sequence[tuple[str, "str | os.PathLike | None"]]
"""``(label, path)`` pairs: the label names the path in a message (an option such as ``--timing``,
or ``""`` for a positional argument); a None path is not given."""


def _given(paths: Labelled) -> list[tuple[str, Path]]:
    return [(label, Path(p)) for label, p in paths if p is not None and str(p) != ""]


def _named(label: str, path: Path) -> str:
    return f"{label} {path}".strip()


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def same_file(a: Path, b: Path) -> bool:
    """Whether ``a`` and ``b`` are one file: the same resolved path, or one existing inode."""
    if _real(a) == _real(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return False


def inside(path: Path, folder: Path) -> bool:
    """Whether ``path`` is ``folder`` or lies inside it (resolved)."""
    p, f = _real(path), _real(folder)
    return p == f or f in p.parents


def database_part(path: Path) -> Path | None:
    """The speaker database ``path`` is part of (it lies inside one of the database's own entries,
    :data:`DATABASE_ENTRIES`), or None."""
    real = _real(path)
    for folder in real.parents:
        if (folder / SPEAKER_JSON).is_file():
            return folder if real.relative_to(folder).parts[0] in DATABASE_ENTRIES else None
    return None


def check_paths(outputs: Labelled, inputs: Labelled = (), *, replaced: Collection[str] = ()) -> None:
    """Refuse (:class:`InputError`, before any work) an output that is the same file as another
    output or as an input, that is part of a speaker database, or that is a folder a command
    ``replaced`` (by label) while an input lies inside it."""
    outs, ins = _given(outputs), _given(inputs)
    for i, (label, path) in enumerate(outs):
        db = database_part(path)
        if db is not None:
            raise InputError(f"{_named(label, path)}: is a file of the speaker database {db}; "
                             "write it outside the database")  # fmt: skip
        for other_label, other in outs[:i]:
            if same_file(path, other):
                raise InputError(f"{_named(label, path)}: is the same file as {_named(other_label, other)}; "
                                 "give each output its own name")  # fmt: skip
        for in_label, source in ins:
            if same_file(path, source):
                raise InputError(f"{_named(label, path)}: is the same file as the input "
                                 f"{_named(in_label, source)}; choose another output name")  # fmt: skip
            if label in replaced and inside(source, path):
                raise InputError(f"{_named(in_label, source)}: the input lies inside {_named(label, path)}, "
                                 "which this command replaces; move it out first or choose another output")  # fmt: skip
