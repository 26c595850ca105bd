"""Shape-corrected mouths: the reshaping of lip landmarks, its rules and bounds, the warp's stretch,
and the correction on a real database (rendered by say, measured again by evaluate)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.evaluate.compare import shown_trajectory
from talkinghead.evaluate.reanalysis import remeasured
from talkinghead.export.timeline import TimelineBuilder
from talkinghead.synthesis.morph import linked_rows, warp_maps, warp_points
from talkinghead.synthesis.mouth import select_mouths
from talkinghead.synthesis.pipeline import Synthesizer
from talkinghead.synthesis.shape import (
    INNER_PAIRS,
    ShapeBounds,
    largest_stretch,
    reshaped,
    selection_shape_plan,
    shape_plan,
)
from talkinghead.synthesis.targets import bilabial_holds
from talkinghead.vision.aam.scheme import INNER_LEFT, INNER_RIGHT, LEFT_CORNER, RIGHT_CORNER, lip_layout
from talkinghead.vision.geometry import lip_geometry

WIDTH = 60.0


def lips(gap: float, tilt: float = 0.0) -> np.ndarray:
    """(20, 2) lip landmarks of the AAM scheme: a mouth 60 px wide centred at (64, 48), lips 8 px
    thick, the inner contours ``gap`` apart at the centre (less towards the corners), turned by ``tilt``."""
    p = np.zeros((20, 2))
    xs = np.array([-30, -20, -10, 0, 10, 20, 30, 20, 10, 0, -10, -20], float)
    prof = 1 - (xs / 30) ** 2
    outer_y = np.where(np.arange(12) <= 6, 1, -1) * (gap / 2 + 8) * prof
    p[:12] = np.column_stack([xs, outer_y])
    ix = np.array([-26, -13, 0, 13, 26, 13, 0, -13], float)
    iprof = 1 - (ix / 26) ** 2
    iy = np.where(np.arange(8) <= 4, 1, -1) * gap / 2 * iprof
    iy[[0, 4]] = 0
    p[12:] = np.column_stack([ix, iy])
    c, s = np.cos(tilt), np.sin(tilt)
    return p @ np.array([[c, s], [-s, c]]) + [64.0, 48.0]


def inner(lm: np.ndarray) -> np.ndarray:
    return np.asarray(lip_geometry(lm, lip_layout()).inner_height)


def test_reshaping_closes_the_lips_keeps_the_corners_and_the_lips_thickness():
    for tilt in (0.0, 0.2):
        lm = np.stack([lips(4.0, tilt), lips(6.0, tilt)])
        closed = reshaped(lm, np.zeros(2), 0.3)
        assert np.allclose(inner(closed), 0.0, atol=1e-6)
        for k in (LEFT_CORNER, RIGHT_CORNER, INNER_LEFT, INNER_RIGHT):
            assert np.allclose(closed[:, k], lm[:, k])
        # the upper inner centre moved by 0.3 of the gap, the lower by 0.7, and the outer centres with them
        up, low = INNER_PAIRS[1]
        assert np.allclose(np.linalg.norm(closed[:, up] - lm[:, up], axis=1), [1.2, 1.8], atol=1e-6)
        assert np.allclose(np.linalg.norm(closed[:, low] - lm[:, low], axis=1), [2.8, 4.2], atol=1e-6)
        assert np.allclose(closed[:, 9] - closed[:, up], lm[:, 9] - lm[:, up])  # upper lip as thick as before
        assert np.allclose(closed[:, 3] - closed[:, low], lm[:, 3] - lm[:, low])
        assert np.allclose(reshaped(lm, np.ones(2), 0.3), lm)
        assert np.allclose(inner(reshaped(lm, np.full(2, 1.5), 0.3)), 1.5 * inner(lm), atol=1e-6)


def test_holds_close_nearly_closed_mouths_only():
    lm = np.stack([lips(4.0), lips(9.0), lips(4.0), lips(0.0)])
    holds = np.array([True, True, False, True])
    plan = shape_plan(lm, holds, None, WIDTH)  # close_gap 0.1 × 60 = 6 px
    assert plan.corrected.tolist() == [True, False, False, False]
    assert np.allclose(inner(plan.target), [0.0, 9.0, 4.0, 0.0], atol=1e-6)
    assert np.allclose(plan.inner[0], [4.0, 0.0])
    assert np.allclose(plan.target[1:], lm[1:])


def test_heard_heights_are_followed_within_the_bounds_and_closed_mouths_never_open():
    lm = np.stack([lips(8.0), lips(8.0), lips(8.0), lips(1.0), lips(8.0)])
    heard = np.array([4.0, 30.0, 0.0, 10.0, np.nan])
    b = ShapeBounds(follow=0.5, max_close=0.5, max_open=0.25, open_from=0.025)
    plan = shape_plan(lm, np.zeros(5, bool), heard, WIDTH, b)
    # 8 → halfway to 4 = 6; towards 30 capped at +25 % = 10; towards 0 capped at −50 % = 4;
    # a gap of 1 px (< 1.5 px) is not opened; no heard height: left alone
    assert np.allclose(inner(plan.target), [6.0, 10.0, 4.0, 1.0, 8.0], atol=1e-6)
    assert plan.corrected.tolist() == [True, True, True, False, False]
    holds = np.array([True, False, False, False, False])
    assert inner(shape_plan(np.stack([lips(5.0)] * 5), holds, heard, WIDTH, b).target)[0] == pytest.approx(
        0.0
    )


def test_a_sound_of_touching_lips_closes_a_nearly_shut_speaking_mouth():
    lm = np.stack([lips(2.5), lips(2.5), lips(2.5), lips(5.0), lips(2.5)])
    heard = np.array([1.0, 1.0, 6.0, 1.0, -2.0])  # under 0.04 × 60 = 2.4 px: the lips touch
    speaking = np.array([True, False, True, True, True])
    plan = shape_plan(lm, np.zeros(5, bool), heard, WIDTH, ShapeBounds(), speaking)
    closed = inner(plan.target) < 1e-6
    # closed: a speaking frame heard touching with a gap of at most 0.05 × 60 = 3 px; not in silence,
    # not where the sound says open, not a 5 px gap (only followed)
    assert closed.tolist() == [True, False, False, False, True]
    assert inner(plan.target)[3] == pytest.approx(3.0)  # halfway from 5 px to the heard 1 px
    off = shape_plan(lm, np.zeros(5, bool), heard, WIDTH, ShapeBounds(heard_close=0.0), speaking)
    assert not (inner(off.target) < 1e-6).any()


def test_bad_bounds_and_shapes_are_refused():
    with pytest.raises(InputError, match="follow"):
        ShapeBounds(follow=1.5)
    with pytest.raises(InputError, match="holds"):
        shape_plan(np.stack([lips(3.0)]), np.zeros(2, bool), None, WIDTH)
    with pytest.raises(InputError, match="heard"):
        shape_plan(np.stack([lips(3.0)]), np.zeros(1, bool), np.zeros(3), WIDTH)


def test_the_stretch_is_one_without_a_correction_and_moderate_for_a_closure():
    lm = np.stack([lips(4.0), lips(3.0)])
    plan = shape_plan(lm, np.array([True, False]), None, WIDTH)
    s = largest_stretch(plan, (128, 96))
    assert s[1] == 1.0
    assert 1.0 < s[0] < 3.0, s


def test_warped_points_land_where_the_warp_maps_them():
    src, dst = lips(6.0), reshaped(lips(6.0)[None], np.zeros(1), 0.3)[0]
    pts = np.array(
        [[20.0, 20.0], [64.0, 60.0], [90.0, 44.0], [64.0, 55.0]]
    )  # none in the opening, which vanishes
    moved = warp_points(pts, 96, 128, src, dst)
    map_x, map_y = warp_maps(96, 128, src, dst)
    for (x0, y0), (x, y) in zip(pts, moved, strict=True):
        i, j = round(y), round(x)
        assert abs(map_x[i, j] - x0) < 1.0 and abs(map_y[i, j] - y0) < 1.0
    assert np.allclose(moved[0], pts[0], atol=0.5)  # far from the lips: hardly moved


def test_say_closes_the_held_bilabials_and_evaluate_measures_them_closed(grid4_speaker, monkeypatch):
    # a voice of its own, loaded (and seeded) afresh: the speech a new process gives, whatever the tests
    # before this one had the shared voice say
    import talkinghead.synthesis.pipeline as pipeline
    from talkinghead.speech.engines import PiperEngine

    monkeypatch.setattr(pipeline, "get_engine", lambda name="joe": PiperEngine())
    speaker = open_speaker(grid4_speaker)
    synth = Synthesizer(speaker)
    plan = next(synth.stream_text("Bob and Pam bought a map. Bin blue at b please."))
    shape = plan.shape
    assert shape is not None
    holds = bilabial_holds(list(plan.phones))
    assert np.allclose(shape.inner[shape.corrected & holds, 1], 0.0)
    assert not shape.corrected[~holds].any()  # text: only the holds are corrected
    frames = list(synth.frames(plan))
    plain = list(synth.frames(dataclasses.replace(plan, shape=None)))
    k = int(np.flatnonzero(shape.corrected)[0]) if shape.corrected.any() else -1
    if k < 0:
        pytest.skip("this selection held every bilabial closed already")
    assert not np.array_equal(frames[k], plain[k])
    # measured again on the corrected images, the corrected holds read closed (< 1.5 px)
    f = speaker.frames
    shown = shown_trajectory(plan.selection, f.inner_height, f.outer_height, f.pca, linked_rows(speaker))
    again = remeasured(speaker, plan.selection, shape, shown)
    assert np.all(again.inner_height[shape.corrected] < 1.5), again.inner_height[shape.corrected]
    assert np.array_equal(again.inner_height[~shape.corrected], shown.inner_height[~shape.corrected])
    timeline = TimelineBuilder(speaker, plan.fps)
    timeline.add(plan)
    reshaped_frames = [e for e in timeline.report()["frames"] if "reshaped_inner_height" in e]
    assert len(reshaped_frames) == int(shape.corrected.sum())
    assert all(e["reshaped_inner_height"][1] == 0.0 for e in reshaped_frames)  # text: holds closed
    same = selection_shape_plan(speaker, select_mouths(synth.index, list(plan.phones)), plan.phones, None)
    assert len(same) == len(plan.phones)
