"""Geometry of the lips: mouth width, outer and inner lip height from lip landmarks (thesis sec. 2.2.1).

Landmarks are pixel coordinates ``(x, y)`` of the normalized image, ``(0, 0)`` the centre of the
top-left pixel, ``y`` down.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError

CLOSURE_THRESHOLD = 0.025
"""Lips are closed when the inner lip height is below this share of the mouth width (1.5 px at the
view's 60 px closed-mouth width): the closure of sec. 5.1 for evaluation, and for selection."""


def _as_index(a: Any, name: str) -> np.ndarray:
    idx = np.asarray(a, dtype=np.int64).ravel()
    if idx.size < 2:
        raise InputError(f"lip layout: {name} needs at least 2 points, got {idx.size}")
    return idx


@dataclass(frozen=True, eq=False)
class LipLayout:
    """Which landmarks are which: four lip chains, each ordered from the left to the right corner.

    ``outer_upper``/``outer_lower`` run along the outer lip contour, ``inner_upper``/``inner_lower``
    along the inner one (the mouth opening); chains may share their end points. ``corners`` are
    the two mouth corners (their distance is the mouth width; heights are measured perpendicular
    to the line through them).
    Build it from closed contours with :meth:`from_contours`.
    """

    outer_upper: np.ndarray
    outer_lower: np.ndarray
    inner_upper: np.ndarray
    inner_lower: np.ndarray
    corners: np.ndarray

    def __post_init__(self) -> None:
        for name in ("outer_upper", "outer_lower", "inner_upper", "inner_lower", "corners"):
            object.__setattr__(self, name, _as_index(getattr(self, name), name))
        if self.corners.size != 2:
            raise InputError(f"lip layout: corners must be 2 landmark indices, got {self.corners.size}")

    @property
    def outer(self) -> np.ndarray:
        """The outer lip polygon (upper chain, then the lower chain backwards)."""
        return _polygon(self.outer_upper, self.outer_lower)

    @property
    def inner(self) -> np.ndarray:
        """The inner lip polygon: the outline of the mouth opening."""
        return _polygon(self.inner_upper, self.inner_lower)

    @property
    def size(self) -> int:
        """Smallest landmark count this layout fits."""
        return int(
            max(
                a.max()
                for a in (
                    self.outer_upper,
                    self.outer_lower,
                    self.inner_upper,
                    self.inner_lower,
                    self.corners,
                )
            )
            + 1
        )

    @staticmethod
    def from_contours(
        outer: Sequence[int], inner: Sequence[int], corners: Sequence[int], reference: np.ndarray
    ) -> LipLayout:
        """Split closed outer and inner contours (landmark indices in order around the lips, either
        direction) into upper and lower chains, using a reference shape ``(L, 2)`` (e.g. an AAM's
        mean shape) to tell left from right and up from down. The outer contour is split at the
        ``corners``, the inner one at its points nearest the left and right corners along the
        mouth axis.
        """
        ref = np.asarray(reference, dtype=np.float64)[..., :2]
        c = _as_index(corners, "corners")
        if ref.ndim != 2 or c.size != 2:
            raise InputError("lip layout: reference must be (L, 2) points and corners 2 indices")
        if ref[c[0], 0] > ref[c[1], 0]:
            c = c[::-1]
        axis = ref[c[1]] - ref[c[0]]
        axis /= max(float(np.linalg.norm(axis)), 1e-12)
        normal = np.array([-axis[1], axis[0]])
        mid = (ref[c[0]] + ref[c[1]]) / 2

        def split(loop_in: Sequence[int], name: str) -> tuple[np.ndarray, np.ndarray]:
            loop = _as_index(loop_in, name)
            if loop.size < 3:
                raise InputError(f"lip layout: the {name} contour needs at least 3 points")
            u = (ref[loop] - mid) @ axis
            pos = [int(np.flatnonzero(loop == ci)[0]) if np.any(loop == ci) else -1 for ci in c]
            a = pos[0] if pos[0] >= 0 else int(np.argmin(u))
            b = pos[1] if pos[1] >= 0 else int(np.argmax(u))
            n = loop.size
            one = loop[(a + np.arange((b - a) % n + 1)) % n]
            two = loop[(b + np.arange((a - b) % n + 1)) % n][::-1]
            if ((ref[one] - mid) @ normal).mean() <= ((ref[two] - mid) @ normal).mean():
                return one, two
            return two, one

        ou, ol = split(outer, "outer")
        iu, il = split(inner, "inner")
        return LipLayout(ou, ol, iu, il, c)


def _polygon(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    low = lower[::-1]
    if low[0] == upper[-1]:
        low = low[1:]
    if low.size and low[-1] == upper[0]:
        low = low[:-1]
    return np.concatenate([upper, low])


@dataclass(frozen=True, eq=False)
class LipGeometry:
    """Geometric features per image, in pixels of the normalized mouth image (sec. 2.2.1).

    ``mouth_width``: distance of the corners; ``outer_height``: extent of the outer lip contour
    perpendicular to the corner line; ``inner_height``: the widest gap between the inner lip
    chains (0 at a closure, never negative).
    """

    mouth_width: np.ndarray
    outer_height: np.ndarray
    inner_height: np.ndarray

    def __len__(self) -> int:
        return len(self.mouth_width)


def check_landmarks(landmarks: Any, layout: LipLayout) -> np.ndarray:
    """``landmarks`` as an ``(N, L, ≥2)`` float64 array with at least the layout's points, or an error."""
    p = np.asarray(landmarks, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] < 2 or p.shape[1] < layout.size:
        raise InputError(
            f"lip landmarks must be an (N, L, 2) array with L ≥ {layout.size}, got shape {p.shape}"
        )
    if not np.all(np.isfinite(p[..., :2])):
        raise InputError("lip landmarks contain NaN or infinite values; mark those frames invalid instead")
    return p[..., :2]


def _mouth_frame(p: np.ndarray, layout: LipLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per image: width, and the mouth's axes (origin between the corners, u → right, v → down)."""
    left, right = p[:, layout.corners[0]], p[:, layout.corners[1]]
    d = right - left
    width = np.linalg.norm(d, axis=1)
    axis = np.where(width[:, None] > 1e-9, d / np.maximum(width, 1e-9)[:, None], [1.0, 0.0])
    axis *= np.where(axis[:, :1] < 0, -1.0, 1.0)  # u → right in the (frontal) image, so v → down
    normal = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    return width, (left + right) / 2, axis, normal


def _uv(p: np.ndarray, idx: np.ndarray, mid: np.ndarray, axis: np.ndarray, normal: np.ndarray):
    q = p[:, idx] - mid[:, None]
    return np.einsum("nlk,nk->nl", q, axis), np.einsum("nlk,nk->nl", q, normal)


def _profile(u: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Piecewise-linear ``v(u)`` of each row's chain, evaluated at ``q`` ``(N, S)``."""
    order = np.argsort(u, axis=1)
    u = np.take_along_axis(u, order, axis=1)
    v = np.take_along_axis(v, order, axis=1)
    j = np.clip((u[:, None, :] <= q[:, :, None]).sum(axis=2) - 1, 0, u.shape[1] - 2)
    u0, u1 = np.take_along_axis(u, j, 1), np.take_along_axis(u, j + 1, 1)
    v0, v1 = np.take_along_axis(v, j, 1), np.take_along_axis(v, j + 1, 1)
    du = u1 - u0
    t = np.clip(np.divide(q - u0, du, out=np.zeros_like(du), where=du > 1e-9), 0.0, 1.0)
    return v0 + t * (v1 - v0)


def lip_geometry(landmarks: Any, layout: LipLayout) -> LipGeometry:
    """Mouth width, outer and inner lip height of every image (sec. 2.2.1), vectorised.

    ``landmarks`` ``(N, L, 2)`` pixel coordinates (extra coordinates beyond ``x, y`` are ignored).
    Heights are measured perpendicular to the line through the corners, so a tilted mouth
    measures the same. The inner height is the largest gap ``lower(u) - upper(u)`` between the
    piecewise-linear inner chains over their common ``u`` range; it is exact (the maximum of a
    difference of piecewise-linear functions lies at a vertex) and clipped at 0, so lips pressed
    together (or crossing landmark chains) give 0.
    """
    p = check_landmarks(landmarks, layout)
    width, mid, axis, normal = _mouth_frame(p, layout)
    _, vou = _uv(p, layout.outer_upper, mid, axis, normal)
    _, vol = _uv(p, layout.outer_lower, mid, axis, normal)
    outer = np.clip(vol.max(axis=1) - vou.min(axis=1), 0.0, None)
    uu, vu = _uv(p, layout.inner_upper, mid, axis, normal)
    ul, vl = _uv(p, layout.inner_lower, mid, axis, normal)
    lo = np.maximum(uu.min(axis=1), ul.min(axis=1))
    hi = np.minimum(uu.max(axis=1), ul.max(axis=1))
    q = np.clip(np.concatenate([uu, ul], axis=1), lo[:, None], hi[:, None])
    gap = (_profile(ul, vl, q) - _profile(uu, vu, q)).max(axis=1)
    inner = np.where(hi > lo, np.clip(gap, 0.0, None), 0.0)
    return LipGeometry(width.astype(np.float32), outer.astype(np.float32), inner.astype(np.float32))
