"""The prompt corpus, its coverage of English, and the session plan (thesis sec. 3.1, 4.1)."""

from __future__ import annotations

import json

import pytest

from talkinghead.analysis.recordings import discover
from talkinghead.cli import main
from talkinghead.errors import InputError
from talkinghead.speech.phones import PHONE_VISEME, SAPI_PHONES
from talkinghead.studio.corpus import SENTENCES, coverage
from talkinghead.studio.coverage import (
    english,
    inventory_of,
    measure,
    phrases,
    sentence_phones,
    viseme_pairs,
)
from talkinghead.studio.plan import (
    CONVERSATION,
    DEFAULT_SENTENCES,
    choose_sentences,
    make_plan,
    plan_sentences,
    read_plan,
    take_seconds,
    write_plan,
)

V = PHONE_VISEME


def test_corpus_is_large_distinct_and_pronounceable():
    assert len(SENTENCES) >= 150
    assert len(set(SENTENCES)) == len(SENTENCES)
    for s in SENTENCES:
        phones = sentence_phones(s)
        assert phones[0] == phones[-1] == "sil" and len(phones) > 4, s


def test_phrases_break_at_punctuation_and_pairs_skip_silence_to_silence():
    assert phrases("Now, I know. Hmm!") == [["now"], ["i", "know"], ["hmm"]]
    assert viseme_pairs(["sil", "sil", "b", "oy", "sil"]) == [(1, 22), (22, 11), (11, 1)]
    assert sentence_phones("How odd.") == ["sil", "h", "aw", "aa", "d", "sil"]


def test_inventory_rates_within_and_across_words():
    inv = inventory_of([(("B", "OY1"), 1.0), (("AW1", "T"), 1.0)], min_rate=0.2)
    r = inv.pair_rates
    assert r[(V["b"], V["oy"])] == pytest.approx(0.5)  # inside "boy", one word in two
    assert r[(V["oy"], V["aw"])] == pytest.approx(0.25)  # "boy out": word-final oy × word-initial aw
    assert r[(V["t"], V["b"])] == pytest.approx(0.25)
    assert r[(V["sil"], V["b"])] == pytest.approx(0.5) and r[(V["t"], V["sil"])] == pytest.approx(0.5)
    assert (V["sil"], V["sil"]) not in r
    assert (V["b"], V["oy"]) in inv.pairs and (V["oy"], V["b"]) in inv.pairs
    assert inv.phones == {"sil", "b", "oy", "aw", "t"}


def test_english_inventory_is_weighted_by_word_frequency():
    eng = english()
    # SAPI's ax/ix/hh have no CMU counterpart through the phone mapping; everything else occurs.
    assert set(SAPI_PHONES) - eng.phones == {"ax", "ix", "hh"}
    # "now I", "boy out": vowel-vowel transitions exist only across words, and they occur.
    assert (V["aw"], V["ay"]) in eng.pairs and (V["oy"], V["aw"]) in eng.pairs
    # A word-final h exists only in rare names of the dictionary (e.g. "saleh"): not English text.
    assert (V["h"], V["sil"]) not in eng.pairs
    assert 0 < eng.pair_rates[(V["h"], V["sil"])] < eng.min_rate
    assert 400 < len(eng.pairs) < 22 * 22


def test_the_whole_corpus_covers_every_english_phone_and_viseme_pair():
    d = coverage().to_dict()
    assert d["missing_phones"] == [] and d["phones_covered"] == d["phones_in_english"] == 40
    assert d["missing_viseme_pairs"] == []
    assert d["viseme_pairs_covered"] == d["viseme_pairs_in_english"] == len(english().pairs)


def test_coverage_reports_what_is_missing():
    cov = measure(["The boy ran."])
    d = cov.to_dict()
    assert d["sentences"] == 1 and 0 < d["viseme_pairs_covered"] < 20
    assert "zh" in cov.missing_phones
    assert (V["oy"], V["r"]) not in cov.missing_pairs  # "boy ran" is there
    assert (V["sh"], V["sil"]) in cov.missing_pairs  # "… much." is English, not in this sentence
    assert set(cov.missing_pairs) | set(cov.pair_counts) == set(english().pairs) | set(cov.pair_counts)


def test_greedy_choice_beats_the_corpus_order_and_grows_with_n():
    order = choose_sentences(60)
    assert len(set(order)) == 60
    greedy = measure([SENTENCES[i] for i in order]).to_dict()["viseme_pairs_covered"]
    first = measure(SENTENCES[:60]).to_dict()["viseme_pairs_covered"]
    assert greedy > first
    assert choose_sentences(10) == order[:10]  # greedy: a prefix of a longer choice
    small = measure([SENTENCES[i] for i in order[:10]]).to_dict()["viseme_pairs_covered"]
    assert small < greedy
    with pytest.raises(InputError, match="between 1 and"):
        choose_sentences(0)
    with pytest.raises(InputError, match="between 1 and"):
        choose_sentences(len(SENTENCES) + 1)


def test_plan_follows_the_protocol():
    takes = make_plan(4)
    speech = [t for t in takes if t.kind == "speech"]
    conv = [t for t in takes if t.kind == "conversation"]
    assert len(speech) == 12 and len(plan_sentences(takes)) == 4
    assert [t.expression for t in speech] == ["neutral"] * 4 + ["smile"] * 4 + ["smile_after"] * 4
    for text in plan_sentences(takes):
        assert sorted(t.expression for t in speech if t.text == text) == ["neutral", "smile", "smile_after"]
    motions = {t.id.split("-")[1] for t in conv}
    assert motions == {"speaking", "listening", "idle", "nod", "shake"}
    assert len(conv) == sum(p.count for p in CONVERSATION)
    assert all(t.text is None and t.expression == "neutral" for t in conv)
    assert len({t.video for t in takes}) == len(takes)
    smile_after = next(t for t in speech if t.expression == "smile_after")
    assert smile_after.seconds > take_seconds(smile_after.text, "neutral")
    assert [t.kind for t in make_plan(2, conversation=False)] == ["speech"] * 6
    assert DEFAULT_SENTENCES == 150


def test_plan_round_trip_and_build_reads_it(tmp_path):
    takes = make_plan(3)
    path = write_plan(takes, tmp_path / "plan.jsonl")
    assert read_plan(path) == takes
    recs = discover([path])
    assert [r.id for r in recs] == [t.id for t in takes]
    assert [(r.expression, r.kind, r.text) for r in recs] == [(t.expression, t.kind, t.text) for t in takes]
    assert recs[0].video == (tmp_path / takes[0].video).resolve()
    with pytest.raises(InputError, match=r"\.jsonl"):
        write_plan(takes, tmp_path / "plan.txt")


GOOD = {
    "id": "a",
    "video": "a.mp4",
    "audio": None,
    "text": "Hello there.",
    "expression": "neutral",
    "kind": "speech",
    "instruction": "Read it.",
    "seconds": 3.0,
}


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"mood": "happy"}, "unknown fields ['mood']"),
        ({"expression": "angry"}, "expression 'angry'"),
        ({"kind": "song"}, "kind 'song'"),
        ({"video": "sub/a.mp4"}, "file name ending .mp4"),
        ({"video": "a.webm"}, "file name ending .mp4"),
        ({"text": None}, "speech take needs its sentence"),
        ({"seconds": 0}, "'seconds'"),
        ({"seconds": "3"}, "'seconds'"),
        ({"audio": "a.wav"}, "'audio' must be null"),
        ({"instruction": None}, "missing ['instruction']"),
    ],
)
def test_read_plan_refuses_bad_lines(tmp_path, change, message):
    p = tmp_path / "plan.jsonl"
    p.write_text(json.dumps(GOOD) + "\n" + json.dumps({**GOOD, "id": "b", "video": "b.mp4", **change}) + "\n")
    with pytest.raises(InputError) as err:
        read_plan(p)
    assert message in str(err.value) and "plan.jsonl:2" in str(err.value)


def test_read_plan_refuses_duplicates_bad_json_and_empty_files(tmp_path):
    p = tmp_path / "plan.jsonl"
    p.write_text(json.dumps(GOOD) + "\n" + json.dumps({**GOOD, "video": "c.mp4"}) + "\n")
    with pytest.raises(InputError, match="appears twice"):
        read_plan(p)
    p.write_text("{not json\n")
    with pytest.raises(InputError, match="not valid JSON"):
        read_plan(p)
    p.write_text("\n")
    with pytest.raises(InputError, match="no takes"):
        read_plan(p)
    with pytest.raises(InputError, match="studio plan"):
        read_plan(tmp_path / "missing.jsonl")


def test_build_still_refuses_unknown_fields_in_a_plan(tmp_path):
    p = tmp_path / "plan.jsonl"
    p.write_text(json.dumps({**GOOD, "mood": "happy"}) + "\n")
    with pytest.raises(InputError, match=r"unknown fields \['mood'\]"):
        discover([p])


def test_cli_plan_and_coverage(tmp_path, capsys):
    out = tmp_path / "plan.jsonl"
    assert main(["studio", "plan", "-n", "5", "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "takes (5 sentences" in err and "viseme pairs" in err
    takes = read_plan(out)
    assert len(plan_sentences(takes)) == 5
    assert main(["studio", "coverage", "--plan", str(out), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["sentences"] == 5
    assert d["viseme_pairs_covered"] == measure(plan_sentences(takes)).to_dict()["viseme_pairs_covered"]
    assert main(["studio", "coverage"]) == 0
    text = capsys.readouterr().out
    assert f"sentences: {len(SENTENCES)}" in text and "viseme pairs:" in text and "missing" not in text
    assert main(["studio", "coverage", "--plan", str(out)]) == 0
    assert "missing viseme pairs" in capsys.readouterr().out  # five sentences cannot cover English


def test_cli_refuses_bad_plans_with_exit_2(tmp_path, capsys):
    bad = tmp_path / "plan.jsonl"
    bad.write_text(json.dumps({**GOOD, "mood": "happy"}) + "\n")
    assert main(["studio", "coverage", "--plan", str(bad)]) == 2
    assert "unknown fields ['mood']" in capsys.readouterr().err
    assert main(["studio", "record", str(bad), "-o", str(tmp_path / "s"), "--no-browser"]) == 2
    assert "unknown fields" in capsys.readouterr().err
    assert not (tmp_path / "s").exists()
    with pytest.raises(SystemExit) as refused:  # a bad number is refused by argparse (app.numbers)
        main(["studio", "plan", "-n", "0", "-o", str(tmp_path / "p.jsonl")])
    assert refused.value.code == 2
    assert "1 to 217 sentences" in capsys.readouterr().err
    assert not (tmp_path / "p.jsonl").exists()
