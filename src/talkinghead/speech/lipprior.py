"""The speaker-independent audio lip model (the prior): how far anyone's lips are open, from the
sound alone.

A speaker's own lip model (:mod:`talkinghead.speech.lipmodel`) learns from their recordings only,
and a minute of footage is little to learn from. The prior is fitted once on the recordings of many
people (``benchmarks/lip_prior.py``, which also measures it on each speaker left out; figures in
benchmarks/RESULTS.md) and ships with the package; a speaker's model can take its predictions as
inputs (:attr:`~talkinghead.speech.lipmodel.LipModel.prior`), and so has to learn only how this
speaker's lips follow them.

Its inputs are each utterance's normalised log-mel spectra
(:func:`~talkinghead.speech.spectrum.utterance_normalised`: microphones, rooms and voices differ more
than sounds do). Its outputs are the outer and inner lip heights of each clip it learnt from,
standardised over that clip (measured by mouth width,
:func:`~talkinghead.vision.landmarks.lip_heights_by_width`): how far open against this person's own
range, since a resting or widest mouth differs between people in ways the sound cannot tell.
It is a ridge regression (a linear model; networks did no better on the speakers left out) that
hears no phones: recognised phones are often wrong, and it must serve every utterance.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Protocol

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.npz import DamagedFile, read_npz, write_npz
from talkinghead.speech.lipmodel import LipModel, fit_lip_model, model_inputs

PRIOR_FILE = "lip_prior.npz"
"""The shipped model, beside this module."""
PACKAGE_PRIOR = "package"
"""What names the shipped prior where a path to another one may be given (``./package`` is a file)."""
PRIOR_CONTEXT = 3
"""Frames of sound on each side of the predicted one (±120 ms at 25 fps)."""
PRIOR_RIDGE = 5000.0
"""``λ`` of the ridge regression: strong, since what it must not learn (one person's voice and lips)
is in every row; chosen on the speakers left out by ``benchmarks/lip_prior.py``."""


class PriorRows(Protocol):
    """What the prior learns from, per clip: ``spectra`` ``(n, D)`` log-mel spectra of its frames,
    ``heights`` ``(n, 2)`` outer and inner lip height by mouth width, ``valid`` ``(n,)`` frames to
    learn from."""

    fps: float
    spectra: np.ndarray
    heights: np.ndarray
    valid: np.ndarray


def standardised(heights: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``heights`` ``(n, k)`` at zero mean and unit deviation over the ``valid`` rows, per column."""
    h = np.asarray(heights, dtype=np.float64)
    ok = np.asarray(valid, bool) & np.isfinite(h).all(axis=1)
    if not ok.any():
        return np.full_like(h, np.nan)
    return (h - h[ok].mean(axis=0)) / (h[ok].std(axis=0) + 1e-6)


def fit_lip_prior(clips: Sequence[PriorRows]) -> LipModel:
    """The prior fitted on ``clips`` (each clip's heights standardised, :func:`standardised`)."""
    if not clips:
        raise InputError("lip prior: no clips to learn from")
    model, _ = fit_lip_model(
        [model_inputs(c.spectra, normalised=True) for c in clips],
        [standardised(c.heights, c.valid) for c in clips],
        [c.valid for c in clips],
        float(np.median([c.fps for c in clips])),
        context=PRIOR_CONTEXT,
        folds=1,
        uses_phones=False,
        kinds=("ridge",),
        ridge=PRIOR_RIDGE,
    )
    return dataclasses.replace(model, normalised=True)


def save_lip_prior(path: str | os.PathLike, model: LipModel) -> None:
    """Write ``model`` to ``path`` (``.npz``, atomically)."""
    with atomic_path(Path(path)) as tmp:
        write_npz(tmp, model.to_arrays(), compressed=True)


def load_lip_prior(path: str | os.PathLike = PACKAGE_PRIOR) -> LipModel:
    """The prior in ``path``, or the one shipped with the package (:data:`PACKAGE_PRIOR`)."""
    shipped = str(path) == PACKAGE_PRIOR
    where = f"the package's {PRIOR_FILE}" if shipped else str(path)
    fix = "reinstall the package" if shipped else "make it again (benchmarks/lip_prior.py --write)"
    source = resources.files("talkinghead.speech") / PRIOR_FILE if shipped else Path(path)
    try:
        with resources.as_file(source) as file:  # the package's own file, or the path itself
            model = LipModel.from_arrays(read_npz(file))
    except DamagedFile as exc:
        raise InputError(f"{where}: cannot read the lip prior ({exc.reason}); {fix}") from None
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{where}: cannot read the lip prior ({exc}); {fix}") from None
    if not model.normalised or model.uses_phones:
        raise InputError(f"{where}: not a lip prior (it must hear normalised sound alone)")
    return model
