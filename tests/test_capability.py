"""What a speaker database can do: held-out figures of its own sentences, its gaps, what to record
next (``build``'s closing report, kept for ``info``)."""

from __future__ import annotations

import json
import shutil

from talkinghead.app.capability import REPORT, capability, phone_runs, write_report
from talkinghead.app.library import speaker_info
from talkinghead.database.info import read_report
from talkinghead.database.store import open_speaker
from talkinghead.studio.corpus import SENTENCES
from talkinghead.studio.coverage import sentence_phones, viseme_pairs
from talkinghead.studio.plan import choose_sentences


def test_sentences_to_record_next_fill_what_is_already_recorded():
    first = choose_sentences(3)
    have = sentence_phones(SENTENCES[first[0]])
    pairs = {p: 5 for p in viseme_pairs(have)}
    after = choose_sentences(3, have_phones=set(have), have_pairs=pairs)
    assert first[0] not in after[:1]  # what is recorded adds nothing: another sentence comes first
    assert len(after) == 3


def test_a_small_database_reports_its_held_out_figures_and_gaps(grid4_speaker, tmp_path):
    speaker = open_speaker(grid4_speaker)
    runs = phone_runs(speaker)
    assert len(runs) == len(speaker.utterances) and all(r[0] == "sil" for r in runs)
    cap = capability(speaker, suggest=4)
    held = cap["held_out"]
    assert held is not None and held["sentences"] == 4
    assert 0.0 <= held["closure_match_rate"] <= 1.0 and -1.0 <= held["r_h"] <= 1.0
    # the figures are those of the mouths as rendered (reshaped, measured again); as selected beside them
    selected = held["as_selected"]
    assert set(selected) == {"closure_match_rate", "r_tp", "f_tp", "r_h", "r_pca"}
    assert selected != {k: held[k] for k in selected}  # the reshaping changed what these mouths measure
    assert cap["viseme_pairs_covered"] < cap["viseme_pairs_in_english"]  # four GRID sentences cover little
    assert len(cap["viseme_pairs_missing"]) == cap["viseme_pairs_in_english"] - cap["viseme_pairs_covered"]
    assert len(cap["record_next"]) == 4 and all(s in SENTENCES for s in cap["record_next"])
    assert cap["visemes_missing"]  # e.g. no aa in four GRID sentences
    # kept beside a copy of the database, read back by info; a damaged report is ignored, not fatal
    copy = tmp_path / "spk"
    shutil.copytree(grid4_speaker, copy)
    assert read_report(copy) is None
    written = write_report(copy)
    assert json.loads((copy / REPORT).read_text()) == written == speaker_info(copy)["capability"]
    (copy / REPORT).write_text("{not json")
    assert speaker_info(copy)["capability"] is None
