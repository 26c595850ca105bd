"""Morphing at large junctions of the selected mouth sequence (synthesis.morph, thesis Fig. 2.13)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.models.weights import Weights
from talkinghead.synthesis.morph import (
    MorphFrame,
    default_threshold,
    detail_preserving_blend,
    feature_warp,
    junction_plan,
    linked_rows,
    morph,
    morphed_features,
    morphed_mouths,
    warp_maps,
)
from talkinghead.synthesis.mouth import Selection
from talkinghead.synthesis.render import cross_dissolve

H, W = 96, 128


def lips(cx: float = 64.0, cy: float = 50.0, half_width: float = 28.0, opening: float = 6.0) -> np.ndarray:
    """A plausible (20, 2) lip shape: 12 outer points round an ellipse, 8 inner ones inside it."""
    a = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    outer = np.column_stack([cx - half_width * np.cos(a), cy + (12 + opening) * np.sin(a)])
    b = np.linspace(0, 2 * np.pi, 8, endpoint=False)
    inner = np.column_stack([cx - 0.7 * half_width * np.cos(b), cy + (1 + opening) * np.sin(b)])
    return np.concatenate([outer, inner])


def texture(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, (H // 8, W // 8, 3), dtype=np.uint8)
    return cv2.resize(small, (W, H), interpolation=cv2.INTER_CUBIC)


def make_selection(rows: np.ndarray, segments: list[tuple[int, int]], visual: np.ndarray) -> Selection:
    n = len(rows)
    zeros = np.zeros(max(n - 1, 0))
    return Selection(
        rows=np.asarray(rows, np.int64),
        target_cost=np.zeros(n),
        visual=np.asarray(visual, np.float64),
        skip=zeros,
        concatenation=zeros,
        c1=0.0,
        c2=0.0,
        c3=0.0,
        cost=0.0,
        segments=np.asarray(segments, np.int64),
        weights=Weights(),
    )


def mad(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.abs(x.astype(np.float64) - y.astype(np.float64)).mean())


# ------------------------------------------------------------------------------------------------
# warp and morph on synthetic images


def test_identity_warp_reproduces_the_image():
    img, pts = texture(), lips()
    mx, my = warp_maps(H, W, pts, pts)
    ys, xs = np.mgrid[0:H, 0:W]
    assert np.abs(mx - xs).max() < 1e-3 and np.abs(my - ys).max() < 1e-3
    assert np.array_equal(feature_warp(img, pts, pts), img)
    nearly = feature_warp(img, pts, pts + 1e-6)  # through the remap
    assert np.abs(nearly.astype(int) - img).max() <= 1
    alpha = img[..., 0]
    assert feature_warp(alpha, pts, pts + 1e-6).shape == alpha.shape


def test_warping_a_drawn_shape_moves_it_with_the_landmarks():
    src = lips()
    shift = np.array([6.0, 3.0])
    img = np.zeros((H, W), np.uint8)
    centre = src[:12].mean(axis=0)
    cv2.circle(img, (int(centre[0]), int(centre[1])), 4, 255, -1)
    out = feature_warp(img, src, src + shift)
    m0, m1 = cv2.moments(img), cv2.moments(out)
    c0 = np.array([m0["m10"], m0["m01"]]) / m0["m00"]
    c1 = np.array([m1["m10"], m1["m01"]]) / m1["m00"]
    np.testing.assert_allclose(c1, c0 + shift, atol=0.15)
    assert abs(m1["m00"] - m0["m00"]) / m0["m00"] < 0.05  # a translation inside the lips
    # the image border (pixel edges) is fixed: the outermost pixel centres move by under half a pixel
    mx, my = warp_maps(H, W, src, src + shift)
    ys, xs = np.mgrid[0:H, 0:W]
    ring = np.zeros((H, W), bool)
    ring[[0, -1]] = ring[:, [0, -1]] = True
    assert np.hypot(mx - xs, my - ys)[ring].max() < 0.5


def test_opening_the_mouth_moves_the_lower_lip_down():
    closed, opened = lips(opening=0.0), lips(opening=8.0)
    img = np.zeros((H, W), np.uint8)
    cv2.fillPoly(img, [np.round(closed[:12]).astype(np.int32)], 255)
    out = feature_warp(img, closed, opened)
    rows = np.flatnonzero(out[:, W // 2] > 127)
    assert rows.max() == pytest.approx(opened[:12, 1].max(), abs=1.5)
    assert rows.min() == pytest.approx(opened[:12, 1].min(), abs=1.5)


def test_morph_endpoints_and_shape():
    a, b = texture(0), texture(1)
    pa, pb = lips(opening=0.0), lips(cx=58.0, opening=8.0)
    out0, p0 = morph(a, pa, b, pb, 0.0)
    out1, p1 = morph(a, pa, b, pb, 1.0)
    assert np.array_equal(out0, a) and np.array_equal(out1, b)
    np.testing.assert_allclose(p0, pa)
    np.testing.assert_allclose(p1, pb)
    mid, pm = morph(a, pa, b, pb, 0.5)
    np.testing.assert_allclose(pm, (pa + pb) / 2)
    assert mid.shape == a.shape and mid.dtype == a.dtype
    four = np.dstack([a, a[..., 0]])
    assert morph(four, pa, np.dstack([b, b[..., 0]]), pb, 0.3)[0].shape == (H, W, 4)


def _detail_energy(img: np.ndarray) -> float:
    """Mean square of the log grey's fine band (what a morph's blend loses), away from the border."""
    g = np.log(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY).astype(np.float32) + 8.0)
    hi = g - cv2.GaussianBlur(g, (0, 0), 1.5)
    return float((hi[8:-8, 8:-8] ** 2).mean())


def test_detail_preserving_blend_keeps_the_texture_of_unrelated_images():
    rng = np.random.default_rng(0)
    shade = np.linspace(90, 160, W, dtype=np.float32)[None, :, None]
    a = np.clip(shade + rng.normal(0, 12, (H, W, 3)), 0, 255).astype(np.uint8)
    b = np.clip(shade + rng.normal(0, 12, (H, W, 3)), 0, 255).astype(np.uint8)
    plain = cross_dissolve(a, b, 0.5)
    kept = detail_preserving_blend(a, b, 0.5)
    own = 0.5 * (_detail_energy(a) + _detail_energy(b))
    assert _detail_energy(plain) < 0.6 * own  # the loss the blend is there to undo
    assert 0.85 * own < _detail_energy(kept) < 1.15 * own
    # never a value neither image has, and the coarse image is the plain blend's
    assert np.all(kept >= np.minimum(a, b)) and np.all(kept <= np.maximum(a, b))
    coarse = [cv2.GaussianBlur(x.astype(np.float32), (0, 0), 4.0)[8:-8, 8:-8] for x in (kept, plain)]
    assert np.abs(coarse[0] - coarse[1]).mean() < 1.0


def test_detail_preserving_blend_changes_nothing_where_the_images_agree():
    rng = np.random.default_rng(1)
    a = rng.integers(60, 200, (H, W, 3), dtype=np.uint8)
    assert np.array_equal(detail_preserving_blend(a, a.copy(), 0.3), a)
    # a fourth channel (the alpha) is the plain blend
    alpha_a, alpha_b = np.full((H, W, 1), 255, np.uint8), np.zeros((H, W, 1), np.uint8)
    b = rng.integers(60, 200, (H, W, 3), dtype=np.uint8)
    out = detail_preserving_blend(np.concatenate([a, alpha_a], 2), np.concatenate([b, alpha_b], 2), 0.25)
    assert np.all(np.abs(out[..., 3].astype(int) - 191) <= 1)


def test_bad_input_raises():
    a, pts = texture(), lips()
    with pytest.raises(InputError):
        feature_warp(a, pts[:10], pts[:10])
    with pytest.raises(InputError):
        feature_warp(a, pts, np.full((20, 2), np.nan))
    with pytest.raises(InputError):
        feature_warp(np.zeros(5, np.uint8), pts, pts)
    with pytest.raises(InputError):
        morph(a, pts, a[..., 0], pts, 0.5)
    with pytest.raises(InputError):
        morph(a, pts, a, pts, 1.5)
    sel = make_selection(np.arange(4), [(0, 2), (2, 4)], np.array([0.0, 1.0, 0.0]))
    with pytest.raises(InputError):
        junction_plan(sel, 0.5, width=-1)
    with pytest.raises(InputError):
        junction_plan(make_selection(np.arange(4), [(0, 4)], np.zeros(2)), 0.5)


# ------------------------------------------------------------------------------------------------
# junction plan


def test_junction_plan_only_touches_frames_near_large_junctions():
    rows = np.r_[np.arange(0, 10), np.arange(100, 110), np.arange(200, 210)]
    visual = np.zeros(29)
    visual[9], visual[19] = 5.0, 0.5
    sel = make_selection(rows, [(0, 10), (10, 20), (20, 30)], visual)
    linked = np.ones(300, bool)
    plan = junction_plan(sel, 1.0, width=2, linked=linked)
    assert [p.frame for p in plan] == [8, 9, 10, 11]
    np.testing.assert_allclose([p.t for p in plan], [0.2, 0.4, 0.6, 0.8])
    # outgoing continued on its recording past the junction, incoming continued backwards before it
    assert [p.row_a for p in plan] == [8, 9, 10, 11]
    assert [p.row_b for p in plan] == [98, 99, 100, 101]
    # without recorded neighbours the rows are held
    held = junction_plan(sel, 1.0, width=2)
    assert [p.row_a for p in held] == [9] * 4 and [p.row_b for p in held] == [100] * 4
    # a recording that ends: held at its last row
    linked[10] = False
    assert [p.row_a for p in junction_plan(sel, 1.0, width=2, linked=linked)] == [8, 9, 10, 10]
    # the default threshold (25th percentile of the junction distances) cuts the smallest quarter,
    # here the small junction; the default morph covers the two frames beside the junction
    assert default_threshold(sel) == pytest.approx(np.percentile([5.0, 0.5], 25))
    assert [p.frame for p in junction_plan(sel)] == [9, 10]
    np.testing.assert_allclose([p.t for p in junction_plan(sel)], [1 / 3, 2 / 3])
    assert junction_plan(sel, 10.0) == []
    assert all(isinstance(p, MorphFrame) for p in plan)


def test_junction_plan_windows_do_not_overlap():
    rows = np.arange(12)
    visual = np.zeros(11)
    visual[[3, 6]] = 2.0
    sel = make_selection(rows, [(0, 4), (4, 7), (7, 12)], visual)
    frames = [p.frame for p in junction_plan(sel, 1.0, width=2)]
    assert frames == [3, 4, 6, 7]
    assert len(set(frames)) == len(frames)
    edge = make_selection(np.arange(4), [(0, 1), (1, 4)], np.array([3.0, 0.0, 0.0]))
    assert [p.frame for p in junction_plan(edge, 1.0, width=2)] == [0, 1, 2]


def test_morphed_features_blend_the_rows_of_morphed_frames():
    feats = np.arange(20, dtype=np.float64).reshape(10, 2) * 10.0
    rows = np.array([1, 2, 7, 8])
    plan = [MorphFrame(1, 2, 6, 1 / 3), MorphFrame(2, 3, 7, 2 / 3)]
    out = morphed_features(feats, rows, plan)
    np.testing.assert_allclose(out[[0, 3]], feats[[1, 8]])
    np.testing.assert_allclose(out[1], feats[2] * 2 / 3 + feats[6] / 3)
    np.testing.assert_allclose(out[2], feats[3] / 3 + feats[7] * 2 / 3)
    np.testing.assert_allclose(morphed_features(feats[:, 0], rows, []), feats[rows, 0])
    assert out.dtype == np.float64 and not np.shares_memory(out, feats)


# ------------------------------------------------------------------------------------------------
# real database


@pytest.fixture(scope="module")
def speaker(grid4_speaker: Path) -> Speaker:
    """The small real database of four GRID clips (built for the test session)."""
    return open_speaker(grid4_speaker)


def mouth_pairs(speaker: Speaker, count: int, seed: int = 0) -> list[tuple[int, int]]:
    """``count`` (open-mouth row, closed-mouth row) pairs of different utterances, each row with
    five recorded frames before and after it."""
    f = speaker.frames
    link = linked_rows(speaker)
    inner = np.ones(len(f), bool)
    for s in range(-5, 5):
        inner &= np.roll(link, -s)  # link[r + s]: rows r − 5 … r + 5 are one recording
    ok = f.valid & inner
    opens = np.flatnonzero(ok & (f.inner_height > np.percentile(f.inner_height, 95)))
    closed = np.flatnonzero(ok & (f.inner_height <= np.percentile(f.inner_height, 10)))
    rng = np.random.default_rng(seed)
    pairs: list[tuple[int, int]] = []
    while len(pairs) < count:
        ra, rb = int(rng.choice(opens)), int(rng.choice(closed))
        if f.utterance[ra] != f.utterance[rb]:
            pairs.append((ra, rb))
    return pairs


def lip_sharpness(image: np.ndarray, pts: np.ndarray) -> float:
    """Laplacian variance of the grey image in the lips' bounding box (plus 4 px)."""
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float32)
    x0, y0 = np.maximum(np.floor(pts.min(axis=0) - 4).astype(int), 0)
    x1, y1 = np.ceil(pts.max(axis=0) + 4).astype(int)
    return float(cv2.Laplacian(grey, cv2.CV_32F)[y0:y1, x0:x1].var())


def test_morphed_junction_is_smoother_than_a_cut_and_sharper_than_a_blend(speaker):
    lm = speaker.frames.landmarks
    (ra, rb), *others = mouth_pairs(speaker, 12)
    rows = np.r_[np.arange(ra - 5, ra + 1), np.arange(rb, rb + 6)]
    visual = np.zeros(11)
    visual[5] = 1.0
    sel = make_selection(rows, [(0, 6), (6, 12)], visual)
    frames = list(morphed_mouths(speaker, sel, threshold=0.5, width=2))
    assert len(frames) == 12
    assert all(rgb.shape == (H, W, 3) and alpha.shape == (H, W) for rgb, alpha in frames)
    plain = list(morphed_mouths(speaker, sel, threshold=2.0))  # nothing morphed: the hard cut
    images, _ = speaker.mouths(rows)
    assert all(np.array_equal(rgb, images[k]) for k, (rgb, _) in enumerate(plain))
    cut = mad(images[5], images[6])
    outside = [0, 1, 2, 3, 8, 9, 10, 11]
    assert all(np.array_equal(frames[k][0], images[k]) for k in outside)
    # every morphed frame is closer to both its neighbours than the hard cut's step
    for k in (4, 5, 6, 7):
        rgb = frames[k][0]
        assert mad(rgb, frames[k - 1][0]) < cut and mad(rgb, frames[k + 1][0]) < cut
    worst_step = max(mad(frames[k][0], frames[k + 1][0]) for k in range(11))
    assert worst_step < 0.75 * cut

    # Fig. 2.13: the morph is sharper on the lips than the cross-dissolve (no ghost lips)
    ratios = []
    for a_row, b_row in [(ra, rb), *others]:
        (a, b), _ = speaker.mouths([a_row, b_row])
        m, _ = morph(a, lm[a_row], b, lm[b_row], 0.5)
        box = np.concatenate([lm[a_row], lm[b_row]])
        ratios.append(lip_sharpness(m, box) / lip_sharpness(cross_dissolve(a, b, 0.5), box))
        assert mad(m, a) < mad(a, b) and mad(m, b) < mad(a, b)
    assert np.median(ratios) > 1.1
    assert np.mean(np.array(ratios) > 1.0) >= 0.75


def crossing(points: np.ndarray, layout) -> float:
    """How far (px) the inner lip chains of ``points`` (20, 2) cross, 0 where they do not: the
    stored inner height is clipped at 0, so lips pressed together hide this overlap. Measured by
    moving the inner lower chain (corners excepted) 5 px down, perpendicular to the mouth axis."""
    from talkinghead.vision.geometry import lip_geometry

    corners = points[layout.corners]
    axis = (corners[1] - corners[0]) / np.linalg.norm(corners[1] - corners[0])
    normal = np.array([-axis[1], axis[0]]) * np.sign(axis[0])
    moved = points.copy()
    lower = np.setdiff1d(layout.inner_lower, np.r_[layout.inner_upper, layout.corners])
    moved[lower] += 5.0 * normal
    return max(5.0 - float(lip_geometry(moved[None], layout).inner_height[0]), 0.0)


def test_morphed_features_are_what_the_morphed_image_measures(speaker):
    """The evaluation scores a morphed frame by the blend of its two rows' features; measuring the
    morphed image itself (lip heights of its lip points, PCA projection of its pixels) agrees, even
    between an open and a closed mouth (junctions of real selections are far smaller steps): the
    outer height to 0.1 px, the appearance to within a third of the step. The inner height is a
    widest gap, at most the blend (to 0.02 px) and within 6 % of the step below it; where a closed mouth's lip
    chains cross by ``c`` px (its stored height clipped at 0), up to ``t·c`` lower still."""
    from talkinghead.vision.aam.scheme import lip_layout
    from talkinghead.vision.geometry import lip_geometry

    layout = lip_layout()
    f, lm, pca = speaker.frames, speaker.frames.landmarks, speaker.pca()
    for ra, rb in mouth_pairs(speaker, 6, seed=3):
        (a, b), (al_a, al_b) = speaker.mouths([ra, rb])
        step = abs(f.inner_height[ra] - f.inner_height[rb])
        for t in (1 / 3, 2 / 3):
            img, pts = morph(np.dstack([a, al_a]), lm[ra], np.dstack([b, al_b]), lm[rb], t)
            blend = morphed_features(
                np.column_stack([f.inner_height, f.outer_height, f.pca[:, 0]]), np.array([0]),
                [MorphFrame(0, ra, rb, t)],
            )[0]  # fmt: skip
            geometry = lip_geometry(pts[None], layout)
            hidden = (1 - t) * crossing(lm[ra], layout) + t * crossing(lm[rb], layout)
            # at most the blend, to 0.02 px: the gap is read across the mouth's axis, which turns a little
            # as the points blend (measured: 0.008 px over on one pair)
            assert geometry.inner_height[0] <= blend[0] + 0.02
            assert geometry.inner_height[0] >= blend[0] - 0.06 * step - hidden - 1e-3
            assert abs(geometry.outer_height[0] - blend[1]) < 0.1
            c0 = pca.transform(img[None, ..., :3], img[None, ..., 3], n_components=1)[0, 0]
            assert abs(c0 - blend[2]) < 0.35 * abs(f.pca[ra, 0] - f.pca[rb, 0])
