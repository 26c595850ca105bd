"""Objective lip-sync metrics (thesis sec. 5.1, Eq. 5.1–5.3, Eq. 2.16) on synthetic trajectories."""

from __future__ import annotations

import math

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.evaluate.correlation import pca_correlation
from talkinghead.evaluate.events import Closures, find_closures, find_turning_points
from talkinghead.evaluate.matching import match_closures, tp_rates
from talkinghead.evaluate.objective import aggregate, score_utterance
from talkinghead.evaluate.plots import plot_trajectories
from talkinghead.evaluate.silence import silence_open_rate
from talkinghead.evaluate.trajectories import Trajectories, tolerance_frames
from talkinghead.series import cross_correlation

FPS = 25.0
WIDTH = 100.0  # mouth width in pixels: closure threshold 2.5 px, hysteresis ~1.6 px
LEAD = 10  # frames of leading and trailing silence
HEIGHTS = (10.0, 6.0, 14.0, 8.0, 12.0, 9.0, 13.0, 7.0)
BUMP = 7  # frames of one opening
GAP = 2  # frames of one closure between openings


def utterance() -> tuple[np.ndarray, np.ndarray]:
    """Inner lip height and phone labels: silence (closed), openings separated by 2-frame closures, silence."""
    inner = [np.zeros(LEAD)]
    phones = ["sil"] * LEAD
    shape = np.sin(np.pi * np.arange(1, BUMP + 1) / (BUMP + 1))
    for i, h in enumerate(HEIGHTS):
        inner.append(h * shape)
        phones += ["aa"] * BUMP
        if i < len(HEIGHTS) - 1:
            inner.append(np.zeros(GAP))
            phones += ["m"] * GAP
    inner.append(np.zeros(LEAD))
    phones += ["sil"] * LEAD
    return np.concatenate(inner), np.array(phones, dtype=object)


def trajectories(inner: np.ndarray, seed: int = 0) -> Trajectories:
    rng = np.random.default_rng(seed)
    outer = inner * 1.2 + 20.0
    pca = np.stack([-outer + 25.0, rng.normal(size=inner.size)], axis=1)
    return Trajectories(inner_height=inner, outer_height=outer, pca=pca)


def shifted(x: np.ndarray, frames: int) -> np.ndarray:
    """``x`` delayed by ``frames`` (the edges are closed silence, so rolling is a shift)."""
    return np.roll(x, frames)


N_CLOSURES = 2 + len(HEIGHTS) - 1  # leading + trailing silence + between openings
N_TP = 2 * len(HEIGHTS) - 1  # peaks at the openings, troughs at the inner closures


def test_identical_sequences_score_perfectly() -> None:
    inner, phones = utterance()
    t = trajectories(inner)
    s = score_utterance(t, t, phones, WIDTH, FPS)
    assert s.closures_real == s.closures_synth == s.closures_matched == N_CLOSURES
    assert s.closure_match_rate == 1.0 and s.closure_count_ratio == 1.0
    assert s.closure_offset_mean == 0.0 and s.closure_offset_max == 0.0
    # the closures between openings are labelled m; the silence closures are not bilabial
    assert s.closures_real_bilabial == s.closures_matched_bilabial == len(HEIGHTS) - 1
    assert s.closure_match_rate_bilabial == 1.0
    assert s.tp_real == s.tp_matched == N_TP
    assert s.r_tp == 1.0 and s.f_tp == 0.0
    assert s.r_h == pytest.approx(1.0) and s.r_inner == pytest.approx(1.0)
    assert s.r_pca == pytest.approx(1.0) and s.r_pca_weighted == pytest.approx(1.0)
    assert s.silence_frames == 2 * LEAD and s.silence_open_rate_synth == 0.0


def test_one_frame_shift_is_within_tolerance() -> None:
    inner, phones = utterance()
    s = score_utterance(trajectories(shifted(inner, 1)), trajectories(inner), phones, WIDTH, FPS)
    assert s.tolerance_frames == 1
    assert s.closure_match_rate == 1.0
    assert 0.0 < s.closure_offset_mean <= 1.0  # synthesized late
    assert s.r_tp == 1.0 and s.f_tp == 0.0
    assert s.tp_offset_mean == pytest.approx(1.0)


def test_three_frame_shift_is_not() -> None:
    inner, phones = utterance()
    s = score_utterance(trajectories(shifted(inner, 3)), trajectories(inner), phones, WIDTH, FPS)
    # Only the long silence closures still match (one contains the other); the 2-frame ones do not.
    assert s.closures_matched == 2
    assert s.closure_match_rate == pytest.approx(2 / N_CLOSURES)
    assert s.closures_real_bilabial == len(HEIGHTS) - 1 and s.closure_match_rate_bilabial == 0.0
    assert s.r_tp == 0.0 and s.f_tp == pytest.approx(2.0)
    # ... but at 100 fps the same 3-frame shift is within ±0.04 s.
    s100 = score_utterance(trajectories(shifted(inner, 3)), trajectories(inner), phones, WIDTH, 100.0)
    assert s100.tolerance_frames == 4 and s100.r_tp == 1.0 and s100.closure_match_rate == 1.0


def test_closure_shift_does_not_match_long_closures_either() -> None:
    real = Closures(start=np.array([20]), end=np.array([27]))
    late = Closures(start=np.array([23]), end=np.array([30]))
    inside = Closures(start=np.array([25]), end=np.array([25]))
    assert match_closures(real, late, 1).n_matched == 0
    assert match_closures(real, inside, 1).n_matched == 1
    m = match_closures(real, Closures(np.array([21]), np.array([28])), 1)
    assert m.n_matched == 1 and m.offset.tolist() == [1.0]


def test_random_noise_correlates_poorly() -> None:
    inner, phones = utterance()
    rng = np.random.default_rng(7)
    noise = rng.uniform(0.0, 14.0, size=inner.size)
    s = score_utterance(trajectories(noise, seed=3), trajectories(inner), phones, WIDTH, FPS)
    assert abs(s.r_h) < 0.3 and abs(s.r_pca) < 0.3
    # Noise turns at almost every frame: it "hits" most real turning points (R_TP alone says little)
    # but F_TP counts all the additional ones.
    assert s.tp_synth > 2 * s.tp_real and s.f_tp > 1.0


def test_closures_in_silence_are_counted() -> None:
    inner, phones = utterance()
    synth = inner.copy()
    synth[:LEAD] = 5.0  # synthesized mouth open in the leading silence (cf. Fig. 2.18)
    s = score_utterance(trajectories(synth), trajectories(inner), phones, WIDTH, FPS)
    assert s.closures_real == N_CLOSURES and s.closures_synth == N_CLOSURES - 1
    assert s.closure_match_rate == pytest.approx((N_CLOSURES - 1) / N_CLOSURES)
    assert s.silence_open_synth == LEAD and s.silence_open_rate_synth == pytest.approx(0.5)
    assert s.silence_open_rate_real == 0.0
    assert silence_open_rate(synth, phones, WIDTH) == pytest.approx(0.5)
    # A sequence that closes only in silence still has those closures.
    open_speech = np.where(phones == "sil", 0.0, 8.0)
    assert len(find_closures(open_speech, WIDTH)) == 2


def test_closure_threshold_scales_with_mouth_width() -> None:
    x = np.array([10.0, 2.0, 2.0, 10.0, 4.0, 10.0])
    assert find_closures(x, 100.0).start.tolist() == [1]  # below 2.5 px
    c = find_closures(x, 200.0)  # below 5 px
    assert c.start.tolist() == [1, 4] and c.end.tolist() == [2, 4]


def test_turning_points_use_hysteresis() -> None:
    x = np.array([0, 4, 8, 7.5, 8.2, 4, 0, 0, 0, 3, 6, 3, 0])
    tp = find_turning_points(x, 100.0)  # 1.6 px: the 0.5 px dip at frame 3 is noise
    assert tp.index.tolist() == [4, 7, 10] and tp.kind.tolist() == [1, -1, 1]
    assert find_turning_points(x, 100.0, hysteresis=0.0).index.tolist() == [2, 3, 4, 7, 10]
    assert len(find_turning_points(np.full(9, 3.0), 100.0)) == 0


def test_invalid_frames_are_interpolated_and_masked() -> None:
    inner, phones = utterance()
    real = trajectories(inner)
    bad = inner.copy()
    bad[30] = np.nan
    valid = np.ones(inner.size, dtype=bool)
    valid[31] = False
    synth = Trajectories(inner_height=bad, outer_height=bad * 1.2 + 20.0, pca=real.pca, valid=valid)
    s = score_utterance(synth, real, phones, WIDTH, FPS)
    assert s.n_valid == inner.size - 2
    assert s.closure_match_rate == 1.0 and s.r_h == pytest.approx(1.0)


def test_thesis_worked_examples() -> None:
    # Fig. 5.2: 12 + 11 real; 10 peaks + 10 troughs valid; 1 + 1 additional, 2 + 1 missing.
    r, f = tp_rates(20, 23, 22)
    assert round(100 * r) == 87 and round(100 * f) == 22
    # Fig. 5.4: 11 + 10 real; 8 + 7 valid; 6 missing.
    r, f = tp_rates(15, 21, 15)
    assert round(100 * r) == 71 and round(100 * f) == 29


def test_tolerance_and_correlation_helpers() -> None:
    assert [tolerance_frames(f) for f in (25, 30, 50, 100)] == [1, 1, 2, 4]
    assert math.isnan(cross_correlation(np.ones(5), np.arange(5.0)))
    assert cross_correlation(np.arange(5.0), -np.arange(5.0)) == pytest.approx(-1.0)
    a = np.stack([np.arange(10.0), np.sin(np.arange(10.0))], axis=1)
    b = np.stack([np.arange(10.0), -np.sin(np.arange(10.0))], axis=1)
    assert pca_correlation(a, b) == pytest.approx(1.0)
    w = pca_correlation(a, b, components=2, eigenvalues=[3.0, 1.0])
    assert w == pytest.approx((3.0 - 1.0) / 4.0)


def test_bad_inputs_raise() -> None:
    inner, phones = utterance()
    t = trajectories(inner)
    short = trajectories(inner[:-1])
    with pytest.raises(InputError):
        score_utterance(short, t, phones, WIDTH, FPS)
    with pytest.raises(InputError):
        score_utterance(t, t, phones[:-1], WIDTH, FPS)
    with pytest.raises(InputError):
        score_utterance(t, t, phones, 0.0, FPS)
    with pytest.raises(InputError):
        score_utterance(t, t, phones, WIDTH, -25.0)
    with pytest.raises(InputError):
        Trajectories(inner_height=np.zeros(0), outer_height=np.zeros(0))
    with pytest.raises(InputError):
        Trajectories(inner_height=np.zeros(4), outer_height=np.zeros(5))
    with pytest.raises(InputError):
        cross_correlation(np.zeros(4), np.zeros(5))
    with pytest.raises(InputError):
        find_closures(np.zeros(0), WIDTH)
    with pytest.raises(InputError):
        aggregate([])
    nothing = Trajectories(inner_height=inner, outer_height=inner, valid=np.zeros(inner.size, dtype=bool))
    with pytest.raises(InputError):
        score_utterance(nothing, t, phones, WIDTH, FPS)


def test_aggregate_means_and_pooled_rates() -> None:
    inner, phones = utterance()
    real = trajectories(inner)
    same = score_utterance(real, real, phones, WIDTH, FPS)
    far = score_utterance(trajectories(shifted(inner, 3)), real, phones, WIDTH, FPS)
    agg = aggregate([same, far])
    assert agg["utterances"] == 2.0
    assert agg["r_tp"] == pytest.approx(0.5)
    assert agg["tp_real"] == 2 * N_TP
    assert agg["pooled_r_tp"] == pytest.approx(0.5)
    assert agg["pooled_f_tp"] == pytest.approx(1.0)
    assert agg["pooled_closure_match_rate"] == pytest.approx((N_CLOSURES + 2) / (2 * N_CLOSURES))
    # standard errors of the means over the utterances: R_TP 1 and 0 → sd √0.5, over √2
    assert agg["r_tp_se"] == pytest.approx(0.5)
    assert agg["r_h_se"] == pytest.approx(abs(same.r_h - far.r_h) / 2)
    assert "tp_real_se" not in agg  # counts are totals
    assert math.isnan(aggregate([same])["r_tp_se"])
    assert set(same.to_dict()) >= {"r_h", "r_pca", "closure_match_rate", "r_tp", "f_tp"}
    # An utterance without real closures (and without phone labels) has undefined rates: left out of means.
    wide = np.full(inner.size, 6.0) + inner
    none = score_utterance(trajectories(wide), trajectories(wide), None, WIDTH, FPS)
    assert math.isnan(none.closure_match_rate) and math.isnan(none.silence_open_rate_synth)
    assert none.r_tp == 1.0
    agg = aggregate([same, none])
    assert agg["closure_match_rate"] == 1.0 and agg["closures_real"] == N_CLOSURES


def test_plot_is_written(tmp_path) -> None:
    inner, phones = utterance()
    out = plot_trajectories(
        tmp_path / "trajectories.png",
        trajectories(shifted(inner, 1)),
        trajectories(inner),
        phones=phones,
        mouth_width=WIDTH,
        fps=FPS,
        title="synthetic utterance",
    )
    data = out.read_bytes()
    assert len(data) > 5000 and data[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InputError):
        plot_trajectories(tmp_path / "bad.png", trajectories(inner[:-1]), trajectories(inner))
    # with the heard lip heights drawn in: a different picture; a wrong shape is refused
    heard = np.column_stack([inner + 10.0, inner])
    with_heard = plot_trajectories(tmp_path / "heard.png", trajectories(shifted(inner, 1)), trajectories(inner),
                                   phones=phones, mouth_width=WIDTH, fps=FPS, heard=heard)  # fmt: skip
    assert with_heard.read_bytes() != data
    with pytest.raises(InputError, match="heard"):
        plot_trajectories(tmp_path / "bad.png", trajectories(inner), trajectories(inner), heard=heard[:, :1])
