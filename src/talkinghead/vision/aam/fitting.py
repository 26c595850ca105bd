"""Fitting the lip AAM to mouth images (thesis sec. 2.3.1).

Search (sec. 2.3.1, "fixed Jacobian estimate"): the residual ``r = g_image(p, c) − g_model(c)`` is reduced
by the constant update ``δq = −R r`` with ``R = J⁺`` and ``J = ∂r/∂q`` estimated once at build time by
displacing the parameters ``q = (a, b, t_x, t_y, c)`` of every training image (Cootes et al. 2001); each
step is tried at 1, ½, ¼ of its length and kept only if the texture error ``mean(r²)`` drops. Warping is
one ``cv2.remap``: the barycentric coordinates of every reference pixel are precomputed, so the sampling
positions are a fixed linear map of the landmarks; a batch of images is stacked into one tall image and
sampled by one ``remap`` per step.

Closures (``settle_inner_lips``, after the search): the texture model sees the dark crease of touching lips
like a thin opening, so a fit may leave its inner contours a pixel or two apart at a closure, depending on
its training set; where the MediaPipe lips the search started from see contact, the fitted inner contours are
collapsed onto the crease in the image, so a closure reads inner height ≈ 0 (sec. 2.2.1).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.aam.model import (
    AAM,
    N_POSE,
    AAMFit,
    align_to,
    max_batch,
    model_shapes,
    q_to_pose,
    sample_textures,
    stack_tall,
    texture_residual,
)
from talkinghead.vision.aam.scheme import INNER_LOWER_COLS, INNER_UPPER_COLS, N_POINTS, inner_gaps


def initial_params(model: AAM, images: np.ndarray, init_shapes: np.ndarray) -> np.ndarray:
    """Search start q (N, 4 + n_c) from initial landmarks: pose by Procrustes, c by Eq. 2.10."""
    images = np.asarray(images)
    init_shapes = np.asarray(init_shapes, float)
    step = max_batch(images.shape[1])
    parts = [
        _initial_q(model, stack_tall(images[s : s + step]), images.shape[1], init_shapes[s : s + step])
        for s in range(0, len(images), step)
    ]
    return np.concatenate(parts)


def _initial_q(model: AAM, tall: np.ndarray, height: int, init_shapes: np.ndarray) -> np.ndarray:
    """``initial_params`` for one stacked batch; b_s, b_g and c are clipped at ±3 standard deviations."""
    aligned, pose_q = align_to(init_shapes, model.mean_shape)
    sd_s = np.sqrt(model.shape_var)
    b_s = (aligned.reshape(len(aligned), -1) - model.mean_shape.reshape(-1)) @ model.shape_modes
    g = sample_textures(model.warp, tall, height, np.arange(len(init_shapes)), init_shapes).astype(float)
    sd_g = np.sqrt(model.texture_var)
    b_g = np.clip((g - model.mean_texture) @ model.texture_modes, -3 * sd_g, 3 * sd_g)
    b = np.concatenate([np.clip(b_s, -3 * sd_s, 3 * sd_s) * model.shape_weight, b_g], axis=1)
    sd_c = np.sqrt(model.combined_var)
    return np.concatenate([pose_q, np.clip(b @ model.combined_modes, -3 * sd_c, 3 * sd_c)], axis=1)


def fit_many(
    model: AAM,
    images: np.ndarray,
    init_shapes: np.ndarray,
    *,
    max_iter: int = 20,
    tol: float = 0.01,
    batch: int = 256,
) -> AAMFit:
    """AAM search (sec. 2.3.1) on images (N, H, W, 3) from initial landmarks (N, 20, 2).

    Each step applies δq = −R r and keeps the first of 1, ½, ¼ × δq that lowers the texture error; an image
    stops when no step helps, when its landmarks move less than ``tol`` pixels, or after ``max_iter`` steps.
    Batches of ``batch`` images are processed together (one remap per step for the whole batch).
    """
    images = np.asarray(images)
    init_shapes = np.asarray(init_shapes, float)
    if init_shapes.shape != (len(images), N_POINTS, 2):
        raise InputError(f"AAM fit: init shapes must be ({len(images)}, 20, 2), got {init_shapes.shape}")
    if len(images) == 0:
        n_c = model.combined_var.size
        return AAMFit(
            np.zeros((0, N_POINTS, 2)), np.zeros((0, 4)), np.zeros((0, n_c)), np.zeros(0), np.zeros(0, int)
        )
    batch = max(1, min(batch, max_batch(images.shape[1])))
    parts = [
        _fit_batch(model, images[s : s + batch], init_shapes[s : s + batch], max_iter, tol)
        for s in range(0, len(images), batch)
    ]
    return AAMFit(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(AAMFit)))


def fit_lips(model: AAM, images: np.ndarray, mediapipe: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The analysis' lip landmarks (N, 20, 2) float32 of a recording's normalized mouths: the AAM
    search from MediaPipe's lips (:func:`fit_many`) on every ``valid`` frame with finite MediaPipe
    landmarks, then the closure step (:func:`settle_inner_lips`, MediaPipe deciding contact, so
    closures read 0 whatever the AAM's training set); NaN on the other frames."""
    out = np.full((len(images), N_POINTS, 2), np.nan, np.float32)
    ok = np.asarray(valid, bool) & np.isfinite(mediapipe).all(axis=(1, 2))
    if ok.any():
        fitted = fit_many(model, images[ok], mediapipe[ok]).landmarks
        out[ok] = settle_inner_lips(images[ok], fitted, mediapipe[ok])
    return out


def fit(
    model: AAM, image: np.ndarray, init_shape: np.ndarray, *, max_iter: int = 20, tol: float = 0.01
) -> AAMFit:
    """AAM search on one image (H, W, 3) from initial landmarks (20, 2); an AAMFit with one row."""
    return fit_many(model, np.asarray(image)[None], np.asarray(init_shape)[None], max_iter=max_iter, tol=tol)


def _fit_batch(model: AAM, images: np.ndarray, init_shapes: np.ndarray, max_iter: int, tol: float) -> AAMFit:
    n = len(images)
    tall = stack_tall(images)
    height = images.shape[1]
    q = _initial_q(model, tall, height, init_shapes)
    sd_c = np.sqrt(model.combined_var)
    lo = np.concatenate([np.full(N_POSE, -np.inf), -3 * sd_c])
    hi = -lo
    idx_all = np.arange(n)
    r = texture_residual(model, tall, height, idx_all, q)
    err = (r**2).mean(axis=1)
    iters = np.zeros(n, int)
    active = np.ones(n, bool)
    update = model.update
    for _ in range(max_iter):
        act = np.flatnonzero(active)
        if act.size == 0:
            break
        dq = -(r[act] @ update.T).astype(float)
        pending = act
        pend_dq = dq
        moved = np.zeros(n, bool)
        for frac in (1.0, 0.5, 0.25):
            cand = np.clip(q[pending] + frac * pend_dq, lo, hi)
            rc = texture_residual(model, tall, height, pending, cand)
            ec = (rc**2).mean(axis=1)
            better = ec < err[pending]
            if better.any():
                ok = pending[better]
                shift = np.abs(model_shapes(model, cand[better]) - model_shapes(model, q[ok])).max(
                    axis=(1, 2)
                )
                q[ok] = cand[better]
                r[ok] = rc[better]
                err[ok] = ec[better]
                iters[ok] += 1
                moved[ok] = shift >= tol
            pending = pending[~better]
            pend_dq = pend_dq[~better]
            if pending.size == 0:
                break
        active &= moved
    return AAMFit(
        landmarks=model_shapes(model, q),
        pose=q_to_pose(q[:, :N_POSE]),
        c=q[:, N_POSE:],
        error=err,
        iterations=iters,
    )


LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def _darkest_points(images: np.ndarray, upper: np.ndarray, lower: np.ndarray, samples: int) -> np.ndarray:
    """Darkest point (N, 3, 2) of every segment upper → lower (N, 3, 2) in the images (N, H, W, 3).

    Luminance (BT.601) is sampled at ``samples`` equidistant points of each segment (bicubic: bilinear
    samples of a blurred line have their minimum at a pixel centre, biased by up to ⅓ px); the minimum
    is refined to sub-sample precision by the parabola through it and its neighbours. At a closure the
    segment crosses the lips' contact line, a dark crease; this is where both inner contours belong.
    """
    n, height, width = images.shape[:3]
    t = np.linspace(0.0, 1.0, samples)
    pts = upper[:, :, None] + t[None, None, :, None] * (lower - upper)[:, :, None]  # (N, 3, S, 2)
    lum = np.empty(pts.shape[:3], np.float32)
    step = max_batch(height)
    for s in range(0, n, step):
        part = pts[s : s + step].reshape(min(step, n - s), -1, 2)
        mx = np.clip(part[..., 0], 0, width - 1).astype(np.float32)
        my = (np.clip(part[..., 1], 0, height - 1) + np.arange(len(part))[:, None] * height).astype(
            np.float32
        )
        rgb = cv2.remap(stack_tall(images[s : s + step]), mx, my, cv2.INTER_CUBIC)
        lum[s : s + step] = (rgb @ LUMA).reshape(-1, *pts.shape[1:3])
    k = np.clip(lum.argmin(axis=2), 1, samples - 2)
    y0, y1, y2 = (np.take_along_axis(lum, (k + o)[..., None], axis=2)[..., 0] for o in (-1, 0, 1))
    curv = y0 - 2 * y1 + y2
    offset = np.where(curv > 1e-6, 0.5 * (y0 - y2) / np.maximum(curv, 1e-6), 0.0)
    at = np.clip((k + np.clip(offset, -1.0, 1.0)) / (samples - 1), 0.0, 1.0)
    at = np.where(lum.min(axis=2) == lum.max(axis=2), 0.5, at)  # a flat profile: the middle
    return upper + at[..., None] * (lower - upper)


def settle_inner_lips(
    images: np.ndarray,
    fitted: np.ndarray,
    reference: np.ndarray,
    *,
    ratio: float = 0.5,
    samples: int = 17,
) -> np.ndarray:
    """Inner lip contours of AAM fits (N, 20, 2) that close where an independent detector sees contact.

    Why: the AAM's texture model cannot tell the dark crease where closed lips touch from a thin mouth
    opening (both are a dark band between the lips), so whether a fitted closure reads 0 depends on how the
    refinement of sec. 2.3.1 happened to label the closed mouths of its 40 training images: on GRID s1,
    AAMs trained on different image sets close the lips at p/b/m very differently
    (``benchmarks/build_grid.py``; ``benchmarks/aam_protocol.py`` reports the errors after this step as
    ``*_settled_px``). ``reference`` (N, 20, 2) are landmarks from a detector that does not
    depend on that training set (the MediaPipe lips the fit started from): its inner contours meet at
    contact.

    What: at each of the three inner column pairs where the reference sees less than ``ratio`` of the
    fitted gap g (``inner_gaps``), i.e. where the two detectors disagree on whether there is an opening
    rather than on its size, the gap is reduced to the reference gap g_ref: both points move towards the
    darkest point of the image on the segment between them (``_darkest_points``, the contact line) by the
    factor g_ref / g, so a closure collapses onto the crease. Elsewhere (openings both detectors see, where
    the AAM's sub-pixel contours are the better measurement) and for all other landmarks the fit is kept. The
    result feeds the inner height of ``features.lip_geometry`` (closure = inner height ≈ 0, sec. 2.2.1).
    """
    images = np.asarray(images)
    out = np.array(fitted, float, copy=True)
    ref = np.asarray(reference, float)
    if out.shape != (len(images), N_POINTS, 2) or ref.shape != out.shape:
        raise InputError(
            f"settle_inner_lips: fitted and reference must be ({len(images)}, 20, 2), "
            f"got {out.shape}, {ref.shape}"
        )
    if len(out) == 0:
        return out
    gap = inner_gaps(out)
    gap_ref = np.maximum(inner_gaps(ref), 0.0)
    shrink = (gap > 0) & (gap_ref < ratio * gap)
    factor = np.where(shrink, gap_ref / np.where(gap > 0, gap, 1.0), 1.0)[..., None]  # (N, 3, 1)
    upper, lower = out[:, INNER_UPPER_COLS], out[:, INNER_LOWER_COLS]
    centre = _darkest_points(images, upper, lower, samples)
    out[:, INNER_UPPER_COLS] = np.where(shrink[..., None], centre + factor * (upper - centre), upper)
    out[:, INNER_LOWER_COLS] = np.where(shrink[..., None], centre + factor * (lower - centre), lower)
    return out
