"""Where and how a mouth is pasted (vision.region, synthesis.composite) and how the result is measured
(evaluate.composite), on synthetic images and on a small real GRID database."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.evaluate.composite import (
    FrameMeasures,
    look_reference,
    measure_frames,
    measure_view,
    seam_bands,
    summarise,
)
from talkinghead.synthesis.composite import LIGHTING_TOLERANCE, Lighting, lighting_cost, lighting_costs
from talkinghead.vision.region import lip_zone, polygon_mask, shading_layout, skin_region

H, W = 96, 128


def ellipse(cx: float, cy: float, rx: float, ry: float, n: int = 36) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([cx + rx * np.cos(a), cy + ry * np.sin(a)])


def lips(count: int = 50, seed: int = 0) -> np.ndarray:
    """(count, 20, 2) plausible lip landmarks round (64, 55): 12 outer, 8 inner points."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        o = ellipse(64, 55, 28 + rng.uniform(-2, 2), 10 + rng.uniform(0, 6), 12)
        i = ellipse(64, 55, 20, rng.uniform(0, 5), 8)
        out.append(np.concatenate([o, i]))
    return np.array(out)


# -- the pasting region ------------------------------------------------------------------------------


def test_skin_region_stays_inside_the_outline_below_the_nose_and_keeps_the_lips():
    outline = ellipse(64, 40, 70, 52)  # the jaw at y ≈ 92
    lip_mask = polygon_mask(ellipse(64, 55, 28, 8), (H, W)) > 0
    region = skin_region((H, W), outline, 20.0, lip_mask, 60.0)
    assert region.shape == (H, W) and region.dtype == np.float32
    assert region.min() >= 0.0 and region.max() == 1.0
    assert (region[:20] == 0).all()  # never above the nose line
    outside = polygon_mask(outline, (H, W)) == 0
    assert (region[outside] == 0).all()
    inside = cv2.distanceTransform((~outside).astype(np.uint8), cv2.DIST_L2, 5)
    assert (region[inside < 0.12 * 60] == 0).all()  # the margin inside the outline
    assert (region[lip_mask] == 1.0).all()
    # a jaw line that cuts the lips: the lips stay opaque, the edge moves out around them
    low = skin_region((H, W), ellipse(64, 30, 70, 40), 20.0, lip_mask, 60.0)
    assert (low[lip_mask & (polygon_mask(ellipse(64, 30, 70, 40), (H, W)) > 0)] == 1.0).all()
    with pytest.raises(InputError):
        skin_region((H, W), outline, 20.0, lip_mask, 0.0)


def test_lip_zone_is_where_the_share_of_mouths_have_lips():
    pts = lips(100)
    zone = lip_zone(pts, (H, W))
    assert zone[55, 64] and not zone[5, 5] and not zone[55, 5]
    every = lip_zone(pts, (H, W), share=1.0)
    assert every.sum() < zone.sum() and every[55, 64]
    with pytest.raises(InputError):
        lip_zone(np.full((3, 20, 2), np.nan), (H, W))


def test_shading_layout_ignores_a_global_gain_and_sees_a_side_light():
    rng = np.random.default_rng(1)
    face = np.clip(150 + rng.normal(0, 3, (1, H, W, 3)), 0, 255).astype(np.uint8)
    alpha = np.full((1, H, W), 255, np.uint8)
    weight = np.ones((H, W), np.float32)
    base = shading_layout(face, alpha, weight)
    brighter = shading_layout(np.clip(face * 1.3, 0, 255).astype(np.uint8), alpha, weight)
    assert np.abs(base - brighter).mean() < 0.01
    side = face.copy()
    side[:, :, W // 2 :] = (side[:, :, W // 2 :] * 0.6).astype(np.uint8)  # the right cheek in shadow
    lit = shading_layout(side, alpha, weight)
    assert np.abs(lit - base).mean() > 3 * LIGHTING_TOLERANCE
    half = alpha.copy()
    half[:, :, : W // 2] = 0  # the left half not skin: its cells are unknown
    assert np.isnan(shading_layout(face, half, weight)).any()


def test_lighting_cost_is_zero_within_one_lighting_and_grows_beyond():
    ref = np.zeros(6)
    layouts = np.array(
        [np.full(6, 0.5 * LIGHTING_TOLERANCE), np.full(6, LIGHTING_TOLERANCE + 0.1), [np.nan] * 6]
    )
    cost = lighting_cost(layouts, ref, 10.0)
    assert cost[0] == 0.0 and cost[1] == pytest.approx(1.0) and cost[2] == 0.0
    assert (lighting_cost(layouts, ref, 0.0) == 0).all()
    with pytest.raises(InputError):
        lighting_cost(layouts, np.zeros(5), 1.0)


# -- the light match ----------------------------------------------------------------------------------


def test_light_match_brings_a_darker_mouth_to_the_background():
    region = np.zeros((H, W), np.float32)
    region[20:90, 10:118] = 1.0
    zone = np.zeros((H, W), bool)
    zone[45:65, 40:88] = True
    light = Lighting.for_region(region, zone)
    ref = np.full((H, W, 3), (160.0, 120.0, 100.0), np.float32)
    mouth = (ref * 0.8).astype(np.uint8)
    visible = np.ones((H, W), np.float32)
    gain = light.gain(mouth, ref, visible)
    assert gain is not None and gain.shape == (H, W, 3)
    assert np.allclose(gain[20:90, 10:118], 1.25, atol=0.02)
    relit, used = light.correct(mouth, ref, visible, np.empty((H, W, 3), np.float32))
    assert used is not None and np.allclose(used, gain)
    assert np.abs(relit[55, 64].astype(float) - ref[55, 64]).max() <= 2.0  # inside the lip zone too
    assert light.gain(mouth, ref, np.zeros((H, W), np.float32)) is None
    same, none = light.correct(mouth, ref, np.zeros((H, W), np.float32), np.empty((H, W, 3), np.float32))
    assert same is mouth and none is None
    with pytest.raises(InputError):
        Lighting.for_region(region, np.ones((H, W), bool))


# -- the measure ----------------------------------------------------------------------------------------


def test_the_seam_measure_sees_a_step_at_the_region_edge_and_its_flicker():
    region = skin_region((H, W), ellipse(64, 40, 70, 52), 20.0, np.zeros((H, W), bool), 60.0)
    face = polygon_mask(ellipse(64, 40, 80, 60), (H, W)) > 0
    bands = seam_bands(region, face, lips(20))
    assert bands.inner.any() and bands.outer.any() and not (bands.inner & bands.outer).any()
    y0, y1, x0, x1 = bands.mouth_box
    assert 0 <= y0 < y1 <= H and 0 <= x0 < x1 <= W
    flat = np.full((H, W, 3), 150, np.uint8)
    step = flat.copy()
    step[region > 0.5] = 175  # a brighter pasted patch
    visible = np.ones((H, W), np.float32)
    seam0, _, skin0 = measure_view(flat, visible, bands)
    seam1, _, skin1 = measure_view(step, visible, bands)
    seen = np.isfinite(seam1[:, 0])
    assert seen.sum() >= 4
    assert np.abs(seam0[seen]).max() < 0.5 and (seam1[seen, 0] > 5.0).all()
    steady = FrameMeasures(seam=np.stack([seam1] * 6), sharpness=np.ones(6))
    flicker = FrameMeasures(seam=np.stack([seam0, seam1] * 3), sharpness=np.ones(6))
    fs, ff = summarise([steady]), summarise([flicker])
    assert fs.seam_flicker == pytest.approx(0.0) and ff.seam_flicker > 5.0
    assert fs.seam_excess == pytest.approx(0.0, abs=1e-9)  # against its own mean
    flat_ref = look_reference([FrameMeasures(np.stack([seam0] * 2), np.ones(2), np.stack([skin0] * 2))])
    stepped = FrameMeasures(np.stack([seam1] * 2), np.ones(2), np.stack([skin1] * 2))
    against_flat = summarise([stepped], flat_ref)
    assert against_flat.seam_excess > 5.0 and against_flat.skin_excess > 5.0  # the patch shows in its cells
    assert summarise([stepped]).skin_excess == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(InputError):
        summarise([FrameMeasures(np.full((2, 8, 3), np.nan), np.full(2, np.nan))])


def test_sharpness_ignores_a_lighting_gain_and_drops_with_blur():
    rng = np.random.default_rng(3)
    region = skin_region((H, W), ellipse(64, 40, 70, 52), 20.0, np.zeros((H, W), bool), 60.0)
    bands = seam_bands(region, np.ones((H, W), bool), lips(20))
    tex = cv2.resize(
        rng.integers(60, 200, (H // 2, W // 2, 3), dtype=np.uint8), (W, H), interpolation=cv2.INTER_NEAREST
    )
    vis = np.ones((H, W), np.float32)
    sharp = measure_view(tex, vis, bands)[1]
    brighter = measure_view(np.clip(tex * 1.2, 0, 255).astype(np.uint8), vis, bands)[1]
    blurred = measure_view(cv2.GaussianBlur(tex, (0, 0), 1.5), vis, bands)[1]
    assert brighter == pytest.approx(sharp, rel=0.1)
    assert blurred < 0.5 * sharp


# -- on real footage ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def speaker(grid4_speaker: Path):
    from talkinghead.database.store import open_speaker

    return open_speaker(grid4_speaker)


def test_each_mouth_image_holds_its_own_frames_skin_and_one_session_costs_nothing(speaker):
    f = speaker.frames
    rows = np.flatnonzero(f.valid)[::40]
    alphas = speaker.alphas(rows)
    assert alphas.dtype == np.uint8 and len({a.tobytes() for a in alphas}) > 1  # per frame, not shared
    zone = lip_zone(f.landmarks[f.valid], alphas.shape[1:])
    assert (alphas[:, zone] >= 250).mean() > 0.99  # the lips are always pasted
    assert (alphas[:, -3:, :] == 0).all() and (alphas[:, :, :3] == 0).all()  # never the view's border
    model = speaker.model("shading")
    assert list(model["utterances"]) == list(speaker.utterances)
    assert model["layout"].shape == (len(speaker.utterances), 36)
    from talkinghead.synthesis.render import default_background

    costs = lighting_costs(speaker, default_background(speaker), 10.0)
    assert costs is not None and costs.shape == (len(f),) and (costs == 0).all()  # one session
    with pytest.raises(InputError):
        lighting_costs(speaker, "nope", 1.0)


def test_a_pasted_mouth_never_covers_the_background_beyond_its_face(speaker):
    from talkinghead.synthesis.render import Renderer, load_background
    from talkinghead.vision.landmarks import FACE_OVAL, LandmarkDetector

    bg = load_background(speaker, speaker.utterances[0])
    renderer = Renderer(speaker, bg)
    other = np.flatnonzero((speaker.frames.utterance == speaker.utterances[1]) & speaker.frames.valid)
    images, alphas = speaker.mouths(other[:: max(1, len(other) // 6)][:6])
    with LandmarkDetector() as det:
        for k in range(len(images)):
            j = 10 * k
            pts, _ = det.detect(bg.frames[j])
            det.reset()
            assert pts is not None
            face = cv2.erode(
                polygon_mask(pts[FACE_OVAL, :2], bg.frames.shape[1:3]), np.ones((5, 5), np.uint8)
            )
            alpha = renderer.frame_alpha(j, alphas[k], bg)
            assert alpha.max() > 0.99
            out = renderer.render_frame(j, images[k], alphas[k], background=bg)
            beyond = (
                cv2.dilate(polygon_mask(pts[FACE_OVAL, :2], bg.frames.shape[1:3]), np.ones((3, 3), np.uint8))
                == 0
            )
            assert (alpha[beyond] == 0).all() and (out[beyond] == bg.frames[j][beyond]).all()
            assert alpha[face == 0].max() < 0.5  # the jaw line itself stays the background's


def test_the_measure_on_real_footage_tells_a_darkened_mouth_from_a_matched_one(speaker, tmp_path):
    from talkinghead.synthesis.render import Renderer, load_background

    bg = load_background(speaker, speaker.utterances[0])
    f = speaker.frames
    other = np.flatnonzero((f.utterance == speaker.utterances[2]) & f.valid)[: len(bg)]
    images, alphas = speaker.mouths(other)
    dark = (images * 0.75).astype(np.uint8)
    matched, plain = Renderer(speaker, bg), Renderer(speaker, bg, match_colour=False)
    norm, mask = matched.normalizer, speaker.mask()
    bands = seam_bands(matched.paste_alpha, norm.face, f.landmarks[f.valid])
    real = measure_frames(list(bg.frames[: len(other)]), norm, mask, bands)
    ref = look_reference([real])
    good = measure_frames(
        [matched.render_frame(i, dark[i], alphas[i], background=bg) for i in range(len(other))],
        norm,
        mask,
        bands,
    )
    bad = measure_frames(
        [plain.render_frame(i, dark[i], alphas[i], background=bg) for i in range(len(other))],
        norm,
        mask,
        bands,
    )
    own, g, b = summarise([real]), summarise([good], ref), summarise([bad], ref)
    assert b.seam_excess > 2.0 * g.seam_excess and b.skin_excess > 2.0 * g.skin_excess
    assert g.seam_excess < 1.5 * own.seam_excess + 1.0
    assert 0.6 * own.sharpness < g.sharpness < 1.6 * own.sharpness


def test_say_debug_composite_writes_every_frame_and_refuses_a_used_folder(grid4_speaker, tmp_path):
    out, debug = tmp_path / "hi.mp4", tmp_path / "debug"

    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True,
                              timeout=300)  # fmt: skip

    proc = run("say", "Bin blue at f two now.", "--speaker", str(grid4_speaker), "-o", str(out),
               "--debug-composite", str(debug))  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in (debug / "frames.jsonl").read_text().splitlines()]
    assert len(lines) > 20 and [x["frame"] for x in lines] == list(range(len(lines)))
    assert {"row", "utterance", "source_frame", "background_frame", "gain_min", "gain_max"} <= set(lines[0])
    first = cv2.imread(str(debug / "000000.png"))
    mask = cv2.imread(str(debug / "000000_mask.png"), cv2.IMREAD_GRAYSCALE)
    assert first.shape == (2 * H, 5 * 2 * W, 3) and mask.shape == (288, 360) and mask.max() == 255
    assert not (tmp_path / "debug.partial").exists()
    again = run("say", "Bin blue.", "--speaker", str(grid4_speaker), "-o", str(tmp_path / "x.mp4"),
                "--debug-composite", str(debug))  # fmt: skip
    assert again.returncode == 2 and "already exists" in again.stderr and "Traceback" not in again.stderr
    assert not (tmp_path / "x.mp4").exists()
