"""Morphing at large junctions of the selected mouth sequence (thesis sec. 2.3.1, Fig. 2.13).

Where two selected segments join with a large visual difference, a plain cross-dissolve shows two
half-transparent mouths at once. The thesis morphs instead: both mouth images are warped to the
interpolated lip shape ``(1 − t)·a_pts + t·b_pts`` (feature points from the lip AAM) and then
cross-dissolved with weight ``t``. Small junctions are cut directly. The thesis morphs only the largest
quarter of the transitions; we morph all but the smallest quarter, over two frames: the thesis' quarter
over four frames blurs the timing of the turning points, and hard cuts everywhere lose closures. Chosen
on the rendered mouths with ``benchmarks/evaluate_grid.py``; figures in benchmarks/RESULTS.md.

:func:`feature_warp` is a piecewise-affine warp over a triangulation of the 20 lip landmarks (the lip
bands of :func:`talkinghead.vision.aam.scheme.lip_triangles`) and fixed points on the image border (joined
to the outer lip contour by angle around its centroid), built into one ``cv2.remap``.
:func:`morph` is the morph of two images, :func:`junction_plan` says which output frames get a morph
of which rows, :func:`morphed_mouths` yields the mouth images of a selection with morphs applied and
:func:`morphed_features` the per-frame features of what they show (for the evaluation).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from typing import NamedTuple

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.mouth import Selection
from talkinghead.vision.aam.scheme import INNER, N_POINTS, OUTER, lip_triangles, zipper

THRESHOLD_PERCENTILE = 25.0
"""Default threshold: this percentile of the selection's junction distances ``f`` (Eq. 2.4), so that
the smallest quarter of the junctions between segments are cut and the rest morphed (see above)."""

WIDTH = 1
"""Default half-width of a morph: the frames ``j`` and ``j + 1`` on either side of a junction."""

BORDER_PER_SIDE = 5
"""Points per image side (corners included) that stay fixed in :func:`feature_warp`."""

BATCH = 256
"""Output frames whose mouths :func:`morphed_mouths` reads from the database at once."""

_LIP_TRIANGLES = np.array(
    sorted((tuple(t) for t in lip_triangles() if max(t) < N_POINTS), key=lambda t: min(t) < INNER[0]), np.intp
)
"""The lip bands of the AAM triangulation, the mouth opening (inner points only) first: where a closed
mouth's inner contours cross and fold the opening, the lips drawn after it win."""
_MIN_AREA = 1e-3
DETAIL_SIGMA = 1.5
"""Pixels: the Gaussian blur that separates a morph's fine detail (kept at full strength) from its
coarse image (blended plainly); see :func:`detail_preserving_blend`."""
DETAIL_WINDOW = 7
"""Pixels: the side of the window over which the detail's energy is matched."""
DETAIL_OFFSET = 8.0
"""Grey levels added before the logarithm the detail is matched in (contrast as the eye sees it, and
as the composite measure's sharpness counts it: a dark cavity's edge is not noise)."""
DETAIL_MAX_GAIN = 2.5
"""The most a morph's fine detail is amplified: where one image is nearly flat (a closed mouth) and the
other holds teeth, the plain blend keeps little of the teeth's contrast in log terms."""


class MorphFrame(NamedTuple):
    """One output ``frame`` shown as the morph of database rows ``row_a`` → ``row_b`` at weight ``t``."""

    frame: int
    row_a: int
    row_b: int
    t: float


def border_points(height: int, width: int, per_side: int = BORDER_PER_SIDE) -> np.ndarray:
    """``(4·(per_side − 1), 2)`` points around the image border (pixel-edge coordinates), anticlockwise
    in image coordinates from the top-left corner."""
    if per_side < 2:
        raise InputError(f"border_points: per_side must be ≥ 2, got {per_side}")
    x0, y0, x1, y1 = -0.5, -0.5, width - 0.5, height - 0.5
    s = np.linspace(0.0, 1.0, per_side)[:-1]
    sides = [
        np.column_stack([x0 + s * 0, y0 + s * (y1 - y0)]),  # left, downwards
        np.column_stack([x0 + s * (x1 - x0), y1 + s * 0]),  # bottom, rightwards
        np.column_stack([x1 + s * 0, y1 - s * (y1 - y0)]),  # right, upwards
        np.column_stack([x1 - s * (x1 - x0), y0 + s * 0]),  # top, leftwards
    ]
    return np.concatenate(sides).astype(np.float64)


def _ring_triangles(pts: np.ndarray, n_border: int) -> np.ndarray:
    """Triangles joining the outer lip contour to the border ring (indices ``N_POINTS…``), both
    ordered by angle around the outer contour's centroid in ``pts``."""
    centre = pts[OUTER].mean(axis=0)
    border = np.arange(N_POINTS, N_POINTS + n_border)
    ang_o = np.arctan2(*(pts[OUTER] - centre)[:, ::-1].T)
    ang_b = np.arctan2(*(pts[border] - centre)[:, ::-1].T)
    start = ang_o.min()
    ang_o = np.mod(ang_o - start, 2 * np.pi)
    ang_b = np.mod(ang_b - start, 2 * np.pi)
    io, ib = np.argsort(ang_o, kind="stable"), np.argsort(ang_b, kind="stable")
    a, ta = [*OUTER[io], OUTER[io[0]]], np.r_[ang_o[io], 2 * np.pi]
    b, tb = [*border[ib], border[ib[0]]], np.r_[ang_b[ib], ang_b[ib[0]] + 2 * np.pi]
    return np.array(zipper(a, ta, b, tb), np.intp)


def _check_points(name: str, pts: np.ndarray) -> np.ndarray:
    p = np.asarray(pts, dtype=np.float64)
    if p.shape != (N_POINTS, 2) or not np.all(np.isfinite(p)):
        raise InputError(f"{name}: expected {N_POINTS} finite lip landmarks (20, 2), got {p.shape}")
    return p


def _check_image(name: str, image: np.ndarray) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.shape[0] < 2 or img.shape[1] < 2 or img.size == 0:
        raise InputError(f"{name}: expected an (H, W) or (H, W, C) image, got shape {img.shape}")
    return img


@lru_cache(maxsize=8)
def pixel_grid(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Read-only ``(H, W)`` float32 pixel-centre coordinates ``x`` and ``y``."""
    ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
    xs.flags.writeable = False
    ys.flags.writeable = False
    return xs, ys


def warp_triangles(
    height: int, width: int, src_pts: np.ndarray, dst_pts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The triangles ``(n, 3, 2)`` of the piecewise-affine warp moving ``src_pts`` to ``dst_pts``
    (lip landmarks ``(20, 2)`` and the fixed border of an ``height`` × ``width`` image), in the source
    and in the destination; triangles without area in the destination are left out."""
    src = _check_points("feature_warp: src_pts", src_pts)
    dst = _check_points("feature_warp: dst_pts", dst_pts)
    border = border_points(height, width)
    s_all = np.concatenate([src, border])
    d_all = np.concatenate([dst, border])
    tris = np.concatenate([_LIP_TRIANGLES, _ring_triangles(d_all, len(border))])
    d_tri = d_all[tris]
    s_tri = s_all[tris]
    e1, e2 = d_tri[:, 1] - d_tri[:, 0], d_tri[:, 2] - d_tri[:, 0]
    keep = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]) > _MIN_AREA
    return s_tri[keep], d_tri[keep]


def warp_points(
    points: np.ndarray, height: int, width: int, src_pts: np.ndarray, dst_pts: np.ndarray
) -> np.ndarray:
    """``points`` ``(P, 2)`` of an image moved as :func:`feature_warp` moves its pixels (lip landmarks
    ``src_pts`` → ``dst_pts``): each through the affine map of the source triangle holding it (the
    nearest one when none does); e.g. another detector's landmarks of the warped image."""
    s_tri, d_tri = warp_triangles(height, width, src_pts, dst_pts)
    p = np.asarray(points, dtype=np.float64)
    e1, e2 = s_tri[:, 1] - s_tri[:, 0], s_tri[:, 2] - s_tri[:, 0]  # (n, 2)
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    ok = np.abs(det) > _MIN_AREA
    s_tri, d_tri, e1, e2, det = s_tri[ok], d_tri[ok], e1[ok], e2[ok], det[ok]
    rel = p[:, None, :] - s_tri[None, :, 0]  # (P, n, 2)
    u = (rel[..., 0] * e2[:, 1] - rel[..., 1] * e2[:, 0]) / det
    v = (e1[:, 0] * rel[..., 1] - e1[:, 1] * rel[..., 0]) / det
    outside = np.maximum.reduce([-u, -v, u + v - 1.0, np.zeros_like(u)])  # 0 inside a triangle
    best = np.argmin(outside, axis=1)
    i = np.arange(len(p))
    ub, vb = u[i, best], v[i, best]
    d0 = d_tri[best, 0]
    return d0 + ub[:, None] * (d_tri[best, 1] - d0) + vb[:, None] * (d_tri[best, 2] - d0)


def _inverse_rows(tri: np.ndarray) -> np.ndarray:
    """``(n, 3, 3)`` the inverse of each triangle's matrix of rows ``[x y 1]`` (``tri`` ``(n, 3, 2)``,
    none degenerate), by its adjugate: a per-triangle LAPACK call costs little alone but stalls on
    the BLAS threads while the pipeline's other threads work."""
    (x0, y0), (x1, y1), (x2, y2) = tri[:, 0].T, tri[:, 1].T, tri[:, 2].T
    det = x0 * (y1 - y2) + x1 * (y2 - y0) + x2 * (y0 - y1)
    adj = np.stack([
        np.stack([y1 - y2, y2 - y0, y0 - y1], axis=1),
        np.stack([x2 - x1, x0 - x2, x1 - x0], axis=1),
        np.stack([x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0], axis=1),
    ], axis=1)  # fmt: skip
    return adj / det[:, None, None]


def warp_maps(
    height: int, width: int, src_pts: np.ndarray, dst_pts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps ``(H, W)`` float32 of the piecewise-affine warp moving ``src_pts`` to
    ``dst_pts`` (lip landmarks ``(20, 2)``; the image border stays fixed). Each output pixel is mapped
    through the affine map of the triangle of the destination shape that holds it."""
    s_tri, d_tri = warp_triangles(height, width, src_pts, dst_pts)
    m = np.einsum("nij,njk->nki", _inverse_rows(d_tri), s_tri)  # affine dst → src, (n, 2, 3): M·[x y 1]ᵀ = src
    m = np.concatenate([m, [[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]])  # last: identity for uncovered pixels
    label = np.full((height, width), -1, np.int32)
    shift = 4
    fixed = np.round(d_tri * (1 << shift)).astype(np.int32)
    for k, poly in enumerate(fixed):
        cv2.fillConvexPoly(label, poly, k, lineType=cv2.LINE_8, shift=shift)
    xs, ys = pixel_grid(height, width)
    a = m.astype(np.float32)[label]  # (H, W, 2, 3)
    map_x = a[..., 0, 0] * xs + a[..., 0, 1] * ys + a[..., 0, 2]
    map_y = a[..., 1, 0] * xs + a[..., 1, 1] * ys + a[..., 1, 2]
    return map_x, map_y


def feature_warp(image: np.ndarray, src_pts: np.ndarray, dst_pts: np.ndarray) -> np.ndarray:
    """``image`` ``(H, W)`` or ``(H, W, C)`` warped piecewise-affinely so that its lip landmarks move
    from ``src_pts`` to ``dst_pts`` (``(20, 2)`` in pixel coordinates); the border stays in place.
    Bicubic sampling (a morphed mouth should be as sharp as the recorded ones), edge pixels
    replicated; same shape and dtype as ``image``."""
    img = _check_image("feature_warp", image)
    if np.array_equal(np.asarray(src_pts), np.asarray(dst_pts)):
        _check_points("feature_warp: src_pts", src_pts)
        return img.copy()
    map_x, map_y = warp_maps(img.shape[0], img.shape[1], src_pts, dst_pts)
    return _remap(img, map_x, map_y)


def _remap(img: np.ndarray, map_x: np.ndarray, map_y: np.ndarray) -> np.ndarray:
    if img.ndim == 3 and img.shape[2] > 4:
        return np.stack([_remap(img[..., c], map_x, map_y) for c in range(img.shape[2])], axis=2)
    out = cv2.remap(img, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(img.shape)


def morph(
    a: np.ndarray,
    a_pts: np.ndarray,
    b: np.ndarray,
    b_pts: np.ndarray,
    t: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The morph of image ``a`` (landmarks ``a_pts``) into ``b`` (``b_pts``) at ``t`` ∈ [0, 1]: both
    warped to the shape ``(1 − t)·a_pts + t·b_pts`` and cross-dissolved with weight ``t``; uint8
    images keep their fine detail (:func:`detail_preserving_blend`). Images ``(H, W)`` or ``(H, W, C)`` of one shape and dtype (stack the alpha as a last
    channel to morph it too). Returns the image and the interpolated landmarks ``(20, 2)``; ``t = 0``
    gives ``a``, ``t = 1`` gives ``b``."""
    ia, ib = _check_image("morph: a", a), _check_image("morph: b", b)
    if ia.shape != ib.shape or ia.dtype != ib.dtype:
        raise InputError(f"morph: images differ: {ia.shape} {ia.dtype} and {ib.shape} {ib.dtype}")
    if not 0.0 <= t <= 1.0:
        raise InputError(f"morph: t must be in [0, 1], got {t}")
    pa = _check_points("morph: a_pts", a_pts)
    pb = _check_points("morph: b_pts", b_pts)
    pts = (1.0 - t) * pa + t * pb
    if t == 0.0:
        return ia.copy(), pts
    if t == 1.0:
        return ib.copy(), pts
    wa = feature_warp(ia, pa, pts)
    wb = feature_warp(ib, pb, pts)
    if ia.dtype == np.uint8:
        return detail_preserving_blend(wa, wb, t), pts
    out = cv2.addWeighted(wa, 1.0 - t, wb, t, 0.0)
    return out.reshape(ia.shape).astype(ia.dtype, copy=False), pts


def _high_pass(img: np.ndarray) -> np.ndarray:
    """``img`` (H, W, C) float32 minus its Gaussian blur of :data:`DETAIL_SIGMA` pixels."""
    return img - cv2.GaussianBlur(img, (0, 0), DETAIL_SIGMA).reshape(img.shape)


def _energy(high: np.ndarray) -> np.ndarray:
    """(H, W) float32 sum of squares of ``high`` (H, W, C) over its channels."""
    return np.einsum("hwc,hwc->hw", high, high, dtype=np.float32)


def _local(energy: np.ndarray) -> np.ndarray:
    """``energy`` (H, W) averaged over a square window of :data:`DETAIL_WINDOW` pixels."""
    return cv2.blur(energy, (DETAIL_WINDOW, DETAIL_WINDOW), borderType=cv2.BORDER_REFLECT)


def detail_preserving_blend(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """The cross-dissolve ``(1 − t)·a + t·b`` of two aligned images (H, W, C) uint8 with their fine
    detail kept at the strength each image has on its own.

    A cross-dissolve averages the fine texture of two images (teeth edges, skin grain, lip creases)
    that does not line up after the warp, and the average of two such textures has less contrast than
    either (at ``t = ½`` half their energy), so a morphed frame looks softer than the recorded ones
    around it: the mouth blurs at every junction. Here the blend's high band (its log intensity minus
    a Gaussian blur of :data:`DETAIL_SIGMA` px) is amplified, per pixel, so that its local energy is
    the interpolation ``(1 − t)·E_a + t·E_b`` of the two images' own (windows of :data:`DETAIL_WINDOW`
    px), the variance-preserving blend of texture synthesis. The gain is at least 1 (where the
    textures agree, e.g. neighbouring frames, nothing changes) and at most :data:`DETAIL_MAX_GAIN`,
    and every pixel stays between the two images' values there: nothing is made brighter or darker
    than either image shows (no halo where a dark cavity meets teeth). The coarse image (shape,
    shading, the lip heights) is the plain blend. The colour channels (the first three) share one
    gain; further channels (an alpha) are blended plainly."""
    fa, fb = a.astype(np.float32), b.astype(np.float32)
    if fa.ndim == 2:
        fa, fb = fa[..., None], fb[..., None]
    out = (1.0 - t) * fa + t * fb
    n = min(3, out.shape[2])
    ca, cb, plain = fa[..., :n], fb[..., :n], out[..., :n]
    off = np.float32(DETAIL_OFFSET)
    cm = np.log(plain + off)
    hm = _high_pass(cm)
    # the blur is linear: one window average of the two images' interpolated energy
    wanted = _local(
        (1.0 - t) * _energy(_high_pass(np.log(ca + off))) + t * _energy(_high_pass(np.log(cb + off)))
    )
    gain = np.sqrt(wanted / np.maximum(_local(_energy(hm)), np.float32(1e-9)))
    np.clip(gain, 1.0, DETAIL_MAX_GAIN, out=gain)
    restored = np.exp(cm + (gain[..., None] - 1.0) * hm) - off
    # the detail is added in log terms, which brightens on average: keep the plain blend's local mean
    restored += cv2.GaussianBlur(plain - restored, (0, 0), 2.0 * DETAIL_SIGMA).reshape(restored.shape)
    out[..., :n] = np.clip(restored, np.minimum(ca, cb), np.maximum(ca, cb))
    return np.clip(np.rint(out), 0, 255).astype(a.dtype).reshape(a.shape)


def default_threshold(selection: Selection, percentile: float = THRESHOLD_PERCENTILE) -> float:
    """``percentile`` of the visual distances ``f`` at the junctions between segments of ``selection``
    (``inf`` when it has none): junctions above it are morphed."""
    starts = np.asarray(selection.segments)[1:, 0]
    if starts.size == 0:
        return float("inf")
    return float(np.percentile(np.asarray(selection.visual, dtype=np.float64)[starts - 1], percentile))


def _continued(rows: np.ndarray, j: int, k: int, linked: np.ndarray | None) -> int:
    """The row shown at output frame ``k`` by the recording through ``rows[j]``: followed along
    ``linked`` (forwards or backwards) as far as it goes, else held."""
    r = int(rows[j])
    if linked is None:
        return r
    for _ in range(abs(k - j)):
        if k > j and r < len(linked) and linked[r]:
            r += 1
        elif k < j and 0 < r <= len(linked) and linked[r - 1]:
            r -= 1
        else:
            break
    return r


def junction_plan(
    selection: Selection,
    threshold: float | None = None,
    width: int = WIDTH,
    *,
    linked: np.ndarray | None = None,
) -> list[MorphFrame]:
    """The morphed output frames of ``selection``, in frame order.

    Every junction between segments (between output frames ``j`` and ``j + 1``) whose visual distance
    ``f`` exceeds ``threshold`` (default :func:`default_threshold`) gets a morph on the frames
    ``j + 1 − w … j + w`` with ``t`` rising linearly (``1/(2w+1) … 2w/(2w+1)``), ``w = width`` shrunk
    so windows of neighbouring morphed junctions do not overlap. ``row_a`` is the outgoing segment's
    recording (``rows[j]``) continued on its recorded neighbours, ``row_b`` the incoming one's
    (``rows[j+1]``), continued backwards. ``linked`` ``(N,)``: ``linked[r]`` is true when database row
    ``r + 1`` is the recorded frame after row ``r`` (:func:`linked_rows`); without it rows are held.
    Smaller junctions are cut directly (no entry)."""
    if width < 0:
        raise InputError(f"junction_plan: width must be ≥ 0, got {width}")
    rows = np.asarray(selection.rows)
    n_frames = len(rows)
    visual = np.asarray(selection.visual, dtype=np.float64)
    if visual.shape != (max(n_frames - 1, 0),):
        raise InputError(f"junction_plan: {n_frames} frames but {visual.shape} junction distances")
    try:
        thr = default_threshold(selection) if threshold is None else float(threshold)
    except (TypeError, ValueError):
        raise InputError(f"junction_plan: threshold must be a number, got {threshold!r}") from None
    if np.isnan(thr):
        raise InputError("junction_plan: threshold is NaN")
    segments = np.asarray(selection.segments)
    if segments.ndim != 2 or segments.shape[1] != 2:
        raise InputError(f"junction_plan: segments must be (L, 2), got {segments.shape}")
    starts = segments[1:, 0].astype(np.int64)
    if starts.size and (starts.min() < 1 or starts.max() > n_frames - 1):
        raise InputError(f"junction_plan: segment starts {starts.tolist()} outside 1…{n_frames - 1}")
    junctions = starts[visual[starts - 1] > thr] - 1 if starts.size else starts
    plan: list[MorphFrame] = []
    for q, j in enumerate(junctions.tolist()):
        w = width
        if q > 0:
            w = min(w, (j - int(junctions[q - 1])) // 2)
        if q + 1 < len(junctions):
            w = min(w, (int(junctions[q + 1]) - j) // 2)
        lo, hi = j + 1 - w, j + w
        for k in range(max(lo, 0), min(hi, n_frames - 1) + 1):
            t = (k - lo + 1) / (2 * w + 1)
            ra = _continued(rows, j, k, linked)
            rb = _continued(rows, j + 1, k, linked)
            plan.append(MorphFrame(k, ra, rb, t))
    return plan


def morphed_features(features: np.ndarray, rows: np.ndarray, plan: list[MorphFrame]) -> np.ndarray:
    """Per-row ``features`` ``(N,)`` or ``(N, D)`` of the output frames ``rows`` ``(T,)`` as rendered with
    ``plan`` (:func:`junction_plan`): ``features[rows]``, and at a morphed frame ``(1 − t)·a + t·b`` of
    its two rows' features (float64, a new array).

    The morph moves the lip points linearly and cross-dissolves linearly, so this is what measuring
    the morphed image gives, up to the inner height's non-linearity: a widest gap clipped at 0 is at
    most the blend, lower where a closed mouth's lip chains cross (``tests/test_morph.py`` bounds it)."""
    feats = np.asarray(features)
    out = feats[np.asarray(rows, dtype=np.int64)].astype(np.float64)
    if plan:
        frame = np.array([p.frame for p in plan], dtype=np.int64)
        t = np.array([p.t for p in plan]).reshape((-1,) + (1,) * (feats.ndim - 1))
        a = feats[np.array([p.row_a for p in plan], dtype=np.int64)]
        b = feats[np.array([p.row_b for p in plan], dtype=np.int64)]
        out[frame] = (1.0 - t) * a + t * b
    return out


def linked_rows(speaker: Speaker) -> np.ndarray:
    """``(N,)`` bool: row ``r + 1`` is the next recorded frame of row ``r``'s utterance (last: false)."""
    f = speaker.frames
    out = np.zeros(len(f), bool)
    if len(f) > 1:
        out[:-1] = (f.utterance[1:] == f.utterance[:-1]) & (np.diff(f.frame) == 1)
    return out


def blend(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """The plain cross-dissolve ``(1 − t)·a + t·b`` of two images of one shape and dtype: the
    transition the thesis compares morphing with (Fig. 2.13), where two half-transparent mouths show."""
    ia, ib = _check_image("blend: a", a), _check_image("blend: b", b)
    if ia.shape != ib.shape or ia.dtype != ib.dtype:
        raise InputError(f"blend: images differ: {ia.shape} {ia.dtype} and {ib.shape} {ib.dtype}")
    if not 0.0 <= t <= 1.0:
        raise InputError(f"blend: t must be in [0, 1], got {t}")
    return cv2.addWeighted(ia, 1.0 - t, ib, t, 0.0).reshape(ia.shape)


TRANSITIONS = ("morph", "blend")
"""How :func:`morphed_mouths` crosses a large junction: feature-based morph or plain cross-dissolve."""


def morphed_mouths(
    speaker: Speaker,
    selection: Selection,
    threshold: float | None = None,
    width: int = WIDTH,
    *,
    transition: str = "morph",
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(rgb (H, W, 3) uint8, alpha (H, W) uint8)`` of every output frame of ``selection``: the
    selected mouth, or at the frames of :func:`junction_plan` the ``transition`` of its two rows:
    their :func:`morph` (default) or their :func:`blend` (alpha alike). Mouths are read in batches
    of :data:`BATCH` output frames."""
    if transition not in TRANSITIONS:
        raise InputError(f"transition must be one of {', '.join(TRANSITIONS)}, got {transition!r}")
    rows = np.asarray(selection.rows, dtype=np.int64)
    if rows.size and (rows.min() < 0 or rows.max() >= len(speaker)):
        raise InputError(f"morphed_mouths: selection rows outside the database's {len(speaker)} frames")
    plan = {p.frame: p for p in junction_plan(selection, threshold, width, linked=linked_rows(speaker))}
    landmarks = speaker.frames.landmarks
    for lo in range(0, len(rows), BATCH):
        frames = range(lo, min(lo + BATCH, len(rows)))
        need = [int(rows[k]) for k in frames]
        need += [r for k in frames if k in plan for r in (plan[k].row_a, plan[k].row_b)]
        uniq = np.unique(need)
        images, alpha = speaker.mouths(uniq)
        at = {int(r): i for i, r in enumerate(uniq)}
        for k in frames:
            p = plan.get(k)
            if p is None:
                i = at[int(rows[k])]
                yield images[i], alpha[i]
                continue
            ia, ib = at[p.row_a], at[p.row_b]
            a = np.dstack([images[ia], alpha[ia]])
            b = np.dstack([images[ib], alpha[ib]])
            if transition == "blend":
                out = blend(a, b, p.t)
            else:
                out, _ = morph(a, landmarks[p.row_a, :N_POINTS], b, landmarks[p.row_b, :N_POINTS], p.t)
            yield np.ascontiguousarray(out[..., :3]), np.ascontiguousarray(out[..., 3])
