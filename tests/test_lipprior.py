"""The speaker-independent lip prior: lip heights by mouth width, normalised sound, the shipped model,
and a speaker's model adapting it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import data_path
from talkinghead.analysis.lipdata import clip_rows, load_rows, save_rows
from talkinghead.analysis.lipmodels import fit_audio_lip_model
from talkinghead.database.layout import LIP_MODEL, LIP_SOUND_MODEL
from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio, load_audio
from talkinghead.speech.lipmodel import LipModel, fit_lip_model, held_out_correlations, model_inputs
from talkinghead.speech.lipprior import (
    fit_lip_prior,
    load_lip_prior,
    save_lip_prior,
    standardised,
)
from talkinghead.speech.spectrum import RATE, frame_spectra, utterance_normalised
from talkinghead.vision.landmarks import (
    LOWER_LIP_INNER,
    LOWER_LIP_OUTER,
    MOUTH_CORNERS,
    N_LANDMARKS,
    UPPER_LIP_INNER,
    UPPER_LIP_OUTER,
    lip_heights_by_width,
)

FPS = 25.0


def face(opening: np.ndarray, width: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """(N, 478, 3) landmarks: eye corners 100 apart, lips ``opening`` apart (outer twice the inner),
    mouth ``width`` wide; everything times ``scale``."""
    n = len(opening)
    p = np.zeros((n, N_LANDMARKS, 3))
    p[:, 33, 0], p[:, 263, 0] = -50, 50
    p[:, MOUTH_CORNERS[0], 0], p[:, MOUTH_CORNERS[1], 0] = -width / 2, width / 2
    p[:, UPPER_LIP_OUTER, 1], p[:, LOWER_LIP_OUTER, 1] = -opening, opening
    p[:, UPPER_LIP_INNER, 1], p[:, LOWER_LIP_INNER, 1] = -opening / 2, opening / 2
    return p * scale


def test_lip_heights_are_by_the_typical_mouth_width_whatever_the_face_size():
    opening = np.array([0.0, 5.0, 10.0, 20.0])
    width = np.array([50.0, 50.0, 50.0, 30.0])  # the last frame rounds the lips
    h = lip_heights_by_width(face(opening, width))
    assert np.allclose(h[:, 0], 2 * opening / 50)  # the median width, not the frame's own
    assert np.allclose(h[:, 1], opening / 50)
    assert np.allclose(lip_heights_by_width(face(opening, width, scale=3.0)), h)
    valid = np.array([True, True, False, True])
    assert np.isnan(lip_heights_by_width(face(opening, width), valid)[2]).all()
    assert np.isnan(lip_heights_by_width(face(opening, width), np.zeros(4, bool))).all()


def test_utterance_normalised_spectra_have_zero_mean_and_unit_deviation():
    rng = np.random.default_rng(0)
    s = rng.normal(3.0, 2.0, (200, 5))
    s[:, 4] = 7.0  # a band that never varies
    z = utterance_normalised(s)
    assert np.allclose(z.mean(axis=0), 0.0) and np.allclose(z[:, :4].std(axis=0), 1.0)
    assert np.allclose(z[:, 4], 0.0)
    assert np.allclose(utterance_normalised(s * 0.1 + 4.0)[:, :4], z[:, :4])  # a louder microphone: the same
    with pytest.raises(InputError, match="frames, bands"):
        utterance_normalised(np.zeros(5))


@dataclasses.dataclass
class Rows:
    fps: float
    spectra: np.ndarray
    heights: np.ndarray
    valid: np.ndarray


def loud_noise(heights: np.ndarray, gain: float, seed: int) -> np.ndarray:
    """Spectra of noise whose loudness follows ``heights``, heard through a microphone of ``gain``."""
    rng = np.random.default_rng(seed)
    env = np.repeat(heights, RATE // int(FPS))
    noise = rng.standard_normal(len(env)) * (0.02 + env) * gain
    return frame_spectra(Audio(noise.astype(np.float32), RATE), FPS, len(heights))


def people(count: int, frames: int = 150, seed: int = 0, one_person: bool = False) -> list[Rows]:
    """Clips of ``count`` 'people' (or of one, ``one_person``) whose lips open as their voice gets
    louder, each with their own microphone gain and their own range of lip heights."""
    rng = np.random.default_rng(seed)
    out = []
    person = rng.uniform(size=3)
    for k in range(count):
        if not one_person:
            person = rng.uniform(size=3)
        h = np.convolve(rng.uniform(0, 1, frames), np.ones(5) / 5, mode="same")
        own = 0.1 + 0.3 * person[0] + h * (0.5 + 1.5 * person[1])  # this person's range
        spectra = loud_noise(h, 10 ** (2 * person[2] - 1), seed + k)
        out.append(Rows(FPS, spectra, np.column_stack([own, own / 2]), np.ones(frames, bool)))
    return out


def test_the_prior_hears_people_it_never_heard_and_round_trips(tmp_path):
    train, test = people(6), people(2, seed=99)
    prior = fit_lip_prior(train)
    assert prior.normalised and not prior.uses_phones and prior.kind == "ridge"
    predicted = [prior.predict_inputs(prior.inputs(c.spectra)) for c in test]
    r = held_out_correlations(predicted, [c.heights for c in test], [c.valid for c in test])
    assert r.min() > 0.6
    save_lip_prior(tmp_path / "p.npz", prior)
    again = load_lip_prior(tmp_path / "p.npz")
    assert np.allclose(again.predict_inputs(again.inputs(test[0].spectra)), predicted[0])
    with pytest.raises(InputError, match="no clips"):
        fit_lip_prior([])


def test_standardised_heights_ignore_invalid_rows():
    h = np.array([[1.0, 2.0], [3.0, 4.0], [np.nan, 0.0], [100.0, 100.0]])
    z = standardised(h, np.array([True, True, True, False]))
    assert np.allclose(z[:2], [[-1, -1], [1, 1]], atol=1e-5)
    assert np.isnan(standardised(h, np.zeros(4, bool))).all()


def test_a_model_that_adapts_the_prior_round_trips_with_it():
    prior = fit_lip_prior(people(4))
    clips = people(5, seed=7)
    model, _ = fit_lip_model([model_inputs(c.spectra, prior=prior) for c in clips], [c.heights for c in clips],
                             [c.valid for c in clips], FPS, uses_phones=False, kinds=("ridge",))  # fmt: skip
    model = dataclasses.replace(model, prior=prior)
    again = LipModel.from_arrays(model.to_arrays())
    assert again.prior is not None and again.prior.normalised
    x = clips[0].spectra
    assert again.inputs(x).shape[1] == x.shape[1] + 2  # the prior's two heights
    assert np.allclose(again.predict_inputs(again.inputs(x)), model.predict_inputs(model.inputs(x)))
    audio = Audio(np.zeros(RATE, np.float32), RATE)
    assert again.predict(audio, None, FPS, 25).shape == (25, 2)


def test_a_database_keeps_the_prior_only_where_it_predicts_the_held_out_folds_better():
    clips = people(6, seed=3, one_person=True)
    heights = np.concatenate([c.heights for c in clips])
    valid = np.concatenate([c.valid for c in clips])
    order = [f"u{k}" for k in range(len(clips))]
    phones = [np.array(["aa"] * len(c.valid)) for c in clips]
    spectra = {u: c.spectra for u, c in zip(order, clips, strict=True)}
    alone = fit_audio_lip_model(order, phones, spectra, heights, valid, FPS)
    assert isinstance(alone, dict) and "prior.w1" not in alone[LIP_SOUND_MODEL]
    # whether a prior helps or not (one trained on heights reversed in time hears nothing), the kept
    # model predicts the held-out folds at least as well as the speaker's model alone
    useless = fit_lip_prior([dataclasses.replace(c, heights=c.heights[::-1]) for c in people(4, seed=11)])
    with_useless = fit_audio_lip_model(order, phones, spectra, heights, valid, FPS, useless)
    good = fit_lip_prior(people(6, seed=21))
    with_good = fit_audio_lip_model(order, phones, spectra, heights, valid, FPS, good)
    for models in (with_useless, with_good):
        assert isinstance(models, dict)
        for name in (LIP_MODEL, LIP_SOUND_MODEL):
            assert float(models[name]["held_out_r"]) >= float(alone[name]["held_out_r"]) - 1e-9


def test_the_shipped_prior_loads_and_a_damaged_one_is_named(tmp_path):
    prior = load_lip_prior()
    assert prior.normalised and not prior.uses_phones
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"bad\.npz"):
        load_lip_prior(bad)
    speaker_model = tmp_path / "own.npz"
    own = fit_lip_prior(people(4))
    save_lip_prior(speaker_model, dataclasses.replace(own, normalised=False))
    with pytest.raises(InputError, match="not a lip prior"):
        load_lip_prior(speaker_model)


def test_the_shipped_prior_hears_the_lips_of_a_real_clip(tmp_path):
    video = data_path("grid_s1", "dev") / "bbaf4p.mpg"
    if not video.exists():
        video = sorted(data_path("grid_s1", "dev").glob("*.mpg"))[0]
    rows = clip_rows(video)
    save_rows(tmp_path / "rows.npz", rows)
    again = load_rows(tmp_path / "rows.npz")
    assert again.fps == rows.fps and np.array_equal(again.valid, rows.valid)
    predicted = load_lip_prior().predict(load_audio(video), None, rows.fps, len(rows.valid))
    r = held_out_correlations([predicted], [rows.heights], [rows.valid])
    assert r[0] > 0.4, r  # a GRID s1 dev clip; the benchmark measures every speaker held out
