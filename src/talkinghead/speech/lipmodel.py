"""The audio lip model: how far a speaker's lips are open, predicted from the sound of the speech
and its phones.

Not in the thesis, whose selection knows only the phones: two frames of the same phone context look
alike to the target cost (Eq. 2.1), yet one is spoken louder, longer, more clearly than the other.
The sound tells them apart; the phones tell apart what sounds alike (the silence of a /b/, closed
lips, from the silence of a /k/, open ones). A ridge regression from the log-mel spectra
(:func:`talkinghead.speech.spectrum.frame_spectra`) and the viseme (Table 2.1, one-hot) of the
frames around a video frame (``±context`` frames) to that frame's outer and inner lip height
(:data:`OUTPUTS`) is fitted on the speaker's own recordings when the database is built, and adds a
cost in feature space to the target cost of a selection driven by recorded speech
(:func:`talkinghead.synthesis.mouth.audio_target`). A second model hears the sound alone, for speech
whose phones were recognised rather than aligned to a transcript: recognised visemes are often wrong
(GRID s1 dev: a third of the frames), and a model that trusts them passes their errors on.

The inputs are standardised (mean and deviation of the training rows) and the ridge penalty
``λ`` (:data:`RIDGE`) is on the standardised coefficients. The normal equations are summed one
utterance at a time, so memory does not grow with the database; the same sums give held-out
predictions of the database's own frames (:func:`held_out_predictions`, ``folds`` groups of whole
utterances), for scoring on database sentences without letting a sentence predict itself.

Chosen on GRID s1 (model fitted on the 300 train utterances): its predictions of the 32 dev
recordings correlate with their measured outer lip height by r = 0.90 (0.87 from the sound alone).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio
from talkinghead.speech.phones import PHONE_VISEME, VISEME_PHONES
from talkinghead.speech.spectrum import frame_spectra
from talkinghead.speech.timing import Timing

OUTPUTS = ("outer_height", "inner_height")
"""What the model predicts for every frame, in this order (pixels of the normalized mouth view)."""
CONTEXT = 2
"""Video frames of sound and phones on each side of the predicted frame (±80 ms at 25 fps)."""
RIDGE = 100.0
"""``λ`` of the ridge regression, chosen on GRID s1 dev (30 and 300 predicted slightly worse)."""
MIN_ROWS = 500
"""Fewest frames with speech and lips to fit a model from (20 s at 25 fps)."""
FOLDS = 5
MIN_HELD_OUT_R = 0.3
"""A model whose held-out outer-height predictions correlate less with the measured heights is not
kept: it would add noise to the target cost (GRID s1: 0.85 from 300 utterances)."""
_VISEMES = max(VISEME_PHONES) + 1


def lip_heights(source: object) -> np.ndarray:
    """``(N, len(OUTPUTS))`` the measured lip heights of ``source`` (anything with ``outer_height`` and
    ``inner_height`` arrays: a database's frames, a :class:`~talkinghead.vision.features.LipGeometry`)
    as columns in the model's :data:`OUTPUTS` order: what it learns from and what it is compared with."""
    return np.column_stack([np.asarray(getattr(source, name), dtype=np.float64) for name in OUTPUTS])


def _shifted(x: np.ndarray, j: int) -> np.ndarray:
    """``x`` moved by ``j`` frames (row ``i`` holds row ``i + j``), edges repeated."""
    n = len(x)
    return x[np.clip(np.arange(n) + j, 0, max(n - 1, 0))]


def stack_context(x: np.ndarray, context: int = CONTEXT) -> np.ndarray:
    """``(n, (2·context + 1)·D)``: each frame's values with those of its neighbours, earliest first."""
    return np.concatenate([_shifted(x, j) for j in range(-context, context + 1)], axis=1)


def frame_inputs(spectra: np.ndarray, phones: Sequence[str] | None) -> np.ndarray:
    """One frame's inputs: its spectra and its viseme one-hot, ``(n, D + 23)``; the spectra alone,
    ``(n, D)``, without ``phones`` (the sound-only model)."""
    spectra = np.asarray(spectra, dtype=np.float64)
    if phones is None:
        return spectra
    if len(phones) != len(spectra):
        raise InputError(f"lip model: {len(phones)} phones for {len(spectra)} frames of sound")
    try:
        codes = np.array([PHONE_VISEME[p] for p in phones], dtype=np.int64)
    except KeyError as exc:
        raise InputError(f"lip model: unknown phone {exc.args[0]!r} (SAPI phones only)") from None
    onehot = np.zeros((len(codes), _VISEMES))
    onehot[np.arange(len(codes)), codes] = 1.0
    return np.concatenate([spectra, onehot], axis=1)


@dataclass(frozen=True, eq=False)
class LipModel:
    """``heights = intercept + Σ_d coef_d · (x_d − mean_d) / scale_d`` over the stacked frame inputs
    ``x`` (:func:`frame_inputs` of ``±context`` frames); ``coef`` ``(D, len(OUTPUTS))``;
    ``uses_phones``: the inputs hold the visemes (else the sound alone)."""

    fps: float
    context: int
    mean: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    intercept: np.ndarray
    uses_phones: bool = True

    def predict_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """``(n, len(OUTPUTS))`` lip heights of each frame of ``inputs`` (one utterance, at :attr:`fps`)."""
        inputs = np.asarray(inputs, dtype=np.float64)
        d = inputs.shape[1]
        if self.coef.shape != ((2 * self.context + 1) * d, len(OUTPUTS)):
            raise InputError(
                f"lip model: coefficients {self.coef.shape} do not fit inputs of {d} values per frame; "
                "rebuild the speaker database"
            )
        out = np.tile(self.intercept, (len(inputs), 1))
        for k, j in enumerate(range(-self.context, self.context + 1)):  # no (n, 5·D) temporary
            s = slice(k * d, (k + 1) * d)
            out += ((_shifted(inputs, j) - self.mean[s]) / self.scale[s]) @ self.coef[s]
        return out

    def predict(self, audio: Audio, timing: Timing | None, fps: float, n: int) -> np.ndarray:
        """``(n, len(OUTPUTS))`` lip heights at the centres of the video frames ``0 … n − 1`` (at
        ``fps``) of ``audio`` spoken with ``timing`` (not needed by a sound-only model); computed at
        the model's own frame rate and interpolated when ``fps`` differs."""
        if self.uses_phones and timing is None:
            raise InputError("lip model: this model hears the phones too; give the speech's timing")

        def own_rate(m: int) -> np.ndarray:
            phones = timing.phones_at_frames(self.fps, m) if self.uses_phones and timing is not None else None
            return self.predict_inputs(frame_inputs(frame_spectra(audio, self.fps, m), phones))

        if abs(fps - self.fps) < 1e-6:
            return own_rate(n)
        m = int(np.ceil(n * self.fps / fps)) + 1
        own = own_rate(m)
        t, t_own = (np.arange(n) + 0.5) / fps, (np.arange(m) + 0.5) / self.fps
        return np.column_stack([np.interp(t, t_own, own[:, k]) for k in range(own.shape[1])])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "fps": np.array(self.fps),
            "context": np.array(self.context),
            "mean": self.mean,
            "scale": self.scale,
            "coef": self.coef,
            "intercept": self.intercept,
            "outputs": np.array(OUTPUTS),
            "uses_phones": np.array(self.uses_phones),
        }

    @staticmethod
    def from_arrays(a: dict[str, np.ndarray]) -> LipModel:
        if tuple(str(x) for x in a.get("outputs", ())) != OUTPUTS:
            raise InputError(
                "the speaker database's lip model is of an older kind; rebuild the speaker database"
            )
        return LipModel(
            fps=float(a["fps"]),
            context=int(a["context"]),
            mean=np.asarray(a["mean"], dtype=np.float64),
            scale=np.asarray(a["scale"], dtype=np.float64),
            coef=np.asarray(a["coef"], dtype=np.float64),
            intercept=np.asarray(a["intercept"], dtype=np.float64),
            uses_phones=bool(a["uses_phones"]) if "uses_phones" in a else True,
        )


def fit_lip_model(
    inputs: Sequence[np.ndarray],
    heights: Sequence[np.ndarray],
    valid: Sequence[np.ndarray],
    fps: float,
    *,
    context: int = CONTEXT,
    ridge: float = RIDGE,
    folds: int = FOLDS,
    uses_phones: bool = True,
) -> tuple[LipModel, list[np.ndarray]]:
    """Fit the model on utterances (``inputs[u]`` ``(n_u, D)`` its :func:`frame_inputs`,
    ``heights[u]`` ``(n_u, len(OUTPUTS))`` the measured lip heights of each frame, ``valid[u]`` the
    frames to learn from; ``uses_phones`` whether they hold the visemes); also return each
    utterance's held-out predictions (from the model fitted without its fold: :func:`held_out_predictions`).

    Raises :class:`InputError` with fewer than :data:`MIN_ROWS` frames to learn from."""
    if not len(inputs) == len(heights) == len(valid):
        raise ValueError("fit_lip_model: one inputs, heights and valid array per utterance")
    ys = [np.asarray(h, dtype=np.float64).reshape(len(h), -1) for h in heights]
    masks = [np.asarray(v, dtype=bool) & np.isfinite(y).all(axis=1) for y, v in zip(ys, valid, strict=True)]
    total = int(sum(m.sum() for m in masks))
    if total < MIN_ROWS:
        raise InputError(
            f"{total} frames with speech and lips found; the audio lip model needs at least {MIN_ROWS}"
        )

    def stacked() -> Iterator[np.ndarray]:  # one utterance at a time: memory stays per utterance
        for x in inputs:
            yield stack_context(np.asarray(x, dtype=np.float64), context)

    # pass 1: standardisation of the training rows
    dim = (2 * context + 1) * np.asarray(inputs[0]).shape[1]
    sx, sxx = np.zeros(dim), np.zeros(dim)
    for x, m in zip(stacked(), masks, strict=True):
        sx += x[m].sum(axis=0)
        sxx += (x[m] ** 2).sum(axis=0)
    mean = sx / total
    scale = np.sqrt(np.maximum(sxx / total - mean**2, 0.0)) + 1e-6
    y_mean = sum(y[m].sum(axis=0) for y, m in zip(ys, masks, strict=True)) / total
    # pass 2: normal equations per fold
    gram = np.zeros((folds, dim, dim))
    rhs = np.zeros((folds, dim, ys[0].shape[1]))
    for u, (x, y, m) in enumerate(zip(stacked(), ys, masks, strict=True)):
        z = (x[m] - mean) / scale
        gram[u % folds] += z.T @ z
        rhs[u % folds] += z.T @ (y[m] - y_mean)
    coef = np.linalg.solve(gram.sum(axis=0) + ridge * np.eye(dim), rhs.sum(axis=0))
    model = LipModel(
        float(fps), int(context), mean, scale, coef, np.asarray(y_mean, dtype=np.float64), uses_phones
    )
    return model, held_out_predictions(model, inputs, gram, rhs, ridge)


def held_out_predictions(
    model: LipModel, inputs: Sequence[np.ndarray], gram: np.ndarray, rhs: np.ndarray, ridge: float
) -> list[np.ndarray]:
    """Each utterance ``u`` predicted by the model fitted on the other folds (``u mod folds`` is its
    fold; ``gram``/``rhs`` the per-fold normal equations). The standardisation stays the whole
    database's (a mean and deviation per input: no sentence's lips leak through it)."""
    folds, dim = gram.shape[:2]
    total_g, total_r = gram.sum(axis=0), rhs.sum(axis=0)
    penalty = ridge * np.eye(dim)
    out = []
    for k in range(folds):
        coef = np.linalg.solve(total_g - gram[k] + penalty, total_r - rhs[k])
        out.append(dataclasses.replace(model, coef=coef))
    return [out[u % folds].predict_inputs(x) for u, x in enumerate(inputs)]
