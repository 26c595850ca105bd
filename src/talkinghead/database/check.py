"""``talkinghead info --check``: every file of a speaker database read whole, and what is damaged.

Opening a database (:func:`~talkinghead.database.store.open_speaker`) checks its files cheaply, and
every later read of a mouth image or a model checks what it reads; neither reads what it does not
need, so a damaged file a render never touches goes unnoticed. :func:`check_speaker` reads all of
it: ``speaker.json``, every table, every chunk of the mouth store (present where the database says
an image is, decoding to exactly its image), every model (read whole and made into its model where
the database knows its type). It goes on past a damaged part and lists them all.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from talkinghead.database.frames import frames_from_table
from talkinghead.database.layout import (
    BACKGROUND_POSES,
    BACKGROUND_SCHEMA,
    FRAME_SCHEMA,
    FRAMES,
    MOUTHS,
    PATTERN_SCHEMA,
    PATTERNS,
    SPEAKER_JSON,
    TIMING_SCHEMA,
    TIMINGS,
    DamagedDatabase,
    rebuild_hint,
)
from talkinghead.database.meta import SpeakerMeta, read_meta
from talkinghead.database.store import MODEL_TYPES, built_model, open_mouths, required_images
from talkinghead.npz import DamagedFile, read_npz

BATCH = 256
"""Mouth images read at a time; a batch that fails is read again image by image to name each."""
SHOWN = 20
"""Damaged parts :meth:`CheckReport.lines` lists one by one; more are counted."""


@dataclass
class CheckReport:
    """What :func:`check_speaker` read (``checked``: one line per kind of part) and what it found
    damaged (``damaged``: one line per part, naming its file)."""

    path: Path
    checked: list[str] = field(default_factory=list)
    damaged: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.damaged

    def verdict(self) -> str:
        """One line: sound, or how many parts are damaged and what to do."""
        if self.ok:
            return f"{self.path}: every part was read whole and is sound"
        n = len(self.damaged)
        return f"{self.path}: the speaker database is damaged ({n} damaged part{'s' * (n != 1)}); {rebuild_hint(self.path)}"

    def lines(self) -> list[str]:
        """The summary as printed: what was read, then the first :data:`SHOWN` damaged parts."""
        out = [f"  checked {c}" for c in self.checked] + [f"  damaged: {d}" for d in self.damaged[:SHOWN]]
        if len(self.damaged) > SHOWN:
            out.append(f"  … and {len(self.damaged) - SHOWN} more damaged parts")
        return out

    def as_dict(self) -> dict[str, object]:
        return {"path": str(self.path), "ok": self.ok, "checked": self.checked, "damaged": self.damaged}


def check_speaker(path: str | os.PathLike) -> CheckReport:
    """Read every file of the database at ``path`` whole; the report says what was read and what is
    damaged. Raises only when ``path`` is no database at all (no readable ``speaker.json``)."""
    p = Path(path)
    report = CheckReport(p)
    meta = read_meta(p)  # without it there is nothing to check against: its error says what to do
    report.checked.append(f"{SPEAKER_JSON}: format {meta.format_version}, {meta.frames} frames")
    frames_table = _table(report, p, FRAMES, FRAME_SCHEMA, meta.frames)
    for rel, schema in (
        (TIMINGS, TIMING_SCHEMA),
        (BACKGROUND_POSES, BACKGROUND_SCHEMA),
        (PATTERNS, PATTERN_SCHEMA),
    ):
        _table(report, p, rel, schema)
    _mouths(report, p, meta, frames_table)
    for name, rel in meta.models.items():
        _model(report, p, name, rel)
    report.checked.append(f"{len(meta.models)} models: {', '.join(meta.models)}")
    return report


def _table(
    report: CheckReport, p: Path, rel: str, schema: pa.Schema, rows: int | None = None
) -> pa.Table | None:
    try:
        table = pq.read_table(p / rel)
    except (OSError, pa.ArrowException) as e:
        report.damaged.append(f"{rel} is missing or unreadable ({e})")
        return None
    gone = sorted(set(schema.names) - set(table.column_names))
    if gone:
        report.damaged.append(f"{rel} lacks the columns {gone}")
        return None
    if rows is not None and table.num_rows != rows:
        report.damaged.append(f"{rel} has {table.num_rows} rows, {SPEAKER_JSON} says {rows}")
        return None
    report.checked.append(f"{rel}: {table.num_rows} rows")
    return table


def _mouths(report: CheckReport, p: Path, meta: SpeakerMeta, frames_table: pa.Table | None) -> None:
    """Every image and alpha chunk, read and decoded."""
    try:
        json.loads((p / MOUTHS / "zarr.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        report.damaged.append(f"{MOUTHS}/zarr.json is missing or unreadable ({e})")
    try:
        if frames_table is None:  # which images may be empty is unknown: all must be there
            required = np.ones(meta.frames, bool)
        else:
            required = required_images(meta, frames_from_table(frames_table, p))
        images, alpha = open_mouths(p, required)
    except DamagedDatabase as e:
        report.damaged.append(e.what)
        return
    w, h = meta.mouth_size
    for name, array, shapes in (
        ("images", images, [(meta.frames, h, w, 3)]),
        ("alpha", alpha, [(meta.frames, h, w), (h, w)]),
    ):
        if tuple(array.shape) not in shapes or np.dtype(array.dtype) != np.uint8:
            report.damaged.append(
                f"{MOUTHS}/{name} is {array.dtype} of shape {array.shape}, expected uint8 {shapes[0]}"
            )
            continue
        report.damaged += _read_all(array)
        report.checked.append(f"{MOUTHS}/{name}: {array.shape[0]} chunks of rows {tuple(array.shape[1:])}")


def _read_all(array: object) -> list[str]:
    """The damage found reading every row of ``array``, a line per damaged row."""
    n = array.shape[0]  # type: ignore[attr-defined]
    bad: list[str] = []
    for start in range(0, n, BATCH):
        rows = np.arange(start, min(n, start + BATCH))
        try:
            array.oindex[rows]  # type: ignore[attr-defined]
        except DamagedDatabase:
            for r in rows.tolist():
                try:
                    array.oindex[np.array([r])]  # type: ignore[attr-defined]
                except DamagedDatabase as e:
                    bad.append(e.what)
    return bad


def _model(report: CheckReport, p: Path, name: str, rel: str) -> None:
    try:
        arrays = read_npz(p / rel)
    except DamagedFile as e:
        report.damaged.append(f"{rel} (the {name} model) is missing or unreadable ({e.reason})")
        return
    make = MODEL_TYPES.get(name)
    if make is None:
        return
    try:
        built_model(p, rel, name, make, arrays)
    except DamagedDatabase as e:
        report.damaged.append(e.what)
