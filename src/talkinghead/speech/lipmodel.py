"""The audio lip model: how far a speaker's lips are open, predicted from the sound of the speech
and its phones.

Not in the thesis, whose selection knows only the phones: two frames of the same phone context look
alike to the target cost (Eq. 2.1), yet one is spoken louder, longer, more clearly than the other.
The sound tells them apart; the phones tell apart what sounds alike (the silence of a /b/, closed
lips, from the silence of a /k/, open ones). A small neural network from the log-mel spectra
(:func:`talkinghead.speech.spectrum.frame_spectra`) and the viseme (Table 2.1, one-hot) of the
frames around a video frame (``±context`` frames) to that frame's outer and inner lip height
(:data:`OUTPUTS`) is fitted on the speaker's own recordings when the database is built, and adds a
cost in feature space to the target cost of a selection driven by recorded speech
(:func:`talkinghead.synthesis.targets.audio_target`). A second model hears the sound alone, for speech
whose phones were recognised rather than aligned to a transcript: recognised visemes are often wrong
(``benchmarks/recognize.py``), and a model that trusts them passes their errors on.

The network has one hidden layer of ReLU units (:class:`Training`), on inputs standardised with the
mean and deviation of the training rows, trained by least squares with Adam and dropout. The model
is an ensemble of ``folds`` networks, each trained without one fold of whole utterances, so the
same fit gives held-out predictions of the database's own frames (each utterance by the member
that never saw it), for scoring on database sentences without letting a sentence predict itself.
The build also fits a ridge regression on the same folds (in no time) and keeps whichever predicts
the held-out folds better: a few minutes of speech (a handful of HDTF clips) are too little for the
networks, while a corpus of hundreds of utterances (GRID s1) is plenty for them to beat the ridge. A
ridge model is held as a network that computes it exactly, and databases built before the networks
load their ridge model so. ``talkinghead info SPEAKER --json`` prints the held-out correlation of
the model kept (``audio_lip_model``); the comparison of networks and ridge is in
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio
from talkinghead.speech.phones import PHONE_VISEME, VISEME_PHONES
from talkinghead.speech.spectrum import frame_spectra, utterance_normalised
from talkinghead.speech.timing import Timing

OUTPUTS = ("outer_height", "inner_height")
"""What the model predicts for every frame, in this order (pixels of the normalized mouth view)."""
CONTEXT = 2
"""Video frames of sound and phones on each side of the predicted frame (±80 ms at 25 fps)."""
KINDS = ("ridge", "network")
"""The models :func:`fit_lip_model` fits and chooses from by their held-out predictions."""
RIDGE = 100.0
"""``λ`` of the ridge regression (on standardised inputs and outputs; chosen on GRID s1 dev)."""
MIN_ROWS = 500
"""Fewest frames with speech and lips to fit a model from (20 s at 25 fps)."""
FOLDS = 5
MIN_HELD_OUT_R = 0.3
"""A model whose held-out outer-height predictions correlate less with the measured heights is not
kept: it would add noise to the target cost (a model fitted on a corpus like GRID s1 lies far above it)."""
PRIOR_KEY = "prior."
"""Prefix of the arrays of a model's :attr:`LipModel.prior` in its stored arrays."""
_VISEMES = max(VISEME_PHONES) + 1


def lip_heights(source: object) -> np.ndarray:
    """``(N, len(OUTPUTS))`` the measured lip heights of ``source`` (anything with ``outer_height`` and
    ``inner_height`` arrays: a database's frames, a :class:`~talkinghead.vision.geometry.LipGeometry`)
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


def model_inputs(
    spectra: np.ndarray,
    phones: Sequence[str] | None = None,
    *,
    normalised: bool = False,
    prior: LipModel | None = None,
) -> np.ndarray:
    """The inputs of a model of one utterance: :func:`frame_inputs` of its ``spectra`` (each
    utterance's normalised, :func:`~talkinghead.speech.spectrum.utterance_normalised`, when
    ``normalised``) and ``phones``, then the ``prior``'s predictions (two columns) when one is given."""
    heard = utterance_normalised(spectra) if normalised else spectra
    x = frame_inputs(heard, phones)
    if prior is None:
        return x
    return np.concatenate([x, prior.predict_inputs(prior.inputs(spectra))], axis=1)


@dataclass(frozen=True, eq=False)
class LipModel:
    """An ensemble of one-hidden-layer networks over the stacked frame inputs ``x``
    (:func:`frame_inputs` of ``±context`` frames): member ``k`` maps the standardised inputs
    ``z = (x − mean) / scale`` to ``relu(z·w1[k] + b1[k])·w2[k] + b2[k]``; the heights are the members'
    mean times ``y_scale`` plus ``y_mean``. ``w1`` ``(K, D, H)``, ``b1`` ``(K, H)``, ``w2``
    ``(K, H, len(OUTPUTS))``, ``b2`` ``(K, len(OUTPUTS))``; ``uses_phones``: the inputs hold the
    visemes (else the sound alone); ``kind``: ``"network"``, or ``"ridge"`` for a linear model held
    as a network that computes it exactly (:func:`_linear_as_network`); ``normalised``: it hears
    each utterance's spectra normalised (:func:`~talkinghead.speech.spectrum.utterance_normalised`;
    the speaker-independent prior does); ``prior``: a model whose predictions are inputs too
    (:meth:`inputs`), the speaker-independent prior a speaker's model adapts."""

    fps: float
    context: int
    mean: np.ndarray
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: np.ndarray
    y_mean: np.ndarray
    y_scale: np.ndarray
    uses_phones: bool = True
    kind: str = "network"
    normalised: bool = False
    prior: LipModel | None = None

    def inputs(self, spectra: np.ndarray, phones: Sequence[str] | None = None) -> np.ndarray:
        """What this model hears of one utterance (:func:`model_inputs`; ``phones`` are used when it
        hears them)."""
        return model_inputs(
            spectra, phones if self.uses_phones else None, normalised=self.normalised, prior=self.prior
        )

    @property
    def members(self) -> int:
        return int(self.w1.shape[0])

    def member(self, k: int) -> LipModel:
        """The model of member ``k`` alone (the one fitted without fold ``k``)."""
        one = slice(k, k + 1)
        return dataclasses.replace(self, w1=self.w1[one], b1=self.b1[one], w2=self.w2[one], b2=self.b2[one])

    def predict_inputs(self, inputs: np.ndarray) -> np.ndarray:
        """``(n, len(OUTPUTS))`` lip heights of each frame of ``inputs`` (one utterance, at :attr:`fps`)."""
        inputs = np.asarray(inputs, dtype=np.float64)
        d = inputs.shape[1]
        if self.w1.shape[1] != (2 * self.context + 1) * d or self.w2.shape[2] != len(OUTPUTS):
            raise InputError(
                f"lip model: weights {self.w1.shape} do not fit inputs of {d} values per frame; "
                "rebuild the speaker database"
            )
        hidden = np.repeat(self.b1[:, None, :], len(inputs), axis=1)  # (K, n, H)
        for k, j in enumerate(range(-self.context, self.context + 1)):  # no (n, 5·D) temporary
            s = slice(k * d, (k + 1) * d)
            z = ((_shifted(inputs, j) - self.mean[s]) / self.scale[s]).astype(np.float32)
            hidden += z @ self.w1[:, s, :]
        np.maximum(hidden, 0.0, out=hidden)
        out = (hidden @ self.w2 + self.b2[:, None, :]).mean(axis=0)
        return out.astype(np.float64) * self.y_scale + self.y_mean

    def predict(self, audio: Audio, timing: Timing | None, fps: float, n: int) -> np.ndarray:
        """``(n, len(OUTPUTS))`` lip heights at the centres of the video frames ``0 … n − 1`` (at
        ``fps``) of ``audio`` spoken with ``timing`` (not needed by a sound-only model); computed at
        the model's own frame rate and interpolated when ``fps`` differs."""
        if self.uses_phones and timing is None:
            raise InputError("lip model: this model hears the phones too; give the speech's timing")

        def own_rate(m: int) -> np.ndarray:
            phones = timing.phones_at_frames(self.fps, m) if self.uses_phones and timing is not None else None
            return self.predict_inputs(self.inputs(frame_spectra(audio, self.fps, m), phones))

        if abs(fps - self.fps) < 1e-6:
            return own_rate(n)
        m = int(np.ceil(n * self.fps / fps)) + 1
        own = own_rate(m)
        t, t_own = (np.arange(n) + 0.5) / fps, (np.arange(m) + 0.5) / self.fps
        return np.column_stack([np.interp(t, t_own, own[:, k]) for k in range(own.shape[1])])

    def to_arrays(self) -> dict[str, np.ndarray]:
        prior = {} if self.prior is None else {PRIOR_KEY + k: v for k, v in self.prior.to_arrays().items()}
        return {
            **prior,
            "normalised": np.array(self.normalised),
            "fps": np.array(self.fps),
            "context": np.array(self.context),
            "mean": self.mean,
            "scale": self.scale,
            "w1": self.w1,
            "b1": self.b1,
            "w2": self.w2,
            "b2": self.b2,
            "y_mean": self.y_mean,
            "y_scale": self.y_scale,
            "outputs": np.array(OUTPUTS),
            "uses_phones": np.array(self.uses_phones),
            "kind": np.array(self.kind),
        }

    @staticmethod
    def from_arrays(a: dict[str, np.ndarray]) -> LipModel:
        """The model stored by :meth:`to_arrays`; also the linear (ridge) model of databases built
        before the networks, as a network that computes it exactly: a hidden layer of
        ``[a, −a]`` (``a`` the linear prediction) and ``relu(a) − relu(−a) = a``."""
        prior_arrays = {k[len(PRIOR_KEY) :]: v for k, v in a.items() if k.startswith(PRIOR_KEY)}
        prior = LipModel.from_arrays(prior_arrays) if prior_arrays else None
        if tuple(str(x) for x in a.get("outputs", ())) != OUTPUTS:
            raise InputError(
                "the speaker database's lip model is of an older kind; rebuild the speaker database"
            )
        f32 = np.float32
        if "coef" in a:  # the linear model of earlier builds
            w1, b1, w2, b2 = (x[None] for x in _linear_as_network(np.asarray(a["coef"], dtype=f32)))
            y_mean, y_scale = np.asarray(a["intercept"], np.float64), np.ones(w2.shape[2])
            kind = "ridge"
        else:
            w1, b1 = np.asarray(a["w1"], f32), np.asarray(a["b1"], f32)
            w2, b2 = np.asarray(a["w2"], f32), np.asarray(a["b2"], f32)
            y_mean, y_scale = np.asarray(a["y_mean"], np.float64), np.asarray(a["y_scale"], np.float64)
            kind = str(a["kind"]) if "kind" in a else "network"
        return LipModel(
            fps=float(a["fps"]),
            context=int(a["context"]),
            mean=np.asarray(a["mean"], dtype=np.float64),
            scale=np.asarray(a["scale"], dtype=np.float64),
            w1=w1,
            b1=b1,
            w2=w2,
            b2=b2,
            y_mean=y_mean,
            y_scale=y_scale,
            uses_phones=bool(a["uses_phones"]) if "uses_phones" in a else True,
            kind=kind,
            normalised=bool(a["normalised"]) if "normalised" in a else False,
            prior=prior,
        )


@dataclass(frozen=True)
class Training:
    """How the networks are trained: ``hidden`` ReLU units, ``dropout`` of them during training,
    an L2 penalty ``weight_decay`` on the weights (weights of inputs that never vary in training,
    such as a viseme a small database lacks, decay to zero instead of keeping their random start),
    Adam (``learning_rate``) on minibatches of ``batch`` rows for ``epochs`` passes over the rows,
    but at least ``min_steps`` and at most ``max_steps`` steps (small databases get enough steps,
    large ones a bounded time), from at most ``max_rows`` rows (a seeded random choice: bounded
    memory), weights drawn from ``seed``."""

    hidden: int = 128
    dropout: float = 0.3
    weight_decay: float = 1e-4
    learning_rate: float = 1e-3
    batch: int = 256
    epochs: int = 20
    min_steps: int = 300
    max_steps: int = 1500
    max_rows: int = 60_000
    seed: int = 0


def _train_member(
    x: np.ndarray, y: np.ndarray, rows: np.ndarray, how: Training, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One network fitted to the ``rows`` of standardised inputs ``x`` ``(N, D)`` and outputs ``y``
    ``(N, O)`` (float32) by least squares: Adam on minibatches, dropout on the hidden units. The
    minibatches are gathered from ``x`` itself, so no copy of the training rows is made."""
    rng = np.random.default_rng(seed)
    m, d = rows.size, x.shape[1]
    h, o = how.hidden, y.shape[1]
    params = [
        (rng.standard_normal((d, h)) / np.sqrt(d)).astype(np.float32),
        np.zeros(h, np.float32),
        (rng.standard_normal((h, o)) / np.sqrt(h)).astype(np.float32),
        np.zeros(o, np.float32),
    ]
    first = [np.zeros_like(p) for p in params]
    second = [np.zeros_like(p) for p in params]
    b1_, b2_ = 0.9, 0.999
    steps = int(np.clip(how.epochs * -(-m // how.batch), how.min_steps, how.max_steps))
    keep_p = 1.0 - how.dropout
    order = rows[rng.permutation(m)]
    at = 0
    for t in range(1, steps + 1):
        if at + how.batch > m:
            order, at = rows[rng.permutation(m)], 0
        idx = order[at : at + how.batch]
        at += how.batch
        xb, yb = x[idx], y[idx]
        w1, b1, w2, b2 = params
        pre = xb @ w1 + b1
        keep = (rng.random(pre.shape, dtype=np.float32) < keep_p) / np.float32(keep_p)
        act = np.maximum(pre, 0.0) * keep
        err = (act @ w2 + b2 - yb) * np.float32(2.0 / len(idx))
        g_pre = (err @ w2.T) * keep * (pre > 0)
        decay = np.float32(how.weight_decay)
        grads = [xb.T @ g_pre + decay * w1, g_pre.sum(axis=0), act.T @ err + decay * w2, err.sum(axis=0)]
        lr = how.learning_rate * np.sqrt(1.0 - b2_**t) / (1.0 - b1_**t)
        for p, g, m1, m2 in zip(params, grads, first, second, strict=True):
            m1 *= b1_
            m1 += (1.0 - b1_) * g
            m2 *= b2_
            m2 += (1.0 - b2_) * g * g
            p -= np.float32(lr) * m1 / (np.sqrt(m2) + np.float32(1e-8))
    return params[0], params[1], params[2], params[3]


def fit_lip_model(
    inputs: Sequence[np.ndarray],
    heights: Sequence[np.ndarray],
    valid: Sequence[np.ndarray],
    fps: float,
    *,
    context: int = CONTEXT,
    folds: int = FOLDS,
    uses_phones: bool = True,
    training: Training = Training(),
    kinds: Sequence[str] = KINDS,
    ridge: float = RIDGE,
    progress: Callable[[], None] | None = None,
) -> tuple[LipModel, list[np.ndarray]]:
    """Fit the model on utterances (``inputs[u]`` ``(n_u, D)`` its :func:`frame_inputs`,
    ``heights[u]`` ``(n_u, len(OUTPUTS))`` the measured lip heights of each frame, ``valid[u]`` the
    frames to learn from; ``uses_phones`` whether they hold the visemes); also return each
    utterance's held-out predictions.

    Utterance ``u`` is in fold ``u mod folds`` (fewer folds with fewer utterances); member ``k`` of
    the ensemble is trained without fold ``k``, so member ``u mod folds`` predicts utterance ``u``
    without having seen it. Each of ``kinds`` is fitted so (``"ridge"``: the ridge regression with
    penalty ``ridge`` on the standardised coefficients, in no time; ``"network"``: the networks of
    ``training``), and the one whose held-out predictions correlate best with the measured heights
    (:func:`held_out_r`) is returned: a few minutes of speech give the networks too little to learn
    from, and the ridge regression predicts the held-out folds better. With a single utterance there is
    no held-out fold: the first kind is fitted on it and the held-out predictions are NaN.
    ``progress()`` is called after each network is trained. Raises
    :class:`InputError` with fewer than :data:`MIN_ROWS` frames to learn from."""
    if not len(inputs) == len(heights) == len(valid):
        raise ValueError("fit_lip_model: one inputs, heights and valid array per utterance")
    ys = [np.asarray(h, dtype=np.float64).reshape(len(h), -1) for h in heights]
    masks = [np.asarray(v, dtype=bool) & np.isfinite(y).all(axis=1) for y, v in zip(ys, valid, strict=True)]
    total = int(sum(m.sum() for m in masks))
    if total < MIN_ROWS:
        raise InputError(
            f"{total} frames with speech and lips found; the audio lip model needs at least {MIN_ROWS}"
        )
    rng = np.random.default_rng(training.seed)
    keep_rows = min(1.0, training.max_rows / total)
    xs, yt, fold = [], [], []
    n_folds = max(1, min(folds, sum(1 for m in masks if m.any())))
    for u, (x, y, m) in enumerate(zip(inputs, ys, masks, strict=True)):
        rows = np.flatnonzero(m)
        if keep_rows < 1.0:
            rows = rows[rng.random(rows.size) < keep_rows]
        xs.append(stack_context(np.asarray(x, dtype=np.float64), context)[rows].astype(np.float32))
        yt.append(y[rows])
        fold.append(np.full(rows.size, u % n_folds))
    x_all, y_all, fold_all = np.concatenate(xs), np.concatenate(yt), np.concatenate(fold)
    del xs
    mean = x_all.mean(axis=0, dtype=np.float64)
    scale = x_all.std(axis=0, dtype=np.float64)
    scale[scale < 1e-6] = 1.0  # inputs constant in training (a viseme never seen) stay as they are
    x_all -= mean.astype(np.float32)
    x_all /= scale.astype(np.float32)
    y_mean, y_scale = y_all.mean(axis=0), y_all.std(axis=0) + 1e-6
    y_std = ((y_all - y_mean) / y_scale).astype(np.float32)
    fitted: list[tuple[float, LipModel, list[np.ndarray]]] = []
    for kind in kinds:
        if kind == "ridge":
            members = _ridge_members(x_all, y_std, fold_all, n_folds, ridge)
        elif kind == "network":
            members = []
            for k in range(n_folds):
                rows = np.flatnonzero(fold_all != k) if n_folds > 1 else np.arange(len(fold_all))
                members.append(_train_member(x_all, y_std, rows, training, training.seed + k))
                if progress is not None:
                    progress()
        else:
            raise ValueError(f"fit_lip_model: unknown kind {kind!r}")
        arrays = [np.stack([m[i] for m in members]) for i in range(4)]
        model = LipModel(float(fps), int(context), mean, scale, *arrays, y_mean, y_scale, uses_phones, kind)
        if n_folds == 1:
            return model, [np.full((len(x), len(OUTPUTS)), np.nan) for x in inputs]
        own = [model.member(k) for k in range(n_folds)]
        held = [own[u % n_folds].predict_inputs(x) for u, x in enumerate(inputs)]
        fitted.append((held_out_r(held, ys, masks), model, held))
    _, model, held = max(fitted, key=lambda f: f[0] if np.isfinite(f[0]) else -np.inf)
    return model, held


def held_out_correlations(
    predicted: Sequence[np.ndarray], heights: Sequence[np.ndarray], valid: Sequence[np.ndarray]
) -> np.ndarray:
    """``(len(OUTPUTS),)`` the correlation of ``predicted`` with the measured ``heights``, per output,
    on the ``valid`` rows with finite heights, pooled over the utterances."""
    keep = [
        np.asarray(v, bool) & np.isfinite(np.asarray(h)).all(axis=1)
        for h, v in zip(heights, valid, strict=True)
    ]
    p = np.concatenate([np.asarray(x)[m] for x, m in zip(predicted, keep, strict=True)])
    y = np.concatenate([np.asarray(h)[m] for h, m in zip(heights, keep, strict=True)])
    return np.array([np.corrcoef(p[:, k], y[:, k])[0, 1] for k in range(y.shape[1])])


def held_out_r(
    predicted: Sequence[np.ndarray], heights: Sequence[np.ndarray], valid: Sequence[np.ndarray]
) -> float:
    """The mean of :func:`held_out_correlations` over :data:`OUTPUTS` (what :func:`fit_lip_model`
    chooses by)."""
    return float(np.mean(held_out_correlations(predicted, heights, valid)))


def _ridge_members(
    x: np.ndarray, y: np.ndarray, fold: np.ndarray, n_folds: int, ridge: float
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Member ``k``: the ridge regression ``y ≈ x·c`` on the rows outside fold ``k`` (all rows with
    one fold; standardised inputs and outputs, penalty ``ridge`` on ``c``), as a network with the
    hidden layer ``[a, −a]`` (``a = x·c``) and ``relu(a) − relu(−a) = a``. The normal equations are
    summed once per fold; each member solves the total less its own fold's."""
    d, o = x.shape[1], y.shape[1]
    gram, rhs = np.zeros((n_folds, d, d)), np.zeros((n_folds, d, o))
    for k in range(n_folds):
        xk, yk = x[fold == k], y[fold == k]
        gram[k], rhs[k] = xk.T @ xk, xk.T @ yk
    total_g, total_r, penalty = gram.sum(axis=0), rhs.sum(axis=0), ridge * np.eye(d)
    members = []
    for k in range(n_folds):
        g, r = (total_g - gram[k], total_r - rhs[k]) if n_folds > 1 else (total_g, total_r)
        members.append(_linear_as_network(np.linalg.solve(g + penalty, r).astype(np.float32)))
    return members


def _linear_as_network(coef: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(w1, b1, w2, b2)`` of the network computing ``x·coef`` exactly."""
    eye = np.eye(coef.shape[1], dtype=np.float32)
    w1 = np.concatenate([coef, -coef], axis=1).astype(np.float32)
    w2 = np.concatenate([eye, -eye], axis=0)
    return w1, np.zeros(w1.shape[1], np.float32), w2, np.zeros(coef.shape[1], np.float32)
