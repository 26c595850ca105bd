"""The audio lip model: spectra per video frame, the network ensemble, and its use on real GRID speech."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.speech.audio import Audio
from talkinghead.speech.lipmodel import (
    MIN_ROWS,
    OUTPUTS,
    LipModel,
    fit_lip_model,
    frame_inputs,
    lip_heights,
    stack_context,
)
from talkinghead.speech.spectrum import BANDS, RATE, SUBFRAMES, frame_spectra, mel_filterbank

FPS = 25.0


def tone(freq: float, seconds: float, rate: int = RATE) -> Audio:
    t = np.arange(round(seconds * rate)) / rate
    return Audio((0.3 * np.sin(2 * np.pi * freq * t)).astype(np.float32), rate)


def test_spectra_put_a_tone_in_its_band_and_silence_beyond_the_audio():
    spec = frame_spectra(tone(1000.0, 1.0), FPS, 30)  # 1.2 s of frames for 1 s of sound
    assert spec.shape == (30, SUBFRAMES * BANDS)
    bands = spec[10].reshape(SUBFRAMES, BANDS)
    centres = np.argmax(mel_filterbank(), axis=1) * RATE / 512
    assert abs(centres[np.argmax(bands[0])] - 1000.0) < 150  # the loudest band is the tone's
    assert np.allclose(spec[-2:], np.log(1e-8))  # frames after the end: silence
    # another sample rate is resampled: the same spectra in the bands that hold the sound
    other = frame_spectra(tone(1000.0, 1.0, 22050), FPS, 30)
    loud = spec[5:20] > spec[5:20].max() - 10
    assert np.abs(other[5:20] - spec[5:20])[loud].max() < 0.5


def test_spectra_refuse_a_bad_frame_rate():
    with pytest.raises(InputError, match="frame rate"):
        frame_spectra(tone(500.0, 0.2), 0.0, 3)


def synthetic_utterances(count: int, frames: int, seed: int = 0):
    """Noise whose loudness follows a random 'lip height' (outer; inner half of it), phones
    alternating between two visemes: the model should hear the heights."""
    rng = np.random.default_rng(seed)
    inputs, heights, valid = [], [], []
    for _ in range(count):
        h = np.convolve(rng.uniform(0, 20, frames), np.ones(5) / 5, mode="same")
        env = np.repeat(h, RATE // int(FPS)) / 20
        noise = rng.standard_normal(len(env)) * env
        phones = ["aa" if i % 6 < 3 else "sil" for i in range(frames)]
        inputs.append(frame_inputs(frame_spectra(Audio(noise.astype(np.float32), RATE), FPS, frames), phones))
        heights.append(np.column_stack([h, h / 2]))
        valid.append(np.ones(frames, bool))
    return inputs, heights, valid


def test_fit_predicts_held_out_heights_and_round_trips():
    spectra, heights, valid = synthetic_utterances(10, 60)
    model, held_out = fit_lip_model(spectra, heights, valid, FPS, kinds=("network",))
    assert held_out[0].shape == (60, len(OUTPUTS))
    for k in range(len(OUTPUTS)):  # each utterance predicted by a model that never saw it
        r = [np.corrcoef(p[:, k], h[:, k])[0, 1] for p, h in zip(held_out, heights, strict=True)]
        assert min(r) > 0.8
    again = LipModel.from_arrays(model.to_arrays())
    assert np.allclose(again.predict_inputs(spectra[0]), model.predict_inputs(spectra[0]))
    # the per-shift prediction equals the stacked-matrix formula, the ensemble the members' mean
    x = stack_context(spectra[0], model.context)
    z = ((x - model.mean) / model.scale).astype(np.float32)
    members = [np.maximum(z @ model.w1[k] + model.b1[k], 0) @ model.w2[k] + model.b2[k] for k in range(5)]
    direct = np.mean(members, axis=0) * model.y_scale + model.y_mean
    assert np.allclose(direct, model.predict_inputs(spectra[0]), atol=1e-4)
    assert np.allclose(held_out[3], model.member(3).predict_inputs(spectra[3]))  # fold 3's member
    # fitting is deterministic
    again_fit, _ = fit_lip_model(spectra, heights, valid, FPS, kinds=(model.kind,))
    assert np.array_equal(again_fit.w1, model.w1)
    # a model stored by another version of the format is refused with what to do
    old = {k: v for k, v in model.to_arrays().items() if k != "outputs"}
    with pytest.raises(InputError, match="rebuild"):
        LipModel.from_arrays(old)


def test_a_linear_model_of_an_earlier_build_predicts_exactly_as_it_did():
    rng = np.random.default_rng(3)
    d, context = 7, 2
    coef, intercept = rng.normal(size=((2 * context + 1) * d, 2)), np.array([5.0, 2.0])
    mean, scale = rng.normal(size=coef.shape[0]), rng.uniform(0.5, 2, coef.shape[0])
    arrays = {"fps": np.array(FPS), "context": np.array(context), "mean": mean, "scale": scale, "coef": coef,
              "intercept": intercept, "outputs": np.array(OUTPUTS), "uses_phones": np.array(False)}  # fmt: skip
    model = LipModel.from_arrays(arrays)
    x = rng.normal(size=(30, d))
    linear = intercept + ((stack_context(x, context) - mean) / scale) @ coef
    assert np.allclose(model.predict_inputs(x), linear, atol=1e-4)


def test_the_kind_that_predicts_the_held_out_folds_best_is_kept():
    from talkinghead.speech.lipmodel import held_out_r

    spectra, heights, valid = synthetic_utterances(10, 60)
    scores = {}
    for kind in ("ridge", "network"):
        model, held = fit_lip_model(spectra, heights, valid, FPS, kinds=(kind,))
        assert model.kind == kind and LipModel.from_arrays(model.to_arrays()).kind == kind
        scores[kind] = held_out_r(held, heights, valid)
    best, held = fit_lip_model(spectra, heights, valid, FPS)
    assert best.kind == max(scores, key=scores.get)
    assert held_out_r(held, heights, valid) == pytest.approx(max(scores.values()))
    ridge, _ = fit_lip_model(spectra, heights, valid, FPS, kinds=("ridge",))
    assert ridge.w1.shape[2] == 2 * len(OUTPUTS)  # the linear model as its exact network
    with pytest.raises(ValueError, match="unknown kind"):
        fit_lip_model(spectra, heights, valid, FPS, kinds=("forest",))


def test_one_utterance_gives_a_model_but_no_held_out_predictions():
    spectra, heights, valid = synthetic_utterances(1, 600)
    model, held_out = fit_lip_model(spectra, heights, valid, FPS, kinds=("network",))
    assert model.members == 1 and np.isnan(held_out[0]).all()
    assert np.corrcoef(model.predict_inputs(spectra[0])[:, 0], heights[0][:, 0])[0, 1] > 0.8


def test_a_sound_only_model_needs_no_timing_and_a_phone_model_does():
    inputs, heights, valid = synthetic_utterances(10, 60)
    sound = [x[:, : SUBFRAMES * BANDS] for x in inputs]
    model, _ = fit_lip_model(sound, heights, valid, FPS, uses_phones=False)
    again = LipModel.from_arrays(model.to_arrays())
    assert not again.uses_phones
    audio = Audio(np.random.default_rng(2).standard_normal(RATE).astype(np.float32) * 0.1, RATE)
    assert again.predict(audio, None, FPS, 25).shape == (25, len(OUTPUTS))
    with_phones, _ = fit_lip_model(inputs, heights, valid, FPS)
    with pytest.raises(InputError, match="timing"):
        with_phones.predict(audio, None, FPS, 25)


def test_inputs_name_a_bad_phone_and_a_length_mismatch():
    spectra = np.zeros((3, SUBFRAMES * BANDS))
    with pytest.raises(InputError, match="unknown phone 'zz'"):
        frame_inputs(spectra, ["sil", "zz", "aa"])
    with pytest.raises(InputError, match="2 phones for 3 frames"):
        frame_inputs(spectra, ["sil", "aa"])


def test_fit_refuses_too_little_speech_and_invalid_frames_do_not_count():
    spectra, heights, valid = synthetic_utterances(2, 100)
    with pytest.raises(InputError, match=f"at least {MIN_ROWS}"):
        fit_lip_model(spectra, heights, valid, FPS)
    spectra, heights, valid = synthetic_utterances(8, 80)
    valid = [np.zeros(80, bool) for _ in valid]
    with pytest.raises(InputError, match="0 frames"):
        fit_lip_model(spectra, heights, valid, FPS)


def test_predict_at_another_frame_rate_interpolates():
    from talkinghead.speech.timing import Segment, Timing

    spectra, heights, valid = synthetic_utterances(10, 60)
    model, _ = fit_lip_model(spectra, heights, valid, FPS)
    audio = Audio(np.random.default_rng(1).standard_normal(RATE * 2).astype(np.float32) * 0.1, RATE)
    timing = Timing(2.0, (), (Segment("sil", 0.0, 1.0), Segment("aa", 1.0, 2.0)))
    own = model.predict(audio, timing, FPS, 51)  # the model's rate, one frame past the end
    double = model.predict(audio, timing, 2 * FPS, 100)
    assert double.shape == (100, len(OUTPUTS))
    t, t_own = (np.arange(100) + 0.5) / 50, (np.arange(51) + 0.5) / 25
    assert np.allclose(double[:, 0], np.interp(t, t_own, own[:, 0]))
    assert np.allclose(double[:, 1], np.interp(t, t_own, own[:, 1]))


# -- on real speech ---------------------------------------------------------------------------------

CLIPS = ["bbaf2n", "bbaf5a", "bbal8p", "bbas3a", "bbaz6p", "bbbf7s", "bbbm1s", "bbbmzn"]


@pytest.fixture(scope="module")
def speaker(tmp_path_factory):
    from conftest import build_tiny_speaker
    from talkinghead.database.store import open_speaker

    return open_speaker(build_tiny_speaker(tmp_path_factory.mktemp("lips"), CLIPS))


def test_build_fits_a_model_that_hears_the_lips_of_unseen_speech(speaker):
    from conftest import data_path
    from talkinghead.analysis.recording import analyse_recording
    from talkinghead.analysis.recordings import discover
    from talkinghead.database.info import info
    from talkinghead.series import cross_correlation

    summary = info(speaker)["audio_lip_model"]
    assert summary is not None and summary["held_out_r"] > 0.5  # 8 utterances of GRID s1
    assert summary["sound_only_held_out_r"] > 0.5
    assert summary["kind"] == speaker.lip_model().kind and summary["kind"] in ("ridge", "network")
    assert (
        speaker.lip_model(recognised=True) is not None and not speaker.lip_model(recognised=True).uses_phones
    )
    held = speaker.held_out_lip_heights()
    assert held is not None and held.shape == (len(speaker.frames), 2) and np.isfinite(held).all()
    (rec,) = discover([data_path("grid_s1", "dev", "bbaz4n.mpg")])
    real = analyse_recording(rec, speaker)
    assert real.heard_lips is not None and real.heard_lips.shape == (len(real.valid), 2)
    assert cross_correlation(real.heard_lips[:, 0], real.outer_height, real.valid) > 0.5
    assert cross_correlation(real.heard_lips[:, 1], real.inner_height, real.valid) > 0.5


def test_recorded_speech_selects_mouths_nearer_the_heard_lip_heights(speaker):
    from dataclasses import replace

    from conftest import data_path
    from talkinghead.speech.audio import load_audio
    from talkinghead.synthesis.pipeline import Synthesizer

    audio = load_audio(data_path("grid_s1", "dev", "bbaz4n.mpg"))
    heard = Synthesizer(speaker)
    deaf = Synthesizer(speaker, replace(heard.weights, wat=0.0))
    assert heard.lip_model is not None
    with_target = heard.plan_audio(audio, "bin blue at z four now")
    without = deaf.plan_audio(audio, "bin blue at z four now")
    predicted = heard.lip_model.predict(audio, with_target.timing, with_target.fps, with_target.frame_count)
    heights = lip_heights(speaker.frames)

    def distance(plan) -> float:
        return float(np.abs(heights[plan.selection.rows] - predicted).mean())

    assert with_target.phones == without.phones
    assert distance(with_target) < 0.95 * distance(without)  # 8 clips: 1.56 against 1.72


def test_evaluate_drives_the_selection_with_the_heard_lips(speaker):
    from conftest import data_path
    from talkinghead.evaluate.compare import evaluate

    report = evaluate(speaker, [data_path("grid_s1", "dev", "bbaz4n.mpg")])
    s = report["summary"]
    assert set(s) == {"unit_selection", "target_only", "viseme_images", "heard_target_only"}
    # the thesis' target-only baseline hears nothing; the ablation with the audio target does
    assert s["heard_target_only"]["r_h"] != s["target_only"]["r_h"]
    assert s["heard_target_only"]["r_h"] > s["target_only"]["r_h"]


def test_speech_without_a_transcript_is_heard_by_the_sound_only_model(speaker):
    from dataclasses import replace

    from conftest import data_path
    from talkinghead.speech.audio import load_audio
    from talkinghead.synthesis.pipeline import Synthesizer

    audio = load_audio(data_path("grid_s1", "dev", "bbaz4n.mpg"))
    heard = Synthesizer(speaker)
    deaf = Synthesizer(speaker, replace(heard.weights, wat_recognised=0.0))
    with_target, without = heard.plan_audio(audio, None), deaf.plan_audio(audio, None)
    predicted = heard.sound_lip_model.predict(audio, None, with_target.fps, with_target.frame_count)
    heights = lip_heights(speaker.frames)

    def distance(plan) -> float:
        return float(np.abs(heights[plan.selection.rows] - predicted).mean())

    assert with_target.phones == without.phones  # the same recognised phones
    assert distance(with_target) < 0.95 * distance(without)  # 8 clips: 1.56 against 1.72


def test_bilabials_of_real_speech_show_closed_lips(speaker):
    """The bilabial closure cost (``Weights.wbc``) on real footage: the p/b/m frames that must show
    closed lips do, where without the cost the selection took open ones (8 clips: 4 of 9 held frames
    of these two dev recordings, one transcribed, one with its phones recognised)."""
    from dataclasses import replace

    from conftest import data_path
    from talkinghead.speech.audio import load_audio
    from talkinghead.synthesis.pipeline import Synthesizer
    from talkinghead.synthesis.targets import bilabial_holds

    with_cost = Synthesizer(speaker)
    without = Synthesizer(speaker, replace(with_cost.weights, wbc=0.0))
    apart = {"with": 0, "without": 0}
    for clip, transcript in (("brbg4p", "bin red by g four please"), ("lrby9s", None)):
        audio = load_audio(data_path("grid_s1", "dev", f"{clip}.mpg"))
        for name, synth in (("with", with_cost), ("without", without)):
            plan = synth.plan_audio(audio, transcript)
            holds = bilabial_holds(plan.phones)
            assert holds.any()
            apart[name] += int(with_cost.index.lips_apart[plan.selection.rows][holds].sum())
    assert apart["without"] >= 2 and apart["with"] == 0, apart
