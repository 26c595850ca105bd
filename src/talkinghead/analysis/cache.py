"""The build's per-utterance cache: each analysed utterance as one ``.npz`` (:class:`UtteranceResult`),
named by a stable hash of its source path and the analysis settings, so an interrupted build resumes
where it stopped."""

from __future__ import annotations

import hashlib
import json
import os
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.npz import DamagedFile, check_npz, read_npz, write_npz
from talkinghead.speech.timing import Timing

CACHE_VERSION = 2
"""Version of the per-utterance cache; part of every cache key, so a new version re-analyses."""
T = TypeVar("T")


def reuse(path: Path, read: Callable[[Path], T], warn: Callable[[str], None]) -> T | None:
    """What ``read(path)`` makes of the work-folder entry an earlier build left at ``path``, or
    ``None`` when there is none. A damaged entry (``read`` raising
    :class:`~talkinghead.npz.DamagedFile`: a disk filled up, a copy cut short) is no reason to stop a
    build that can make it again: it is removed, ``warn`` is told, and ``None`` makes it anew."""
    if not path.is_file():
        return None
    try:
        return read(path)
    except DamagedFile as e:
        warn(f"{path}: a damaged entry of the build's work folder ({e.reason}); analysed again")
        path.unlink(missing_ok=True)
        return None


@dataclass(frozen=True, eq=False)
class UtteranceResult:
    """Everything the per-utterance analysis found in one recording (the build's resumable unit).

    Per frame (``N`` rows): ``time`` (s, float64), ``phone`` (SAPI), ``word`` (``""`` in pauses),
    ``valid`` (face found), ``pose`` ``(N, 6)`` (``rx ry rz tx ty tz``), ``landmarks`` ``(N, L, D)``
    float32 (the 478×3 face mesh or lip points only), ``mouths`` ``(N, H, W, 3)`` uint8 normalized
    mouth images with ``alpha`` ``(N, H, W)`` uint8, ``frame`` (index in the recording; default
    ``0 … N−1``), ``eyes`` how far the eyes are open (float32,
    :func:`~talkinghead.vision.landmarks.eye_openness`; NaN where not known). ``timing`` is
    ``Timing.to_dict()`` of the utterance, on the video's clock;
    ``av_offset`` how much later the recording's sound came than its mouth (s; the build moved the
    timing by it, :mod:`talkinghead.analysis.avsync`; 0 when in sync). ``changes`` the manifest's
    changes of expression while the take goes on (:attr:`~talkinghead.analysis.recordings.Recording.changes`).
    """

    utterance: str
    source: str
    expression: str | None  # None: not labelled (analysis.write labels it)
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
    eyes: np.ndarray | None = None
    changes: tuple[tuple[float, str], ...] = ()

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
            "eyes": np.full(n, np.nan, np.float32) if self.eyes is None else np.asarray(self.eyes, np.float32),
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
        object.__setattr__(self, "changes", tuple((float(t), str(e)) for t, e in self.changes))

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


_ARRAYS = ("time", "phone", "word", "valid", "pose", "landmarks", "mouths", "alpha", "frame", "eyes")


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
        "changes": [list(c) for c in result.changes],
        "settings": settings,
    }
    arrays = {name: getattr(result, name) for name in _ARRAYS}
    with atomic_path(path) as tmp:
        write_npz(tmp, {"meta": np.array(json.dumps(meta, default=str)), **arrays}, compressed=True)
    return path


def _read_meta(value: Any) -> dict:
    meta = json.loads(str(value))
    if not isinstance(meta, dict):
        raise ValueError("meta is not an object")
    return meta


def check_utterance(path: Path) -> Path:
    """``path`` when the cache file there holds every array of an utterance (the cheap check:
    its zip directory), else :class:`~talkinghead.npz.DamagedFile`."""
    check_npz(path, ("meta", *_ARRAYS))
    return path


def read_cached(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Some arrays of an utterance's cache file; :class:`InputError` (delete it and build again)
    when they cannot be read."""
    try:
        return read_npz(path, names)
    except DamagedFile as e:
        raise InputError(
            f"{path}: the cached analysis is damaged ({e.reason}); delete it and run the build again"
        ) from None


def read_utterance(path: str | os.PathLike) -> UtteranceResult:
    """Read one cache file; a damaged one raises :class:`InputError` (delete it and build again)."""
    arrays = read_cached(Path(path), ("meta", *_ARRAYS))
    try:
        meta = _read_meta(arrays.pop("meta"))
        return UtteranceResult(
            utterance=meta["utterance"],
            source=meta["source"],
            expression=meta["expression"],
            kind=meta["kind"],
            fps=meta["fps"],
            timing=meta["timing"],
            av_offset=float(meta.get("av_offset", 0.0)),
            changes=tuple(meta.get("changes", ())),
            **arrays,
        )
    except (ValueError, KeyError, TypeError) as e:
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
            meta = _read_meta(read_npz(path, ("meta",))["meta"])
            if meta.get("cache_version") != CACHE_VERSION:
                continue
            out.append(CacheEntry(meta["key"], path, meta["utterance"], meta["source"], int(meta["frames"])))
        except (DamagedFile, ValueError, KeyError, TypeError):
            continue
    return tuple(sorted(out, key=lambda e: (e.utterance, e.key)))
