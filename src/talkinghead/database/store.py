"""Reading a speaker database: :func:`open_speaker` checks it and gives a read-only :class:`Speaker`.

:func:`open_speaker` checks the format version and the parts and says what to do when they are old
or damaged; the frames table is read into memory, images and models on demand, the images straight
from their chunk files (:mod:`talkinghead.database.chunks`).
"""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from talkinghead.database.chunks import CheckedZarr, direct_chunks
from talkinghead.database.frames import Frames, frames_from_table
from talkinghead.database.layout import (
    BACKGROUND_EYES,
    BACKGROUND_POSES,
    BACKGROUND_SCHEMA,
    FRAMES,
    LIP_MODEL,
    LIP_SOUND_MODEL,
    MOUTHS,
    PATTERN_SCHEMA,
    PATTERNS,
    POSE_COLUMNS,
    SPEAKER_JSON,
    TIMING_SCHEMA,
    TIMINGS,
    damaged,
    rebuild_hint,
)
from talkinghead.database.meta import SpeakerMeta, read_meta
from talkinghead.errors import InputError
from talkinghead.models.phone_distance import PhoneDistances
from talkinghead.models.switching import SwitchingMatrix
from talkinghead.npz import DamagedFile, check_npz, read_npz
from talkinghead.speech.lipmodel import LipModel
from talkinghead.speech.timing import Segment, Timing
from talkinghead.vision.aam.model import AAM
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.pca import MouthPCA

T = TypeVar("T")


@dataclass(frozen=True, eq=False)
class Speaker:
    """An opened speaker database (read-only). ``frames`` and ``table`` are in memory; images and
    models are read on demand. Valid as long as the directory is not replaced."""

    path: Path
    meta: SpeakerMeta
    frames: Frames
    table: pa.Table
    images: Any
    """``(N, H, W, 3)`` uint8, read-only: a zarr array, or the :class:`~talkinghead.database.chunks.
    DirectChunks` reading its chunk files (the store's own layout); ``images[i]`` reads one image."""
    alpha: Any
    """``(N, H, W)`` uint8 (like :attr:`images`), or one shared ``(H, W)`` numpy mask."""

    @property
    def format_version(self) -> int:
        return self.meta.format_version

    @property
    def fps(self) -> float:
        return self.meta.fps

    @property
    def mouth_size(self) -> tuple[int, int]:
        """``(width, height)`` of the mouth images."""
        return self.meta.mouth_size

    @property
    def analysis_settings(self) -> dict[str, Any]:
        """The build's analysis settings (``BuildSettings.as_dict()``; empty for old databases)."""
        return self.meta.analysis_settings

    @property
    def view_mouth_width(self) -> float:
        """View pixels between the corners of a closed neutral mouth (the normalized view's scale)."""
        return self.meta.view_mouth_width

    @property
    def utterances(self) -> tuple[str, ...]:
        return self.meta.utterance_ids

    def __len__(self) -> int:
        return len(self.frames)

    def has_model(self, name: str) -> bool:
        return name in self.meta.models

    def mask(self) -> FaceMask:
        """The speaker's 3D mask as the build made it. Databases built before ``mask3d`` stored
        ``mouth_width`` fall back to the mean mesh's frontal mouth-corner distance."""
        return self.typed_model("mask3d", MODEL_TYPES["mask3d"])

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
        """The arrays of ``models/NAME.npz``, read whole (a damaged file names the database)."""
        rel = self.meta.models.get(name)
        if rel is None:
            raise InputError(
                f"{self.path}: the speaker database has no {name!r} model "
                f"(it has: {', '.join(self.meta.models) or 'none'}); {rebuild_hint(self.path)}"
            )
        try:
            return read_npz(self.path / rel)
        except DamagedFile as e:
            raise damaged(self.path, f"{rel} is unreadable ({e.reason})") from None

    def typed_model(self, name: str, make: Callable[[dict[str, np.ndarray]], T]) -> T:
        """``make(arrays)`` of ``models/NAME.npz``: the one path from a model file to a model. Arrays
        that are missing or do not fit (``make`` raising) are damage, named with the file."""
        return built_model(self.path, self.meta.models[name], name, make, self.model(name))

    def pca(self) -> MouthPCA:
        return self.typed_model("pca", MODEL_TYPES["pca"])

    def phone_distance(self) -> PhoneDistances:
        return self.typed_model("phone_distance", MODEL_TYPES["phone_distance"])

    def aam(self) -> AAM:
        """The lip AAM the build trained (``models/aam.npz``)."""
        return self.typed_model("aam", MODEL_TYPES["aam"])

    def lip_model(self, recognised: bool = False) -> LipModel | None:
        """The audio lip model (:mod:`talkinghead.speech.lipmodel`) for speech with aligned phones,
        or with ``recognised`` the sound-only one for speech whose phones were recognised; ``None``
        when the database has none (built before it existed, or from too little speech)."""
        name = LIP_SOUND_MODEL if recognised else LIP_MODEL
        return self.typed_model(name, MODEL_TYPES[name]) if self.has_model(name) else None

    def held_out_lip_heights(self) -> np.ndarray | None:
        """``(N, 2)`` each row's outer and inner lip height predicted from its sound and phones by the
        lip model fitted without its utterance's fold (NaN where the utterance had no speech), or
        ``None`` without a model."""
        if not self.has_model(LIP_MODEL):
            return None
        return self.typed_model(LIP_MODEL, lambda a: np.asarray(a["held_out"], dtype=np.float64))

    def switching(self) -> SwitchingMatrix | None:
        """The switching matrix (Eq. 3.1–3.2), or ``None`` when the database has one expression."""
        if not self.has_model("switching"):
            return None
        return self.typed_model("switching", MODEL_TYPES["switching"])

    def _table(self, rel: str, schema: pa.Schema) -> pa.Table:
        try:
            t = pq.read_table(self.path / rel)
        except (OSError, pa.ArrowException) as e:
            raise damaged(self.path, f"{rel} is unreadable ({e})") from None
        if not set(schema.names) <= set(t.column_names):
            raise damaged(self.path, f"{rel} lacks columns {sorted(set(schema.names) - set(t.column_names))}")
        return t

    def timing(self, utterance: str) -> Timing:
        """The timed words and phones of one utterance (``phone_seg`` indexes its ``phones``)."""
        t = self._table(TIMINGS, TIMING_SCHEMA)
        t = t.filter(pc.equal(t.column("utterance"), utterance))
        src = self.meta.source(utterance)
        if src is None:
            raise InputError(f"{self.path}: no utterance {utterance!r}; see `talkinghead info {self.path}`")
        tiers: dict[str, list[tuple[int, Segment]]] = {"phones": [], "words": []}
        for tier, i, label, start, end in zip(
            *(t.column(c).to_pylist() for c in ("tier", "index", "label", "start", "end")), strict=True
        ):
            tiers[tier].append((i, Segment(label, start, end)))
        phones = tuple(s for _, s in sorted(tiers["phones"], key=lambda x: x[0]))
        words = tuple(s for _, s in sorted(tiers["words"], key=lambda x: x[0]))
        return Timing(duration=src.duration, words=words, phones=phones)

    def backgrounds(self) -> pa.Table:
        """Per-frame head poses of the background sequences (``backgrounds/poses.parquet``), read once
        and kept (Arrow tables do not change)."""
        return self._backgrounds

    @functools.cached_property
    def _backgrounds(self) -> pa.Table:
        return self._table(BACKGROUND_POSES, BACKGROUND_SCHEMA)

    @functools.cached_property
    def _background_order(self) -> dict[str, np.ndarray]:
        """Per utterance, the rows of :meth:`backgrounds` that are its frames, in frame order."""
        t = self.backgrounds()
        utt = np.asarray(t.column("utterance").to_numpy(zero_copy_only=False)).astype(str)
        frame = np.asarray(t.column("frame").to_numpy(), np.int64)
        out = {}
        for u in np.unique(utt):
            sel = np.flatnonzero(utt == u)
            out[str(u)] = sel[np.argsort(frame[sel], kind="stable")]
        return out

    def background_rows(self) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
        """Per utterance: poses (F, 6) and valid flags of :meth:`backgrounds` in frame order (valid
        only where the pose is finite), and the index of its first frame in its video (on the
        database's clock). Read once and kept (the renderer, the head's track and every background
        piece ask for them): the same dict each call, not to be changed."""
        return self._background_rows

    @functools.cached_property
    def _background_rows(self) -> dict[str, tuple[np.ndarray, np.ndarray, int]]:
        t = self.backgrounds()
        frame = np.asarray(t.column("frame").to_numpy(), np.int64)
        valid = np.asarray(t.column("valid").to_numpy(zero_copy_only=False), bool)
        poses = np.stack([np.asarray(t.column(c).to_numpy(), np.float64) for c in POSE_COLUMNS], 1)
        out = {}
        for u, sel in self._background_order.items():
            ok = valid[sel] & np.isfinite(poses[sel]).all(axis=1)
            out[u] = (poses[sel], ok, int(frame[sel[0]]))
        return out

    def background_eyes(self) -> dict[str, np.ndarray]:
        """Per utterance, in the frame order of :meth:`background_rows`: how far the eyes are open in
        each frame (:data:`~talkinghead.database.layout.BACKGROUND_EYES`; all NaN in a database built
        before it, or without a face). Read once and kept, like :meth:`background_rows`."""
        return self._background_eyes

    @functools.cached_property
    def _background_eyes(self) -> dict[str, np.ndarray]:
        t = self.backgrounds()
        order = self._background_order
        if BACKGROUND_EYES not in t.column_names:
            return {u: np.full(len(sel), np.nan) for u, sel in order.items()}
        eyes = np.asarray(t.column(BACKGROUND_EYES).to_numpy(zero_copy_only=False), np.float64)
        return {u: eyes[sel] for u, sel in order.items()}

    def patterns(self) -> pa.Table:
        return self._table(PATTERNS, PATTERN_SCHEMA)

    def utterance_rows(self) -> Iterator[tuple[str, slice]]:
        """``(utterance, rows)`` of every utterance, in database order."""
        for s in self.meta.sources:
            yield s.utterance, slice(*s.rows)


def _face_mask(arrays: dict[str, np.ndarray]) -> FaceMask:
    points = np.asarray(arrays["points"], np.float32)
    if points.shape != (478, 3):
        raise ValueError(f"points of shape {points.shape}, expected (478, 3)")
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


MODEL_TYPES: dict[str, Callable[[dict[str, np.ndarray]], Any]] = {
    "pca": MouthPCA.from_arrays,
    "phone_distance": PhoneDistances.from_arrays,
    "switching": SwitchingMatrix.from_arrays,
    "aam": AAM.from_arrays,
    LIP_MODEL: LipModel.from_arrays,
    LIP_SOUND_MODEL: LipModel.from_arrays,
    "mask3d": _face_mask,
}
"""The models a :class:`Speaker` makes of its files, by name (the others it hands over as arrays)."""


def open_speaker(path: str | os.PathLike) -> Speaker:
    """Open a speaker database read-only, after checking its version and its parts.

    Raises :class:`InputError` saying what to do when it is missing, of another format version,
    or damaged (missing or unreadable files, frame and image counts that disagree).
    """
    p = Path(path)
    meta = read_meta(p)
    n = meta.frames
    w, h = meta.mouth_size
    if not (p / FRAMES).is_file():
        raise damaged(p, f"{FRAMES} is missing")
    try:
        table = pq.read_table(p / FRAMES)
    except (OSError, pa.ArrowException) as e:
        raise damaged(p, f"{FRAMES} is unreadable ({e})") from None
    if table.num_rows != n:
        raise damaged(p, f"{FRAMES} has {table.num_rows} rows, {SPEAKER_JSON} says {n} frames")
    frames = frames_from_table(table, p)
    if not (p / MOUTHS).is_dir():
        raise damaged(p, f"{MOUTHS} is missing")
    images, alpha = open_mouths(p, required_images(meta, frames))
    if images.shape != (n, h, w, 3):
        raise damaged(
            p,
            f"{MOUTHS} holds {images.shape[0]} images of shape {images.shape[1:]}, expected {n} of {(h, w, 3)}",
        )
    if alpha.shape == (h, w):
        alpha = np.asarray(alpha[...])
    elif alpha.shape != (n, h, w):
        raise damaged(p, f"{MOUTHS} alpha has shape {alpha.shape}, expected {(n, h, w)} or {(h, w)}")
    if n and (frames.image.min() < 0 or frames.image.max() >= n):
        raise damaged(p, f"{FRAMES} refers to images outside {MOUTHS}")
    _check_files(p, meta)
    return Speaker(p, meta, frames, table, images, alpha)


def _check_files(p: Path, meta: SpeakerMeta) -> None:
    """The cheap check of the files read later (a truncation loses a Parquet footer and a zip
    directory, both at the end): a damaged database fails when it is opened, not in the middle of
    a render or after a model was half used."""
    for rel in (TIMINGS, BACKGROUND_POSES, PATTERNS):
        if not (p / rel).is_file():
            raise damaged(p, f"{rel} is missing")
        try:
            pq.read_metadata(p / rel)
        except (OSError, pa.ArrowException) as e:
            raise damaged(p, f"{rel} is unreadable ({e})") from None
    try:
        json.loads((p / MOUTHS / "zarr.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise damaged(p, f"{MOUTHS}/zarr.json is missing or unreadable ({e})") from None
    for name, rel in meta.models.items():
        if not (p / rel).is_file():
            raise damaged(p, f"the {name} model ({rel}) is missing")
        try:
            check_npz(p / rel)
        except DamagedFile as e:
            raise damaged(p, f"the {name} model ({rel}) is unreadable ({e.reason})") from None


def required_images(meta: SpeakerMeta, frames: Frames) -> np.ndarray:
    """``(N,)`` bool: the images whose chunk files must be there. A build that wrote every chunk
    (``speaker.json`` ``mouths.every_chunk``) requires all; older ones left out the chunks of
    frames without a face (zarr skips chunks of its fill value), so there only the images of frames
    with a face are required."""
    if meta.mouths.get("every_chunk") is True:
        return np.ones(meta.frames, bool)
    required = np.zeros(meta.frames, bool)
    used = frames.image[frames.valid]
    required[used[(used >= 0) & (used < meta.frames)]] = True
    return required


def built_model(
    database: Path, rel: str, name: str, make: Callable[[dict[str, np.ndarray]], T], arrays: dict[str, np.ndarray]
) -> T:
    """``make(arrays)``, the model ``name`` of the file ``rel`` of ``database``; arrays that are
    missing or do not fit (``make`` raising) are damage, named with the file."""
    try:
        return make(arrays)
    except (KeyError, ValueError, TypeError, IndexError, InputError) as e:
        raise damaged(database, f"{rel} is not a usable {name} model ({e})") from None


def open_mouths(p: Path, required: np.ndarray) -> tuple[Any, Any]:
    """The ``images`` and ``alpha`` arrays of the mouth store: read directly when they have the
    store's own layout (:mod:`talkinghead.database.chunks`, without even importing zarr), else
    through zarr; either way a missing or damaged chunk of a ``required`` image is an error."""
    meta = {}
    for name in ("images", "alpha"):
        try:
            meta[name] = json.loads((p / MOUTHS / name / "zarr.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise damaged(p, f"{MOUTHS}/{name}/zarr.json is missing or unreadable ({e})") from None
    images, alpha = (direct_chunks(p / MOUTHS / n, p, required, meta[n]) for n in ("images", "alpha"))
    if images is not None and alpha is not None:
        return images, alpha
    import zarr  # heavy: only a store in another layout than the build's needs it

    try:
        group = zarr.open_group(p / MOUTHS, mode="r")
        if images is None:
            images = CheckedZarr(group["images"], f"{MOUTHS}/images", p, required)
        if alpha is None:
            a = group["alpha"]
            alpha = CheckedZarr(
                a, f"{MOUTHS}/alpha", p, required if a.ndim == 3 else np.ones(a.shape[0], bool)
            )
        return images, alpha
    except (OSError, KeyError, ValueError, zarr.errors.BaseZarrError) as e:
        raise damaged(p, f"{MOUTHS} is unreadable ({type(e).__name__}: {e})") from None
