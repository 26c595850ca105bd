"""Fast reads of whole mouth images from the store's zarr arrays.

zarr 3 spends about a millisecond of Python per chunk in its asynchronous codec pipeline, while a
mouth image is one chunk of some 37 kB that zstd decodes in a tenth of that. Rendering reads a
mouth (and its alpha) for every output frame, so the read cost most of a frame's time.
:class:`DirectChunks` reads the chunk files of an array laid out as the store writes it (regular
chunks of one image along the first axis, the default ``c/…`` chunk keys with ``/``, the codecs
``bytes`` then ``zstd``, no sharding) itself and decodes them straight into the output array.
:func:`direct_chunks` gives ``None`` for any other layout, and the caller reads through zarr; the
files stay a plain zarr store either way.

Both read with one rule (:class:`DirectChunks`, :class:`CheckedZarr`): zarr takes a chunk file that
is not there for an image of its fill value, which drew a black mouth without a word when a
database lost files. Here a missing chunk is damage wherever the database says the image is
there (``required``: every row when the build wrote every chunk, else the rows of frames with a
face), and so is a chunk that does not decode to its image; both name the database and the file.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.database.layout import damaged


def _rows(index: Any, n: int) -> np.ndarray:
    """The rows ``index`` (an int, a slice, integer rows or ``...``) means, in ``[0, n)``."""
    if index is Ellipsis:
        return np.arange(n)
    if isinstance(index, slice):
        return np.arange(*index.indices(n))
    idx = np.asarray(index, dtype=np.int64).reshape(-1)
    if idx.size and (idx.min() < -n or idx.max() >= n):
        raise IndexError(f"rows outside 0…{n - 1}")
    return np.where(idx < 0, idx + n, idx)


class _RowArray:
    """Indexing of a read-only image array along its first axis, as zarr's: ``self[rows]`` (an int, a
    slice, integer rows or ``...``) and ``self.oindex[rows]``, both through ``take`` (subclasses give
    ``shape`` and ``take``)."""

    shape: tuple[int, ...]

    def take(self, rows: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def oindex(self) -> _RowArray:
        """Orthogonal indexing along the first axis is the only kind there is: ``self``."""
        return self

    def __getitem__(self, index: Any) -> np.ndarray:
        if isinstance(index, (int, np.integer)):
            return self.take(np.array([int(index)]))[0]
        return self.take(_rows(index, self.shape[0]))


@dataclass(frozen=True, eq=False)
class DirectChunks(_RowArray):
    """A read-only zarr 3 array of one chunk per leading index, read without zarr.

    ``self[rows]`` (an int, a slice or integer rows) and ``self.oindex[rows]`` return a new
    ``(n, *shape[1:])`` array (or ``shape[1:]`` for an int), like the zarr array they stand for. A
    chunk file that is absent holds the fill value (zarr does not write chunks equal to it) unless
    its row is ``required``: then, like a chunk that does not decode, it is an :class:`InputError`
    naming ``database``."""

    path: Path
    shape: tuple[int, ...]
    dtype: np.dtype
    fill_value: int
    database: Path
    required: np.ndarray
    """``(N,)`` bool: rows whose chunk must be there."""

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The images at ``rows`` (integers in ``[-N, N)``), in that order."""
        # heavy: the codec loads only when a mouth image is read
        from numcodecs import Zstd

        idx = _rows(rows, self.shape[0])
        out = np.empty((idx.size, *self.shape[1:]), self.dtype)
        codec = Zstd()
        tail = "/".join("0" * (self.ndim - 1))
        for k, r in enumerate(idx.tolist()):
            chunk = self.path / "c" / str(r) / tail
            try:
                data = chunk.read_bytes()
            except FileNotFoundError:
                if self.required[r]:
                    raise damaged(
                        self.database, f"{self._name(chunk)} (mouth image {r}) is missing"
                    ) from None
                out[k] = self.fill_value
                continue
            except OSError as e:
                raise damaged(self.database, f"{self._name(chunk)} is unreadable ({e.strerror})") from None
            try:
                raw = codec.decode(data)
            except Exception as e:  # numcodecs raises RuntimeError/ValueError for bad frames
                raise damaged(
                    self.database, f"{self._name(chunk)} (mouth image {r}) does not decode ({e})"
                ) from None
            if len(raw) != out[k].nbytes:  # a frame of another size decodes without complaint
                raise damaged(
                    self.database,
                    f"{self._name(chunk)} (mouth image {r}) holds {len(raw)} bytes, not {out[k].nbytes}",
                )
            out[k] = np.frombuffer(raw, self.dtype).reshape(out[k].shape)
        return out

    def _name(self, chunk: Path) -> str:
        return chunk.relative_to(self.database).as_posix()


@dataclass(frozen=True, eq=False)
class CheckedZarr(_RowArray):
    """A zarr array of another layout than the build's, read through zarr with the rule of
    :class:`DirectChunks`: the chunks of ``required`` rows must be there, and must decode."""

    array: Any
    name: str
    """The array's path in the database, e.g. ``mouths.zarr/alpha``."""
    database: Path
    required: np.ndarray

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(self.array.shape)

    @property
    def dtype(self) -> np.dtype:
        return np.dtype(self.array.dtype)

    def take(self, rows: np.ndarray) -> np.ndarray:
        """The rows ``rows`` along the first axis, in that order."""
        idx = _rows(rows, self.shape[0])
        self._check_present(idx[self.required[idx]])
        try:
            return np.asarray(self.array.oindex[idx])
        except Exception as e:  # zarr's codecs raise their own types for a chunk they cannot decode
            raise damaged(self.database, f"{self.name} does not decode ({type(e).__name__}: {e})") from None

    def _check_present(self, rows: np.ndarray) -> None:
        # heavy: only a store in another layout than the build's is read through zarr
        from zarr.core.sync import sync

        meta = self.array.metadata
        chunk = meta.chunk_grid.chunk_shape
        rest = [range(-(-n // c)) for n, c in zip(self.shape[1:], chunk[1:], strict=True)]
        for c0 in np.unique(rows // chunk[0]).tolist():
            for coords in itertools.product([c0], *rest):
                key = meta.encode_chunk_key(coords)
                if not sync((self.array.store_path / key).exists()):
                    raise damaged(self.database, f"{self.name}/{key} is missing")


def direct_chunks(
    path: str | Path,
    database: Path | None = None,
    required: np.ndarray | None = None,
    meta: dict[str, Any] | None = None,
) -> DirectChunks | None:
    """A :class:`DirectChunks` of the zarr 3 array at ``path`` (in ``database``, by default two
    folders up; ``required`` rows, by default none: zarr's own reading), or ``None`` when its
    metadata (``meta``: its ``zarr.json`` when the caller has read it) is not the store's own layout
    (then read it through zarr)."""
    p = Path(path)
    try:
        if meta is None:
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
    if required is None:
        required = np.zeros(shape[0], bool)
    return DirectChunks(p, shape, dtype, fill, p.parent.parent if database is None else database, required)
