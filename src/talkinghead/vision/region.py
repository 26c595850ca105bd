"""The skin region of a mouth view: where a normalized mouth image may be pasted (thesis Fig. 2.1 (d)).

A mouth image is pasted onto another frame, so its opaque part must hold this face's skin and
nothing else, at every pose and every jaw opening: not the jaw line (its position changes with the
jaw; pasted at the wrong height it shows as a second chin contour), not the neck or a collar, not
the background behind a turned cheek, not the nose. The region is therefore bounded by the face
outline, kept :data:`OUTLINE_MARGIN` inside it, by a line just below the nostrils, and by the view's
border, with a soft edge :data:`FEATHER` wide; the lips it must show are always inside with
:data:`LIP_ROOM` to spare (a wide-open jaw would otherwise cut the lower lip).

:func:`skin_region` draws it from any outline: a frame's own (the build gives each mouth image the
region of its frame) or the 3D mask's (the renderer's pose-independent bound).
"""

from __future__ import annotations

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import FACE_OVAL
from talkinghead.vision.normalize import Normalizer

OUTLINE_MARGIN = 0.12
"""How far (× the view's mouth width) the region's soft edge starts inside the face outline."""
FEATHER = 0.15
"""Width of the region's soft edge (× the view's mouth width)."""
LIP_ROOM = 3.0
"""View pixels of opaque region kept beyond the lips."""
OUTER_LIP = slice(0, 12)
"""The outer lip contour among the 20 AAM landmarks (left corner, lower lip, right corner, upper lip)."""


def smoothstep(t: np.ndarray) -> np.ndarray:
    """``3t² − 2t³`` of ``t`` clipped to [0, 1]: a soft edge without a kink at either end."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def polygon_mask(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(h, w) uint8 1 inside the polygon ``points`` (K, 2) pixel coordinates (¼-pixel precision)."""
    out = np.zeros(shape, np.uint8)
    p = np.asarray(points, np.float64)
    if len(p) >= 3 and np.isfinite(p).all():
        cv2.fillPoly(out, [np.rint(p * 4).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=2)
    return out


def skin_region(
    shape: tuple[int, int],
    outline: np.ndarray,
    nose_y: float,
    lips: np.ndarray,
    mouth_width: float,
    *,
    margin: float = OUTLINE_MARGIN,
) -> np.ndarray:
    """(h, w) float32 alpha in [0, 1] of the skin region of a mouth view of ``shape`` (h, w).

    ``outline``: (K, 2) the face outline in view pixels; ``nose_y``: the view row where the region
    may begin (below the nostrils); ``lips``: (h, w) bool where lips must be shown (always opaque,
    with :data:`LIP_ROOM`); ``mouth_width``: the view's mouth width in pixels, the unit of
    ``margin`` and :data:`FEATHER`."""
    h = shape[0]
    if not mouth_width > 0:
        raise InputError(f"skin region: mouth_width must be positive, got {mouth_width}")
    face = polygon_mask(outline, shape)
    face[[0, -1], :] = 0
    face[:, [0, -1]] = 0
    to_outline = cv2.distanceTransform(face, cv2.DIST_L2, 5)
    rows = np.arange(h, dtype=np.float32)[:, None]
    depth = np.minimum(to_outline - margin * mouth_width, rows - np.float32(nose_y))
    feather = FEATHER * mouth_width
    if lips.any():
        to_lips = cv2.distanceTransform((~lips.astype(bool)).astype(np.uint8), cv2.DIST_L2, 5)
        depth = np.maximum(depth, feather + LIP_ROOM - to_lips)  # the edge moves out where it would cut lips
    alpha = smoothstep(depth / feather).astype(np.float32)
    alpha[face == 0] = 0.0
    alpha[: max(int(np.ceil(nose_y)), 0)] = 0.0  # never the nose, lips or not
    return alpha


LIP_SHARE = 0.005
"""A pixel belongs to the lip zone when this share of the database's mouths have lips there."""


def lip_zone(
    lips: np.ndarray, shape: tuple[int, int], share: float = LIP_SHARE, sample: int = 4000
) -> np.ndarray:
    """(h, w) bool: where at least ``share`` of the mouths ``lips`` (N, 20, 2 view pixels; rows with
    NaN are skipped, at most ``sample`` rows are drawn, evenly) have their lips (the outer contour)."""
    pts = np.asarray(lips, np.float64)
    pts = pts[np.isfinite(pts).all(axis=(1, 2))]
    if len(pts) == 0:
        raise InputError("lip zone: no mouth of the database has lip landmarks; rebuild it")
    pts = pts[np.linspace(0, len(pts) - 1, min(sample, len(pts))).round().astype(int)]
    h, w = shape
    count = np.zeros((h, w), np.float32)
    one = np.zeros((h, w), np.uint8)
    for p in np.rint(pts[:, OUTER_LIP] * 4).astype(np.int32):  # 2 bits of sub-pixel precision
        one[...] = 0
        cv2.fillPoly(one, [p], 1, lineType=cv2.LINE_8, shift=2)
        count += one
    return count >= max(1.0, share * len(pts))


def paste_region(normalizer: Normalizer, zone: np.ndarray) -> np.ndarray:
    """(h, w) float32 the pose-independent bound of the pasting region: the skin region
    (:func:`~talkinghead.vision.region.skin_region`) of the 3D mask's own outline, with the lip
    zone ``zone`` (h, w bool) inside. Each mouth image and each background frame bring their own
    frame's region on top (their alpha)."""
    spec = normalizer.spec
    pts = normalizer.mask_to_view(normalizer.mask.points)
    region = skin_region((spec.height, spec.width), pts[FACE_OVAL], normalizer.nose_y, zone, spec.mouth_width)
    if not (region >= 1.0).any():
        raise InputError(
            f"mouth view {spec.width}×{spec.height}: no room for a pasting region between the face "
            "outline and the nose; rebuild the database with a larger --mouth-size"
        )
    return region


SHADING_GRID = (4, 3)
"""Columns × rows of the cells whose mean log colour describe how a mouth image's skin is lit."""
SHADING_MIN_PIXELS = 30
"""A cell counts only where this many of its pixels are skin of the image."""


def shading_layout(
    images: np.ndarray, alphas: np.ndarray, weight: np.ndarray, grid: tuple[int, int] = SHADING_GRID
) -> np.ndarray:
    """(N, cells·3) float32 how the skin of each mouth image is lit: the mean log colour of each cell
    of a ``grid`` over the view, where ``weight`` (h, w; the skin beside the lips) and the image's
    alpha are both at least ½, less the mean over the cells (a global gain or colour cast, which the
    renderer's light match removes, does not count). NaN where a cell shows too little skin.

    Two recordings lit from different sides differ here by several times what the frames of one
    recording differ by, so it tells which mouth images can be pasted onto which background."""
    imgs = np.asarray(images)
    alp = np.asarray(alphas)
    if imgs.ndim != 4 or alp.shape != imgs.shape[:3]:
        raise InputError(
            f"shading layout: images {imgs.shape} and alphas {alp.shape} must be (N, h, w, 3) and (N, h, w)"
        )
    h, w = weight.shape
    gx, gy = grid
    cell = ((np.arange(h)[:, None] * gy // h) * gx + (np.arange(w)[None] * gx // w)).ravel()
    cells = gx * gy
    out = np.full((len(imgs), cells, 3), np.nan, np.float32)
    base = np.asarray(weight).ravel() >= 0.5
    for i in range(len(imgs)):
        use = base & (alp[i].ravel() >= 128 if alp.dtype == np.uint8 else alp[i].ravel() >= 0.5)
        count = np.bincount(cell[use], minlength=cells)
        logs = np.log(imgs[i].reshape(-1, 3)[use].astype(np.float32) + np.float32(8.0))
        sums = np.stack([np.bincount(cell[use], weights=logs[:, c], minlength=cells) for c in range(3)], 1)
        ok = count >= SHADING_MIN_PIXELS
        if ok.any():
            means = sums[ok] / count[ok, None]
            out[i, ok] = means - means.mean(axis=0)
    return out.reshape(len(imgs), cells * 3)
