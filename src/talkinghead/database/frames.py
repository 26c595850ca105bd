"""``frames.parquet`` read into numpy: one row per recorded frame (:class:`Frames`), and the list
columns it stores its PCA coefficients and lip landmarks in."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from talkinghead.database.layout import FRAME_SCHEMA, FRAMES, POSE_COLUMNS, SMILE_INTENSITY, damaged
from talkinghead.speech.phones import PHONE_INDEX
from talkinghead.vision.geometry import LipGeometry
from talkinghead.vision.visibility import Visibility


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
    smile_intensity: np.ndarray | None = None
    """How much each frame's lips smile, 0–1 (float32); None in a database built before it was stored."""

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
        raise damaged(path, f"column {name!r} has lists of different lengths")
    return pc.list_flatten(col).to_numpy(zero_copy_only=False).astype(np.float32).reshape(n, int(lengths[0]))


def frames_from_table(table: pa.Table, path: Path = Path("?")) -> Frames:
    """:class:`Frames` of a ``frames.parquet`` table."""
    missing = [c for c in FRAME_SCHEMA.names if c not in table.column_names]
    if missing:
        raise damaged(path, f"{FRAMES} lacks the columns {missing}")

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
        smile_intensity=num(SMILE_INTENSITY, np.float32) if SMILE_INTENSITY in table.column_names else None,
    )


def list_array(values: np.ndarray) -> pa.Array:
    """``list<float32>`` column of the rows of ``values`` ``(N, …)``, flattened."""
    flat = np.ascontiguousarray(values, dtype=np.float32).reshape(len(values), -1)
    offsets = np.arange(len(flat) + 1, dtype=np.int32) * flat.shape[1]
    return pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat.ravel()))
