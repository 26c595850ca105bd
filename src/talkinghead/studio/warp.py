"""Piecewise-affine warp of the actor's photo onto a deformed, posed triangle mesh (vectorised).

For one output frame: every triangle of the destination mesh is rasterised into an index image
(far triangles first, so nearer ones cover them when the head turns), each triangle's affine map
destination → photo is solved in one batched call, and every pixel's photo coordinate is its
triangle's map applied to it; ``cv2.remap`` then samples the photo. Triangles share vertices, so
the warp is continuous and needs no blending between triangles. Pixels that no triangle covers
(the mouth opening, a hole in the mesh) come back flagged, for the inner mouth to fill.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.errors import InputError

SUBPIXEL = 4
"""Bits of sub-pixel precision for rasterising the triangles (``cv2.fillConvexPoly(shift=…)``)."""


@functools.lru_cache(maxsize=4)
def _grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel x and y coordinates (H, W) float32 (shared, read-only)."""
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    xs.flags.writeable = False
    ys.flags.writeable = False
    return xs, ys


@dataclass(frozen=True, eq=False)
class Warper:
    """Warps ``image`` whose mesh vertices are ``source`` (V, 2) with ``triangles`` (T, 3)."""

    image: np.ndarray
    source: np.ndarray
    triangles: np.ndarray

    def __post_init__(self) -> None:
        if self.source.ndim != 2 or self.source.shape[1] != 2:
            raise InputError(f"warp: expected (V, 2) source vertices, got {self.source.shape}")
        if self.triangles.size and self.triangles.max() >= len(self.source):
            raise InputError("warp: a triangle names a vertex that does not exist")

    def affines(self, dest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, 2, 3) maps destination → source per triangle, and (T,) bool: non-degenerate."""
        d = dest[self.triangles, :2]  # (T, 3, 2)
        s = self.source[self.triangles]
        e1, e2 = d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]
        f1, f2 = s[:, 1] - s[:, 0], s[:, 2] - s[:, 0]
        det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
        ok = np.abs(det) > 1e-6
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        # the 2×2 part F · E⁻¹ (E = [e1 e2], F = [f1 f2]) and the offset that sends d0 to s0
        e_inv = (
            np.stack([np.stack([e2[:, 1], -e2[:, 0]], -1), np.stack([-e1[:, 1], e1[:, 0]], -1)], axis=1)
            * inv[:, None, None]
        )
        f = np.stack([f1, f2], axis=-1)  # (T, 2, 2) columns f1, f2
        lin = f @ e_inv
        off = s[:, 0] - np.einsum("tij,tj->ti", lin, d[:, 0])
        a = np.concatenate([lin, off[:, :, None]], axis=2)
        return a, ok

    def index_image(self, dest: np.ndarray, depth: np.ndarray | None = None) -> np.ndarray:
        """(H, W) int32: the triangle covering each pixel of the destination mesh, −1 for none."""
        h, w = self.image.shape[:2]
        ids = np.full((h, w), -1, np.int32)
        tri_xy = np.round(dest[self.triangles, :2] * (1 << SUBPIXEL)).astype(np.int32)
        order = np.arange(len(self.triangles))
        if depth is not None:
            order = np.argsort(-depth[self.triangles].mean(axis=1), kind="stable")  # far first
        for t in order.tolist():
            cv2.fillConvexPoly(ids, tri_xy[t], t, lineType=cv2.LINE_8, shift=SUBPIXEL)
        return ids

    def warp(self, dest: np.ndarray, depth: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """The photo warped onto ``dest`` (V, 2) vertices: (H, W, 3) uint8 and (H, W) bool covered."""
        if dest.shape[0] != len(self.source):
            raise InputError(f"warp: expected {len(self.source)} destination vertices, got {dest.shape[0]}")
        ids = self.index_image(dest, depth)
        a, ok = self.affines(dest)
        covered = ids >= 0
        covered &= ok[np.clip(ids, 0, None)]
        h, w = ids.shape
        xs, ys = _grid(h, w)
        coef = a.reshape(len(a), 6).T.astype(np.float32)  # (6, T)
        k = np.clip(ids, 0, None)
        mx = np.take(coef[0], k)
        mx *= xs
        mx += np.take(coef[1], k) * ys
        mx += np.take(coef[2], k)
        my = np.take(coef[3], k)
        my *= xs
        my += np.take(coef[4], k) * ys
        my += np.take(coef[5], k)
        mx[~covered] = -10.0
        my[~covered] = -10.0
        out = cv2.remap(self.image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        return out, covered
