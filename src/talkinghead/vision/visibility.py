"""Articulators in the mouth opening: the visible share of teeth and tongue (thesis sec. 2.2.1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.geometry import LipLayout, check_landmarks, lip_geometry
from talkinghead.vision.images import alpha_rows, check_images, take_rows


@dataclass(frozen=True)
class ColourRules:
    """Colour rules for teeth and tongue pixels inside the mouth opening, in CIELAB.

    CIELAB (``L*`` 0–100, ``a*`` red–green, ``b*`` yellow–blue) separates lightness from colour, and
    every threshold is *relative to the image's own lip colour* (the median ``L*, a*, b*`` of the lip
    ring between the outer and inner polygon), so a global change of illumination or a speaker's
    skin tone does not move the decisions.

    * **teeth**: lighter than the lips by ``teeth_min_dl`` and nearly grey: chroma
      ``C* = hypot(a*, b*)`` at most ``max(teeth_max_chroma × C*_lips, teeth_abs_chroma)``.
    * **tongue** (not teeth): lip-like colour (hue within ``tongue_max_hue`` degrees of the lip hue,
      chroma at least ``tongue_min_chroma × C*_lips``), not the dark oral cavity (``L*`` at least
      ``tongue_min_l × L*_lips``) and not much lighter than the lips (``tongue_max_dl``).

    A mouth whose inner height is below ``closed_px`` has neither (0, 0). Pixels with alpha below
    ``min_alpha`` are ignored.
    """

    teeth_min_dl: float = 10.0
    teeth_max_chroma: float = 0.6
    teeth_abs_chroma: float = 12.0
    tongue_min_chroma: float = 0.5
    tongue_max_hue: float = 30.0
    tongue_min_l: float = 0.4
    tongue_max_dl: float = 12.0
    closed_px: float = 1.0
    min_alpha: int = 128


@dataclass(frozen=True, eq=False)
class Visibility:
    """Share (0–1) of the mouth opening (inner lip polygon) showing teeth and tongue (sec. 2.2.1)."""

    teeth: np.ndarray
    tongue: np.ndarray


def _fill(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(mask, [np.round(points * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _masked_median(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per row median of ``values`` ``(b, P, c)`` over the pixels where ``mask`` ``(b, P)``; 0 if none."""
    v = np.sort(np.where(mask[..., None], values, np.inf), axis=1)
    k = mask.sum(axis=1)
    lo = np.clip((k - 1) // 2, 0, None)[:, None, None]
    hi = np.clip(k // 2, 0, None)[:, None, None]
    med = (np.take_along_axis(v, lo, 1) + np.take_along_axis(v, hi, 1))[:, 0] / 2
    return np.where(k[:, None] > 0, med, 0.0)


def teeth_tongue(
    images: Any,
    landmarks: Any,
    layout: LipLayout,
    *,
    alphas: Any = None,
    inner_height: np.ndarray | None = None,
    rules: ColourRules = ColourRules(),
    batch_size: int = 256,
) -> Visibility:
    """Visibility of teeth and tongue per image (sec. 2.2.1), with :class:`ColourRules`.

    ``images`` ``(N, H, W, 3)`` RGB uint8 (numpy or zarr), ``landmarks`` ``(N, L, 2)``, ``alphas``
    as in :func:`fit_mouth_pca`. ``inner_height`` is computed from the landmarks unless given.
    """
    n, h, w = check_images(images)
    p = check_landmarks(landmarks, layout)
    if len(p) != n:
        raise InputError(f"{n} mouth images but {len(p)} landmark sets; give one per image")
    inner_h = lip_geometry(p, layout).inner_height if inner_height is None else np.asarray(inner_height)
    teeth = np.zeros(n, dtype=np.float32)
    tongue = np.zeros(n, dtype=np.float32)
    inner_idx, outer_idx = layout.inner, layout.outer
    cos_hue = np.cos(np.deg2rad(rules.tongue_max_hue))
    for s in range(0, n, batch_size):
        idx = np.arange(s, min(n, s + batch_size))
        open_ = inner_h[idx] >= rules.closed_px
        if not open_.any():
            continue
        idx = idx[open_]
        b = len(idx)
        # work on the box around this batch's lips only (the rest of the image never counts)
        box = p[idx][:, outer_idx]
        x0, y0 = np.clip(np.floor(box.min(axis=(0, 1))).astype(int) - 1, 0, [w, h])
        x1, y1 = np.clip(np.ceil(box.max(axis=(0, 1))).astype(int) + 2, 0, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        bh, bw = y1 - y0, x1 - x0
        rgb = take_rows(images, idx)[:, y0:y1, x0:x1].astype(np.float32) * np.float32(1 / 255)
        lab = cv2.cvtColor(rgb.reshape(b * bh, bw, 3), cv2.COLOR_RGB2Lab).reshape(b, bh * bw, 3)
        shift = np.array([x0, y0], dtype=np.float64)
        inner = np.stack([_fill(p[i, inner_idx] - shift, (bh, bw)) for i in idx]).reshape(b, -1)
        outer = np.stack([_fill(p[i, outer_idx] - shift, (bh, bw)) for i in idx]).reshape(b, -1)
        alpha = alpha_rows(alphas, idx, (h, w))
        if alpha is not None:
            ok = (alpha[:, y0:y1, x0:x1] >= rules.min_alpha).reshape(len(alpha), -1)
            inner &= ok
            outer &= ok
        ring = outer & ~inner
        ring = np.where(ring.sum(axis=1, keepdims=True) >= 8, ring, outer)
        ref = _masked_median(lab, ring)  # no lip pixels at all: 0 (black), nothing will match
        big_l, a, bb = lab[..., 0], lab[..., 1], lab[..., 2]
        lip_l, lip_a, lip_b = ref[:, :1], ref[:, 1:2], ref[:, 2:3]
        lip_c = np.hypot(lip_a, lip_b)
        chroma = np.hypot(a, bb)
        is_teeth = (big_l >= lip_l + rules.teeth_min_dl) & (
            chroma <= np.maximum(rules.teeth_max_chroma * lip_c, rules.teeth_abs_chroma)
        )
        same_hue = (a * lip_a + bb * lip_b) >= cos_hue * chroma * lip_c
        is_tongue = (
            ~is_teeth
            & same_hue
            & (chroma >= rules.tongue_min_chroma * lip_c)
            & (big_l >= rules.tongue_min_l * lip_l)
            & (big_l <= lip_l + rules.tongue_max_dl)
        )
        area = inner.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            teeth[idx] = np.where(area > 0, (is_teeth & inner).sum(axis=1) / area, 0.0)
            tongue[idx] = np.where(area > 0, (is_tongue & inner).sum(axis=1) / area, 0.0)
    return Visibility(teeth, tongue)
