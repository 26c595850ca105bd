"""Writing a speaker database: :class:`SpeakerWriter` stores what it is given, atomically.

A database is built in a hidden temporary directory beside the target and renamed into place at
:meth:`SpeakerWriter.commit` (an existing database is swapped out in one step; until then it stays
untouched, and an error or a crash leaves it intact). The writer computes nothing: the analysis
(:mod:`talkinghead.analysis`) hands it every column, feature and model.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import datetime as _dt
import os
import shutil
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from talkinghead import __version__
from talkinghead.database.frames import list_array
from talkinghead.database.layout import (
    BACKGROUND_EYES,
    BACKGROUND_POSES,
    BACKGROUND_SCHEMA,
    FORMAT_VERSION,
    FRAME_SCHEMA,
    FRAMES,
    MODEL_NAME,
    MODELS,
    MOUTHS,
    PATTERN_SCENE,
    PATTERN_SCHEMA,
    PATTERNS,
    PHONE_SET,
    POSE_COLUMNS,
    SMILE_INTENSITY,
    SPEAKER_JSON,
    TIMING_SCHEMA,
    TIMINGS,
)
from talkinghead.database.lock import BUILDING, OLD
from talkinghead.database.meta import Source, SpeakerMeta, write_meta
from talkinghead.errors import InputError
from talkinghead.files import RANDOM_PART, disk_errors, hidden_name, raise_disk_error, umask
from talkinghead.models.phone_distance import PhoneDistances
from talkinghead.models.switching import SwitchingMatrix
from talkinghead.npz import write_npz
from talkinghead.speech.phones import SAPI_PHONES, VISEME_PHONES
from talkinghead.speech.timing import Timing
from talkinghead.vision.geometry import LipGeometry
from talkinghead.vision.pca import MouthPCA
from talkinghead.vision.visibility import Visibility

EVERY_CHUNK = {"write_empty_chunks": True}
"""Every image's chunk is written, even an empty one (a frame without a face): zarr would leave
it out, and a reader could not tell a lost chunk from an empty one (``mouths.every_chunk``)."""
FRAME_COLUMNS = ("frame", "time", "phone", "phone_seg", "phone_prev", "phone_next", "viseme", "word",
                 "expression", "valid", "pose")  # fmt: skip
"""The per-frame columns of an utterance the writer is given (:class:`UtteranceRows`)."""


@dataclass(frozen=True, eq=False)
class UtteranceRows:
    """One analysed utterance as the database stores it: its :class:`~talkinghead.database.meta.Source`
    facts, its ``timing`` (on the video's clock), its mouth images ``(N, H, W, 3)`` uint8 with
    ``alpha`` ``(N, H, W)`` uint8, and ``columns``: every name of :data:`FRAME_COLUMNS` → an
    ``(N,)`` array (``pose`` ``(N, 6)``); and optionally ``eyes`` (N,), stored as
    :data:`~talkinghead.database.layout.BACKGROUND_EYES` when every utterance has it."""

    utterance: str
    source: str
    expression: str
    kind: str
    fps: float
    timing: Timing
    av_offset: float
    mouths: np.ndarray
    alpha: np.ndarray
    columns: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.mouths)


def check_target(target: str | os.PathLike) -> Path:
    """Refuse an output that cannot become a speaker database (before any work is done): a missing
    or read-only parent folder, a file, or a folder with other contents (nothing is overwritten but
    an existing database, and that only at commit)."""
    t = Path(target).absolute()
    parent = t.parent
    if not parent.is_dir():
        raise InputError(f"{t}: the folder {parent} does not exist; create it first")
    if not os.access(parent, os.W_OK):
        raise InputError(f"{t}: the folder {parent} is not writable; choose another output")
    if t.exists():
        if not t.is_dir():
            raise InputError(f"{t}: is a file; give a folder name for the speaker database")
        if any(t.iterdir()) and not (t / SPEAKER_JSON).is_file():
            raise InputError(
                f"{t}: is a folder that is not a speaker database; choose another output folder or empty it first"
            )
    return t


class SpeakerWriter:
    """Builds a speaker database in a temporary directory and moves it into place at :meth:`commit`.

    Use it as a context manager; leaving the block without :meth:`commit` (by an error or
    otherwise) removes the temporary directory and leaves ``target`` as it was::

        with SpeakerWriter("speakers/anna", fps=25) as w:
            for rows in utterances:
                w.add_utterance(rows)
            w.set_features(pca=…, geometry=…, visibility=…, landmarks=…)
            w.set_models(pca, phone_distance, switching)
            w.commit()

    Rows are numbered in the order of :meth:`add_utterance`; row ``i`` is image ``i``. A writer that
    is killed leaves its hidden temporary folder (``.NAME.building-*``) beside the target; the next
    build removes it (:mod:`talkinghead.database.lock`).
    """

    def __init__(
        self,
        target: str | os.PathLike,
        *,
        fps: float,
        mouth_size: tuple[int, int] = (128, 96),
        analysis: Mapping[str, Any] | None = None,
        weights: Mapping[str, Any] | None = None,
        compression_level: int = 3,
    ) -> None:
        import zarr  # heavy: only a build writes the image store
        from zarr.codecs import ZstdCodec

        self.target = check_target(target)
        if fps <= 0:
            raise InputError(f"fps must be positive, got {fps}")
        self.fps = float(fps)
        self.mouth_size = (int(mouth_size[0]), int(mouth_size[1]))
        self.analysis = dict(analysis or {})
        self.weights = dict(weights or {})
        with disk_errors(self.target):
            self._tmp = Path(tempfile.mkdtemp(prefix=hidden_name(self.target.name, BUILDING, room=RANDOM_PART),
                                              dir=self.target.parent))  # fmt: skip
            self._state = "open"
            try:  # a constructor that fails (a full disk, an interrupt) gets no __exit__: clean up here
                self._tmp.chmod(
                    0o777 & ~umask()
                )  # mkdtemp makes it private; a database is an ordinary folder
                w, h = self.mouth_size
                self._codec = ZstdCodec(level=compression_level)
                self._group = zarr.open_group(self._tmp / MOUTHS, mode="w")
                self._images = self._group.create_array(
                    "images",
                    shape=(0, h, w, 3),
                    chunks=(1, h, w, 3),
                    dtype="uint8",
                    compressors=self._codec,
                    config=EVERY_CHUNK,
                )
            except BaseException:
                self.abort()
                raise
        self._alpha_shared: np.ndarray | None = None
        self._alpha_images: Any = None
        self._utts: list[UtteranceRows] = []
        self._spans: list[tuple[int, int]] = []
        self._rows = 0
        self._features: dict[str, np.ndarray] | None = None
        self._expressions: tuple[np.ndarray, np.ndarray] | None = None
        self._models: dict[str, dict[str, np.ndarray]] = {}
        self._patterns: pa.Table = PATTERN_SCHEMA.empty_table()

    # context manager ---------------------------------------------------------------------------

    def __enter__(self) -> SpeakerWriter:
        return self

    def __exit__(self, kind: Any, error: Any, trace: Any) -> None:
        if self._state == "open":
            self.abort()
        if error is not None:  # a full disk is the user's to fix: said plainly, the target intact
            raise_disk_error(error, self.target)

    def abort(self) -> None:
        """Throw the temporary directory away; the target is untouched."""
        if self._state == "open":
            self._state = "aborted"
            _remove_tree(self._tmp)

    def _check_open(self) -> None:
        if self._state != "open":
            raise RuntimeError(f"SpeakerWriter for {self.target} is {self._state}")

    # content -----------------------------------------------------------------------------------

    @property
    def rows(self) -> int:
        """Frames added so far."""
        return self._rows

    @property
    def utterance_rows(self) -> tuple[UtteranceRows, ...]:
        """The utterances added so far, in order."""
        return tuple(self._utts)

    @property
    def images(self) -> Any:
        """The mouth images written so far: a zarr array ``(rows, H, W, 3)`` (valid until commit)."""
        return self._images

    @property
    def alpha(self) -> Any:
        """Their alpha: one shared ``(H, W)`` numpy mask, or a zarr array ``(rows, H, W)``."""
        if self._alpha_images is not None:
            return self._alpha_images
        w, h = self.mouth_size
        return self._alpha_shared if self._alpha_shared is not None else np.full((h, w), 255, np.uint8)

    def add_utterance(self, rows: UtteranceRows) -> slice:
        """Append one analysed utterance: its images, alpha and per-frame columns. Returns its rows."""
        self._check_open()
        if any(u.utterance == rows.utterance for u in self._utts):
            raise InputError(
                f"utterance id {rows.utterance!r} ({rows.source}) is used twice; ids must be unique"
            )
        if abs(rows.fps - self.fps) > 1e-6:
            raise InputError(
                f"{rows.source}: recorded at {rows.fps:g} fps, the database is {self.fps:g} fps; "
                "convert the recordings to one frame rate"
            )
        w, h = self.mouth_size
        if rows.mouths.shape[1:3] != (h, w):
            got = rows.mouths.shape
            raise InputError(f"{rows.source}: mouth images are {got[2]}×{got[1]}, the database's are {w}×{h}")
        missing = [c for c in FRAME_COLUMNS if c not in rows.columns]
        if missing:
            raise ValueError(f"add_utterance: {rows.utterance!r} lacks the columns {missing}")
        n = len(rows)
        if n:
            self._images.append(rows.mouths, axis=0)
            self._add_alpha(rows.alpha)
        self._utts.append(rows)
        self._spans.append((self._rows, self._rows + n))
        self._rows += n
        return slice(self._rows - n, self._rows)

    def _add_alpha(self, alpha: np.ndarray) -> None:
        if self._alpha_images is None:
            if self._alpha_shared is None:
                self._alpha_shared = alpha[0].copy()
            if np.all(alpha == self._alpha_shared):
                return
            w, h = self.mouth_size
            self._alpha_images = self._group.create_array(
                "alpha",
                shape=(0, h, w),
                chunks=(1, h, w),
                dtype="uint8",
                compressors=self._codec,
                config=EVERY_CHUNK,
            )
            for s in range(0, self._rows, 256):
                k = min(256, self._rows - s)
                self._alpha_images.append(np.broadcast_to(self._alpha_shared, (k, h, w)), axis=0)
        self._alpha_images.append(alpha, axis=0)

    def set_features(
        self, *, pca: np.ndarray, geometry: LipGeometry, visibility: Visibility, landmarks: np.ndarray
    ) -> None:
        """Per-frame features of all rows: PCA coefficients ``(N, C)``, geometry, teeth/tongue, and
        the lip landmarks ``(N, L, 2)`` they were measured on."""
        self._check_open()
        n = self._rows
        cols = {
            "pca": np.asarray(pca, dtype=np.float32),
            "landmarks": np.asarray(landmarks, dtype=np.float32)[..., :2],
            "mouth_width": np.asarray(geometry.mouth_width, np.float32),
            "outer_height": np.asarray(geometry.outer_height, np.float32),
            "inner_height": np.asarray(geometry.inner_height, np.float32),
            "teeth": np.asarray(visibility.teeth, np.float32),
            "tongue": np.asarray(visibility.tongue, np.float32),
        }
        for name, v in cols.items():
            if len(v) != n:
                raise ValueError(f"set_features: {name} has {len(v)} rows, the database has {n}")
        if cols["pca"].ndim != 2 or cols["landmarks"].ndim != 3:
            raise ValueError("set_features: pca must be (N, C) and landmarks (N, L, 2)")
        self._features = cols

    def set_expressions(self, expression: np.ndarray, intensity: np.ndarray) -> None:
        """Every row's ``expression`` label, in place of the utterances' own, and its smile
        ``intensity`` (0–1, :data:`~talkinghead.database.layout.SMILE_INTENSITY`)."""
        self._check_open()
        labels = np.asarray(expression).astype(str)
        level = np.asarray(intensity, np.float32)
        if len(labels) != self._rows or len(level) != self._rows:
            raise ValueError(
                f"set_expressions: {len(labels)} labels and {len(level)} intensities, {self._rows} rows"
            )
        self._expressions = (labels, level)

    def set_models(
        self, pca: MouthPCA, phone_distance: PhoneDistances, switching: SwitchingMatrix | None = None
    ) -> None:
        """The selection's models: the mouth PCA, the phone distances ``M`` (Eq. 2.2, rows in
        ``SAPI_PHONES`` order) and, when the database holds two expressions, the switching matrix
        (Eq. 3.1–3.2)."""
        self._check_open()
        if phone_distance.phones != SAPI_PHONES:
            raise ValueError("the phone distance matrix must be in SAPI_PHONES order")
        self._models.update({"pca": pca.to_arrays(), "phone_distance": phone_distance.to_arrays()})
        if switching is not None:
            self._models["switching"] = switching.to_arrays()

    def add_model(self, name: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Store ``models/NAME.npz`` (e.g. ``aam``, ``mask3d``) as given."""
        self._check_open()
        if not MODEL_NAME.match(name) or name in {"pca", "phone_distance", "switching"}:
            raise ValueError(
                f"model name {name!r}: use lower-case letters, digits and _, not a built-in model"
            )
        self._models[name] = {k: np.asarray(v) for k, v in arrays.items()}

    def set_patterns(self, columns: Mapping[str, Any]) -> None:
        """Head-motion patterns as columns of :data:`PATTERN_SCHEMA` (all of them) and, when given,
        :data:`PATTERN_SCENE`."""
        self._check_open()
        missing = [c for c in PATTERN_SCHEMA.names if c not in columns]
        if missing:
            raise ValueError(f"set_patterns: missing columns {missing}")
        table = pa.table({c: columns[c] for c in PATTERN_SCHEMA.names}).cast(PATTERN_SCHEMA)
        if PATTERN_SCENE in columns:
            table = table.append_column(PATTERN_SCENE, pa.array(columns[PATTERN_SCENE], pa.int32()))
        self._patterns = table

    # commit ------------------------------------------------------------------------------------

    def commit(self) -> Path:
        """Write the tables, models and ``speaker.json``, then move the database into place
        (replacing an old one)."""
        self._check_open()
        if self._rows == 0:
            raise InputError(
                f"{self.target}: no frames to build a speaker database from; check the recordings"
            )
        if self._features is None or "pca" not in self._models or "phone_distance" not in self._models:
            raise RuntimeError("SpeakerWriter.commit: call set_features() and set_models() first")
        alpha_mode = self._finish_mouths()
        self._write_tables()
        (self._tmp / MODELS).mkdir()
        for name, arrays in self._models.items():
            write_npz(self._tmp / MODELS / f"{name}.npz", arrays)
        write_meta(self._tmp, self._meta(alpha_mode))  # last: a folder without it is not a database
        _fsync_dir(self._tmp)
        install(self.target, self._tmp)
        self._state = "committed"
        return self.target

    def _finish_mouths(self) -> str:
        """The shared alpha (when every frame has one) and the image store's attributes; the mode."""
        w, h = self.mouth_size
        if self._alpha_images is None:
            shared = self._group.create_array(
                "alpha",
                shape=(h, w),
                chunks=(h, w),
                dtype="uint8",
                compressors=self._codec,
                config=EVERY_CHUNK,
            )
            shared[...] = self.alpha
        mode = "shared" if self._alpha_images is None else "per_image"
        self._group.attrs.update({"talkinghead": "mouths", "alpha": mode, "mouth_size": [w, h]})
        return mode

    def _column(self, name: str) -> np.ndarray:
        return np.concatenate([np.asarray(u.columns[name]) for u in self._utts])

    def _per_row(self, value: str) -> np.ndarray:
        """An utterance-level attribute (``utterance``, ``kind``) repeated over its rows."""
        return np.concatenate([np.full(len(u), getattr(u, value)) for u in self._utts])

    def _write_tables(self) -> None:
        feats = self._features
        assert feats is not None
        pose = self._column("pose")
        utt = self._per_row("utterance")
        scalar = ("frame", "time", "phone", "phone_seg", "phone_prev", "phone_next", "viseme", "word")
        columns: dict[str, Any] = {
            "utterance": utt,
            **{c: self._column(c) for c in scalar},
            "expression": self._column("expression") if self._expressions is None else self._expressions[0],
            "kind": self._per_row("kind"),
            "valid": self._column("valid"),
            **{c: pose[:, i] for i, c in enumerate(POSE_COLUMNS)},
            **{k: feats[k] for k in ("mouth_width", "outer_height", "inner_height", "teeth", "tongue")},
            "pca": list_array(feats["pca"]),
            "landmarks": list_array(feats["landmarks"]),
            "image": np.arange(self._rows, dtype=np.int32),
        }
        arrays = [
            v if isinstance(v, pa.Array) else pa.array(v, type=FRAME_SCHEMA.field(k).type)
            for k, v in columns.items()
        ]
        tmp = self._tmp
        table = pa.Table.from_arrays(arrays, schema=FRAME_SCHEMA)
        if self._expressions is not None:
            table = table.append_column(SMILE_INTENSITY, pa.array(self._expressions[1], pa.float32()))
        pq.write_table(table, tmp / FRAMES, compression="zstd")
        pq.write_table(self._timings_table(), tmp / TIMINGS, compression="zstd")
        bg = {
            "utterance": utt,
            "frame": columns["frame"],
            "time": columns["time"],
            "valid": columns["valid"],
            **{c: pose[:, i] for i, c in enumerate(POSE_COLUMNS)},
        }
        table = pa.table(bg).cast(BACKGROUND_SCHEMA)
        if all("eyes" in u.columns for u in self._utts):
            table = table.append_column(BACKGROUND_EYES, pa.array(self._column("eyes"), pa.float32()))
        (tmp / BACKGROUND_POSES).parent.mkdir()
        pq.write_table(table, tmp / BACKGROUND_POSES, compression="zstd")
        pq.write_table(self._patterns, tmp / PATTERNS, compression="zstd")

    def _timings_table(self) -> pa.Table:
        rows: dict[str, list] = {name: [] for name in TIMING_SCHEMA.names}
        for u in self._utts:
            for tier, segs in (("phones", u.timing.phones), ("words", u.timing.words)):
                for i, s in enumerate(segs):
                    for k, v in zip(
                        TIMING_SCHEMA.names, (u.utterance, tier, i, s.label, s.start, s.end), strict=True
                    ):
                        rows[k].append(v)
        return pa.table(rows, schema=TIMING_SCHEMA)

    def _meta(self, alpha_mode: str) -> SpeakerMeta:
        w, h = self.mouth_size
        sources = tuple(
            Source(
                u.utterance,
                os.path.abspath(u.source),
                u.expression,
                u.kind,
                span,
                u.timing.duration,
                round(float(u.av_offset), 4),
                _start(u, self.fps),
            )
            for u, span in zip(self._utts, self._spans, strict=True)
        )
        return SpeakerMeta(
            format_version=FORMAT_VERSION,
            talkinghead_version=__version__,
            created=_dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            fps=self.fps,
            mouth_size=(w, h),
            frames=self._rows,
            utterances=len(self._utts),
            phone_set={
                "name": PHONE_SET,
                "phones": list(SAPI_PHONES),
                "visemes": {str(v): list(p) for v, p in VISEME_PHONES.items()},
            },
            sources=sources,
            backgrounds=tuple(
                {
                    "utterance": s.utterance,
                    "video": s.source,
                    "frames": s.rows[1] - s.rows[0],
                    "start": s.start,
                }
                for s in sources
            ),
            analysis=self.analysis,
            weights=self.weights,
            mouths={
                "path": MOUTHS,
                "images": "images",
                "alpha": alpha_mode,
                "dtype": "uint8",
                "chunks": [1, h, w, 3],
                "codec": f"zstd level {self._codec.level}",
                "every_chunk": True,
            },
            models={name: f"{MODELS}/{name}.npz" for name in self._models},
            tables={
                "frames": FRAMES,
                "timings": TIMINGS,
                "backgrounds": BACKGROUND_POSES,
                "patterns": PATTERNS,
            },
            columns=(*FRAME_SCHEMA.names, *((SMILE_INTENSITY,) if self._expressions is not None else ())),
        )


def _start(rows: UtteranceRows, fps: float) -> float:
    """Where in its video an utterance begins (s): its first frame's index on the database's clock."""
    frames = np.asarray(rows.columns["frame"])
    return round(float(frames[0]) / fps, 6) if len(frames) else 0.0


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directory entries atomically (Linux ``renameat2(RENAME_EXCHANGE)``); False if unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


async def _other_tasks_done(seconds: float) -> None:
    others = asyncio.all_tasks() - {asyncio.current_task()}
    if others:
        await asyncio.wait(others, timeout=seconds)


def _remove_tree(folder: Path, seconds: float = 10.0) -> None:
    """Remove ``folder`` once the image store's writes have ended: when one chunk write fails (a
    full disk), zarr raises at once while its other writes of the batch still run on its event loop,
    and each would create its folders again after an ``rmtree``."""
    # heavy: zarr is only loaded by a build; its event loop is where the writes run
    from zarr.core.sync import sync

    with contextlib.suppress(Exception):
        sync(_other_tasks_done(seconds))
    shutil.rmtree(folder, ignore_errors=True)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def install(target: Path, tmp: Path) -> None:
    """Move the finished folder ``tmp`` to ``target`` (beside it), swapping out an old one in one
    step: at every moment ``target`` is the old folder or the new one, never missing or half made."""
    if not target.exists():
        os.rename(tmp, target)
    elif _exchange(tmp, target):
        shutil.rmtree(tmp, ignore_errors=True)  # now the old database
    else:
        old = Path(
            tempfile.mkdtemp(prefix=hidden_name(target.name, OLD, room=RANDOM_PART), dir=target.parent)
        )
        os.rename(target, old / "db")
        try:
            os.rename(tmp, target)
        except OSError:
            os.rename(old / "db", target)
            raise
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(target.parent)
