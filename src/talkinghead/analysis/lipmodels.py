"""The build's audio lip models (:mod:`talkinghead.speech.lipmodel`), fitted on the database's own
speech, with every row's held-out prediction (the build's last stage)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import numpy as np

from talkinghead.database.layout import LIP_MODEL, LIP_SOUND_MODEL
from talkinghead.errors import InputError
from talkinghead.speech.lipmodel import (
    MIN_HELD_OUT_R,
    LipModel,
    Training,
    fit_lip_model,
    held_out_correlations,
    model_inputs,
)

DEFAULT_TRAINING = Training()
"""How the build trains the networks."""


def fit_audio_lip_model(
    order: list[str],
    phones: list[np.ndarray],
    spectra: dict[str, np.ndarray],
    heights: np.ndarray,
    valid: np.ndarray,
    fps: float,
    prior: LipModel | None = None,
    progress: Callable[[], None] | None = None,
    training: Training = DEFAULT_TRAINING,
) -> dict[str, dict[str, np.ndarray]] | list[str]:
    """The audio lip models (:mod:`talkinghead.speech.lipmodel`) of a database whose rows are the
    utterances ``order`` (``phones[i]`` the phone of each of its frames, in order), fitted on the
    utterances with sound (``spectra[u]``: :attr:`Track.spectra`, heard on the video's clock) to
    ``heights`` ``(N, 2)``, the measured outer and inner lip height of every row: the model that
    hears sound and visemes (``LIP_MODEL``) and the one that hears the sound alone
    (``LIP_SOUND_MODEL``). With a speaker-independent ``prior`` (:mod:`talkinghead.speech.lipprior`)
    each is fitted twice, without and with the prior's predictions as inputs, and the one whose
    held-out predictions correlate better is kept: the prior helps most where the speaker's own
    footage is short. Returns each one's arrays plus ``held_out`` ``(N, 2)``, every row
    predicted without its fold (NaN for utterances without speech) and ``held_out_r``, the
    correlation of the held-out outer heights with the measured ones on the rows it learnt from; or
    the warnings saying why there is none. ``progress()`` is called after each network is trained
    (:data:`~talkinghead.speech.lipmodel.FOLDS` per fit); ``training``: how the networks are trained
    (another ``seed`` measures how much a random start moves the figures)."""
    lengths = [len(p) for p in phones]
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(int)
    spoken = [i for i, uid in enumerate(order) if uid in spectra]
    sounds = [spectra[order[i]] for i in spoken]
    targets = [heights[starts[i] : starts[i + 1]] for i in spoken]
    masks = [valid[starts[i] : starts[i + 1]] for i in spoken]
    if not sounds:
        return ["no audio lip model: no recording with speech"]
    heard = [[str(p) for p in phones[i]] for i in spoken]
    out: dict[str, dict[str, np.ndarray]] = {}
    warnings: list[str] = []
    # the prior's predictions hear the sound alone: the same columns for both models, computed once
    heard_by_prior = None if prior is None else [prior.predict_inputs(prior.inputs(x)) for x in sounds]
    for name, uses_phones in ((LIP_MODEL, True), (LIP_SOUND_MODEL, False)):
        what = "audio lip model" if uses_phones else "sound-only lip model (for speech without a transcript)"
        fits = []
        own = [model_inputs(x, ph if uses_phones else None) for x, ph in zip(sounds, heard, strict=True)]
        try:
            for p in (None, prior) if prior is not None else (None,):
                # model_inputs(x, phones, prior=p), from the columns above
                data = own if p is None else [np.concatenate([x, c], axis=1) for x, c in zip(own, heard_by_prior, strict=True)]
                model, held_out = fit_lip_model(
                    data, targets, masks, fps, uses_phones=uses_phones, training=training, progress=progress
                )
                r = float(held_out_correlations(held_out, targets, masks)[0])  # outer height
                fits.append((r if np.isfinite(r) else -np.inf, dataclasses.replace(model, prior=p), held_out))
        except InputError as exc:
            warnings.append(f"no {what}: {exc}; selection driven by recorded speech will use the phones only")
            break
        r, model, held_out = max(fits, key=lambda f: f[0])
        if not r >= MIN_HELD_OUT_R:
            warnings.append(
                f"no {what}: its held-out predictions correlate with the measured lip heights by "
                f"r = {r:.3f} only (< {MIN_HELD_OUT_R}); selection driven by recorded speech will use the phones only"
            )
            continue
        rows_out = np.full((int(starts[-1]), heights.shape[1]), np.nan, np.float32)
        for k, i in enumerate(spoken):
            rows_out[starts[i] : starts[i + 1]] = held_out[k]
        out[name] = {**model.to_arrays(), "held_out": rows_out, "held_out_r": np.array(r)}
    return out or warnings
