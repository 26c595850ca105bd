"""Fast reads of whole mouth images from the store's zarr arrays.

zarr 3 spends about a millisecond of Python per chunk in its asynchronous codec pipeline, while a
mouth image is one chunk of some 37 kB that zstd decodes in a tenth of that. Rendering reads a
mouth (and its alpha) for every output frame, so the read cost most of a frame's time.
:class:`DirectChunks` reads the chunk files of an array laid out as the store writes it (regular
chunks of one image along the first axis, the default ``c/…`` chunk keys with ``/``, the codecs
``bytes`` then ``zstd``, no sharding) itself and decodes them straight into the output array.
:func:`direct_chunks` gives ``None`` for any other layout, and the caller reads through zarr; the
files stay a plain zarr store either way.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.errors import InputError


@dataclass(frozen=True)
class DirectChunks:
    """A read-only zarr 3 array of one chunk per leading index, read without zarr.

    ``self[rows]`` (an int, a slice or integer rows) and ``self.oindex[rows]`` return a new
    ``(n, *shape[1:])`` array (or ``shape[1:]`` for an int), like the zarr array they stand for. A
    chunk file that is absent holds the fill value (zarr does not write chunks equal to it)."""

    path: Path
    shape: tuple[int, ...]
    dtype: np.dtype
    fill_value: int

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def oindex(self) -> DirectChunks:
        """Orthogonal indexing along the first axis is the only kind there is: ``self``."""
        return self

    def __getitem__(self, index: Any) -> np.ndarray:
        if isinstance(index, (int, np.integer)):
            return self.take(np.array([int(index)]))[0]
        if isinstance(index, slice):
            return self.take(np.arange(*index.indices(self.shape[0])))
        return self.take(np.asarray(index))

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The images at ``rows`` (integers in ``[-N, N)``), in that order."""
        # heavy: the codec loads only when a mouth image is read
        from numcodecs import Zstd

        idx = np.asarray(rows, dtype=np.int64).reshape(-1)
        n = self.shape[0]
        if idx.size and (idx.min() < -n or idx.max() >= n):
            raise IndexError(f"{self.path}: rows outside 0…{n - 1}")
        idx = np.where(idx < 0, idx + n, idx)
        out = np.empty((idx.size, *self.shape[1:]), self.dtype)
        codec = Zstd()
        tail = "/".join("0" * (self.ndim - 1))
        for k, r in enumerate(idx.tolist()):
            chunk = self.path / "c" / str(r) / tail
            try:
                data = chunk.read_bytes()
            except FileNotFoundError:
                out[k] = self.fill_value
                continue
            try:
                codec.decode(data, out=out[k])
            except Exception as e:  # numcodecs raises RuntimeError/ValueError for bad frames
                raise InputError(
                    f"{chunk}: a damaged mouth image ({e}); rebuild the speaker database"
                ) from None
        return out


def direct_chunks(path: str | Path) -> DirectChunks | None:
    """A :class:`DirectChunks` of the zarr 3 array at ``path``, or ``None`` when its metadata is not
    the store's own layout (then read it through zarr)."""
    p = Path(path)
    try:
        meta = json.loads((p / "zarr.json").read_text(encoding="utf-8"))
        shape = tuple(int(s) for s in meta["shape"])
        chunks = tuple(int(s) for s in meta["chunk_grid"]["configuration"]["chunk_shape"])
        grid = meta["chunk_grid"]["name"]
        keys = meta["chunk_key_encoding"]
        codecs = [c["name"] for c in meta["codecs"]]
        dtype = np.dtype(meta["data_type"])
        fill = meta["fill_value"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if (
        meta.get("zarr_format") != 3
        or grid != "regular"
        or keys.get("name") != "default"
        or keys.get("configuration", {}).get("separator", "/") != "/"
        or codecs != ["bytes", "zstd"]
        or meta.get("storage_transformers")
        or dtype != np.uint8
        or not isinstance(fill, int)
        or len(shape) < 2
        or chunks != (1, *shape[1:])
    ):
        return None
    return DirectChunks(p, shape, dtype, fill)
