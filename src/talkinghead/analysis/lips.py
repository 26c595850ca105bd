"""Stages 4 and 5 of the build: the lip AAM trained on mouths chosen from the whole database (its
training landmarks refined iteratively, thesis sec. 2.3.1), then fitted to every mouth image."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.analysis.cache import read_cached, read_utterance, reuse
from talkinghead.analysis.settings import BuildSettings, digest
from talkinghead.errors import InputError
from talkinghead.files import atomic_path, write_text_atomic
from talkinghead.npz import DamagedFile
from talkinghead.vision.aam.fitting import fit_lips
from talkinghead.vision.aam.model import AAM
from talkinghead.vision.aam.training import refine, select_training_images, selection_features


def train_aam(
    order: list[str],
    utt_paths: dict[str, Path],
    settings: BuildSettings,
    work: Path,
    mask_digest: str,
    warn: Callable[[str], None],
) -> tuple[Path, dict[str, Any]]:
    """Stage 4: choose the training mouths from an even sample of all valid frames and refine the
    AAM (kept in the work folder: ``aam-KEY.npz`` and its report ``aam-KEY.json``; a damaged one is
    trained again)."""
    aam_path = work / f"aam-{digest(mask_digest, settings.as_dict(), order)}.npz"
    info_path = aam_path.with_suffix(".json")
    kept = reuse(info_path, _read_info, warn) if reuse(aam_path, AAM.load, warn) else None
    if kept is not None:
        return aam_path, kept
    counts = []
    for uid in order:
        z = read_cached(utt_paths[uid], ("valid", "landmarks"))
        counts.append(np.flatnonzero(z["valid"] & np.isfinite(z["landmarks"]).all(axis=(1, 2))))
    total = sum(len(c) for c in counts)
    if total < 3:
        raise InputError("too few frames with a face to train the lip model (AAM); check the recordings")
    step = max(1, total // settings.aam_candidates)
    images, shapes = [], []
    k = 0
    for uid, idx in zip(order, counts, strict=True):
        take = [i for j, i in enumerate(idx) if (k + j) % step == 0]
        k += len(idx)
        if take:
            z = read_cached(utt_paths[uid], ("mouths", "landmarks"))
            images.append(z["mouths"][take])
            shapes.append(z["landmarks"][take])
    images_a = np.concatenate(images)
    shapes_a = np.concatenate(shapes)
    chosen = select_training_images(selection_features(images_a, shapes_a), k=settings.aam_training)
    ref = refine(images_a[chosen], shapes_a[chosen], max_iter=settings.aam_max_iter)
    with atomic_path(aam_path) as tmp:  # an interrupted save must not be found by --resume
        ref.model.save(tmp)
    info = {
        "training_images": len(chosen),
        "iterations": len(ref.corrections),
        "converged": bool(ref.converged),
        "corrections": np.asarray(ref.corrections).round(4).tolist(),
    }
    write_text_atomic(info_path, json.dumps(info))
    return aam_path, info


def _read_info(path: Path) -> dict[str, Any]:
    """The training report beside a kept AAM; :class:`DamagedFile` when it does not parse."""
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise DamagedFile(path, f"{type(e).__name__}: {e}") from None
    if not isinstance(info, dict):
        raise DamagedFile(path, "not a JSON object")
    return info


def fit_recording(path: Path, aam_path: Path) -> np.ndarray:
    """AAM lip landmarks (N, 20, 2) of every valid frame of a cached utterance (runs in a worker)."""
    result = read_utterance(path)
    return fit_lips(AAM.load(aam_path), result.mouths, result.landmarks, result.valid)
