"""Pareto optimisation of the unit-selection weights (sec. 2.3.2, Eq. 2.12–2.17, Fig. 2.16–2.17).

Fast tests run on a synthetic speaker index (no video): the FIDM of a hand-made selection, the
non-dominated front, the choice on it, resuming, the weights file and the refusals. The end-to-end
CLI run on a tiny real GRID database is marked slow.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from talkinghead.cli import main
from talkinghead.database.meta import Source
from talkinghead.errors import InputError
from talkinghead.evaluate.trajectories import Trajectories
from talkinghead.models.weights import Weights
from talkinghead.optimize.objectives import Evaluation, TrainingData, evaluate_weights, fidm
from talkinghead.optimize.pareto import choose, improves, non_dominated, run_nsga2
from talkinghead.optimize.space import PARAMETERS, search_space
from talkinghead.optimize.training import LeftOut, load_left_out
from talkinghead.optimize.weightsfile import apply_to_speaker, read_weights, write_weights
from talkinghead.speech.phones import PHONE_INDEX, SAPI_PHONES
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.mouth import Selection

# phones of the synthetic speaker and the inner lip height each opens the mouth to (pixels)
HEIGHT = {"sil": 1.0, "m": 0.0, "aa": 18.0, "iy": 8.0, "s": 4.0, "uw": 10.0, "f": 3.0, "ae": 15.0}


def _track(rng: np.random.Generator, frames: int) -> list[str]:
    out: list[str] = []
    while len(out) < frames:
        out += [str(rng.choice(list(HEIGHT)))] * int(rng.integers(2, 7))
    return out[:frames]


def _heights(track: list[str], rng: np.random.Generator, noise: float) -> np.ndarray:
    h = np.array([HEIGHT[p] for p in track], dtype=np.float64)
    h = np.convolve(np.r_[h[0], h, h[-1]], [0.25, 0.5, 0.25], mode="valid")  # co-articulation
    return np.maximum(h + rng.normal(0, noise, len(h)), 0.0)


def synthetic_data(seed: int = 0, utterances: int = 12, sentences: int = 3) -> TrainingData:
    """A database of fake utterances whose lip heights follow their phones, and left-out sentences."""
    rng = np.random.default_rng(seed)
    phones, utt, frame, inner = [], [], [], []
    for u in range(utterances):
        track = _track(rng, 50)
        phones += track
        utt += [f"u{u:02d}"] * len(track)
        frame += list(range(len(track)))
        inner.append(_heights(track, rng, 0.8))
    inner_h = np.concatenate(inner)
    outer_h = inner_h * 1.3 + 6.0
    pca = np.column_stack([inner_h / 5.0, rng.normal(0, 0.5, (len(inner_h), 3))]).astype(np.float32)
    x = np.random.default_rng(99).uniform(0.1, 1.0, len(SAPI_PHONES))
    for p, h in HEIGHT.items():
        x[PHONE_INDEX[p]] = h / 18.0
    matrix = np.abs(x[:, None] - x[None, :])
    feats = np.column_stack([pca, inner_h / 20.0, outer_h / 20.0])
    index = SelectionIndex.from_arrays(phones, utt, frame, feats, np.ones(feats.shape[1]), matrix, 25.0)
    left_out = []
    for s in range(sentences):
        track = _track(rng, 40)
        h = _heights(track, rng, 0.5)
        real = Trajectories(h, h * 1.3 + 6.0, np.column_stack([h / 5.0, rng.normal(0, 0.5, (40, 3))]))
        left_out.append(LeftOut(f"s{s}", 25.0, tuple(track), real))
    return TrainingData(index, inner_h, outer_h, pca, tuple(left_out), mouth_width=60.0)


@pytest.fixture(scope="module")
def data() -> TrainingData:
    return synthetic_data()


def _selection(rows: list[int], starts: list[int], target: list[float]) -> Selection:
    """A selection of ``rows`` whose segments start at the output frames ``starts``."""
    n = len(rows)
    skip = np.zeros(n - 1)
    skip[[s - 1 for s in starts if s > 0]] = 1.8
    cuts = np.flatnonzero(skip > 0) + 1
    segments = np.column_stack([np.r_[0, cuts], np.r_[cuts, n]])
    zeros = np.zeros(n - 1)
    return Selection(np.array(rows), np.array(target), zeros, skip, zeros, 0.0, 0.0, 0.0, 0.0,
                     segments, Weights())  # fmt: skip


def test_fidm_of_the_thesis_example_and_hand_computed_joints():
    # Fig. 2.7: segments of 6, 3, 2, 11 and 3 frames → SL_avg = 25 / 5 = 5 (Eq. 2.13)
    lengths = [6, 3, 2, 11, 3]
    starts = list(np.cumsum([0, *lengths[:-1]]))
    rows, r = [], 0
    for length in lengths:
        rows += list(range(r, r + length))
        r += length + 10  # a jump between segments
    pca = np.zeros((r, 2), np.float32)
    pca[:, 0] = np.arange(r)  # the PCA distance of rows a, b is |a − b|
    target = list(np.linspace(0.0, 0.5, len(rows)))
    f = fidm([_selection(rows, starts, target)], pca)
    assert f.sl_avg == 5.0 and f.segments == 5 and f.joints == 4
    assert f.tc_avg == pytest.approx(np.mean(target))  # Eq. 2.12
    assert f.vc_avg == pytest.approx(11.0)  # Eq. 2.14–2.15: every joint jumps 11 rows
    # pooled over two sentences: N, L and the joints add up
    g = fidm([_selection(rows, starts, target), _selection([0, 1, 2, 3], [0], [1, 1, 1, 1])], pca)
    assert g.sl_avg == pytest.approx(29 / 6) and g.joints == 4 and g.vc_avg == pytest.approx(11.0)


def test_non_dominated_against_brute_force():
    rng = np.random.default_rng(3)
    F = np.round(rng.uniform(0, 1, (80, 3)), 1)  # rounding makes ties and duplicates
    F[5] = F[4]
    keep = non_dominated(F)

    def dominates(a, b):
        return bool(np.all(a <= b) and np.any(a < b))

    for i in range(len(F)):
        dominated = any(dominates(F[j], F[i]) for j in range(len(F)))
        duplicate_of_earlier = any((F[j] == F[i]).all() for j in range(i))
        assert keep[i] == (not dominated and not duplicate_of_earlier)
    assert not non_dominated(np.array([[np.nan, 0, 0], [1, 1, 1]]))[0]


def test_search_space_round_trip_and_refusals():
    space = search_space(list(PARAMETERS), Weights())
    w = Weights(wtc=2.0, wcc=0.5, wccf=0.3, wccg=0.004, beta1=-0.5, beta3=0.9, context=3, candidates=60)
    back = space.decode(space.encode(w, 25.0))
    for name in PARAMETERS:
        assert getattr(back, name) == pytest.approx(getattr(w, name))
    assert space.decode(space.upper + 5).wccg == PARAMETERS["wccg"].high  # clipped into the bounds
    assert isinstance(space.decode(space.lower).context, int)
    for bad in ([], ["wtc", "wtc"], ["nonsense"]):
        with pytest.raises(InputError):
            search_space(bad, Weights())


def _check_front_and_choice(result) -> None:
    F = result.F
    front = set(result.front)
    for i in range(len(F)):
        dominated = bool(np.any(np.all(F[i] >= F, axis=1) & np.any(F[i] > F, axis=1)))
        if i in front:
            assert not dominated
        else:  # off the front: dominated, or a duplicate of a front point
            assert dominated or any((F[j] == F[i]).all() for j in front)
    sims = [result.evaluations[i].similarity for i in result.front]
    assert result.chosen in front
    assert result.evaluations[result.chosen].similarity == max(sims)
    vc = [result.evaluations[i].vc_avg for i in result.front]
    assert vc == sorted(vc)  # ordered along VC_avg as Fig. 2.17


def test_run_front_is_non_dominated_and_the_choice_is_most_similar(data):
    space = search_space(["wtc", "wcc", "wccf", "wccg", "context"], Weights())
    result = run_nsga2(data, space, population=8, generations=3, seed=5)
    assert len(result.evaluations) == 24 and result.generations == 3
    assert len(result.front) >= 2
    _check_front_and_choice(result)
    # the first individual is the base weights, scored like a direct evaluation
    direct = evaluate_weights(data, space.decode(result.X[0]))
    assert result.evaluations[0].minimised.tolist() == direct.minimised.tolist()
    assert result.evaluations[0].r_h == direct.r_h
    # the sentences' own real trajectories correlate with what a good selection picks
    assert result.evaluations[result.chosen].r_h > 0.5


def test_choose_prefers_similarity_then_r_h_without_losing_closures():
    def ev(r_pca, r_h, tc=0.1, closure=1.0):
        return Evaluation(tc, 5.0, 1.0, r_pca, r_h, closure, 1.0, 0.0)

    evs = [
        ev(0.9, 0.7),
        ev(0.7, 0.9, tc=0.2),
        ev(0.7, 0.9, tc=0.1),
        ev(0.95, math.nan),
        ev(0.9, 0.9, closure=0.5),
    ]
    assert choose(evs, [0, 1, 2, 3]) == 2  # equal means: the higher r_h, then the lower TC
    assert choose(evs, [0, 3]) == 0  # an undefined correlation ranks last
    assert choose(evs, [0, 4]) == 4  # without a bound the better correlations win …
    assert choose(evs, [0, 4], closure_floor=0.9) == 0  # … but not by losing closures
    assert choose(evs, [4], closure_floor=0.9) == 4  # nothing keeps them: the best point still
    assert evs[0].similarity == pytest.approx((0.9 + 0.7) / 2)
    assert ev(0.9, 0.7, closure=math.nan).similarity == pytest.approx(0.8)


def test_a_front_point_replaces_the_current_weights_only_when_more_similar():
    def ev(r_pca, r_h, closure):
        return Evaluation(0.1, 5.0, 1.0, r_pca, r_h, closure, 1.0, 0.0)

    base = ev(0.85, 0.86, 0.90)
    assert improves(ev(0.86, 0.87, 0.90), base)
    assert not improves(ev(0.86, 0.88, 0.85), base)  # r_h up, closures traded away: no
    assert not improves(ev(0.84, 0.86, 0.99), base)  # closures up, less similar: no
    assert not improves(base, base)  # a tie keeps the current weights
    assert not improves(ev(math.nan, 0.99, 1.0), base)
    assert improves(ev(0.86, 0.87, math.nan), ev(0.85, 0.86, math.nan))  # no closure in the sentences


def test_a_gain_within_the_noise_of_the_sentences_is_not_clear():
    from talkinghead.optimize.pareto import paired_gain

    rng = np.random.default_rng(3)
    base = rng.uniform(0.6, 0.95, 100)
    noisy = base + rng.normal(0.0, 0.05, 100)  # no real gain: the mean difference is noise
    assert not paired_gain(noisy, base).clear
    better = base + 0.02 + rng.normal(0.0, 0.05, 100)  # 0.02 a sentence, SE 0.005
    g = paired_gain(better, base)
    assert g.clear and g.sentences == 100 and g.mean == pytest.approx(0.02, abs=0.012)
    # undefined sentences are left out; one sentence is never clear
    assert paired_gain(np.array([np.nan, 0.9, 0.8]), np.array([0.5, 0.5, 0.5])).sentences == 2
    assert not paired_gain(np.array([0.99]), np.array([0.1])).clear


def test_resume_reproduces_an_uninterrupted_run(data, tmp_path):
    space = search_space(["wtc", "wcc", "wccf", "wccg", "beta1"], Weights())
    kw = {"population": 6, "generations": 3, "seed": 2}
    whole = run_nsga2(data, space, work=tmp_path / "a", **kw)

    def stop_after_first(report):
        if report.generation == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_nsga2(data, space, work=tmp_path / "b", progress=stop_after_first, **kw)
    assert (tmp_path / "b" / "state.pkl").is_file()
    with pytest.raises(InputError, match="another run"):
        run_nsga2(data, space, work=tmp_path / "b", resume=True, **{**kw, "population": 8})
    resumed = run_nsga2(data, space, work=tmp_path / "b", resume=True, **kw)
    assert np.array_equal(whole.X, resumed.X)
    assert np.array_equal(whole.F, resumed.F)
    assert whole.front == resumed.front and whole.chosen == resumed.chosen
    assert list(resumed.born) == [1] * 6 + [2] * 6 + [3] * 6


def test_parallel_workers_give_the_same_run(data):
    space = search_space(["wtc", "wcc", "wccf", "wccg"], Weights())
    serial = run_nsga2(data, space, population=6, generations=2, seed=4, workers=1)
    parallel = run_nsga2(data, space, population=6, generations=2, seed=4, workers=2)
    assert np.array_equal(serial.X, parallel.X) and np.array_equal(serial.F, parallel.F)


def test_bad_run_settings_are_refused(data):
    space = search_space(["wtc"], Weights())
    for kw in ({"population": 2}, {"generations": 0}, {"workers": 0}):
        with pytest.raises(InputError):
            run_nsga2(data, space, **kw)


# -- weights file -----------------------------------------------------------------------------------


def test_weights_file_round_trip_and_hand_edited_errors(tmp_path):
    w = Weights(wtc=2.5, wccg=0.004, candidates=55)
    path = tmp_path / "weights.json"
    write_weights(path, w, {"chosen": {"r_h": 0.9}})
    assert read_weights(path) == w
    doc = json.loads(path.read_text())
    assert doc["format"] == "talkinghead-weights" and doc["chosen"] == {"r_h": 0.9}
    edits = [
        (lambda d: d["unit_selection"].update(wccg=-1.0), "wccg"),
        (lambda d: d["unit_selection"].update(beta3=0.0), "beta3"),
        (lambda d: d["unit_selection"].update(candidates=2.5), "candidates"),
        (lambda d: d["unit_selection"].update(speed=1), "unknown"),
        (lambda d: d["unit_selection"]["visual"].update(teeth="a lot"), "teeth"),
        (lambda d: d.pop("unit_selection"), "unit_selection"),
        (lambda d: d.update(format="other"), "not a talkinghead weights file"),
    ]
    for edit, needle in edits:
        d = json.loads(path.read_text())
        edit(d)
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps(d))
        with pytest.raises(InputError, match=needle) as exc:
            read_weights(bad)
        assert str(bad) in str(exc.value)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InputError, match="not readable JSON"):
        read_weights(tmp_path / "broken.json")
    with pytest.raises(InputError, match="no such weights file"):
        read_weights(tmp_path / "missing.json")


def test_apply_writes_speaker_json_atomically_and_keeps_the_rest(tmp_path):
    spk = tmp_path / "spk"
    spk.mkdir()
    meta = {"format_version": 1, "fps": 25.0, "mouth_size": [128, 96], "frames": 0, "sources": [],
            "models": {}, "mouths": {}, "weights": {"visual": {"teeth": 0.25}}, "note": [1, 2]}  # fmt: skip
    (spk / "speaker.json").write_text(json.dumps(meta))
    (spk / "speaker.json").chmod(0o644)
    w = Weights(wtc=3.0, wcc=0.7, wccf=0.2, wccg=0.001, context=4)
    apply_to_speaker(spk, w)
    new = json.loads((spk / "speaker.json").read_text())
    assert new["note"] == [1, 2] and new["weights"]["visual"] == {"teeth": 0.25}
    got = Weights.from_stored(new["weights"])
    assert (got.wtc, got.wcc, got.wccf, got.wccg, got.context) == (3.0, 0.7, 0.2, 0.001, 4)
    assert got.visual.teeth == 0.25  # the build's visual weights stay
    assert (spk / "speaker.json").stat().st_mode & 0o777 == 0o644
    assert sorted(p.name for p in spk.iterdir()) == ["speaker.json"]  # no temporary file left


# -- refusals of the training set --------------------------------------------------------------------


def test_training_set_refusals(tmp_path):
    inside = tmp_path / "db_clip.mpg"
    inside.write_bytes(b"")
    source = Source("db_clip", str(inside), "neutral", "speech", (0, 10), 0.4)
    fake = SimpleNamespace(path=tmp_path / "spk", meta=SimpleNamespace(sources=(source,)))
    with pytest.raises(InputError, match="no training recordings"):
        load_left_out(fake, [])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="no videos found"):
        load_left_out(fake, [empty])
    with pytest.raises(InputError, match="part of the speaker database"):
        load_left_out(fake, [inside])


def test_cli_refuses_before_any_work(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    out = tmp_path / "w.json"
    code = main(["optimize", "--speaker", str(tmp_path / "nospk"), "--train", str(empty), "-o", str(out)])
    assert code == 2 and "no videos found" in capsys.readouterr().err
    code = main(["optimize", "--speaker", str(tmp_path / "nospk"), "--train", str(tmp_path / "gone"),
                 "-o", str(out)])  # fmt: skip
    assert code == 2 and "no such folder" in capsys.readouterr().err
    code = main(
        ["optimize", "--speaker", str(tmp_path / "nospk"), "--database-sentences", "0", "-o", str(out)]
    )
    assert code == 2 and "the training set is empty" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    write_weights(bad, Weights())
    d = json.loads(bad.read_text())
    d["unit_selection"]["wcc"] = 5e9
    bad.write_text(json.dumps(d))
    code = main(["evaluate", "--speaker", str(tmp_path / "nospk"), str(empty), "--weights", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and "wcc" in err and str(bad) in err
    assert not out.exists() and not (tmp_path / "w.json.work").exists()


# -- end to end on a tiny real database ---------------------------------------------------------------


@pytest.mark.slow
def test_cli_optimize_apply_and_evaluate_with_the_weights(tmp_path):
    from conftest import build_tiny_speaker, data_path

    spk = build_tiny_speaker(tmp_path, ["bbaf2n", "bbaf5a", "bbal8p", "bbas3a"])
    train = [str(data_path("grid_s1", "dev", f"{n}.mpg")) for n in ("bbaz4n", "bbiz2p")]
    test = [str(data_path("grid_s1", "dev", "bgbb2p.mpg"))]
    out, plots = tmp_path / "weights.json", tmp_path / "plots"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True,
                              timeout=600)  # fmt: skip

    proc = run("optimize", "--speaker", str(spk), "--train", *train, "--test", *test, "-o", str(out),
               "--plots", str(plots), "--population", "6", "--generations", "2", "--workers", "2", "--apply")  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(out.read_text())
    chosen = read_weights(out)
    assert doc["run"]["evaluations"] == 12 and doc["test"]["recordings"] == ["bgbb2p"]
    front_sims = [row["similarity"] for row in doc["front"]]
    assert doc["front_best"]["similarity"] == max(front_sims)
    gain = doc["similarity_gain"]
    if doc["kept_current_weights"]:  # no front point beat the weights before, or not beyond the noise
        assert doc["chosen"] == doc["before"]
        assert doc["before"]["similarity"] >= max(front_sims) or not gain["mean"] > 2 * gain["standard_error"]
    else:
        assert (
            doc["chosen"] == doc["front_best"] and doc["chosen"]["similarity"] > doc["before"]["similarity"]
        )
    assert all((plots / n).stat().st_size > 5000 for n in ("pareto_vc_sl.png", "pareto_vc_tc.png",
                                                           "front_similarity.png"))  # fmt: skip
    assert not (tmp_path / "weights.json.work").exists()
    meta = json.loads((spk / "speaker.json").read_text())
    assert Weights.from_stored(meta["weights"]) == chosen
    # optimize scores the selections as selected: evaluate gives its figure without the shape correction
    proc = run(
        "evaluate", "--speaker", str(spk), *test, "--weights", str(out), "--json", "--no-shape-correction"
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["summary"]["unit_selection"]["r_h"] == pytest.approx(
        doc["test"]["chosen"]["r_h"]
    )
    # a hand-edited weights file with a weight out of range: say and evaluate refuse it
    d = json.loads(out.read_text())
    d["unit_selection"]["wccg"] = -0.5
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    for args in (("say", "hello", "--speaker", str(spk), "-o", str(tmp_path / "x.mp4")),
                 ("evaluate", "--speaker", str(spk), *test)):  # fmt: skip
        proc = run(*args, "--weights", str(bad))
        assert proc.returncode == 2 and "wccg" in proc.stderr and str(bad) in proc.stderr
    assert not (tmp_path / "x.mp4").exists()
    # a recording of the database is refused: it would leak
    db_clip = str(data_path("grid_s1", "train", "bbaf2n.mpg"))
    proc = run("optimize", "--speaker", str(spk), "--train", db_clip, "-o", str(out))
    assert proc.returncode == 2 and "part of the speaker database" in proc.stderr


def test_optimize_a_speaker_without_left_out_recordings(tmp_path):
    # Footage recorded once, nothing left out: the held-out database sentences are the training set.
    from conftest import build_tiny_speaker

    spk = build_tiny_speaker(tmp_path, ["bbaf2n", "bbaf5a", "bbal8p"])
    out = tmp_path / "weights.json"
    code = main(
        ["optimize", "--speaker", str(spk), "-o", str(out), "--population", "4", "--generations", "1"]
    )
    assert code == 0
    doc = json.loads(out.read_text())
    assert doc["training"]["recordings"] == []
    assert sorted(doc["training"]["database_sentences"]) == ["bbaf2n", "bbaf5a", "bbal8p"]
    assert doc["run"]["evaluations"] == 4 and math.isfinite(doc["chosen"]["r_h"])
    read_weights(out)


def test_target_cost_objective_uses_the_reference_context(data):
    from talkinghead.optimize.objectives import select_all

    base = Weights()
    sels = select_all(data, base)
    for k, s in enumerate(sels):  # with the index's own weights it is the selection's TC (Eq. 2.1)
        assert np.allclose(data.reference_target_costs(k, s.rows), s.target_cost)
    short = Weights(context=0)  # a context of the frame alone: its own TC ignores the neighbours
    sels = select_all(data, short)
    own = np.mean(np.concatenate([s.target_cost for s in sels]))
    assert own == 0.0  # the frame's own phone always matches its viseme's best candidates
    assert evaluate_weights(data, short).tc_avg > evaluate_weights(data, base).tc_avg > own


def test_held_out_database_sentence_never_selects_its_own_utterance(data):
    import dataclasses

    from talkinghead.optimize.objectives import select_all

    index = data.index
    code = index.utterance_names.index("u03")
    rows = np.flatnonzero(index.utterance == code)
    phones = tuple(SAPI_PHONES[p] for p in index.phone[rows])
    real = Trajectories(data.inner_height[rows], data.outer_height[rows], data.pca[rows])
    kept = LeftOut("db:u03", 25.0, phones, real)  # not held out: it finds itself
    held = LeftOut("db:u03", 25.0, phones, real, exclude="u03")
    both = dataclasses.replace(data, sentences=(kept, held))
    own, out = select_all(both, Weights())
    assert np.mean(index.utterance[own.rows] == code) > 0.9
    assert not np.any(index.utterance[out.rows] == code)
    assert evaluate_weights(dataclasses.replace(data, sentences=(held,)), Weights()).r_h < 1.0
