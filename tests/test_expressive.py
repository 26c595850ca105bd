"""Expressive unit selection (thesis sec. 3.3): the stages of a tagged track, the switch between
expressions, and the refusal of an expression the database lacks."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from talkinghead.cli import main
from talkinghead.errors import InputError
from talkinghead.evaluate.expressed import expression_right, recording_tags
from talkinghead.speech.timing import Segment, Timing
from talkinghead.studio.default import DefaultSession, open_default_speaker
from talkinghead.studio.synthetic import load_truth
from talkinghead.synthesis.expressive import expression_stages, switch_steps
from talkinghead.synthesis.mouth import select_mouths
from talkinghead.synthesis.smiles import choose_pattern, smile_patterns
from test_unit_selection import make_index

N, S = "neutral", "smile"
WORDS = [(0, 4), (5, 10), (10, 16), (16, 21), (21, 25)]


def test_a_change_may_move_one_word_either_side() -> None:
    st = expression_stages([N] * 10 + [S] * 15, 25, WORDS, window=1)
    assert st.names == (N, S) and st.boundaries == (10,)
    assert st.windows == ((5, 16),)  # from the word before the tag to the end of the first smiling one
    assert st.lo.tolist() == [0] * 16 + [1] * 9
    assert st.hi.tolist() == [0] * 5 + [1] * 20


def test_without_a_window_the_switch_is_at_the_tag() -> None:
    st = expression_stages([N] * 10 + [S] * 15, 25, WORDS, window=0)
    assert (st.lo == st.tagged).all() and (st.hi == st.tagged).all()


def test_two_expressions_other_than_neutral_pass_through_neutral() -> None:
    st = expression_stages([S] * 10 + ["surprise"] * 15, 25, WORDS, window=0)
    assert st.names == (S, N, "surprise")
    assert st.hi[9] == 2 and st.lo[9] == 0  # the frame before the change may show the neutral stage
    assert st.lo[10] == 2


def test_switch_steps_go_forward_one_stage_at_a_time() -> None:
    prev = np.array([0, 1, 2])
    nxt = np.array([0, 1, 2])
    vis = np.array([1, 1, 1])
    ability = {(N, S): np.full((22, 22), 0.25)}
    steps = switch_steps(prev, nxt, vis, vis, (N, S, N), ability, 2.0)
    assert steps[0, 0] == 0 and steps[1, 1] == 0 and steps[2, 2] == 0
    assert steps[0, 1] == pytest.approx(2.0 * 0.75)  # wsw · (1 − p), Eq. 3.1–3.2
    assert steps[1, 2] == pytest.approx(2.0)  # no ability known for smile → neutral: the full weight
    assert np.isinf(steps[1, 0]) and np.isinf(steps[0, 2])  # never back, never past a stage


def _index():
    track = ["sil", "m", "aa", "p", "iy", "t", "s", "ow", "m", "sil"]
    utts = {f"{e}{k}": track for e in ("n", "s", "u") for k in range(3)}
    labels = [lab for e, lab in (("n", N), ("s", S), ("u", "surprise")) for _ in range(3) for _ in track]
    return make_index(utts, expression=labels), track


def _shown(index, sel) -> list[str]:
    return [index.expression_names[c] for c in index.expression[sel.rows]]


def test_the_four_cases_of_section_3_3() -> None:
    index, track = _index()
    assert set(_shown(index, select_mouths(index, track, expression=[N] * 10))) == {N}  # case 1
    assert set(_shown(index, select_mouths(index, track, expression=[S] * 10))) == {S}  # case 2
    words = [(1, 3), (3, 6), (6, 9)]
    for labels in ([N] * 5 + [S] * 5, [S] * 5 + [N] * 5):  # case 3, both directions
        stages = expression_stages(labels, 10, words, window=1)
        sel = select_mouths(index, track, expression=stages)
        assert len(sel.switches) == 1
        (a, c), s = stages.windows[0], int(sel.switches[0])
        assert a <= s <= c
        shown = _shown(index, sel)
        assert shown[:a] == labels[:a] and shown[c:] == labels[c:]
        assert sel.expressions == tuple(shown)
        assert sel.switching[s - 1] > 0 and (np.delete(sel.switching, s - 1) == 0).all()


def test_a_recording_that_changes_expression_gives_a_recorded_switch() -> None:
    """Where a recording changes expression while speaking, the next stage takes its next frame as a
    candidate (a successor across the change): the switch is then the recorded one, with no junction
    at all. Without successors the only smiling candidates are another recording's, and the switch
    joins two recordings."""
    track = ["sil", "m", "aa", "p", "iy", "t", "s", "ow", "m", "sil"] * 2
    index = make_index({"s0": track, "w": track}, expression=[S] * 20 + [N] * 10 + [S] * 10)
    stages = expression_stages([N] * 10 + [S] * 10, 20, [(1, 5), (6, 9), (11, 15), (16, 19)], window=1)
    w = index.weights
    shown = select_mouths(index, track, replace(w, candidates=1), expression=stages)
    s = int(shown.switches[0])
    assert set(index.utterance[shown.rows].tolist()) == {index.utterance[20]}  # all of "w", in order
    assert s == 10 and shown.skip[s - 1] == 0 and shown.concatenation[s - 1] == 0
    joined = select_mouths(index, track, replace(w, candidates=1, successors=0), expression=stages)
    t = int(joined.switches[0])
    assert index.utterance[joined.rows[t - 1]] != index.utterance[joined.rows[t]] and joined.skip[t - 1] > 0


def test_the_default_speakers_switch_takes_change_expression_where_the_actor_did():
    """The built-in speaker's switch takes (a manifest's ``changes``) are stored with the expression the
    actor showed in every frame, changing while it speaks."""
    speaker = open_default_speaker(progress=False)
    f = speaker.frames
    takes = [src for src in speaker.meta.sources if src.utterance.endswith("_switch")]
    assert len(takes) == DefaultSession().switch
    for src in takes:
        rows = np.arange(*src.rows)
        truth = load_truth(src.source).expression[f.frame[rows]]
        stored = f.expression[rows].astype(str)
        assert (stored == truth).all() and (stored[1:] != stored[:-1]).sum() >= 2, src.utterance
        assert set(f.phone[rows][np.flatnonzero(stored[1:] != stored[:-1])].tolist()) - {"sil"}


def test_smile_to_surprise_shows_neutral_between() -> None:
    index, track = _index()
    sel = select_mouths(index, track, expression=expression_stages([S] * 5 + ["surprise"] * 5, 10))
    shown = _shown(index, sel)
    assert shown[0] == S and shown[-1] == "surprise" and N in shown
    assert shown.index(N) < shown.index("surprise")
    assert len(sel.switches) == 2


def test_an_expression_the_database_lacks_is_refused_naming_those_it_has() -> None:
    index, track = _index()
    with pytest.raises(InputError, match=r'"anger".*it has: neutral, smile, surprise'):
        select_mouths(index, track, expression=["anger"] * 10)
    only_smiles = make_index({"s": track}, expression=[S] * 10)
    assert set(_shown(only_smiles, select_mouths(only_smiles, track, expression=[N] * 10))) == {S}


def test_say_switches_the_default_speakers_mouths_where_the_tag_says(tmp_path, capsys):
    """``say`` end to end on the built-in speaker (neutral and smiling takes): the timeline names every
    frame's expression and the switch, inside its window; an expression it lacks is refused (exit 2)."""
    out, tl = tmp_path / "s.mp4", tmp_path / "s.json"
    text = 'We met at noon. <prosody expression="smile">It was lovely to see you.</prosody> Goodbye now.'
    assert main(["say", text, "-o", str(out), "--timeline", str(tl), "--head-motion", "repeated"]) == 0
    report = json.loads(tl.read_text())
    switches = report["expression_switches"]
    assert [(s["from"], s["to"]) for s in switches] == [(N, S), (S, N)]
    shown = [f["expression"] for f in report["frames"]]
    for s in switches:
        (a, c), (landed,) = s["window"], s["switched"]
        assert a <= landed["frame"] <= c
        assert shown[landed["frame"] - 1] == s["from"] and shown[landed["frame"]] == s["to"]
    assert shown.count(S) > 20 and shown[0] == N and shown[-1] == N
    assert {f["tagged_expression"] for f in report["frames"]} == {N, S}

    capsys.readouterr()
    bad = tmp_path / "bad.mp4"
    assert main(["say", 'Hi <prosody expression="surprise">there</prosody>.', "-o", str(bad)]) == 2
    err = capsys.readouterr().err
    assert '"surprise"' in err and "neutral, smile" in err and not bad.exists()


def test_smile_patterns_are_the_smiles_after_speaking_sized_by_their_width():
    speaker = open_default_speaker(progress=False)
    patterns = smile_patterns(speaker)
    f = speaker.frames
    assert patterns and all(str(f.utterance[p.rows[0]]).endswith("smile_after") for p in patterns)
    assert all((np.diff(f.frame[p.rows]) >= 1).all() and (f.phone[p.rows] == "sil").all() for p in patterns)
    by_size = {s: [p.gain for p in patterns if p.size == s] for s in ("small", "medium", "large")}
    assert max(by_size["small"]) <= min(by_size["medium"]) and max(by_size["medium"]) <= min(by_size["large"])
    typical = np.median(f.mouth_width[(f.expression == "neutral") & f.valid])  # the speaker's, not the take's
    for p in patterns:
        assert np.isclose(p.gain, np.mean(f.mouth_width[p.rows[len(p.rows) // 2 :]]) / typical)
    with pytest.raises(InputError, match="smile_after"):
        choose_pattern([], "small")


def test_say_shows_a_smile_pattern_after_the_speech(tmp_path, capsys, grid4_speaker):
    out, tl = tmp_path / "p.mp4", tmp_path / "p.json"
    assert main(["say", 'Thank you. <smilepattern size="large"/>', "-o", str(out), "--timeline", str(tl)]) == 0
    frames = json.loads(tl.read_text())["frames"]
    tail = frames[-20:]
    assert {fr["expression"] for fr in tail} == {S} and {fr["tagged_expression"] for fr in tail} == {S}
    assert len({fr["utterance"] for fr in tail}) == 1 and tail[0]["utterance"].endswith("smile_after")
    assert np.all(np.diff([fr["source_frame"] for fr in tail]) == 1)  # the recorded smile, in order
    for fr in frames[-10:]:  # and its own head: cheeks, eyes and pose as recorded with that smile
        assert (fr["background"]["utterance"], fr["background"]["background_frame"]) == (fr["utterance"], fr["source_frame"])
    assert len(frames) / 25 >= 1.2  # the tag's pause

    capsys.readouterr()
    bad = tmp_path / "bad.mp4"
    assert main(["say", 'Hi. <smilepattern size="small"/>', "--speaker", str(grid4_speaker), "-o", str(bad)]) == 2
    assert "smile_after" in capsys.readouterr().err and not bad.exists()


def test_a_left_out_take_is_tagged_as_it_was_spoken():
    """``evaluate``'s tags of a recording (evaluate.expressed): a smiling take smiles throughout; a
    smile-after take speaks neutral, then shows a smile pattern in the silence after its last word."""
    speaker = open_default_speaker(progress=False)
    patterns = smile_patterns(speaker)
    timing = Timing(3.0, (Segment("hello", 0.2, 1.4),), (Segment("sil", 0.0, 0.2), Segment("hh", 0.2, 1.4),
                                                          Segment("sil", 1.4, 3.0)))  # fmt: skip
    smiling = recording_tags("smile", timing, 75, 25.0, patterns)
    assert smiling.stages.names == (S,) and (smiling.pinned < 0).all() and set(smiling.truth) == {S}
    after = recording_tags("smile_after", timing, 75, 25.0, patterns)
    assert after.stages.labels[:35] == (N,) * 35 and set(after.stages.labels[35:]) == {S}
    assert (after.pinned[:35] < 0).all() and (after.pinned[35:] >= 0).all()
    assert list(after.truth[:35]) == [N] * 35 and set(after.truth[35:]) == {S}
    assert expression_right([N] * 35 + [S] * 40, after.truth) == 1.0
    changing = recording_tags(N, timing, 75, 25.0, patterns, changes=((1.0, S), (2.0, N)))
    assert list(changing.truth) == [N] * 25 + [S] * 25 + [N] * 25 == list(changing.stages.labels)
    later = recording_tags(N, timing, 75, 25.0, patterns, changes=((1.0, S),), first_frame=25)  # a part from 1 s on
    assert set(later.truth) == {S}
