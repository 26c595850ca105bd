"""Unit selection (sec. 2.2.2, Eq. 2.1–2.7): costs, Viterbi, candidate lists, weights."""

from __future__ import annotations

import itertools
import logging
from pathlib import Path

import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.models.visual import visual_cost
from talkinghead.models.weights import Weights
from talkinghead.speech.phones import PHONE_INDEX, SAPI_PHONES, closest_viseme
from talkinghead.speech.timing import Segment, Timing
from talkinghead.synthesis.costs import SIL_INDEX, context_indices, skip_costs, target_costs, visual_costs
from talkinghead.synthesis.index import SelectionIndex, unclosed_bilabials
from talkinghead.synthesis.mouth import candidate_lists, search, select_for_timing, select_mouths
from talkinghead.synthesis.targets import FeatureTarget, bilabial_holds
from talkinghead.synthesis.viterbi import viterbi


def phone_matrix(seed: int = 0) -> np.ndarray:
    """A symmetric 43×43 ``M`` with a zero diagonal (distances of random points on a line)."""
    x = np.random.default_rng(seed).uniform(0.1, 1.0, len(SAPI_PHONES))
    return np.abs(x[:, None] - x[None, :])


def make_index(
    utterances: dict[str, list[str]], *, seed: int = 0, weights: Weights | None = None, **kw
) -> SelectionIndex:
    """An index of fake utterances (phone per frame); features are random but smooth in time."""
    rng = np.random.default_rng(seed)
    phones, utt, frame, feats = [], [], [], []
    for name, track in utterances.items():
        walk = np.cumsum(rng.normal(0, 0.1, (len(track), 4)), axis=0)
        phones += track
        utt += [name] * len(track)
        frame += list(range(len(track)))
        feats.append(walk)
    return SelectionIndex.from_arrays(
        phones,
        utt,
        frame,
        np.concatenate(feats),
        np.ones(4),
        phone_matrix(seed),
        25.0,
        weights=weights,
        **kw,
    )


def test_context_indices_pad_with_silence_across_utterances() -> None:
    ph = np.array([PHONE_INDEX[p] for p in ["m", "aa", "p", "iy", "t"]])
    ctx = context_indices(ph, np.array(["a", "a", "a", "b", "b"]), 2)
    assert ctx.shape == (5, 5)
    assert ctx[0].tolist() == [SIL_INDEX, SIL_INDEX, ph[0], ph[1], ph[2]]
    assert ctx[2].tolist() == [ph[0], ph[1], ph[2], SIL_INDEX, SIL_INDEX]  # "b" is not its context
    assert ctx[3].tolist() == [SIL_INDEX, SIL_INDEX, ph[3], ph[4], SIL_INDEX]


def test_context_length_scales_with_fps_and_weights_decay() -> None:
    w = Weights()
    assert w.context_length(25) == 5 and w.context_length(50) == 10
    assert Weights(context=3).context_length(50) == 3
    v = w.context_weights(5)
    assert v.shape == (11,) and v[5] == 1.0 and np.isclose(v[0], np.exp(-1.5))  # e^(β1 |t|)


def test_target_cost_is_weighted_mean_of_m() -> None:
    m = phone_matrix()
    tq = np.array([[1, 2, 3]])
    cc = np.array([[1, 2, 3], [1, 5, 3], [4, 2, 6]])
    v = np.array([0.5, 1.0, 0.5])
    tc = target_costs(tq, cc, m, v)
    assert tc[0, 0] == 0.0
    expect = (0.5 * m[1, 4] + m[2, 2] + 0.5 * m[3, 6]) / 2.0
    assert np.isclose(tc[0, 2], expect)


def test_skip_cost_eq_2_5() -> None:
    w = Weights()
    table = w.skip_table()
    wi = np.exp(0.6 * np.arange(1, 6))
    g = skip_costs(
        np.array([0]),
        np.array([10]),
        np.array([0, 0, 0, 0, 0, 0, 1]),
        np.array([11, 10, 12, 13, 14, 30, 11]),
        table,
    )
    assert np.allclose(g[0], [0.0, wi[0], wi[1], wi[2], wi[3], wi[4], wi[4]])


def test_visual_costs_match_eq_2_4() -> None:
    rng = np.random.default_rng(1)
    a, b, kd = rng.normal(size=(3, 5)), rng.normal(size=(4, 5)), rng.uniform(size=5)
    f = visual_costs(a, b, kd)
    assert f.shape == (3, 4)
    assert np.isclose(f[2, 1], visual_cost(a[2], b[1], kd))


def test_viterbi_equals_brute_force() -> None:
    rng = np.random.default_rng(7)
    sizes = [3, 2, 4, 3, 2]
    target = [rng.uniform(size=k) for k in sizes]
    c2 = [rng.uniform(size=(a, b)) for a, b in itertools.pairwise(sizes)]
    c3 = [rng.uniform(size=(a, b)) for a, b in itertools.pairwise(sizes)]
    factors = (1.0, 0.7, 0.3)

    def cost(path: tuple[int, ...]) -> float:
        tc = sum(target[t][p] for t, p in enumerate(path))
        tr = sum(
            factors[1] * c2[t][path[t], path[t + 1]] + factors[2] * c3[t][path[t], path[t + 1]]
            for t in range(len(path) - 1)
        )
        return factors[0] * tc + tr

    best = min(itertools.product(*(range(k) for k in sizes)), key=cost)
    res = viterbi(target, lambda t: (c2[t], c3[t]), factors)
    assert tuple(res.path.tolist()) == best
    assert np.isclose(res.cost, cost(best))
    assert np.isclose(factors[0] * res.c1 + factors[1] * res.c2 + factors[2] * res.c3, res.cost)  # Eq. 2.7
    # precomputed blocks give the same answer
    sq = [rng.uniform(size=3) for _ in range(4)]
    blocks2, blocks3 = rng.uniform(size=(3, 3, 3)), rng.uniform(size=(3, 3, 3))
    a = viterbi(sq, (blocks2, blocks3))
    b = viterbi(sq, lambda t: (blocks2[t], blocks3[t]))
    assert a.path.tolist() == b.path.tolist() and np.isclose(a.cost, b.cost)


def test_exact_phone_context_wins_over_mismatched_context() -> None:
    # "aa" occurs in both utterances; only in "good" with the target's context m _ p
    index = make_index(
        {
            "bad": ["sil", "k", "k", "aa", "aa", "s", "s", "sil"],
            "good": ["sil", "m", "m", "aa", "aa", "p", "p", "sil"],
        }
    )
    track = ["sil", "m", "m", "aa", "aa", "p", "p", "sil"]
    sel = select_mouths(index, track, Weights(wcc=0.0))  # target cost only
    good = index.utterance_names.index("good")
    assert np.all(index.utterance[sel.rows[3:5]] == good)
    assert sel.target_cost[3:5].max() == 0.0


def test_consecutive_frames_are_preferred() -> None:
    track = ["sil", "m", "aa", "aa", "p", "iy", "iy", "sil"]
    index = make_index({"a": track, "b": track, "c": track[::-1]})
    sel = select_mouths(index, track)
    assert len(sel.segments) == 1 and sel.mean_segment_length == len(track)
    assert np.all(np.diff(sel.rows) == 1) and sel.c3 == 0.0
    assert sel.concatenation.tolist() == [0.0] * (len(track) - 1)


def random_database(seed: int) -> tuple[SelectionIndex, list[str]]:
    rng = np.random.default_rng(seed)
    pool = ["sil", "m", "aa", "iy", "s", "t", "ow", "f", "l", "k"]
    utts = {f"u{i}": list(rng.choice(pool, 30)) for i in range(6)}
    return make_index(utts, seed=seed), list(rng.choice(pool, 40))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weights_change_the_trade_off(seed: int) -> None:
    index, track = random_database(seed)
    c3 = [select_mouths(index, track, Weights(wccg=g, candidates=15)).c3 for g in (0.0, 0.05, 0.3, 2.0)]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(c3))  # more skip weight, fewer skips
    assert c3[-1] < c3[0]
    c1 = [select_mouths(index, track, Weights(wtc=t, candidates=15)).c1 for t in (0.1, 1.0, 10.0)]
    assert all(b <= a + 1e-9 for a, b in itertools.pairwise(c1))  # more target weight, better sync
    sl = [select_mouths(index, track, Weights(wccg=g, candidates=15)).mean_segment_length for g in (0, 2)]
    assert sl[1] >= sl[0]


def test_missing_viseme_falls_back_to_the_one_that_looks_alike() -> None:
    index = make_index({"a": ["sil", "aa", "iy", "s", "sil"]})  # no p/b/m (viseme 22)
    sel = select_mouths(index, ["sil", "m", "aa", "sil"])
    assert sel.fallbacks == ((22, 1),)  # closed lips: the closed mouth at rest, not an open vowel
    assert len(sel) == 4
    assert closest_viseme(6, [2, 3, 7, 14, 20, 22]) == 14  # er looks like r, not like p b m
    assert closest_viseme(19, [1, 3, 16, 22]) != 3  # f v: lips near closed, never wide open


def test_synthesizer_warns_once_per_missing_viseme(caplog: pytest.LogCaptureFixture) -> None:
    from talkinghead.synthesis.pipeline import warn_fallbacks

    index = make_index({"a": ["sil", "aa", "iy", "s", "sil"]})
    warned: set[tuple[int, int]] = set()
    with caplog.at_level(logging.WARNING, logger="talkinghead.synthesis.pipeline"):
        for _ in range(3):
            warn_fallbacks(select_mouths(index, ["sil", "m", "aa", "sil"]), warned)
    assert caplog.text.count("viseme 22") == 1


def test_expression_restricts_candidates() -> None:
    track = ["sil", "m", "aa", "p", "sil"]
    index = make_index({"n": track, "s": track}, expression=["neutral"] * 5 + ["smile"] * 5)
    sel = select_mouths(index, track, expression=["smile"] * 5)
    assert np.all(index.expression[sel.rows] == index.expression_names.index("smile"))


def test_select_for_timing_and_invalid_frames() -> None:
    track = ["sil", "m", "aa", "p", "sil"]
    valid = np.array([True, True, False, True, True, True, True, True, True, True])
    index = make_index({"a": track, "b": track}, valid=valid)
    timing = Timing(
        0.2,
        phones=(
            Segment("sil", 0, 0.04),
            Segment("m", 0.04, 0.08),
            Segment("aa", 0.08, 0.12),
            Segment("p", 0.12, 0.16),
            Segment("sil", 0.16, 0.2),
        ),
    )
    sel = select_for_timing(index, timing)
    assert len(sel) == 5 and index.valid[sel.rows].all()


def test_bad_input_raises_input_error() -> None:
    for bad in (
        {"wtc": -1.0},
        {"wcc": float("nan")},
        {"beta1": 0.5},
        {"beta3": 0.0},
        {"candidates": 0},
        {"context": -1},
        {"skip_p": 2.5},
        {"wtc": 0.0, "wcc": 0.0},
    ):
        with pytest.raises(InputError):
            Weights(**bad)
    with pytest.raises(InputError):
        Weights.from_dict({"bogus": 1})
    with pytest.raises(InputError):
        Weights.from_stored({"unit_selection": {"wccg": "high"}})
    assert Weights.from_stored({"visual": {"pca": 2.0}, "unit_selection": {"wccg": 0.2}}) == Weights(
        wccg=0.2, visual=Weights().visual.__class__(pca=2.0)
    )
    index = make_index({"a": ["sil", "aa", "sil"]})
    with pytest.raises(InputError):
        select_mouths(index, ["sil", "xx"])
    with pytest.raises(InputError):
        select_mouths(index, [])
    with pytest.raises(InputError):
        select_mouths(index, ["sil"], expression=["smile", "smile"])


def test_real_database_selects_its_own_frames(grid4_speaker: Path) -> None:
    from talkinghead.database.store import open_speaker

    speaker = open_speaker(grid4_speaker)
    index = SelectionIndex.from_speaker(speaker)
    utt = speaker.utterances[3]
    track = speaker.timing(utt).phones_at_frames(speaker.fps)
    sel = select_mouths(index, track)
    own = np.mean(speaker.frames.utterance[sel.rows] == utt)
    assert own >= 0.8, f"only {own:.0%} of the frames come from the utterance itself"
    # while it speaks, its frames play in recorded order (a silence may hold one frame)
    speech = np.asarray(track[1:]) != "sil"
    forward = np.diff(sel.rows) == 1
    assert forward[speech].mean() >= 0.9


def test_feature_target_steers_the_selection_towards_wanted_features() -> None:
    # two recordings of the same phones; their lip height differs: the target picks the matching one
    track = ["sil", "m", "aa", "aa", "p", "sil"]
    index = make_index({"a": track, "b": track})
    height = np.r_[np.zeros(6), np.full(6, 5.0)][:, None]  # per database row
    plain = select_mouths(index, track)
    for want, name in ((0.0, "a"), (5.0, "b")):
        target = FeatureTarget(height, np.full((6, 1), want), weight=1.0)
        sel = select_mouths(index, track, feature_target=target)
        assert np.all(index.utterance[sel.rows] == index.utterance_names.index(name))
        assert np.all(sel.target_cost >= 0.0)
    zero = select_mouths(index, track, feature_target=FeatureTarget(height, np.zeros((6, 1)), 0.0))
    assert zero.rows.tolist() == plain.rows.tolist()
    with pytest.raises(InputError, match="database rows"):
        select_mouths(index, track, feature_target=FeatureTarget(height[:5], np.zeros((6, 1)), 1.0))
    with pytest.raises(InputError, match="finite"):
        FeatureTarget(height, np.full((6, 1), np.nan), 1.0)


def test_heard_speech_weighs_the_concatenation_cost_by_its_factor() -> None:
    from dataclasses import replace

    index, track = random_database(3)
    w = Weights(candidates=12)
    assert w.path_terms() == w.terms
    assert w.path_terms(0.7) == pytest.approx((w.wtc, w.wcc * 0.7 * w.wccf, w.wcc * 0.7 * w.wccg))
    assert w.concatenation_factor(False) == w.heard_concatenation and w.concatenation_factor(True) == 1.0
    heights = np.random.default_rng(5).uniform(0, 10, (len(index.utterance), 1))
    target = FeatureTarget(heights, np.full((len(track), 1), 4.0), 0.3, w.heard_concatenation)
    cands = candidate_lists(index, track, w, feature_target=target)
    assert cands.concatenation == 0.7 and candidate_lists(index, track, w).concatenation == 1.0
    heard = search(index, cands, w)
    same = search(index, replace(cands, concatenation=1.0), replace(w, wcc=w.wcc * w.heard_concatenation))
    assert heard.rows.tolist() == same.rows.tolist() and heard.cost == pytest.approx(same.cost)
    with pytest.raises(InputError, match="heard_concatenation"):
        Weights(heard_concatenation=-1.0)


def test_candidate_lists_serve_any_path_cost_weights() -> None:
    index, track = random_database(3)
    cands = candidate_lists(index, track, Weights(candidates=12))
    for w in (
        Weights(candidates=12),
        Weights(candidates=12, wtc=3.0, wccg=0.3),
        Weights(candidates=12, wcc=0.0),
    ):
        once = select_mouths(index, track, w)
        again = search(index, cands, w)
        assert again.rows.tolist() == once.rows.tolist() and again.cost == pytest.approx(once.cost)
    with pytest.raises(InputError, match="candidate_lists"):
        search(index, cands, Weights(candidates=13))


def test_bilabial_segments_whose_lips_never_close_are_no_candidates() -> None:
    phones = np.array(["sil", "b", "b", "aa", "b", "b", "aa", "m", "sil"])
    utt = np.array(["u"] * 9)
    closed = np.array([1, 0, 0, 0, 0, 1, 0, 0, 1], bool)
    assert unclosed_bilabials(phones, utt, closed).tolist() == [0, 1, 1, 0, 0, 0, 0, 1, 0]
    # the same phone in two utterances is two segments
    two = unclosed_bilabials(np.array(["b", "b"]), np.array(["u", "v"]), np.array([True, False]))
    assert two.tolist() == [False, True]
    # when no bilabial of the database closes, the measurement is at fault: nothing is left out
    assert not unclosed_bilabials(phones, utt, np.zeros(9, bool)).any()


def test_bilabial_holds_spare_the_release_of_a_held_bilabial() -> None:
    track = ["sil", "p", "p", "ay", "m", "b", "ah", "b", "sil", "m", "m", "m"]
    assert bilabial_holds(track).astype(int).tolist() == [0, 1, 0, 0, 1, 0, 0, 1, 0, 1, 1, 0]
    indices = np.array([PHONE_INDEX[p] for p in track])
    assert bilabial_holds(indices).tolist() == bilabial_holds(track).tolist()
    assert not bilabial_holds(["sil", "aa", "s"]).any()


def test_bilabial_closure_prefers_closed_lips_where_the_phones_tie() -> None:
    # two recordings of "sil m m aa sil": in "open" the lips part early, in "closed" they stay shut.
    # The phones tie (target cost 0 for both), so without the closure cost the first listed wins.
    track = ["sil", "m", "m", "aa", "sil"]
    apart = np.array([0, 1, 1, 1, 0, 0, 0, 0, 1, 0], bool)  # the rows of "open", then of "closed"
    index = make_index({"open": track, "closed": track}, lips_apart=apart)
    off = select_mouths(index, track, Weights(wbc=0.0, wcc=0.0))
    on = select_mouths(index, track, Weights(wbc=1.0, wcc=0.0))
    held = bilabial_holds(track)
    assert index.lips_apart[off.rows][held].all()  # the tie went to the open lips
    assert not index.lips_apart[on.rows][held].any()
    assert on.target_cost[held].max() == 0.0  # closed candidates pay nothing
    # a database that knows nothing of its lips (all closed, the default) selects as before
    plain = make_index({"open": track, "closed": track})
    assert select_mouths(plain, track, Weights(wcc=0.0)).rows.tolist() == off.rows.tolist()
    # the candidate lists depend on wbc: lists made without it are refused for weights with it
    cands = candidate_lists(index, track, Weights(wbc=0.0))
    with pytest.raises(InputError, match="candidate_lists"):
        search(index, cands, Weights(wbc=1.0))
    with pytest.raises(InputError, match="wbc"):
        Weights(wbc=-1.0)
    with pytest.raises(InputError, match="lips_apart"):
        make_index({"open": track}, lips_apart=apart)


def test_a_row_cost_steers_the_selection_away_from_otherwise_lit_recordings() -> None:
    # two recordings of the same phones: the one pasted onto a background of another lighting costs more
    track = ["sil", "m", "aa", "iy", "s", "sil"]
    index = make_index({"a": track, "b": track})
    for avoid, want in (("a", "b"), ("b", "a")):
        cost = np.where(index.utterance == index.utterance_names.index(avoid), 1.0, 0.0)
        sel = select_mouths(index.with_row_cost(cost), track)
        assert np.all(index.utterance[sel.rows] == index.utterance_names.index(want))
    assert index.with_row_cost(np.zeros(len(index))).row_cost is None  # nothing to add
    assert index.with_row_cost(None) is index
    with pytest.raises(InputError, match="row cost"):
        index.with_row_cost(np.full(len(index), -1.0))
    with pytest.raises(InputError, match="row cost"):
        index.with_row_cost(np.zeros(3))
    with pytest.raises(InputError, match="wlc"):
        Weights(wlc=-1.0)
