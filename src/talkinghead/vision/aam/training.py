"""Choosing and refining the AAM's training set, and its accuracy study (thesis sec. 2.3.1, Fig. 2.10).

The training mouths are chosen automatically to cover the database's mouth shapes (``select_training_images``);
their initial ("manual") landmarks, MediaPipe's lips, are refined iteratively by fitting a model built
without each image (``refine``), and ``protocol`` measures the accuracy as the thesis does.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.aam.fitting import fit_many
from talkinghead.vision.aam.model import AAM, build, max_batch, stack_tall
from talkinghead.vision.aam.scheme import mouth_measures


def selection_features(images: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Per-image features (N, 6) for choosing a diverse training set: geometry plus coarse appearance.

    Columns: mouth width, outer height, inner height (``mouth_measures``), and inside the mouth opening
    (nine points between the inner lips) relative to the lips: mean luminance, maximum luminance (teeth)
    and mean redness r/(r+g+b) (tongue).
    """
    images = np.asarray(images)
    lm = np.asarray(landmarks, float)
    geom = mouth_measures(lm)
    pairs_lo = lm[:, [13, 14, 15]]
    pairs_up = lm[:, [19, 18, 17]]
    t = np.array([0.25, 0.5, 0.75])[None, None, :, None]
    inside = (pairs_up[:, :, None] + t * (pairs_lo - pairs_up)[:, :, None]).reshape(len(lm), -1, 2)
    lips = np.concatenate(
        [(lm[:, [2, 3, 4]] + lm[:, [13, 14, 15]]) / 2, (lm[:, [8, 9, 10]] + lm[:, [17, 18, 19]]) / 2], axis=1
    )
    pts = np.concatenate([inside, lips], axis=1)
    height, width = images.shape[1:3]
    step = max_batch(height)
    rgb = np.empty((*pts.shape[:2], 3))
    for s in range(0, len(lm), step):
        part = pts[s : s + step]
        mx = np.clip(part[..., 0], 0, width - 1).astype(np.float32)
        my = (np.clip(part[..., 1], 0, height - 1) + np.arange(len(part))[:, None] * height).astype(
            np.float32
        )
        rgb[s : s + step] = cv2.remap(stack_tall(images[s : s + step]), mx, my, cv2.INTER_LINEAR)
    lum = rgb @ np.array([0.299, 0.587, 0.114])
    red = rgb[..., 0] / np.maximum(rgb.sum(axis=-1), 1.0)
    n_in = inside.shape[1]
    lip_lum = lum[:, n_in:].mean(axis=1)
    return np.column_stack(
        [
            geom,
            lum[:, :n_in].mean(axis=1) - lip_lum,
            lum[:, :n_in].max(axis=1) - lip_lum,
            red[:, :n_in].mean(axis=1) - red[:, n_in:].mean(axis=1),
        ]
    )


def select_training_images(features: np.ndarray, k: int = 40, *, clip: float = 3.0) -> np.ndarray:
    """Indices of ``k`` diverse images (sec. 2.3.1: "about 40 mouth images … according to lip open size,
    teeth and tongue") by farthest-point sampling of robustly standardized features (N, F).

    Features are centred on their median, scaled by their interquartile range and clipped at ±``clip``
    so that a few failed detections do not dominate; sampling starts at the most typical image (nearest the
    median) and then repeatedly adds the image farthest from all chosen ones. Deterministic.
    """
    f = np.asarray(features, float)
    if f.ndim != 2 or len(f) == 0:
        raise InputError(f"select_training_images: features must be (N, F), got {f.shape}")
    k = min(k, len(f))
    f = np.where(np.isfinite(f), f, np.nanmedian(f, axis=0))
    med = np.median(f, axis=0)
    iqr = np.subtract(*np.percentile(f, [75, 25], axis=0))
    z = np.clip((f - med) / np.where(iqr > 1e-12, iqr / 1.349, 1.0), -clip, clip)
    chosen = [int(np.argmin((z**2).sum(axis=1)))]
    dist = ((z - z[chosen[0]]) ** 2).sum(axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, ((z - z[nxt]) ** 2).sum(axis=1))
    return np.array(chosen, np.intp)


@dataclass(frozen=True, eq=False)
class Refinement:
    """Outcome of the iterative training-set refinement."""

    model: AAM  # built on the final landmarks
    landmarks: np.ndarray  # (N, 20, 2) refined training landmarks
    corrections: np.ndarray  # (n_iter, 3): mean landmark correction per iteration: euclidean, |dx|, |dy|
    trajectories: np.ndarray  # (n_iter + 1, N, 20, 2): landmarks before the first and after every iteration
    converged: bool


def refine(
    images: np.ndarray,
    init_landmarks: np.ndarray,
    max_iter: int = 10,
    tol: float = 0.05,
    *,
    fit_iter: int = 20,
    **build_options: float | tuple[float, ...],
) -> Refinement:
    """Reduce the "manual" errors of training landmarks (sec. 2.3.1, steps 1–3, Fig. 2.10).

    Step 1: build the AAM from the training set; step 2: fit it to every training image, starting from the
    current landmarks; stop when the mean correction is below ``tol`` pixels; step 3: replace the landmarks
    by the fitted ones and repeat. The returned model is built on the final landmarks.
    """
    images = np.asarray(images)
    current = np.asarray(init_landmarks, float)
    track = [current]
    corrections = []
    converged = False
    model = build(images, current, **build_options)
    build_options = {
        "modes": (model.shape_var.size, model.texture_var.size, model.combined_var.size),
        **build_options,
    }
    for _ in range(max_iter):
        fitted = fit_many(model, images, current, max_iter=fit_iter).landmarks
        delta = fitted - current
        corrections.append([np.linalg.norm(delta, axis=2).mean(), *np.abs(delta).mean(axis=(0, 1))])
        current = fitted
        track.append(current)
        model = build(images, current, **build_options)
        if corrections[-1][0] < tol:
            converged = True
            break
    return Refinement(
        model=model,
        landmarks=current,
        corrections=np.array(corrections).reshape(-1, 3),
        trajectories=np.stack(track),
        converged=converged,
    )


def error_stats(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Point-to-point distances (pixels) between landmark sets: mean, std, max, and mean per axis."""
    d = a - b
    e = np.linalg.norm(d, axis=-1)
    per_image = e.mean(axis=-1)
    return {
        "mean": float(e.mean()),
        "std": float(e.std()),
        "max": float(e.max()),
        "image_std": float(per_image.std()),
        "mean_x": float(np.abs(d[..., 0]).mean()),
        "mean_y": float(np.abs(d[..., 1]).mean()),
    }


@dataclass(frozen=True, eq=False)
class ProtocolResult:
    """The figures of the thesis' accuracy study, plus what produced them."""

    train: np.ndarray  # indices of the 40 training images
    test: np.ndarray  # indices of the 100 test images
    manual_error: dict[str, float]  # manual (initial) vs ground-truth landmarks of the test images
    detection_error: dict[str, float]  # refined 40-image AAM on the test images vs ground truth
    detection_error_unrefined: dict[str, float]  # non-refined 40-image AAM vs ground truth
    refinement: Refinement  # of the 40-image model
    extended: Refinement  # of the 140-image model (ground truth)
    ground_truth: np.ndarray  # (n_test, 20, 2)
    detected: np.ndarray  # (n_test, 20, 2) refined model
    detected_unrefined: np.ndarray  # (n_test, 20, 2)
    fit_ms: float  # wall time of fitting the refined model, per test image


def protocol(
    images: np.ndarray,
    landmarks: np.ndarray,
    *,
    n_train: int = 40,
    n_test: int = 100,
    seed: int = 0,
    max_iter: int = 10,
    tol: float = 0.05,
    **build_options: float | tuple[float, ...],
) -> ProtocolResult:
    """The accuracy study of sec. 2.3.1 on a database of mouth images (N, H, W, 3) with initial landmarks.

    ``n_train`` diverse training images are selected (``select_training_images``) and ``n_test`` test images
    drawn at random from the rest; the initial ("manual") landmarks of both are refined: the 40-image model
    alone, and the extended model on all 140, whose fit to the test images is the ground truth. Reported:
    manual error (manual vs ground truth) and detection error (40-image model fitted from the manual marks vs
    ground truth), for the refined and the non-refined model.
    """

    images = np.asarray(images)
    landmarks = np.asarray(landmarks, float)
    if len(images) < n_train + n_test:
        raise InputError(f"protocol: needs {n_train + n_test} images, got {len(images)}")
    train = select_training_images(selection_features(images, landmarks), n_train)
    rest = np.setdiff1d(np.arange(len(images)), train)
    test = np.sort(np.random.default_rng(seed).choice(rest, n_test, replace=False))
    both = np.concatenate([train, test])
    opts = {"max_iter": max_iter, "tol": tol, **build_options}
    unrefined = build(images[train], landmarks[train], **build_options)
    refined = refine(images[train], landmarks[train], **opts)
    extended = refine(images[both], landmarks[both], **opts)
    manual = landmarks[test]
    truth = fit_many(extended.model, images[test], manual).landmarks
    t0 = time.perf_counter()
    detected = fit_many(refined.model, images[test], manual).landmarks
    fit_ms = (time.perf_counter() - t0) * 1e3 / n_test
    detected_un = fit_many(unrefined, images[test], manual).landmarks
    return ProtocolResult(
        train=train,
        test=test,
        manual_error=error_stats(manual, truth),
        detection_error=error_stats(detected, truth),
        detection_error_unrefined=error_stats(detected_un, truth),
        refinement=refined,
        extended=extended,
        ground_truth=truth,
        detected=detected,
        detected_unrefined=detected_un,
        fit_ms=fit_ms,
    )
