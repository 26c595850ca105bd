"""Batched access to stacks of mouth images, in numpy or zarr, read a batch at a time, never whole.

Images are RGB ``uint8`` arrays ``(N, H, W, 3)`` with an alpha mask ``(N, H, W)`` or one shared
``(H, W)`` mask.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from talkinghead.errors import InputError


def take_rows(array: Any, index: np.ndarray) -> np.ndarray:
    """Rows ``index`` (sorted ints) of a numpy or zarr array, as numpy."""
    if isinstance(array, np.ndarray):
        return array[index]
    if len(index) and np.all(np.diff(index) == 1):
        return np.asarray(array[int(index[0]) : int(index[-1]) + 1])
    if hasattr(array, "oindex"):
        return np.asarray(array.oindex[index])
    return np.asarray(array[index])


def alpha_rows(alphas: Any, index: np.ndarray, shape: tuple[int, int]) -> np.ndarray | None:
    """Alpha of rows ``index``: ``None``, a shared ``(H, W)`` mask or per-image masks ``(n, H, W)``."""
    if alphas is None:
        return None
    if getattr(alphas, "ndim", None) == 2:
        a = np.asarray(alphas)
        if a.shape != shape:
            raise InputError(f"alpha mask is {a.shape[1]}×{a.shape[0]}, images are {shape[1]}×{shape[0]}")
        return a[None]
    a = take_rows(alphas, index)
    if a.shape[1:] != shape:
        raise InputError(f"alpha masks are {a.shape[2]}×{a.shape[1]}, images are {shape[1]}×{shape[0]}")
    return a


def check_images(images: Any) -> tuple[int, int, int]:
    shape = tuple(getattr(images, "shape", ()))
    if len(shape) != 4 or shape[3] != 3:
        raise InputError(f"mouth images must be an (N, H, W, 3) RGB array, got shape {shape}")
    if np.dtype(images.dtype) != np.uint8:
        raise InputError(f"mouth images must be uint8, got {images.dtype}")
    return int(shape[0]), int(shape[1]), int(shape[2])
