"""Selection of head-motion patterns (synthesis.headmotion, thesis sec. 4.2.1, Eq. 4.14)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.synthesis import headmotion
from talkinghead.synthesis.headmotion import (
    Pattern,
    fixed_windows,
    load_patterns,
    pattern_kinds,
    select_patterns,
)
from talkinghead.vision.motion import motion

FPS = 25.0


def _pattern(tag: str, ry: np.ndarray, utterance: str = "u", start: int = 0) -> Pattern:
    pose = np.zeros((len(ry), 6))
    pose[:, 1] = ry
    v, a = motion(pose, FPS)
    return Pattern(tag, utterance, start, pose, v, a)


def test_the_path_joins_windows_where_the_poses_meet():
    start = _pattern("start", np.zeros(10))
    end = _pattern("end", np.zeros(10))
    # two speaking patterns: one ends turned 10° (a bad join into the still nod), one comes back to 0°
    away = _pattern("speaking", np.r_[np.linspace(0, 10, 30)], "away")
    back = _pattern("speaking", np.r_[np.linspace(0, 10, 15), np.linspace(10, 0, 15)], "back")
    nod = _pattern("nod", np.zeros(40), "nod")
    windows = select_patterns([start, end, away, back, nod], [(None, 30), ("nod", 20)])
    assert [w.frames for w in windows] == [30, 20]
    assert windows[0].utterance == "back" and windows[1].utterance == "nod"


def test_a_smiling_span_moves_on_a_face_recorded_smiling():
    """Windows come from recordings of the expression the mouths show over their span (cheeks and eyes
    follow the mouth), though a neutral recording's motion would join better; any where none has it."""
    still = replace(_pattern("speaking", np.zeros(40), "calm"), expression="neutral")
    moving = replace(_pattern("speaking", np.r_[np.linspace(0, 6, 20), np.linspace(6, 0, 20)], "smiling"),
                     expression="smile")  # fmt: skip
    patterns, span = [still, moving], [(None, 30)]
    assert [w.utterance for w in select_patterns(patterns, span)] == ["calm"]  # the calmer join, by Eq. 4.14
    assert [w.utterance for w in select_patterns(patterns, span, expressions=["smile"])] == ["smiling"]
    assert [w.utterance for w in select_patterns(patterns, span, expressions=["neutral"])] == ["calm"]
    assert [w.utterance for w in select_patterns([still], span, expressions=["smile"])] == ["calm"]


def test_a_span_longer_than_every_pattern_takes_several_windows():
    patterns = [_pattern("listening", np.sin(np.arange(40) / 6.0), f"l{k}") for k in range(2)]
    windows = select_patterns(patterns, [("medium", 100)])
    assert sum(w.frames for w in windows) == 100 and len(windows) == 3
    assert all(w.frames <= 40 for w in windows)


def test_a_kind_with_few_patterns_is_shown_with_the_next_of_its_list():
    """``medium`` prefers listening patterns; with one only (a single stretch would loop), the idle ones
    join it; with three or more, listening alone."""
    one = [_pattern("listening", np.sin(np.arange(40) / 6.0), "l0")]
    idle = [_pattern("idle", np.sin(np.arange(40) / (7.0 + k)), f"i{k}") for k in range(2)]
    assert pattern_kinds("medium", one + idle) == ("listening", "idle")
    windows = select_patterns(one + idle, [("medium", 30)] * 3)
    assert {w.utterance for w in windows} == {"l0", "i0", "i1"}  # no window twice
    many = [_pattern("listening", np.sin(np.arange(40) / (6.0 + k)), f"l{k}") for k in range(3)]
    assert pattern_kinds("medium", many + idle) == ("listening",)
    assert pattern_kinds("idle", one + idle) == ("idle", "listening") and pattern_kinds("nod", idle) == ()


def test_a_fixed_span_shows_the_recorded_frames_asked_for_where_a_pattern_holds_them():
    calm = _pattern("speaking", np.zeros(60), "calm")
    other = _pattern("idle", np.r_[np.linspace(0, 8, 30), np.linspace(8, 0, 30)], "smiling", start=10)
    spans = [(None, 20), (None, 25)]
    assert [w.utterance for w in select_patterns([calm, other], spans)] == ["calm", "calm"]
    windows = select_patterns([calm, other], spans, fixed=[None, ("smiling", 30)])
    assert (windows[1].utterance, windows[1].first, windows[1].frames) == ("smiling", 30, 25)  # any tag, one piece
    assert fixed_windows([calm, other], "smiling", 30, 25) == [(1, 20)]
    assert fixed_windows([calm, other], "smiling", 50, 25) == []  # past its pattern: chosen as usual
    unheld = select_patterns([calm, other], spans, fixed=[None, ("smiling", 50)])
    assert [w.utterance for w in unheld] == ["calm", "calm"]
    long = select_patterns([calm, other], [(None, 20), (None, 100)], fixed=[None, ("smiling", 50)])
    assert sum(w.frames for w in long) == 120 and len(long) > 2  # not held: cut into pieces as usual


def test_a_pattern_is_not_replayed_while_another_can_follow():
    loops = [_pattern("speaking", np.zeros(30), f"s{k}") for k in range(2)]  # both return to 0°: replay is free
    windows = select_patterns(loops, [(None, 30)] * 4)
    assert [w.utterance for w in windows] in (["s0", "s1", "s0", "s1"], ["s1", "s0", "s1", "s0"])
    alone = select_patterns(loops[:1], [(None, 30)] * 2)  # one pattern only: it plays again
    assert [w.utterance for w in alone] == ["s0", "s0"]


def test_a_tag_without_patterns_names_the_ones_there_are():
    patterns = [_pattern("speaking", np.zeros(30))]
    with pytest.raises(InputError, match="no nod patterns; it has speaking"):
        select_patterns(patterns, [("nod", 10)])
    with pytest.raises(InputError, match="give one of"):
        select_patterns(patterns, [("wave", 10)])
    assert select_patterns(patterns, []) == []


def test_patterns_of_a_built_database_can_be_selected(grid4_speaker):
    speaker = open_speaker(grid4_speaker)
    patterns = load_patterns(speaker)
    assert patterns and {p.tag for p in patterns} >= {"speaking"}
    windows = select_patterns(patterns, [(None, 30), ("strong", 45)])
    assert [w.frames for w in windows] == [30, 45]
    names = set(speaker.utterances)
    for w in windows:
        p = patterns[w.pattern]
        assert w.utterance in names and p.start <= w.first and w.first + w.frames <= p.start + len(p)


def test_a_database_keeps_how_far_the_eyes_are_open_in_every_background_frame(grid4_speaker, tmp_path, capsys):
    """A build stores each background frame's eye openness; a database built before it reads as not known,
    and ``info`` says to rebuild it."""
    import shutil

    import pyarrow.parquet as pq

    from talkinghead.database.layout import BACKGROUND_EYES, BACKGROUND_POSES

    speaker = open_speaker(grid4_speaker)
    eyes, rows = speaker.background_eyes(), speaker.background_rows()
    assert set(eyes) == set(rows)
    for u, (poses, ok, _) in rows.items():
        assert len(eyes[u]) == len(poses) and np.isfinite(eyes[u][ok]).all()
    assert 0.15 < np.median(np.concatenate(list(eyes.values()))) < 0.5  # open eyes: lids a quarter of the eye apart
    older = tmp_path / "older"
    shutil.copytree(grid4_speaker, older)
    table = pq.read_table(older / BACKGROUND_POSES)
    pq.write_table(table.drop_columns([BACKGROUND_EYES]), older / BACKGROUND_POSES)
    before = open_speaker(older).background_eyes()
    assert set(before) == set(rows) and all(np.isnan(e).all() for e in before.values())
    from talkinghead.cli import main
    from talkinghead.database.info import info

    assert info(speaker)["eyes_stored"] and not info(open_speaker(older))["eyes_stored"]
    capsys.readouterr()
    assert main(["info", str(older)]) == 0
    assert "rebuild so that joins begin and end on open eyes" in capsys.readouterr().out
    assert main(["info", str(grid4_speaker)]) == 0 and "open eyes" not in capsys.readouterr().out


def test_a_join_into_a_fast_movement_is_avoided(monkeypatch):
    """A window that starts inside a fast turn joins by Eq. 4.14 alone better than one that starts
    still but further away; no morph of a join's length can reach the turn's speed without a jolt, so
    the selection takes the still one (W_JERK)."""
    still = _pattern("speaking", np.zeros(40), "still")
    turning = _pattern("nod", 3.0 + 2.4 * np.arange(30), "turning")  # 60 deg/s from its first frame
    resting = _pattern("nod", np.full(30, 6.0), "resting")
    spans = [(None, 30), ("nod", 20)]
    assert [w.utterance for w in select_patterns([still, turning, resting], spans)] == ["still", "resting"]
    monkeypatch.setattr(headmotion, "W_JERK", 0.0)
    assert [w.utterance for w in select_patterns([still, turning, resting], spans)] == ["still", "turning"]


def test_a_window_ending_in_a_blink_is_judged_by_the_join_with_open_eyes():
    """A join begins on open eyes where it can (synthesis.eyes): a window that ends still but with
    its eyes shut joins from the frames before its blink, here a fast turn, so the selection takes
    a window that ends with open eyes, though its pose is a little further off."""
    ry = np.r_[np.zeros(20), np.linspace(0.0, 6.0, 7), np.full(3, 6.0)]  # a turn at 25 deg/s, then still
    blinking = _pattern("speaking", ry, "blinking")
    open_eyed = _pattern("speaking", np.full(30, 6.5), "open")
    nod = _pattern("nod", np.full(30, 6.0), "nod")
    spans = [(None, 30), ("nod", 20)]
    eyes = {"blinking": np.r_[np.ones(27), np.full(3, 0.1)], "open": np.ones(30), "nod": np.ones(30)}
    patterns = [blinking, open_eyed, nod]
    assert [w.utterance for w in select_patterns(patterns, spans)] == ["blinking", "nod"]
    assert [w.utterance for w in select_patterns(patterns, spans, eyes=eyes)] == ["open", "nod"]


def test_no_window_shows_the_frames_a_held_span_shows():
    """A smile pattern's own head is shown once: the speech before it moves in other frames, though the
    held take's frames run on into its first one (a replay the rule against loops would not see, with
    another window between)."""
    held_take = _pattern("speaking", np.r_[np.zeros(30), np.linspace(0.0, 6.0, 10), np.full(40, 6.0)], "smile_after")
    other = _pattern("speaking", np.full(60, 6.0), "other")
    spans = [(None, 30), (None, 4), (None, 25)]
    windows = select_patterns([held_take, other], spans, fixed=[None, None, ("smile_after", 40)])
    assert (windows[2].utterance, windows[2].first) == ("smile_after", 40)
    for w in windows[:2]:
        assert w.utterance != "smile_after" or w.first + w.frames <= 40 or w.first >= 65
