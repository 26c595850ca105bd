"""Flexible head motion: tags to spans, windows laid out and joined, scenes, and say on a real database
(synthesis.labels, headmotion, backdrop, scenes, headtrack; thesis sec. 4.2)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from talkinghead.analysis.patterns import gestures
from talkinghead.speech.timing import Segment, Timing
from talkinghead.synthesis.backdrop import join_alpha, plan_backdrop
from talkinghead.synthesis.headmotion import Pattern, Window, motion_spans
from talkinghead.synthesis.labels import frame_motions
from talkinghead.vision.motion import motion
from talkinghead.vision.scenes import scene_labels

FPS = 25.0


def _pattern(tag: str, ry_deg: np.ndarray, utterance: str) -> Pattern:
    pose = np.zeros((len(ry_deg), 6))
    pose[:, 1] = ry_deg
    v, a = motion(pose, FPS)
    return Pattern(tag, utterance, 0, pose, v, a)


def _rows(patterns: list[Pattern]) -> dict:
    """Raw background rows matching the patterns (ry in radians, tz = 1)."""
    out = {}
    for p in patterns:
        raw = np.zeros((len(p), 6))
        raw[:, 1] = np.radians(p.pose[:, 1])
        raw[:, 5] = 1.0
        out[p.utterance] = (raw, np.ones(len(p), bool), 0)
    return out


def test_spans_are_runs_of_one_tag_cut_again_at_breaks():
    assert motion_spans([None, None, "nod", "nod", None], [1]) == [(None, 1), (None, 1), ("nod", 2), (None, 1)]
    assert motion_spans([]) == []


def test_a_head_motion_break_moves_its_pause_as_idle_and_cuts_there():
    words = (Segment("are", 0.0, 0.4), Segment("you", 0.4, 0.8), Segment("ok", 1.2, 1.6))
    timing = Timing(duration=1.6, words=words)
    labels, cuts = frame_motions(timing, ["nod", "nod", None], [2], 40, FPS, "idle")
    assert cuts == [20, 30]
    assert set(labels[20:30]) == {"idle"} and labels[5] == "nod" and labels[35] is None
    spans = motion_spans(labels, cuts)
    assert [t for t, _ in spans] == ["nod", "idle", None] and sum(n for _, n in spans) == 40


def test_windows_are_joined_by_morphs_no_longer_than_the_next_window_allows():
    a = _pattern("speaking", np.linspace(0.0, 10.0, 40), "a")  # turns to 10°
    b = _pattern("speaking", np.zeros(40), "b")  # looks ahead
    patterns = [a, b]
    windows = [Window(0, "a", 0, 40), Window(1, "b", 0, 30), Window(0, "a", 0, 1)]
    bd = plan_backdrop(patterns, windows, _rows(patterns), FPS, "linear")
    assert bd.frame_count == 71 and bd.starts == (0, 40, 70)
    join = bd.joins[1]
    assert bd.joins[0] is None and bd.joins[2] is None  # the first window, and a window of one frame: a cut
    assert join is not None and 1 <= join.frames <= 12 and 0 <= join.lead <= 6 and join.at == 40 - join.lead
    assert np.all(np.diff(join.alpha) > 0) and join.alpha[0] > 0 and join.alpha[-1] < 1
    # the morphed frames' poses lie between the frame of a shown last (10° less its lead) and frame N of b (0°)
    n = join.frames - join.lead
    ry = np.degrees(bd.poses[join.at : 40 + n, 1])
    start = np.degrees(bd.poses[join.at - 1, 1])
    assert np.all(np.diff(ry) < 0) and ry.max() < start and ry.min() > 0.0
    assert bd.describe(join.at - 1)["background_frame"] == 39 - join.lead
    assert bd.describe(join.at)["transition"] == ["a", 39 - join.lead, "b", n]
    assert bd.describe(40 + n)["background_frame"] == n


def test_a_window_a_few_frames_on_in_the_same_recording_plays_on_from_the_one_before():
    """No morph between two frames of one recording a few frames apart: the recording goes on."""
    turn = _pattern("speaking", np.linspace(0.0, 12.0, 80), "m")
    patterns = [turn]
    rows = _rows(patterns)
    bd = plan_backdrop(patterns, [Window(0, "m", 0, 30), Window(0, "m", 33, 30)], rows, FPS, "hermite")
    assert bd.joins == (None, None) and bd.windows[1].first == 30
    assert np.allclose(np.diff(bd.poses[:, 1]), np.diff(rows["m"][0][:60, 1]))  # as recorded: no stop
    far = plan_backdrop(patterns, [Window(0, "m", 0, 30), Window(0, "m", 45, 30)], rows, FPS, "hermite")
    assert far.joins[1] is not None and far.windows[1].first == 45  # too far on: joined by a morph
    back = plan_backdrop(patterns, [Window(0, "m", 0, 30), Window(0, "m", 20, 30)], rows, FPS, "hermite")
    assert back.joins[1] is not None and back.windows[1].first == 20  # it would show frames again: a morph


def test_selection_prefers_a_window_the_head_can_be_morphed_into_along_its_motion():
    """Eq. 4.14 plus the speed a join loses across its line: of two windows as near in pose and speed,
    the one the head moves toward is joined, not the one beside its path."""
    from talkinghead.synthesis.headmotion import select_patterns

    coming = np.zeros((30, 6))
    coming[:, 1] = np.linspace(0.0, 6.0, 30)  # turning at 5°/s
    v, a = motion(coming, FPS)
    first = Pattern("speaking", "first", 0, coming, v, a)
    ahead, beside = np.zeros((30, 6)), np.zeros((30, 6))
    ahead[:, 1] = 7.0  # further along the turn
    beside[:, 1], beside[:, 0] = 6.0, 1.0  # as far from the last pose, off to the side
    nexts = [Pattern("listening", u, 0, p, *motion(p, FPS)) for u, p in (("beside", beside), ("ahead", ahead))]
    windows = select_patterns([first, *nexts], [(None, 30), ("medium", 30)])
    assert [w.utterance for w in windows] == ["first", "ahead"]


def test_a_join_begins_and_ends_on_frames_with_open_eyes():
    """A morph into a blink would close the eyes slowly over the join: its two frames have open eyes
    where the windows offer them, and any frames where none has (or where nothing is known)."""
    from talkinghead.synthesis.eyes import eyes_against_typical

    a = _pattern("speaking", np.linspace(0.0, 10.0, 40), "a")
    b = _pattern("speaking", np.zeros(40), "b")
    patterns, rows = [a, b], _rows([a, b])
    windows = [Window(0, "a", 0, 40), Window(1, "b", 0, 30)]
    free = plan_backdrop(patterns, windows, rows, FPS, "hermite").joins[1]
    assert free is not None
    eyes = {"a": np.full(40, 0.3), "b": np.full(40, 0.3)}
    eyes["a"][39 - free.lead] = eyes["b"][free.frames - free.lead] = 0.05  # a blink on both of its frames
    eyes["a"][:30], eyes["b"][20:] = 0.31, 0.29  # the typical frame's
    rel = eyes_against_typical(eyes)
    assert np.isclose(np.median(np.concatenate(list(rel.values()))), 1.0)
    join = plan_backdrop(patterns, windows, rows, FPS, "hermite", eyes=rel).joins[1]
    assert join is not None and (join.lead, join.frames) != (free.lead, free.frames)
    assert join.before.eyes >= 0.7 and join.after.eyes >= 0.7
    shut = {u: np.full(40, 0.1) for u in rel}  # no frame has open eyes: the join is as without them
    closed = plan_backdrop(patterns, windows, rows, FPS, "hermite", eyes=shut).joins[1]
    assert closed is not None and (closed.lead, closed.frames) == (free.lead, free.frames)
    unknown = eyes_against_typical({u: np.full(40, np.nan) for u in rel})
    assert all(np.isnan(e).all() for e in unknown.values())


def _largest_speed_change(poses_deg: np.ndarray, first: int, last: int) -> float:
    """The largest ``|Δv|`` (deg/s per frame) of the rotations over output frames ``first … last``."""
    v = np.diff(poses_deg[:, :3], axis=0) * FPS
    return float(np.linalg.norm(np.diff(v, axis=0), axis=1)[first - 1 : last].max())


def test_a_join_begins_early_where_the_head_moved_along_the_line_to_the_next(monkeypatch):
    from talkinghead.synthesis import backdrop

    turn = np.zeros((40, 6))
    turn[:34, 1] = np.linspace(0.0, 11.0, 34)  # turns toward 12°, ...
    turn[34:, 1] = 11.0
    turn[34:, 0] = [1.0, 2.0, 2.5, 2.0, 1.0, 0.3]  # ... then nods across the way to the next window
    v, a = motion(turn, FPS)
    moving = Pattern("speaking", "m", 0, turn, v, a)
    still = _pattern("speaking", np.full(30, 12.0), "s")
    patterns = [moving, still]
    rows = _rows(patterns)
    rows["m"][0][:, 0] = np.radians(turn[:, 0])
    windows = [Window(0, "m", 0, 40), Window(1, "s", 0, 30)]
    early = plan_backdrop(patterns, windows, rows, FPS, "hermite")
    monkeypatch.setattr(backdrop, "LEAD_MOST", 0)
    at_start = plan_backdrop(patterns, windows, rows, FPS, "hermite")
    j, k = early.joins[1], at_start.joins[1]
    assert j is not None and k is not None and k.lead == 0 and j.lead > 0
    assert j.at == 40 - j.lead and j.before.row == 39 - j.lead and early.frame_count == at_start.frame_count == 70
    peaks = [_largest_speed_change(np.degrees(b.poses), x.at, x.at + x.frames) for b, x in ((early, j), (at_start, k))]
    # joined at the window's end, the nod's speed across the line to the next window stops at once
    assert peaks[0] < 0.25 * peaks[1]


def test_hermite_alpha_keeps_the_speed_the_head_had():
    moving = _pattern("speaking", np.linspace(0.0, 12.0, 25), "m")  # 12.5°/s
    still = _pattern("speaking", np.full(25, 24.0), "s")
    patterns = [moving, still]
    rows = _rows(patterns)
    bd = plan_backdrop(patterns, [Window(0, "m", 0, 25), Window(1, "s", 0, 25)], rows, FPS, "hermite")
    j = bd.joins[1]
    assert j is not None
    lin = join_alpha(j.before, j.after, j.frames, FPS, "linear")
    first_step_deg = j.alpha[0] * (j.after.pose[1] - j.before.pose[1])
    # Hermite: the first step continues the 0.5° per frame the pattern moved; linear jumps to 12°/(N+1)
    assert abs(first_step_deg - 0.5) < abs(lin[0] * 12.0 - 0.5)
    assert j.alpha[-1] > lin[-1]  # and it arrives slowly at the still pattern


def test_nods_inside_a_longer_movement_are_patterns_of_their_own():
    t = np.arange(100) / FPS
    poses = np.zeros((100, 6))
    poses[:, 1] = 10 * t / t[-1]  # a slow turn of 10° over 4 s
    nod = (t > 1.5) & (t < 2.5)
    poses[nod, 0] = 5 * np.sin(2 * np.pi * 2 * (t[nod] - 1.5))
    found = gestures(poses, FPS)
    assert [g[2] for g in found] == ["nod"]
    a, b, _ = found[0]
    assert a <= 40 and b >= 60
    poses[:, 0] = 0
    assert gestures(poses, FPS) == []


def test_recordings_of_one_file_or_alike_are_one_scene():
    base = np.full((24, 32, 3), 100.0, np.float32)
    other = base + 40  # another session: other light and clothes
    thumbs = np.stack([base, base + 2, other, other + 1, other + 60])
    labels = scene_labels(["a.mp4", "b.mp4", "c.mp4", "d.mp4", "c.mp4"], thumbs)
    assert labels.tolist() == [0, 0, 1, 1, 1]


@pytest.fixture(scope="module")
def default_speaker():
    from talkinghead.studio.default import open_default_speaker

    return open_default_speaker()


def test_say_moves_the_default_speaker_as_tagged_and_names_every_frame(default_speaker, tmp_path):
    from talkinghead.synthesis.pipeline import Synthesizer

    synth = Synthesizer(default_speaker)
    assert synth.track is not None and {"speaking", "nod"} <= synth.track.tags
    text = 'Well. <prosody motion="nod">I think so, yes indeed.</prosody> And the rest is spoken plainly here.'
    plans = list(synth.stream_text(text))
    tags = [t for p in plans for t in p.backdrop.tags]
    assert "nod" in tags and "speaking" in tags
    joins: list = []
    frames = [f for p in plans for f in synth.frames(p, joins=joins)]
    assert len(frames) == sum(p.frame_count for p in plans)
    assert joins and all(np.isfinite(q.lce) and q.psnr > 20 for q in joins)
    # idle frames continue from the last frame shown, and the next utterance from them
    rest = list(synth.resting_frames(30))
    assert len(rest) == 30
    nxt = next(synth.stream_text("And now I speak again."))
    first_join = nxt.backdrop.joins[0]
    assert first_join is None or first_join.before.key == synth.track._shown[0]


def _join_peaks(track, spans) -> tuple[list[float], list]:
    """Per join of ``track``'s plans of ``spans``, the largest planned ``|Δv|`` over its frames (rotation
    in deg/s per frame, motion units as the patterns), and the backdrops."""
    from talkinghead.synthesis.headmotion import camera_distance
    from talkinghead.vision.motion import pose_units

    backdrops = [track.plan(s) for s in spans]
    units = pose_units(np.vstack([b.poses for b in backdrops]), camera_distance(track.rows))
    dv = np.full(len(units), np.nan)
    dv[1:-1] = np.linalg.norm(np.diff(units[:, :3], 2, axis=0), axis=1) * FPS
    peaks, offset = [], 0
    for b in backdrops:
        peaks += [float(np.nanmax(dv[offset + j.at - 1 : offset + j.at + j.frames + 1])) for j in b.joins if j]
        offset += b.frame_count
    return peaks, backdrops


def test_the_default_speakers_joins_begin_early_where_that_keeps_its_speed(default_speaker, monkeypatch):
    from talkinghead.synthesis import backdrop
    from talkinghead.synthesis.headtrack import HeadTrack

    spans = [[(None, 31), ("medium", 31), (None, 30), ("medium", 31)], [(None, 200)], [(None, 186), ("medium", 152)]]
    track = HeadTrack(default_speaker)
    peaks, backdrops = _join_peaks(track, spans)
    joins = [j for b in backdrops for j in b.joins if j is not None]
    assert any(j.lead > 0 for j in joins) and all(b.joins[0] is None or b.joins[0].lead == 0 for b in backdrops)
    monkeypatch.setattr(backdrop, "LEAD_MOST", 0)
    at_start, _ = _join_peaks(HeadTrack(default_speaker), spans)
    assert len(peaks) == len(at_start)  # the same windows: the selection does not see the joins
    assert np.mean(peaks) < 0.95 * np.mean(at_start)
    monkeypatch.undo()
    # the pieces show every frame once: a window less the frames its next join begins in place of
    pieces = list(track.pieces(backdrops[1], lambda piece: None))
    assert sum(len(p) for p, _ in pieces) == backdrops[1].frame_count


def test_a_motion_the_database_lacks_is_refused_naming_the_ones_it_has(grid4_speaker, tmp_path):
    from talkinghead.database.store import open_speaker
    from talkinghead.synthesis.headtrack import HeadTrack

    have = HeadTrack(open_speaker(grid4_speaker)).tags
    assert "shake" not in have  # four GRID sentences: the head hardly moves
    out = tmp_path / "x.mp4"
    proc = subprocess.run(
        [sys.executable, "-m", "talkinghead.cli", "say", '<prosody motion="shake">No, no.</prosody>', "-o",
         str(out), "--speaker", str(grid4_speaker)],
        capture_output=True, text=True, check=False, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    assert "shake" in proc.stderr and all(t in proc.stderr for t in have)
    assert not out.exists()


def test_a_database_built_before_scenes_gets_them_from_its_first_frames(grid4_speaker, tmp_path):
    import shutil

    import pyarrow.parquet as pq

    from talkinghead.database.layout import PATTERN_SCENE, PATTERNS
    from talkinghead.database.store import open_speaker
    from talkinghead.synthesis.headtrack import HeadTrack

    old = tmp_path / "old"
    shutil.copytree(grid4_speaker, old)
    table = pq.read_table(old / PATTERNS)
    assert PATTERN_SCENE in table.column_names  # this build stores them
    pq.write_table(table.drop_columns([PATTERN_SCENE]), old / PATTERNS)
    built, again = HeadTrack(open_speaker(grid4_speaker)), HeadTrack(open_speaker(old))
    assert all(p.scene == -1 for p in again.patterns)
    assert again.scenes.tolist() == built.scenes.tolist()  # the same labels, read from the videos now
    from talkinghead.database.info import info

    assert info(open_speaker(old))["head_motion_scenes"] is None
    assert info(open_speaker(grid4_speaker))["head_motion_scenes"] == len(set(built.scenes.tolist()))


def test_a_join_is_morphed_in_growing_pieces_with_the_frames_of_one_morph():
    from talkinghead.synthesis.backdrop import Join, morph_pieces
    from talkinghead.synthesis.render import Background
    from talkinghead.synthesis.transition import morph_frames, optical_flow

    rng = np.random.default_rng(3)
    a_frame = (rng.random((48, 40, 3)) * 255).astype(np.uint8)
    b_frame = np.roll(a_frame, 2, axis=1)

    def bg(frame: np.ndarray, name: str) -> Background:
        return Background(name, frame[None], np.zeros((1, 6)), np.ones(1, bool), 50.0, np.array([20.0, 24.0]))

    a, b = bg(a_frame, "a"), bg(b_frame, "b")
    alpha = np.linspace(0.1, 0.9, 9)
    join = Join(4, 9, None, None, alpha, 1.0)  # type: ignore[arg-type]
    pieces = list(morph_pieces(a, b, join, None))
    assert [len(p) for p, _ in pieces] == [1, 2, 4, 2]
    assert pieces[0][1] is not None and pieces[0][1].at == 4 and all(q is None for _, q in pieces[1:])
    forward, backward = optical_flow(a_frame, b_frame), optical_flow(b_frame, a_frame)
    whole = np.concatenate([p.frames for p, _ in pieces])
    for t, frame in zip(alpha, whole, strict=True):
        assert np.array_equal(frame, morph_frames(a_frame, b_frame, float(t), forward, backward))
    assert all(p.utterance == "a>b" for p, _ in pieces)


def test_a_stopped_head_carries_on_its_pattern_into_the_next_plan(default_speaker, monkeypatch):
    """``stop_at(..., carry)``: the next plan first shows the recorded frames after the one shown
    (decoded already, not read again), joins its own windows only after all of them; within a morph
    it joins at once."""
    from talkinghead.synthesis import backdrop as backdrop_module
    from talkinghead.synthesis.pipeline import Synthesizer
    from talkinghead.synthesis.render import load_background

    synth = Synthesizer(default_speaker)
    track = synth.track
    begun, frames = synth.resting(2)
    next(frames)
    frames.close()
    assert not track._decoded, "a video made in one go keeps what it decoded"
    synth.stop_at(begun, 0)  # a stream from here on
    rest, frames = synth.resting(50)
    shown = [f for _, f in zip(range(30), frames, strict=False)]
    frames.close()

    def recorded(k: int) -> tuple:
        w = rest.windows[int(np.searchsorted(rest.starts, k, side="right")) - 1]
        row = w.first + k - rest.starts[rest.windows.index(w)]
        pattern = track.patterns[w.pattern]
        return w, row, min(pattern.start + len(pattern), w.first + w.frames) - (row + 1)

    # the last recorded (not morphed) frame shown with at least 8 frames of its window (decoded with it) after it
    k = next((k for k in range(len(shown) - 1, 0, -1) if not rest.morphed(k) and recorded(k)[2] >= 8), None)
    if k is None:
        pytest.skip("every resting frame shown lies in a morph or near its window's end")
    w, row, _ = recorded(k)
    synth.stop_at(rest, k, carry=8)
    read: list = []
    monkeypatch.setattr(backdrop_module, "load_background", lambda *a: read.append(a[1:]) or load_background(*a))
    plan = next(synth.stream_text("Hello there, how are you?"))
    carried = plan.backdrop.windows[0]
    assert (carried.pattern, carried.utterance, carried.first, carried.frames) == (w.pattern, w.utterance, row + 1, 8)
    assert plan.backdrop.joins[0] is None
    assert plan.backdrop.joins[1] is None or plan.backdrop.joins[1].at >= 8  # not begun inside it
    first, _ = next(track.pieces(plan.backdrop, lambda piece: None))
    assert (w.utterance, row + 1, 8) not in read, "the carried frames were decoded again"
    assert np.array_equal(first.frames, load_background(default_speaker, w.utterance, row + 1, 8).frames)
    morphed = next((i for i in range(plan.backdrop.frame_count) if plan.backdrop.morphed(i)), None)
    if morphed is not None:
        synth.stop_at(plan.backdrop, morphed, carry=8)
        again = next(synth.stream_text("And again."))
        assert again.backdrop.joins[0] is not None  # from inside a morph: joined at once


def test_a_stream_stopped_inside_a_morph_goes_on_from_the_end_its_picture_is_nearer(default_speaker):
    """A live stream stopped on a morph's first frames shows nearly the frame before it: what comes
    next joins that frame, not the window's own frame at that time (a whole pose step away)."""
    from talkinghead.synthesis.headtrack import HeadTrack

    track = HeadTrack(default_speaker)
    track.plan([("medium", 50)])
    second = track.plan([("medium", 50)])  # joined from the first one's end
    join = next(j for j in second.joins if j is not None and j.frames >= 4)
    assert second.nearer_end(join.at) is join.before and second.nearer_end(join.at + join.frames - 1) is join.after
    assert second.nearer_end(join.at + join.frames) is None  # a recorded frame
    track.continue_from(second, join.at)
    shown_next = track.plan([(None, 40)])
    first = shown_next.joins[0]
    assert first is not None and first.before is join.before


def test_the_part_of_a_run_a_stored_pattern_holds_is_found_from_its_end():
    from talkinghead.synthesis.headmotion import held_from

    a = Pattern("idle", "take", 10, np.zeros((20, 6)), np.zeros((20, 6)), np.zeros((20, 6)))  # rows 10-29
    b = Pattern("end", "take", 20, np.zeros((15, 6)), np.zeros((15, 6)), np.zeros((15, 6)))  # rows 20-34
    assert held_from([a, b], "take", 12, 10) == 0  # rows 12-21: all in a
    assert held_from([a, b], "take", 5, 20) == 5  # rows 5-24: a holds them from row 10 on
    assert held_from([a, b], "take", 8, 25) == 12  # rows 8-32: only b holds their end, from row 20
    assert held_from([a, b], "take", 30, 10) is None  # rows 30-39: none holds the last
    assert held_from([a, b], "other", 12, 10) is None
