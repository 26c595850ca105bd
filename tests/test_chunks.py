"""The direct chunk reader of the mouth store gives what zarr gives, or steps aside."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr
from zarr.codecs import ZstdCodec

from talkinghead.database.chunks import CheckedZarr, DirectChunks, direct_chunks
from talkinghead.errors import InputError


def _array(path: Path, data: np.ndarray, chunks: tuple[int, ...] | None = None) -> zarr.Array:
    group = zarr.open_group(path, mode="w")
    arr = group.create_array(
        "images",
        shape=data.shape,
        chunks=chunks or (1, *data.shape[1:]),
        dtype="uint8",
        compressors=ZstdCodec(level=3),
    )
    arr[...] = data
    return arr


@pytest.fixture
def images(tmp_path: Path) -> tuple[Path, np.ndarray]:
    rng = np.random.default_rng(0)
    data = rng.integers(0, 256, (7, 6, 5, 3), dtype=np.uint8)
    data[2] = 0  # equal to the fill value: zarr writes no chunk file for it
    _array(tmp_path / "m.zarr", data)
    return tmp_path / "m.zarr" / "images", data


def test_reads_what_zarr_stores(images: tuple[Path, np.ndarray]) -> None:
    path, data = images
    assert not (path / "c" / "2" / "0" / "0" / "0").exists()
    reader = direct_chunks(path)
    assert isinstance(reader, DirectChunks)
    assert reader.shape == data.shape and reader.ndim == 4
    rows = np.array([6, 2, 0, 6, -1])
    np.testing.assert_array_equal(reader.oindex[rows], data[rows])
    np.testing.assert_array_equal(reader[3], data[3])
    np.testing.assert_array_equal(reader[1:4], data[1:4])
    assert reader[np.zeros(0, np.int64)].shape == (0, 6, 5, 3)
    with pytest.raises(IndexError):
        reader[np.array([7])]


def test_other_layouts_are_left_to_zarr(tmp_path: Path) -> None:
    data = np.ones((4, 3, 2), np.uint8)
    _array(tmp_path / "two.zarr", data, chunks=(2, 3, 2))
    assert direct_chunks(tmp_path / "two.zarr" / "images") is None
    assert direct_chunks(tmp_path / "absent") is None


def test_a_damaged_chunk_is_named(images: tuple[Path, np.ndarray]) -> None:
    path, _ = images
    chunk = path / "c" / "4" / "0" / "0" / "0"
    chunk.write_bytes(chunk.read_bytes()[:10])
    reader = direct_chunks(path)
    assert reader is not None
    np.testing.assert_array_equal(reader[3].shape, (6, 5, 3))
    with pytest.raises(InputError, match="c/4/0/0/0"):
        reader[4]


def test_a_required_chunk_that_is_missing_is_damage(images: tuple[Path, np.ndarray]) -> None:
    path, data = images
    required = np.ones(len(data), bool)
    required[2] = False  # image 2 equals the fill value: zarr wrote no chunk for it
    reader = direct_chunks(path, path.parents[1], required)
    assert reader is not None
    np.testing.assert_array_equal(reader[[1, 2]], data[[1, 2]])
    (path / "c" / "5" / "0" / "0" / "0").unlink()
    with pytest.raises(InputError, match=r"m.zarr/images/c/5/0/0/0 \(mouth image 5\) is missing"):
        reader[4:6]


def test_other_layouts_read_through_zarr_by_the_same_rule(tmp_path: Path) -> None:
    """A store of two images a chunk (not the build's layout) is read by zarr, which fills a lost
    chunk with zeros; :class:`CheckedZarr` refuses it where an image must be."""
    rng = np.random.default_rng(1)
    data = rng.integers(1, 256, (6, 4, 3), dtype=np.uint8)
    array = _array(tmp_path / "two.zarr", data, chunks=(2, 4, 3))
    reader = CheckedZarr(array, "two.zarr/images", tmp_path, np.array([1, 1, 0, 0, 1, 1], bool))
    np.testing.assert_array_equal(reader[[5, 0]], data[[5, 0]])
    (tmp_path / "two.zarr" / "images" / "c" / "1" / "0" / "0").unlink()
    assert not reader[[2, 3]].any()  # not required: what zarr reads, its fill value
    (tmp_path / "two.zarr" / "images" / "c" / "2" / "0" / "0").write_bytes(b"\x00" * 7)
    with pytest.raises(InputError, match=r"two.zarr/images does not decode"):
        reader[4]
    (tmp_path / "two.zarr" / "images" / "c" / "0" / "0" / "0").unlink()
    with pytest.raises(InputError, match=r"two.zarr/images/c/0/0/0 is missing"):
        reader[...]
