"""Compositing of mouth images onto background frames (synthesis.render) on a tiny real database."""

from __future__ import annotations

import numpy as np
import pytest

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.render import (
    Background,
    Renderer,
    background_frame_index,
    cross_dissolve,
    load_background,
    read_background,
)
from talkinghead.vision.landmarks import EYE_INNER, EYE_OUTER, FOREHEAD, MOUTH_CORNERS
from talkinghead.vision.pose import project

CLIPS = ["bbaf2n", "bbaf5a"]


@pytest.fixture(scope="module")
def speaker(tmp_path_factory) -> Speaker:
    from conftest import build_tiny_speaker

    return open_speaker(build_tiny_speaker(tmp_path_factory.mktemp("render"), CLIPS))


@pytest.fixture(scope="module")
def background(speaker: Speaker) -> Background:
    return load_background(speaker, CLIPS[0])


def rows_of(speaker: Speaker, utterance: str) -> np.ndarray:
    rows = np.flatnonzero(speaker.frames.utterance == utterance)
    return rows[np.argsort(speaker.frames.frame[rows])]


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2))
    return 10.0 * np.log10(255.0**2 / max(mse, 1e-12))


def test_ping_pong_indexing():
    assert [background_frame_index(i, 4) for i in range(10)] == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3]
    assert [background_frame_index(i, 1) for i in range(3)] == [0, 0, 0]
    assert [background_frame_index(i, 2) for i in range(5)] == [0, 1, 0, 1, 0]
    with pytest.raises(InputError):
        background_frame_index(0, 0)
    with pytest.raises(InputError):
        background_frame_index(-1, 5)


def test_cross_dissolve_is_plain():
    a = np.full((4, 5, 3), 100, np.uint8)
    b = np.full((4, 5, 3), 200, np.uint8)
    assert (cross_dissolve(a, b, 0.0) == a).all() and (cross_dissolve(a, b, 1.0) == b).all()
    assert (cross_dissolve(a, b, 0.5) == 150).all()
    with pytest.raises(InputError):
        cross_dissolve(a, b[:3], 0.5)
    with pytest.raises(InputError):
        cross_dissolve(a, b, 1.5)


def test_own_mouths_on_own_background_reproduce_the_frames(speaker, background):
    renderer = Renderer(speaker, background)
    rows = rows_of(speaker, background.utterance)
    frames = list(renderer.render(rows))
    assert len(frames) == len(rows) == len(background)
    worst = np.inf
    for i, f in enumerate(frames):
        assert f.shape == background.frames[i].shape and f.dtype == np.uint8
        region = renderer.region(i)
        assert region is not None
        worst = min(worst, psnr(f[region], background.frames[i][region]))
        outside = np.ones(f.shape[:2], bool)
        outside[region] = False
        assert (f[outside] == background.frames[i][outside]).all()
    print(f"worst mouth-region PSNR {worst:.1f} dB")
    assert worst > 30.0, worst
    # longer than the background: ping-pong, frame F shows background frame F − 2
    n = len(background)
    extra = list(renderer.render(np.concatenate([rows, rows[:3]])))
    region = renderer.region(n)
    assert psnr(extra[n][region], background.frames[n - 2][region]) > 30.0


def test_another_utterances_mouth_changes_the_mouth_not_the_eyes(speaker, background):
    renderer = Renderer(speaker, background)
    other = rows_of(speaker, CLIPS[1])[: len(background)]
    mask = renderer.normalizer.mask
    changed = []
    for i, f in enumerate(renderer.render(other)):
        orig = background.frames[i]
        pose = background.pose(i)
        assert pose is not None
        corners = project(mask.points[MOUTH_CORNERS], pose)
        (x0, y0), (x1, y1) = (
            np.floor(corners.min(axis=0)).astype(int),
            np.ceil(corners.max(axis=0)).astype(int),
        )
        box = (slice(y0 - 8, y1 + 8), slice(x0, x1))
        changed.append(np.abs(f[box].astype(int) - orig[box].astype(int)).mean())
        upper = project(mask.points[np.concatenate([EYE_OUTER, EYE_INNER, FOREHEAD])], pose)
        top = int(np.ceil(upper[:, 1].max())) + 3  # below the eyes
        assert (f[:top] == orig[:top]).all()
    print(f"mouth change {np.mean(changed):.1f} levels")
    assert np.mean(changed) > 4.0, changed


def test_colour_match_hides_the_seam_of_a_darker_mouth(speaker, background):
    matched = Renderer(speaker, background)
    plain = Renderer(speaker, background, match_colour=False)
    rows = rows_of(speaker, background.utterance)[::5]
    images, alphas = speaker.mouths(rows)
    dark = (images * 0.8).astype(np.uint8)
    seam_plain, seam_matched = [], []
    for k in range(len(rows)):
        i = 5 * k
        orig = background.frames[i].astype(np.float64)
        a = plain.render_frame(i, dark[k], alphas[k]).astype(np.float64)
        b = matched.render_frame(i, dark[k], alphas[k]).astype(np.float64)
        alpha = plain.frame_alpha(i, alphas[k])
        band = (alpha > 0.05) & (alpha < 0.95)  # the feathered edge: cheeks, chin, neck side
        assert band.sum() > 50
        seam_plain.append(np.abs(a - orig)[band].mean())
        seam_matched.append(np.abs(b - orig)[band].mean())
    print(f"seam error: {np.mean(seam_plain):.2f} plain, {np.mean(seam_matched):.2f} colour-matched")
    assert np.mean(seam_matched) < 0.35 * np.mean(seam_plain), (seam_matched, seam_plain)


def test_bad_inputs_are_refused(speaker, background):
    renderer = Renderer(speaker, background)
    images, alphas = speaker.mouths(0)
    with pytest.raises(InputError):
        renderer.render_frame(0, images[0][:10], alphas[0])
    with pytest.raises(InputError):
        list(renderer.render([len(speaker)]))
    with pytest.raises(InputError):
        load_background(speaker, "nope")


def test_default_background_is_a_valid_recording(speaker):
    bg = load_background(speaker)
    assert bg.utterance in CLIPS and bg.valid.all()
    assert bg.frames.shape[1:] == (288, 360, 3)


def test_a_window_is_read_in_two_goes_from_one_decoding(speaker, background):
    """``read_background`` gives a window's first frame, then the whole window, each as
    ``load_background`` reads it; a window of one frame comes once."""
    first, count = 20, 15
    head, whole = list(read_background(speaker, CLIPS[0], first, count))
    assert len(head) == 1 and np.array_equal(head.frames[0], background.frames[first])
    assert np.array_equal(whole.frames, background.frames[first : first + count])
    assert np.array_equal(whole.poses, background.poses[first : first + count], equal_nan=True)
    (one,) = read_background(speaker, CLIPS[0], first, 1)
    assert np.array_equal(one.frames, head.frames)
    with pytest.raises(InputError, match="no frames from"):
        next(read_background(speaker, CLIPS[0], len(background), 3))
