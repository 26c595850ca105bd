"""A recording session on disk: the folder that the browser page fills, take by take, for ``build``.

The folder holds a copy of the plan (``plan.jsonl``, which makes it *this plan's* session, so an
interrupted session can be resumed), one MP4 per recorded take with its transcript sidecar
(``NAME.txt``), and ``manifest.jsonl`` listing the recorded takes with their expression and kind
(``talkinghead build FOLDER/manifest.jsonl``). A folder that holds anything else is refused, so a
session never writes over someone's files. Every file is written atomically; redoing a take
replaces its video only once the new one is complete.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import threading
from dataclasses import asdict
from pathlib import Path

from talkinghead.errors import InputError
from talkinghead.files import write_text_atomic
from talkinghead.studio.convert import FPS, SavedTake, convert_take
from talkinghead.studio.plan import Take, plan_text, read_plan

PLAN_NAME = "plan.jsonl"
MANIFEST_NAME = "manifest.jsonl"
MAX_UPLOAD = 512 * 1024 * 1024
"""Largest take accepted (bytes): ten minutes of HD WebM with room to spare."""


class UnknownTake(InputError):
    """A take id that is not in the session's plan."""


def _visible(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if not p.name.startswith("."))


def prepare_folder(folder: str | Path, takes: list[Take]) -> Path:
    """Make ``folder`` the session folder of ``takes``: new, empty, or a previous session of the same plan.

    Anything else (a file, a folder with other files, another plan's session) is refused with
    :class:`InputError`, before anything is written.
    """
    f = Path(folder)
    if f.exists() and not f.is_dir():
        raise InputError(f"{f}: is a file; give a folder for the session's takes")
    if not f.exists():
        if not f.parent.is_dir():
            raise InputError(f"{f}: its parent folder {f.parent} does not exist; create it first")
        f.mkdir()
    elif (f / PLAN_NAME).is_file():
        try:
            previous = read_plan(f / PLAN_NAME)
        except InputError as exc:
            raise InputError(f"{f}: holds a damaged session plan ({exc}); choose a new folder") from None
        if previous != takes:
            raise InputError(
                f"{f}: holds the session of another plan; choose a new folder, or record that plan "
                f"({f / PLAN_NAME})"
            )
        return f
    else:
        other = _visible(f)
        if other:
            shown = ", ".join(other[:5]) + (" …" if len(other) > 5 else "")
            raise InputError(
                f"{f}: exists and holds other files ({shown}); give a new or empty folder, or the folder "
                "of a previous session of this plan to resume it"
            )
    if not os.access(f, os.W_OK):
        raise InputError(f"{f}: is not writable; choose another folder")
    write_text_atomic(f / PLAN_NAME, plan_text(takes))
    return f


def manifest_row(take: Take) -> dict:
    """The manifest line ``build`` reads for a recorded take."""
    return {
        "id": take.id,
        "video": take.video,
        "audio": None,
        "text": take.text,
        "expression": take.expression,
        "kind": take.kind,
    }


class Session:
    """The takes of a plan and their recordings in a session folder; safe to use from threads."""

    def __init__(self, plan: str | Path, folder: str | Path, fps: float = FPS) -> None:
        self.takes = read_plan(plan)
        self.folder = prepare_folder(folder, self.takes)
        self.fps = fps
        self._by_id = {t.id: t for t in self.takes}
        self._lock = threading.Lock()

    def take(self, take_id: str) -> Take:
        try:
            return self._by_id[take_id]
        except KeyError:
            raise UnknownTake(f"no take {take_id!r} in this session's plan") from None

    def recorded(self, take: Take) -> bool:
        return (self.folder / take.video).is_file()

    def status(self) -> dict:
        """The plan with each take's state, for the page."""
        takes = [{**asdict(t), "recorded": self.recorded(t)} for t in self.takes]
        return {
            "folder": str(self.folder),
            "fps": self.fps,
            "takes": takes,
            "recorded": sum(t["recorded"] for t in takes),
        }

    def save(self, take_id: str, data: bytes, suffix: str = ".webm") -> SavedTake:
        """Convert and store one uploaded take, its transcript, and the updated manifest.

        A rejected upload (no sound, not a video, …) raises :class:`InputError` and changes nothing.
        """
        take = self.take(take_id)
        if not data:
            raise InputError(f"take {take_id}: the upload is empty; record the take again")
        if len(data) > MAX_UPLOAD:
            raise InputError(f"take {take_id}: the upload is larger than {MAX_UPLOAD >> 20} MB")
        with self._lock:
            fd, tmp = tempfile.mkstemp(prefix=f".upload-{take.id}.", suffix=suffix, dir=self.folder)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                try:
                    saved = convert_take(tmp, self.folder / take.video, self.fps)
                except InputError as exc:
                    raise InputError(f"take {take_id}: {exc}") from None
            finally:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            sidecar = (self.folder / take.video).with_suffix(".txt")
            if take.text is not None:
                write_text_atomic(sidecar, take.text + "\n")
            self._write_manifest()
        return saved

    def _write_manifest(self) -> None:
        rows = [manifest_row(t) for t in self.takes if self.recorded(t)]
        write_text_atomic(
            self.folder / MANIFEST_NAME, "".join(json.dumps(r, ensure_ascii=False) + "\n" for r in rows)
        )

    @property
    def manifest(self) -> Path:
        return self.folder / MANIFEST_NAME
