"""The on-disk speaker database and the build's per-utterance cache (DESIGN.md, "Speaker database").

One speaker is one directory (format version :data:`FORMAT_VERSION`)::

    speakers/anna/
      speaker.json            format_version, fps, mouth_size [w, h], phone set, sources, backgrounds,
                              analysis settings, weights, models, mouths (image store description)
      frames.parquet          one row per recorded frame (columns: FRAME_SCHEMA)
      timings.parquet         every utterance's timed words and phones (TIMING_SCHEMA); frames refer
                              to their phone by ``phone_seg``
      mouths.zarr/            zarr v3 group: ``images`` N×H×W×3 uint8, chunks of one image, zstd;
                              ``alpha`` N×H×W uint8 (one chunk per image) or, when every frame has
                              the same mask, one shared H×W array (``speaker.json``
                              ``mouths.alpha`` says which: ``"per_image"`` or ``"shared"``)
      models/                 pca.npz (MouthPCA), phone_distance.npz (M, Eq. 2.2),
                              switching.npz (Eq. 3.1–3.2, only when both expressions were recorded),
                              aam.npz, mask3d.npz, lips_audio.npz and lips_sound.npz (the audio lip models), …
                              (arrays handed over by their builders)
      backgrounds/poses.parquet   per-frame head pose of every recorded utterance (BACKGROUND_SCHEMA);
                              the videos themselves stay where they are: ``speaker.json``
                              ``backgrounds[].video`` is their path
      patterns.parquet        head-motion patterns (PATTERN_SCHEMA; may be empty)

:class:`SpeakerWriter` builds a database in a hidden temporary directory beside the target and
renames it into place at :meth:`SpeakerWriter.commit` (an existing database is swapped out in one
step; until then it stays untouched, and an error or a crash leaves it intact). :func:`open_speaker`
checks the version and the parts and says what to do when they are old or damaged; images are read
lazily, straight from their chunk files (:mod:`talkinghead.database.chunks`). :func:`info`
summarises a database (``talkinghead info``).

The build caches each analysed utterance as one ``.npz`` (:class:`UtteranceResult`,
:func:`save_utterance`, :func:`load_utterance`, :func:`list_finished`), named by a stable hash of its
source path and the analysis settings, so an interrupted build resumes where it stopped.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import datetime as _dt
import hashlib
import json
import os
import re
import shutil
import tempfile
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from talkinghead import __version__
from talkinghead.database.chunks import direct_chunks
from talkinghead.errors import InputError
from talkinghead.files import atomic_path, umask
from talkinghead.speech.lipmodel import LipModel
from talkinghead.speech.phones import PHONE_INDEX, PHONE_VISEME, SAPI_PHONES, VISEME_PHONES
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.vision.features import (
    LipGeometry,
    MouthPCA,
    PhoneDistances,
    SwitchingMatrix,
    Visibility,
    VisualWeights,
    phone_distance_matrix,
    switching_matrix,
)

FORMAT_VERSION = 1
"""Version of the directory format; readers refuse any other."""
CACHE_VERSION = 1
"""Version of the per-utterance cache; part of every cache key, so a new version re-analyses."""

SPEAKER_JSON = "speaker.json"
FRAMES = "frames.parquet"
TIMINGS = "timings.parquet"
MOUTHS = "mouths.zarr"
MODELS = "models"
LIP_MODEL = "lips_audio"
"""``models/lips_audio.npz``: the audio lip model's arrays and its held-out predictions of every row."""
LIP_SOUND_MODEL = "lips_sound"
"""``models/lips_sound.npz``: the same from the sound alone, for speech whose phones were recognised."""
BACKGROUND_POSES = "backgrounds/poses.parquet"
PATTERNS = "patterns.parquet"
POSE_COLUMNS = ("rx", "ry", "rz", "tx", "ty", "tz")
"""Head pose per frame: Euler angles rx, ry, rz (rad; rx > 0 bows, ry > 0 turns the nose to the image's left, rz > 0 tilts clockwise) and translation, as ``vision.pose`` estimates them."""
PHONE_SET = "SAPI 5.1 American English (43 phones, 22 visemes, Table 2.1)"

_F32 = pa.float32()
_F64 = pa.float64()
FRAME_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),  # utterance id (speaker.json sources[].utterance)
        ("frame", pa.int32()),  # frame index in its recording
        ("time", _F64),  # s, timestamp of the frame in its recording
        ("phone", pa.string()),  # SAPI phone at the frame, "sil" for silence
        ("phone_seg", pa.int32()),  # index of that phone in the utterance's phones (timings), -1: none
        ("phone_prev", pa.string()),  # phone context: the previous and next phone segments' labels
        ("phone_next", pa.string()),  # ("sil" beyond the ends of the utterance)
        ("viseme", pa.int8()),  # 1–22 (Table 2.1)
        ("word", pa.string()),  # word spoken at the frame, "" in pauses
        ("expression", pa.string()),  # "neutral", "smile", …
        ("kind", pa.string()),  # "speech" or "conversation"
        ("valid", pa.bool_()),  # the face was found
        *((c, _F64) for c in POSE_COLUMNS),
        ("mouth_width", _F32),  # pixels of the normalized mouth image
        ("outer_height", _F32),
        ("inner_height", _F32),  # 0 at a closure
        ("teeth", _F32),  # 0–1
        ("tongue", _F32),  # 0–1
        ("pca", pa.list_(_F32)),  # PCA coefficients (models/pca.npz), same length in every row
        ("landmarks", pa.list_(_F32)),  # lip landmarks x0, y0, x1, y1, … in mouth-image pixels
        ("image", pa.int32()),  # index into mouths.zarr
    ]
)
TIMING_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),
        ("tier", pa.string()),  # "phones" or "words"
        ("index", pa.int32()),  # position in its tier (phone_seg refers to it)
        ("label", pa.string()),
        ("start", _F64),
        ("end", _F64),
    ]
)
BACKGROUND_SCHEMA = pa.schema(
    [
        ("utterance", pa.string()),
        ("frame", pa.int32()),
        ("time", _F64),
        ("valid", pa.bool_()),
        *((c, _F64) for c in POSE_COLUMNS),
    ]
)
PATTERN_SCHEMA = pa.schema(
    [
        ("tag", pa.string()),  # speaking, listening, idle, nod, shake, start, end (sec. 4.1)
        ("utterance", pa.string()),  # the background sequence it comes from
        ("start", pa.int32()),  # first frame
        ("end", pa.int32()),  # last frame + 1
        ("start_time", _F64),
        ("end_time", _F64),
        ("mean_speed_r", _F64),  # mean |v_R| (Eq. 4.2–4.4), rad/s
        ("mean_speed_t", _F64),  # mean |v_T|
        ("mean_accel_r", _F64),  # mean |a_R| (Eq. 4.5–4.7)
        ("mean_accel_t", _F64),
    ]
)
_MODEL_NAME = re.compile(r"^[a-z][a-z0-9_]*$")


def _rebuild(path: Path | str) -> str:
    return f"rebuild it with `talkinghead build RECORDINGS -o {path}`"


def _damaged(path: Path, what: str) -> InputError:
    return InputError(f"{path}: the speaker database is damaged: {what}; {_rebuild(path)}")


# --------------------------------------------------------------------------------------------------
# the per-utterance cache of the build


@dataclass(frozen=True, eq=False)
class UtteranceResult:
    """Everything the per-utterance analysis found in one recording (the build's resumable unit).

    Per frame (``N`` rows): ``time`` (s, float64), ``phone`` (SAPI), ``word`` (``""`` in pauses),
    ``valid`` (face found), ``pose`` ``(N, 6)`` (``rx ry rz tx ty tz``), ``landmarks`` ``(N, L, D)``
    float32 (the 478×3 face mesh or lip points only), ``mouths`` ``(N, H, W, 3)`` uint8 normalized
    mouth images with ``alpha`` ``(N, H, W)`` uint8, ``frame`` (index in the recording; default
    ``0 … N−1``). ``timing`` is ``Timing.to_dict()`` of the utterance, on the video's clock;
    ``av_offset`` how much later the recording's sound came than its mouth (s; the build moved the
    timing by it, :mod:`talkinghead.database.avsync`; 0 when in sync).
    """

    utterance: str
    source: str
    expression: str
    kind: str
    fps: float
    time: np.ndarray
    phone: np.ndarray
    word: np.ndarray
    valid: np.ndarray
    pose: np.ndarray
    landmarks: np.ndarray
    mouths: np.ndarray
    alpha: np.ndarray
    timing: dict
    frame: np.ndarray | None = None
    av_offset: float = 0.0

    def __post_init__(self) -> None:
        n = len(np.asarray(self.time))
        conv = {
            "time": np.asarray(self.time, dtype=np.float64),
            "phone": np.asarray(self.phone).astype(str),
            "word": np.asarray(self.word).astype(str),
            "valid": np.asarray(self.valid, dtype=bool),
            "pose": np.asarray(self.pose, dtype=np.float64),
            "landmarks": np.asarray(self.landmarks, dtype=np.float32),
            "mouths": np.asarray(self.mouths),
            "alpha": np.asarray(self.alpha),
            "frame": np.arange(n, dtype=np.int32)
            if self.frame is None
            else np.asarray(self.frame, dtype=np.int32),
        }
        for name, value in conv.items():
            if len(value) != n:
                raise ValueError(
                    f"UtteranceResult {self.utterance!r}: {name} has {len(value)} rows, time has {n}"
                )
            object.__setattr__(self, name, value)
        if self.pose.shape != (n, 6):
            raise ValueError(
                f"UtteranceResult {self.utterance!r}: pose must be (N, 6), got {self.pose.shape}"
            )
        if self.mouths.ndim != 4 or self.mouths.shape[3] != 3 or self.mouths.dtype != np.uint8:
            raise ValueError(f"UtteranceResult {self.utterance!r}: mouths must be (N, H, W, 3) uint8")
        if self.alpha.shape != self.mouths.shape[:3] or self.alpha.dtype != np.uint8:
            raise ValueError(f"UtteranceResult {self.utterance!r}: alpha must be (N, H, W) uint8")
        if self.landmarks.ndim != 3:
            raise ValueError(f"UtteranceResult {self.utterance!r}: landmarks must be (N, L, D)")
        object.__setattr__(self, "fps", float(self.fps))
        object.__setattr__(self, "timing", dict(self.timing))

    def __len__(self) -> int:
        return len(self.time)

    def timing_value(self) -> Timing:
        return Timing.from_dict(self.timing)


@dataclass(frozen=True)
class CacheEntry:
    """A finished utterance in a build cache (:func:`list_finished`)."""

    key: str
    path: Path
    utterance: str
    source: str
    frames: int


_ARRAYS = ("time", "phone", "word", "valid", "pose", "landmarks", "mouths", "alpha", "frame")


def cache_key(source: str | os.PathLike, settings: Mapping[str, Any]) -> str:
    """Stable hash of the absolute source path, the analysis settings and :data:`CACHE_VERSION`."""
    text = json.dumps(
        {"cache_version": CACHE_VERSION, "source": os.path.abspath(source), "settings": settings},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def cache_path(directory: str | os.PathLike, source: str | os.PathLike, settings: Mapping[str, Any]) -> Path:
    """``DIR/<source stem>-<cache_key>.npz`` (the stem only makes the folder readable)."""
    stem = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(source).stem)[:40] or "utterance"
    return Path(directory) / f"{stem}-{cache_key(source, settings)}.npz"


def save_utterance(
    directory: str | os.PathLike, result: UtteranceResult, settings: Mapping[str, Any]
) -> Path:
    """Write ``result`` to the cache folder atomically (compressed ``.npz``); returns its path."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    path = cache_path(d, result.source, settings)
    meta = {
        "cache_version": CACHE_VERSION,
        "key": cache_key(result.source, settings),
        "utterance": result.utterance,
        "source": os.path.abspath(result.source),
        "expression": result.expression,
        "kind": result.kind,
        "fps": result.fps,
        "frames": len(result),
        "timing": result.timing,
        "av_offset": result.av_offset,
        "settings": settings,
    }
    arrays = {name: getattr(result, name) for name in _ARRAYS}
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta, default=str)), **arrays)
    return path


def _read_meta(z: Any) -> dict:
    meta = json.loads(str(z["meta"]))
    if not isinstance(meta, dict):
        raise ValueError("meta is not an object")
    return meta


def read_utterance(path: str | os.PathLike) -> UtteranceResult:
    """Read one cache file; a damaged one raises :class:`InputError` (delete it and build again)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = _read_meta(z)
            arrays = {name: z[name] for name in _ARRAYS}
        return UtteranceResult(
            utterance=meta["utterance"],
            source=meta["source"],
            expression=meta["expression"],
            kind=meta["kind"],
            fps=meta["fps"],
            timing=meta["timing"],
            av_offset=float(meta.get("av_offset", 0.0)),
            **arrays,
        )
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(
            f"{path}: the cached analysis is damaged ({type(e).__name__}: {e}); delete it and run the build again"
        ) from None


def load_utterance(
    directory: str | os.PathLike, source: str | os.PathLike, settings: Mapping[str, Any]
) -> UtteranceResult | None:
    """The cached analysis of ``source`` under ``settings``, or ``None`` when it was not finished."""
    path = cache_path(directory, source, settings)
    if not path.is_file():
        return None
    return read_utterance(path)


def list_finished(directory: str | os.PathLike) -> tuple[CacheEntry, ...]:
    """Finished utterances in a cache folder (only their headers are read), by utterance id.
    Unreadable files and files of another cache version are skipped: they will be analysed again."""
    d = Path(directory)
    if not d.is_dir():
        return ()
    out = []
    for path in sorted(d.glob("*.npz")):
        if path.name.startswith("."):
            continue
        try:
            with np.load(path, allow_pickle=False) as z:
                meta = _read_meta(z)
            if meta.get("cache_version") != CACHE_VERSION:
                continue
            out.append(CacheEntry(meta["key"], path, meta["utterance"], meta["source"], int(meta["frames"])))
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            continue
    return tuple(sorted(out, key=lambda e: (e.utterance, e.key)))


# --------------------------------------------------------------------------------------------------
# frames table


@dataclass(frozen=True, eq=False)
class Frames:
    """The columns of ``frames.parquet`` as numpy arrays (strings as numpy ``str``), row = frame."""

    utterance: np.ndarray
    frame: np.ndarray
    time: np.ndarray
    phone: np.ndarray
    phone_seg: np.ndarray
    phone_prev: np.ndarray
    phone_next: np.ndarray
    viseme: np.ndarray
    word: np.ndarray
    expression: np.ndarray
    kind: np.ndarray
    valid: np.ndarray
    pose: np.ndarray
    """``(N, 6)``: ``rx ry rz tx ty tz``."""
    mouth_width: np.ndarray
    outer_height: np.ndarray
    inner_height: np.ndarray
    teeth: np.ndarray
    tongue: np.ndarray
    pca: np.ndarray
    """``(N, C)`` float32."""
    landmarks: np.ndarray
    """``(N, L, 2)`` float32."""
    image: np.ndarray

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def phone_index(self) -> np.ndarray:
        """Row of each frame's phone in ``SAPI_PHONES`` (and in the matrix ``M``)."""
        uniq, inv = np.unique(self.phone, return_inverse=True)
        return np.array([PHONE_INDEX[p] for p in uniq], dtype=np.int16)[inv]

    @property
    def geometry(self) -> LipGeometry:
        return LipGeometry(self.mouth_width, self.outer_height, self.inner_height)

    @property
    def visibility(self) -> Visibility:
        return Visibility(self.teeth, self.tongue)


def _strings(col: pa.ChunkedArray) -> np.ndarray:
    return np.asarray(col.to_numpy(zero_copy_only=False)).astype(str)


def _fixed_lists(col: pa.ChunkedArray, name: str, path: Path) -> np.ndarray:
    lengths = pc.list_value_length(col).to_numpy(zero_copy_only=False)
    n = len(lengths)
    if n == 0:
        return np.zeros((0, 0), np.float32)
    if np.any(lengths != lengths[0]):
        raise _damaged(path, f"column {name!r} has lists of different lengths")
    return pc.list_flatten(col).to_numpy(zero_copy_only=False).astype(np.float32).reshape(n, int(lengths[0]))


def frames_from_table(table: pa.Table, path: Path = Path("?")) -> Frames:
    """:class:`Frames` of a ``frames.parquet`` table."""
    missing = [c for c in FRAME_SCHEMA.names if c not in table.column_names]
    if missing:
        raise _damaged(path, f"{FRAMES} lacks the columns {missing}")

    def num(name: str, dtype: Any) -> np.ndarray:
        return table.column(name).to_numpy(zero_copy_only=False).astype(dtype)

    lm = _fixed_lists(table.column("landmarks"), "landmarks", path)
    return Frames(
        utterance=_strings(table.column("utterance")),
        frame=num("frame", np.int32),
        time=num("time", np.float64),
        phone=_strings(table.column("phone")),
        phone_seg=num("phone_seg", np.int32),
        phone_prev=_strings(table.column("phone_prev")),
        phone_next=_strings(table.column("phone_next")),
        viseme=num("viseme", np.int8),
        word=_strings(table.column("word")),
        expression=_strings(table.column("expression")),
        kind=_strings(table.column("kind")),
        valid=num("valid", bool),
        pose=np.column_stack([num(c, np.float64) for c in POSE_COLUMNS]).reshape(-1, 6),
        mouth_width=num("mouth_width", np.float32),
        outer_height=num("outer_height", np.float32),
        inner_height=num("inner_height", np.float32),
        teeth=num("teeth", np.float32),
        tongue=num("tongue", np.float32),
        pca=_fixed_lists(table.column("pca"), "pca", path),
        landmarks=lm.reshape(len(lm), -1, 2),
        image=num("image", np.int32),
    )


def _list_array(values: np.ndarray) -> pa.Array:
    """``list<float32>`` column of the rows of ``values`` ``(N, …)``, flattened."""
    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(len(values), -1)
    offsets = np.arange(len(flat) + 1, dtype=np.int32) * flat.shape[1]
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat.ravel()))


def phone_segments(timing: Timing, time: np.ndarray, phone: np.ndarray, fps: float) -> np.ndarray:
    """Index of every frame's phone in ``timing.phones`` (``-1`` where none matches).

    The segment holding the frame centre ``time + 0.5 / fps`` (as :meth:`Timing.phones_at_frames`)
    is taken when its label is the frame's phone, else a neighbouring segment with that label.
    """
    if not timing.phones:
        return np.full(len(time), -1, dtype=np.int32)
    starts = np.array([s.start for s in timing.phones])
    labels = np.array([s.label for s in timing.phones])
    j = np.clip(np.searchsorted(starts, np.asarray(time) + 0.5 / fps, side="right") - 1, 0, len(starts) - 1)
    ok = labels[j] == phone
    for off in (-1, 1):
        cand = np.clip(j + off, 0, len(starts) - 1)
        fix = ~ok & (labels[cand] == phone)
        j = np.where(fix, cand, j)
        ok |= fix
    return np.where(ok, j, -1).astype(np.int32)


# --------------------------------------------------------------------------------------------------
# writing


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


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    with open(path, "w", encoding="utf-8") as f:
        json.dump(data, f, indent=1, default=str)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())


def _save_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    with open(path, "wb") as f:
        np.savez(f, **arrays)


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
            for result in results:
                w.add_utterance(result)
            pca = fit_mouth_pca(w.images, w.alpha)            # the images written so far (zarr)
            w.set_pca(pca)
            w.set_features(pca=pca.transform(w.images, w.alpha), geometry=..., visibility=...,
                           landmarks=...)
            w.commit()

    Rows are numbered in the order of :meth:`add_utterance`; row ``i`` is image ``i``. The phone
    distance matrix (Eq. 2.2) and, when the frames have both ``neutral`` and ``smile`` expressions,
    the switching matrix (Eq. 3.1) are computed at commit unless set before. A writer that is
    killed leaves its hidden temporary folder (``.NAME.building-*``) beside the target.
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
        self.target = check_target(target)
        parent = self.target.parent
        if fps <= 0:
            raise InputError(f"fps must be positive, got {fps}")
        self.fps = float(fps)
        self.mouth_size = (int(mouth_size[0]), int(mouth_size[1]))
        self.analysis = dict(analysis or {})
        self.weights = {"visual": dataclasses.asdict(VisualWeights()), **dict(weights or {})}
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.building-", dir=parent))
        self._tmp.chmod(0o777 & ~umask())  # mkdtemp makes it private; the database is an ordinary folder
        self._state = "open"
        w, h = self.mouth_size
        import zarr
        from zarr.codecs import ZstdCodec

        self._codec = ZstdCodec(level=compression_level)
        self._group = zarr.open_group(self._tmp / MOUTHS, mode="w")
        self._images = self._group.create_array(
            "images", shape=(0, h, w, 3), chunks=(1, h, w, 3), dtype="uint8", compressors=self._codec
        )
        self._alpha_shared: np.ndarray | None = None
        self._alpha_images: Any = None
        self._utts: list[dict[str, Any]] = []
        self._rows = 0
        self._features: dict[str, np.ndarray] | None = None
        self._models: dict[str, dict[str, np.ndarray]] = {}
        self._pca: MouthPCA | None = None
        self._phone_distance: PhoneDistances | None = None
        self._switching: SwitchingMatrix | None = None
        self._patterns: pa.Table = PATTERN_SCHEMA.empty_table()

    # context manager ---------------------------------------------------------------------------

    def __enter__(self) -> SpeakerWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        if self._state == "open":
            self.abort()

    def abort(self) -> None:
        """Throw the temporary directory away; the target is untouched."""
        if self._state == "open":
            self._state = "aborted"
            shutil.rmtree(self._tmp, ignore_errors=True)

    def _check_open(self) -> None:
        if self._state != "open":
            raise RuntimeError(f"SpeakerWriter for {self.target} is {self._state}")

    # content -----------------------------------------------------------------------------------

    @property
    def rows(self) -> int:
        """Frames added so far."""
        return self._rows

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

    def add_utterance(self, result: UtteranceResult, expressions: np.ndarray | None = None) -> slice:
        """Append one analysed utterance: its images, alpha and per-frame columns. Returns its rows.

        ``expressions`` optionally labels each frame (a ``smile_after`` take is neutral while it
        speaks and smiling after); by default every frame has the utterance's expression.
        """
        self._check_open()
        if expressions is not None and len(expressions) != len(result):
            raise ValueError(f"expressions has {len(expressions)} rows, the utterance {len(result)}")
        if any(u["utterance"] == result.utterance for u in self._utts):
            raise InputError(
                f"utterance id {result.utterance!r} ({result.source}) is used twice; ids must be unique"
            )
        if abs(result.fps - self.fps) > 1e-6:
            raise InputError(
                f"{result.source}: recorded at {result.fps:g} fps, the database is {self.fps:g} fps; "
                "convert the recordings to one frame rate"
            )
        w, h = self.mouth_size
        if result.mouths.shape[1:3] != (h, w):
            got = result.mouths.shape
            raise InputError(
                f"{result.source}: mouth images are {got[2]}×{got[1]}, the database's are {w}×{h}"
            )
        uniq, inv = np.unique(result.phone, return_inverse=True)
        bad = [p for p in uniq if p not in PHONE_VISEME]
        if bad:
            raise InputError(
                f"{result.source}: unknown phones {bad}; SAPI phones are: {' '.join(SAPI_PHONES)}"
            )
        n = len(result)
        timing = result.timing_value()
        seg = phone_segments(timing, result.time, result.phone, result.fps)
        labels = np.array([s.label for s in timing.phones] + [SILENCE])  # labels[len] = sil
        prev = np.where(seg >= 1, labels[np.maximum(seg - 1, 0)], SILENCE)
        nxt = np.where(seg >= 0, labels[seg + 1], SILENCE)
        if n:
            self._images.append(result.mouths, axis=0)
            self._add_alpha(result.alpha)
        self._utts.append(
            {
                "utterance": result.utterance,
                "source": os.path.abspath(result.source),
                "expression": result.expression,
                "kind": result.kind,
                "rows": (self._rows, self._rows + n),
                "timing": timing,
                "av_offset": float(result.av_offset),
                "columns": {
                    "frame": result.frame,
                    "time": result.time,
                    "phone": result.phone,
                    "phone_seg": seg,
                    "phone_prev": prev,
                    "phone_next": nxt,
                    "viseme": np.array([PHONE_VISEME[p] for p in uniq], dtype=np.int8)[inv],
                    "word": result.word,
                    "valid": result.valid,
                    "pose": result.pose,
                    "expression": np.full(n, result.expression)
                    if expressions is None
                    else np.asarray(expressions).astype(str),
                },
            }
        )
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
                "alpha", shape=(0, h, w), chunks=(1, h, w), dtype="uint8", compressors=self._codec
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

    def set_pca(self, pca: MouthPCA) -> None:
        self._check_open()
        self._pca = pca

    def set_phone_distance(self, distances: PhoneDistances) -> None:
        self._check_open()
        if distances.phones != SAPI_PHONES:
            raise ValueError("the phone distance matrix must be in SAPI_PHONES order")
        self._phone_distance = distances

    def set_switching(self, matrix: SwitchingMatrix) -> None:
        self._check_open()
        self._switching = matrix

    def add_model(self, name: str, arrays: Mapping[str, np.ndarray]) -> None:
        """Store ``models/NAME.npz`` (e.g. ``aam``, ``mask3d``) as given."""
        self._check_open()
        if not _MODEL_NAME.match(name) or name in {"pca", "phone_distance", "switching"}:
            raise ValueError(
                f"model name {name!r}: use lower-case letters, digits and _, not a built-in model"
            )
        self._models[name] = {k: np.asarray(v) for k, v in arrays.items()}

    def set_patterns(self, columns: Mapping[str, Any]) -> None:
        """Head-motion patterns as columns of :data:`PATTERN_SCHEMA` (all of them)."""
        self._check_open()
        missing = [c for c in PATTERN_SCHEMA.names if c not in columns]
        if missing:
            raise ValueError(f"set_patterns: missing columns {missing}")
        self._patterns = pa.table({c: columns[c] for c in PATTERN_SCHEMA.names}).cast(PATTERN_SCHEMA)

    # commit ------------------------------------------------------------------------------------

    def _column(self, name: str) -> np.ndarray:
        return np.concatenate([u["columns"][name] for u in self._utts])

    def commit(self) -> Path:
        """Write the tables and models, then move the database into place (replacing an old one)."""
        self._check_open()
        if self._rows == 0:
            raise InputError(
                f"{self.target}: no frames to build a speaker database from; check the recordings"
            )
        if self._features is None or self._pca is None:
            raise RuntimeError("SpeakerWriter.commit: call set_features() and set_pca() first")
        tmp = self._tmp
        feats = self._features
        n = self._rows
        w, h = self.mouth_size
        if self._alpha_images is None:
            shared = self._group.create_array(
                "alpha", shape=(h, w), chunks=(h, w), dtype="uint8", compressors=self._codec
            )
            shared[...] = self.alpha
        alpha_mode = "shared" if self._alpha_images is None else "per_image"
        self._group.attrs.update({"talkinghead": "mouths", "alpha": alpha_mode, "mouth_size": [w, h]})

        utt_col = np.concatenate([np.full(u["rows"][1] - u["rows"][0], u["utterance"]) for u in self._utts])
        expr = np.concatenate([u["columns"]["expression"] for u in self._utts])
        kind = np.concatenate([np.full(u["rows"][1] - u["rows"][0], u["kind"]) for u in self._utts])
        pose = self._column("pose")
        phone = self._column("phone")
        valid = self._column("valid")
        frame = self._column("frame")
        columns: dict[str, Any] = {
            "utterance": utt_col,
            "frame": frame,
            "time": self._column("time"),
            "phone": phone,
            "phone_seg": self._column("phone_seg"),
            "phone_prev": self._column("phone_prev"),
            "phone_next": self._column("phone_next"),
            "viseme": self._column("viseme"),
            "word": self._column("word"),
            "expression": expr,
            "kind": kind,
            "valid": valid,
            **{c: pose[:, i] for i, c in enumerate(POSE_COLUMNS)},
            **{k: feats[k] for k in ("mouth_width", "outer_height", "inner_height", "teeth", "tongue")},
            "pca": _list_array(feats["pca"]),
            "landmarks": _list_array(feats["landmarks"]),
            "image": np.arange(n, dtype=np.int32),
        }
        arrays = [
            v if isinstance(v, pa.Array) else pa.array(v, type=FRAME_SCHEMA.field(k).type)
            for k, v in columns.items()
        ]
        pq.write_table(pa.Table.from_arrays(arrays, schema=FRAME_SCHEMA), tmp / FRAMES, compression="zstd")
        pq.write_table(self._timings_table(), tmp / TIMINGS, compression="zstd")
        bg = {
            "utterance": utt_col,
            "frame": frame,
            "time": columns["time"],
            "valid": valid,
            **{c: pose[:, i] for i, c in enumerate(POSE_COLUMNS)},
        }
        (tmp / BACKGROUND_POSES).parent.mkdir()
        pq.write_table(pa.table(bg).cast(BACKGROUND_SCHEMA), tmp / BACKGROUND_POSES, compression="zstd")
        pq.write_table(self._patterns, tmp / PATTERNS, compression="zstd")

        pdist = self._phone_distance or phone_distance_matrix(
            phone, feats["pca"], SAPI_PHONES, PHONE_VISEME, valid=valid
        )
        switching = self._switching
        if switching is None and {"neutral", "smile"} <= set(np.unique(expr[valid]).tolist()):
            switching = switching_matrix(
                feats["pca"], columns["viseme"], expr, utterances=utt_col, frames=frame, valid=valid
            )
        models = {"pca": self._pca.to_arrays(), "phone_distance": pdist.to_arrays(), **self._models}
        if switching is not None:
            models["switching"] = switching.to_arrays()
        (tmp / MODELS).mkdir()
        for name, arr in models.items():
            _save_npz(tmp / MODELS / f"{name}.npz", arr)

        meta = {
            "format_version": FORMAT_VERSION,
            "talkinghead_version": __version__,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "fps": self.fps,
            "mouth_size": [w, h],
            "frames": n,
            "utterances": len(self._utts),
            "phone_set": {
                "name": PHONE_SET,
                "phones": list(SAPI_PHONES),
                "visemes": {str(v): list(p) for v, p in VISEME_PHONES.items()},
            },
            "sources": [
                {
                    "utterance": u["utterance"],
                    "source": u["source"],
                    "expression": u["expression"],
                    "kind": u["kind"],
                    "rows": list(u["rows"]),
                    "duration": u["timing"].duration,
                    "av_offset_s": round(u["av_offset"], 4),
                }
                for u in self._utts
            ],
            "backgrounds": [
                {"utterance": u["utterance"], "video": u["source"], "frames": u["rows"][1] - u["rows"][0]}
                for u in self._utts
            ],
            "analysis": self.analysis,
            "weights": self.weights,
            "mouths": {
                "path": MOUTHS,
                "images": "images",
                "alpha": alpha_mode,
                "dtype": "uint8",
                "chunks": [1, h, w, 3],
                "codec": f"zstd level {self._codec.level}",
            },
            "models": {name: f"{MODELS}/{name}.npz" for name in models},
            "tables": {
                "frames": FRAMES,
                "timings": TIMINGS,
                "backgrounds": BACKGROUND_POSES,
                "patterns": PATTERNS,
            },
            "columns": FRAME_SCHEMA.names,
        }
        _write_json(tmp / SPEAKER_JSON, meta)  # last: a folder without it is not a database
        _fsync_dir(tmp)
        self._install()
        self._state = "committed"
        return self.target

    def _timings_table(self) -> pa.Table:
        rows: dict[str, list] = {name: [] for name in TIMING_SCHEMA.names}
        for u in self._utts:
            for tier, segs in (("phones", u["timing"].phones), ("words", u["timing"].words)):
                for i, s in enumerate(segs):
                    for k, v in zip(
                        TIMING_SCHEMA.names, (u["utterance"], tier, i, s.label, s.start, s.end), strict=True
                    ):
                        rows[k].append(v)
        return pa.table(rows, schema=TIMING_SCHEMA)

    def _install(self) -> None:
        target, tmp = self.target, self._tmp
        if not target.exists():
            os.rename(tmp, target)
        elif _exchange(tmp, target):
            shutil.rmtree(tmp, ignore_errors=True)  # now the old database
        else:
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.rename(target, old / "db")
            try:
                os.rename(tmp, target)
            except OSError:
                os.rename(old / "db", target)
                raise
            shutil.rmtree(old, ignore_errors=True)
        _fsync_dir(target.parent)


# --------------------------------------------------------------------------------------------------
# reading


@dataclass(frozen=True, eq=False)
class Speaker:
    """An opened speaker database (read-only). ``frames`` and ``table`` are in memory; images and
    models are read on demand. Valid as long as the directory is not replaced."""

    path: Path
    meta: dict
    frames: Frames
    table: pa.Table
    images: Any
    """``(N, H, W, 3)`` uint8, read-only: a zarr array, or the :class:`~talkinghead.database.chunks.
    DirectChunks` reading its chunk files (the store's own layout); ``images[i]`` reads one image."""
    alpha: Any
    """``(N, H, W)`` uint8 (like :attr:`images`), or one shared ``(H, W)`` numpy mask."""

    @property
    def format_version(self) -> int:
        return int(self.meta["format_version"])

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def mouth_size(self) -> tuple[int, int]:
        """``(width, height)`` of the mouth images."""
        w, h = self.meta["mouth_size"]
        return int(w), int(h)

    @property
    def analysis_settings(self) -> dict[str, Any]:
        """The build's analysis settings (``BuildSettings.as_dict()``; empty for old databases)."""
        return dict(self.meta.get("analysis", {}).get("settings", {}))

    @property
    def view_mouth_width(self) -> float:
        """View pixels between the corners of a closed neutral mouth (the normalized view's scale)."""
        return float(self.analysis_settings.get("mouth_width", self.meta.get("mouth_width", 60.0)))

    def mask(self) -> Any:
        """The speaker's 3D mask (:class:`~talkinghead.vision.pose.FaceMask`) as the build made it.

        Databases built before ``mask3d`` stored ``mouth_width`` fall back to the mean mesh's
        frontal mouth-corner distance."""
        from talkinghead.vision.pose import FaceMask

        arrays = self.model("mask3d")
        points = np.asarray(arrays["points"], np.float32)
        if points.shape != (478, 3) or "rigid" not in arrays:
            raise InputError(f"{self.path}: the mask3d model is damaged; rebuild the speaker database")
        if "mouth_width" in arrays:
            corners = float(arrays["mouth_width"])
        else:
            corners = float(np.linalg.norm(points[291, :2] - points[61, :2]))
        return FaceMask(
            points=points,
            rigid=np.asarray(arrays["rigid"], np.int64),
            frames=int(arrays.get("frames", 0)),
            mouth_width=corners,
        )

    @property
    def utterances(self) -> tuple[str, ...]:
        return tuple(s["utterance"] for s in self.meta["sources"])

    def __len__(self) -> int:
        return len(self.frames)

    def mouths(self, index: Any) -> tuple[np.ndarray, np.ndarray]:
        """Images ``(n, H, W, 3)`` and alpha ``(n, H, W)`` of frame rows ``index`` (int, slice, ints)."""
        idx = np.atleast_1d(self.frames.image[index]).astype(np.int64)
        uniq, inv = np.unique(idx, return_inverse=True)
        return np.asarray(self.images.oindex[uniq])[inv], self._alphas(uniq, inv)

    def alphas(self, index: Any) -> np.ndarray:
        """The alpha ``(n, H, W)`` of frame rows ``index`` alone (their images are not read)."""
        idx = np.atleast_1d(self.frames.image[index]).astype(np.int64)
        uniq, inv = np.unique(idx, return_inverse=True)
        return self._alphas(uniq, inv)

    def _alphas(self, uniq: np.ndarray, inv: np.ndarray) -> np.ndarray:
        if getattr(self.alpha, "ndim", 0) == 2:
            return np.broadcast_to(np.asarray(self.alpha), (len(inv), *self.alpha.shape)).copy()
        return np.asarray(self.alpha.oindex[uniq])[inv]

    def model(self, name: str) -> dict[str, np.ndarray]:
        """The arrays of ``models/NAME.npz``."""
        rel = self.meta.get("models", {}).get(name)
        if rel is None:
            raise InputError(
                f"{self.path}: the speaker database has no {name!r} model "
                f"(it has: {', '.join(self.meta.get('models', {})) or 'none'}); {_rebuild(self.path)}"
            )
        try:
            with np.load(self.path / rel, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
            raise _damaged(self.path, f"{rel} is unreadable ({e})") from None

    def pca(self) -> MouthPCA:
        return MouthPCA.from_arrays(self.model("pca"))

    def phone_distance(self) -> PhoneDistances:
        return PhoneDistances.from_arrays(self.model("phone_distance"))

    def lip_model(self, recognised: bool = False) -> LipModel | None:
        """The audio lip model (:mod:`talkinghead.speech.lipmodel`) for speech with aligned phones,
        or with ``recognised`` the sound-only one for speech whose phones were recognised; ``None``
        when the database has none (built before it existed, or from too little speech)."""
        name = LIP_SOUND_MODEL if recognised else LIP_MODEL
        if name not in self.meta.get("models", {}):
            return None
        return LipModel.from_arrays(self.model(name))

    def held_out_lip_heights(self) -> np.ndarray | None:
        """``(N, 2)`` each row's outer and inner lip height predicted from its sound and phones by the
        lip model fitted without its utterance's fold (NaN where the utterance had no speech), or
        ``None`` without a model."""
        if LIP_MODEL not in self.meta.get("models", {}):
            return None
        return np.asarray(self.model(LIP_MODEL)["held_out"], dtype=np.float64)

    def switching(self) -> SwitchingMatrix | None:
        """The switching matrix (Eq. 3.1–3.2), or ``None`` when the database has one expression."""
        if "switching" not in self.meta.get("models", {}):
            return None
        return SwitchingMatrix.from_arrays(self.model("switching"))

    def _table(self, rel: str, schema: pa.Schema) -> pa.Table:
        try:
            t = pq.read_table(self.path / rel)
        except (OSError, pa.ArrowException) as e:
            raise _damaged(self.path, f"{rel} is unreadable ({e})") from None
        if not set(schema.names) <= set(t.column_names):
            raise _damaged(
                self.path, f"{rel} lacks columns {sorted(set(schema.names) - set(t.column_names))}"
            )
        return t

    def timing(self, utterance: str) -> Timing:
        """The timed words and phones of one utterance (``phone_seg`` indexes its ``phones``)."""
        t = self._table(TIMINGS, TIMING_SCHEMA)
        t = t.filter(pc.equal(t.column("utterance"), utterance))
        if utterance not in self.utterances:
            raise InputError(f"{self.path}: no utterance {utterance!r}; see `talkinghead info {self.path}`")
        tiers = {"phones": [], "words": []}
        for tier, i, label, start, end in zip(
            *(t.column(c).to_pylist() for c in ("tier", "index", "label", "start", "end")), strict=True
        ):
            tiers[tier].append((i, Segment(label, start, end)))
        phones = tuple(s for _, s in sorted(tiers["phones"], key=lambda x: x[0]))
        words = tuple(s for _, s in sorted(tiers["words"], key=lambda x: x[0]))
        src = next(s for s in self.meta["sources"] if s["utterance"] == utterance)
        return Timing(duration=float(src["duration"]), words=words, phones=phones)

    def backgrounds(self) -> pa.Table:
        """Per-frame head poses of the background sequences (``backgrounds/poses.parquet``)."""
        return self._table(BACKGROUND_POSES, BACKGROUND_SCHEMA)

    def patterns(self) -> pa.Table:
        return self._table(PATTERNS, PATTERN_SCHEMA)


def _read_meta_json(path: Path) -> dict:
    f = path / SPEAKER_JSON
    if not path.exists():
        raise InputError(
            f"{path}: no speaker database here; build one with `talkinghead build RECORDINGS -o {path}`"
        )
    if not path.is_dir():
        raise InputError(f"{path}: is a file, not a speaker database folder; give the database's folder")
    if not f.is_file():
        raise InputError(f"{path}: not a speaker database ({SPEAKER_JSON} is missing); {_rebuild(path)}")
    try:
        meta = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise _damaged(path, f"{SPEAKER_JSON} is unreadable ({e})") from None
    if not isinstance(meta, dict) or "format_version" not in meta:
        raise _damaged(path, f"{SPEAKER_JSON} has no format_version")
    version = meta["format_version"]
    if not isinstance(version, int):
        raise _damaged(path, f"{SPEAKER_JSON} has format_version {version!r}, not a number")
    if version < FORMAT_VERSION:
        raise InputError(
            f"{path}: the speaker database has format {version}, older than this talkinghead "
            f"({__version__}) reads (format {FORMAT_VERSION}); {_rebuild(path)}"
        )
    if version > FORMAT_VERSION:
        raise InputError(
            f"{path}: the speaker database has format {version}, newer than this talkinghead "
            f"({__version__}, format {FORMAT_VERSION}) reads; upgrade talkinghead"
        )
    for key in ("fps", "mouth_size", "frames", "sources", "models", "mouths"):
        if key not in meta:
            raise _damaged(path, f"{SPEAKER_JSON} lacks {key!r}")
    return meta


def open_speaker(path: str | os.PathLike) -> Speaker:
    """Open a speaker database read-only, after checking its version and its parts.

    Raises :class:`InputError` saying what to do when it is missing, of another format version,
    or damaged (missing or unreadable files, frame and image counts that disagree).
    """
    p = Path(path)
    meta = _read_meta_json(p)
    n = int(meta["frames"])
    w, h = (int(v) for v in meta["mouth_size"])
    if not (p / FRAMES).is_file():
        raise _damaged(p, f"{FRAMES} is missing")
    try:
        table = pq.read_table(p / FRAMES)
    except (OSError, pa.ArrowException) as e:
        raise _damaged(p, f"{FRAMES} is unreadable ({e})") from None
    if table.num_rows != n:
        raise _damaged(p, f"{FRAMES} has {table.num_rows} rows, {SPEAKER_JSON} says {n} frames")
    frames = frames_from_table(table, p)
    if not (p / MOUTHS).is_dir():
        raise _damaged(p, f"{MOUTHS} is missing")
    images, alpha = _open_mouths(p)
    if images.shape != (n, h, w, 3):
        raise _damaged(
            p,
            f"{MOUTHS} holds {images.shape[0]} images of shape {images.shape[1:]}, expected {n} of {(h, w, 3)}",
        )
    if alpha.shape == (h, w):
        alpha = np.asarray(alpha[...])
    elif alpha.shape != (n, h, w):
        raise _damaged(p, f"{MOUTHS} alpha has shape {alpha.shape}, expected {(n, h, w)} or {(h, w)}")
    if n and (frames.image.min() < 0 or frames.image.max() >= n):
        raise _damaged(p, f"{FRAMES} refers to images outside {MOUTHS}")
    for name, rel in meta["models"].items():
        if not (p / rel).is_file():
            raise _damaged(p, f"the {name} model ({rel}) is missing")
    return Speaker(p, meta, frames, table, images, alpha)


def _open_mouths(p: Path) -> tuple[Any, Any]:
    """The ``images`` and ``alpha`` arrays of the mouth store: read directly when they have the
    store's own layout (:mod:`talkinghead.database.chunks`, without even importing zarr), else
    through zarr."""
    images = direct_chunks(p / MOUTHS / "images")
    alpha = direct_chunks(p / MOUTHS / "alpha")
    if images is not None and alpha is not None:
        return images, alpha
    import zarr

    try:
        group = zarr.open_group(p / MOUTHS, mode="r")
        return images or group["images"], alpha or group["alpha"]
    except (OSError, KeyError, ValueError, zarr.errors.BaseZarrError) as e:
        raise _damaged(p, f"{MOUTHS} is unreadable ({type(e).__name__}: {e})") from None


def info(speaker: Speaker) -> dict[str, Any]:
    """Summary for ``talkinghead info DIR --json``.

    ``phones`` and ``visemes`` count the *valid* frames (face found) per SAPI phone (all 43, in
    ``SAPI_PHONES`` order) and per viseme 1–22; ``missing_phones`` have none (their row of ``M``
    is filled from their viseme, see :class:`PhoneDistances`). ``av_offsets``: the recordings whose
    audio–video offset the build corrected, in seconds (the sound after the mouth: positive).
    """
    f = speaker.frames
    ok = f.valid
    counts = np.bincount(f.phone_index[ok], minlength=len(SAPI_PHONES))
    vis = np.bincount(f.viseme[ok].astype(np.int64), minlength=23)
    expr, expr_n = np.unique(f.expression, return_counts=True)
    pca = speaker.pca()
    return {
        "path": str(speaker.path),
        "format_version": speaker.format_version,
        "frames": len(f),
        "valid_frames": int(ok.sum()),
        "utterances": len(speaker.utterances),
        "fps": speaker.fps,
        "mouth_size": list(speaker.mouth_size),
        "duration": round(float(sum(s.get("duration", 0.0) for s in speaker.meta["sources"])), 3),
        "expressions": {str(e): int(c) for e, c in zip(expr, expr_n, strict=True)},
        "phones": {p: int(c) for p, c in zip(SAPI_PHONES, counts, strict=True)},
        "visemes": {v: int(vis[v]) for v in range(1, 23)},
        "missing_phones": [p for p, c in zip(SAPI_PHONES, counts, strict=True) if c == 0],
        "pca_components": pca.n_components,
        "pca_explained_variance": [round(float(r), 6) for r in pca.explained_variance_ratio],
        "models": sorted(speaker.meta["models"]),
        "audio_lip_model": _lip_model_info(speaker),
        "alpha": speaker.meta["mouths"].get("alpha"),
        "av_offsets": {
            s["utterance"]: s["av_offset_s"] for s in speaker.meta["sources"] if s.get("av_offset_s")
        },
    }


def _lip_model_info(speaker: Speaker) -> dict[str, Any] | None:
    """The audio lip models' context, held-out r and kind (``kind``, ``sound_only_kind``: "network" or
    "ridge"; None for a model the database lacks)."""
    models = speaker.meta.get("models", {})
    arrays = {n: speaker.model(n) for n in (LIP_MODEL, LIP_SOUND_MODEL) if n in models}  # each read once
    if not arrays:
        return None
    out: dict[str, Any] = {"context_frames": int(next(iter(arrays.values()))["context"])}
    for prefix, name in (("", LIP_MODEL), ("sound_only_", LIP_SOUND_MODEL)):
        a = arrays.get(name)
        out[prefix + "held_out_r"] = None if a is None else round(float(a["held_out_r"]), 4)
        out[prefix + "kind"] = None if a is None else LipModel.from_arrays(a).kind
    return out


def iter_utterance_rows(speaker: Speaker) -> Iterator[tuple[str, slice]]:
    """``(utterance, rows)`` of every utterance, in database order."""
    for s in speaker.meta["sources"]:
        a, b = s["rows"]
        yield s["utterance"], slice(int(a), int(b))
