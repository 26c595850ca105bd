"""Mouth-image features (vision.pca, vision.geometry, vision.visibility), the selection models (models/) and the speaker database format (database.store)."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
import zarr

from talkinghead.analysis.cache import (
    UtteranceResult,
    cache_path,
    list_finished,
    load_utterance,
    read_utterance,
    save_utterance,
)
from talkinghead.analysis.write import selection_models, utterance_rows
from talkinghead.database.info import info
from talkinghead.database.layout import FORMAT_VERSION
from talkinghead.database.store import open_speaker
from talkinghead.database.writer import SpeakerWriter
from talkinghead.errors import InputError
from talkinghead.models.phone_distance import gamma_weights, phone_distance_matrix
from talkinghead.models.switching import switching_matrix
from talkinghead.models.visual import visual_cost, visual_features
from talkinghead.speech.phones import PHONE_INDEX, PHONE_VISEME, SAPI_PHONES
from talkinghead.speech.timing import Segment, Timing
from talkinghead.vision.geometry import LipLayout, lip_geometry
from talkinghead.vision.pca import MouthPCA, fit_mouth_pca, load_pca, save_pca
from talkinghead.vision.visibility import teeth_tongue

W, H = 128, 96
SKIN, LIPS, CAVITY = (200, 150, 130), (170, 60, 75), (35, 20, 25)
TEETH, TONGUE = (235, 235, 228), (160, 55, 70)


# --------------------------------------------------------------------------------------------------
# synthetic mouths: 12 outer points (0 = left corner, 1–5 upper, 6 = right corner, 7–11 lower),
# 8 inner points (12 = left, 13–15 upper, 16 = right, 17–19 lower)


def lips(cx=64.0, cy=48.0, a=30.0, b=14.0, ia=22.0, ib=7.0, angle=0.0) -> np.ndarray:
    to = np.pi - np.arange(12) * 2 * np.pi / 12
    ti = np.pi - np.arange(8) * 2 * np.pi / 8
    pts = np.concatenate(
        [
            np.column_stack([a * np.cos(to), -b * np.sin(to)]),
            np.column_stack([ia * np.cos(ti), -ib * np.sin(ti)]),
        ]
    )
    c, s = np.cos(angle), np.sin(angle)
    return pts @ np.array([[c, s], [-s, c]]) + [cx, cy]


LAYOUT = LipLayout.from_contours(range(12), range(12, 20), [0, 6], lips())


def fill(points: np.ndarray) -> np.ndarray:
    m = np.zeros((H, W), np.uint8)
    cv2.fillPoly(m, [np.round(points * 16).astype(np.int32)], 1, shift=4)
    return m.astype(bool)


def mouth_image(
    pts: np.ndarray, teeth_rows: int = 0, tongue_rows: int = 0
) -> tuple[np.ndarray, float, float]:
    """Skin, red lips, dark opening; teeth in its top ``teeth_rows`` rows, tongue in the bottom ones."""
    img = np.empty((H, W, 3), np.uint8)
    img[:] = SKIN
    img[fill(pts[LAYOUT.outer])] = LIPS
    inner = fill(pts[LAYOUT.inner])
    img[inner] = CAVITY
    rows = np.flatnonzero(inner.any(axis=1))
    teeth = inner & (np.arange(H)[:, None] < rows[0] + teeth_rows) if rows.size else inner
    tongue = inner & (np.arange(H)[:, None] > rows[-1] - tongue_rows) & ~teeth if rows.size else inner
    img[teeth] = TEETH
    img[tongue] = TONGUE
    area = max(inner.sum(), 1)
    return img, teeth.sum() / area, tongue.sum() / area


def test_layout_splits_contours_whichever_way_they_run():
    assert list(LAYOUT.outer_upper) == [0, 1, 2, 3, 4, 5, 6]
    assert list(LAYOUT.outer_lower) == [0, 11, 10, 9, 8, 7, 6]
    assert list(LAYOUT.inner_upper) == [12, 13, 14, 15, 16]
    assert list(LAYOUT.inner_lower) == [12, 19, 18, 17, 16]
    rev = LipLayout.from_contours(list(range(11, -1, -1)), list(range(19, 11, -1)), [6, 0], lips())
    assert list(rev.outer_upper) == list(LAYOUT.outer_upper)
    assert list(rev.inner_lower) == list(LAYOUT.inner_lower)


def test_geometry_of_drawn_ellipses_is_exact_and_rotation_invariant():
    pts = np.stack([lips(), lips(angle=0.35, cx=60, cy=50), lips(ib=0.0), lips(ib=-3.0)])
    g = lip_geometry(pts, LAYOUT)
    np.testing.assert_allclose(g.mouth_width, 60.0, atol=1e-4)
    np.testing.assert_allclose(g.outer_height, 28.0, atol=1e-4)
    np.testing.assert_allclose(g.inner_height, [14.0, 14.0, 0.0, 0.0], atol=1e-4)  # closed, crossed: 0
    swapped = LipLayout(
        LAYOUT.outer_upper, LAYOUT.outer_lower, LAYOUT.inner_upper, LAYOUT.inner_lower, [6, 0]
    )
    np.testing.assert_allclose(lip_geometry(pts, swapped).inner_height, g.inner_height, atol=1e-6)


def test_teeth_and_tongue_shares_match_the_drawing_under_any_light():
    pts = lips(ib=10.0)
    img, t_true, g_true = mouth_image(pts, teeth_rows=7, tongue_rows=6)
    closed, _, _ = mouth_image(lips(ib=0.0))
    cavity, _, _ = mouth_image(pts)
    dim = (img.astype(np.float32) * 0.65).astype(np.uint8)
    images = np.stack([img, dim, closed, cavity])
    lm = np.stack([pts, pts, lips(ib=0.0), pts])
    v = teeth_tongue(images, lm, LAYOUT)
    assert 0.2 < t_true < 0.6 and 0.15 < g_true < 0.6
    np.testing.assert_allclose(v.teeth[:2], t_true, atol=0.03)
    np.testing.assert_allclose(v.tongue[:2], g_true, atol=0.03)
    assert v.teeth[2] == v.tongue[2] == 0.0  # closed mouth
    assert v.teeth[3] < 0.02 and v.tongue[3] < 0.02  # dark cavity only
    no_alpha = teeth_tongue(images[:1], lm[:1], LAYOUT, alphas=np.zeros((H, W), np.uint8))
    assert no_alpha.teeth[0] == 0.0


# --------------------------------------------------------------------------------------------------
# PCA


def low_rank_images(n: int, rank: int = 5, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.normal(size=(rank, 12, 16, 3))
    basis = np.stack([cv2.resize(b, (W, H), interpolation=cv2.INTER_CUBIC) for b in small])
    basis /= np.abs(basis).max()
    z = rng.normal(size=(n, rank)) * np.array([30, 20, 12, 8, 5])[:rank]
    x = 128 + np.tensordot(z, basis, axes=1)
    return np.clip(np.round(x), 0, 255).astype(np.uint8)


def test_pca_recovers_a_low_rank_space_and_round_trips(tmp_path: Path):
    images = low_rank_images(240)
    pca = fit_mouth_pca(images, n_components=10, downsample=2)
    assert pca.components.shape == (10, (H // 2) * (W // 2) * 3)
    assert pca.explained_variance_ratio[:5].sum() > 0.99
    assert np.all(np.diff(pca.eigenvalues) <= 1e-9)
    c = pca.transform(images, batch_size=64)
    assert c.shape == (240, 10) and c.dtype == np.float32
    err = np.abs(pca.reconstruct(c[:, :5]) - pca.input.vectors(images).reshape(240, *pca.input.shape))
    assert err.max() < 0.02
    save_pca(tmp_path / "pca.npz", pca)
    back = load_pca(tmp_path / "pca.npz")
    assert isinstance(back, MouthPCA) and back.input == pca.input
    np.testing.assert_array_equal(back.transform(images[:7]), pca.transform(images[:7]))
    z = zarr.create_array(tmp_path / "m.zarr", shape=images.shape, chunks=(1, H, W, 3), dtype="uint8")
    z[...] = images
    np.testing.assert_allclose(pca.transform(z, batch_size=50), c, atol=1e-4)


def test_incremental_pca_agrees_with_the_in_memory_fit_and_alpha_masks():
    images = low_rank_images(200, seed=1)
    full = fit_mouth_pca(images, n_components=5, color=False, downsample=4)
    inc = fit_mouth_pca(images, n_components=5, color=False, downsample=4, max_memory=1, batch_size=40)
    np.testing.assert_allclose(inc.eigenvalues, full.eigenvalues, rtol=1e-3)
    overlap = np.abs(inc.components @ full.components.T)
    np.testing.assert_allclose(np.diag(overlap), 1.0, atol=1e-3)
    sub = fit_mouth_pca(images, n_components=5, max_samples=120)
    assert sub.samples == 120
    blank = full.transform(images[:3], np.zeros((H, W), np.uint8))  # everything masked out
    np.testing.assert_allclose(blank, np.broadcast_to(-full.mean @ full.components.T, blank.shape), atol=1e-5)


# --------------------------------------------------------------------------------------------------
# M, visual features, switching


def test_phone_distance_matrix_follows_eq_2_2():
    rng = np.random.default_rng(2)
    present = ["sil", "ae", "aa", "iy", "m", "p", "s", "t"]
    phones = rng.choice(present, size=500)
    coef = rng.normal(size=(500, 16)) + np.array([PHONE_INDEX[p] for p in phones])[:, None] * 0.1
    d = phone_distance_matrix(phones, coef, SAPI_PHONES, PHONE_VISEME)
    m = d.matrix
    assert m.shape == (43, 43)
    np.testing.assert_array_equal(m, m.T)
    np.testing.assert_array_equal(np.diag(m), 0.0)
    assert set(d.missing) == set(SAPI_PHONES) - set(present)
    i, j = PHONE_INDEX["ae"], PHONE_INDEX["m"]
    g = gamma_weights(12, 0.1)
    mean = {p: coef[phones == p, :12].mean(axis=0) for p in ("ae", "m")}
    assert g[0] == pytest.approx(np.exp(1.1)) and g[-1] == 1.0
    assert m[i, j] == pytest.approx(np.sqrt(np.sum(g**2 * (mean["ae"] - mean["m"]) ** 2)) / g.sum())
    assert m[PHONE_INDEX["ae"], PHONE_INDEX["ax"]] == pytest.approx(0.0)  # ax filled from viseme 2 (= ae)
    assert d.filled_from[PHONE_INDEX["ax"]] == "viseme" and d.filled_from[PHONE_INDEX["ow"]] == "global"
    with pytest.raises(InputError, match="unknown phone"):
        phone_distance_matrix(["xx"], coef[:1], SAPI_PHONES, PHONE_VISEME)


def test_visual_features_weight_pca_by_eigenvalue():
    rng = np.random.default_rng(3)
    lm = np.stack([lips(ib=rng.uniform(0, 10)) for _ in range(20)])
    geo = lip_geometry(lm, LAYOUT)
    images = np.stack([mouth_image(p, 3, 3)[0] for p in lm])
    vis = teeth_tongue(images, lm, LAYOUT)
    coef = rng.normal(size=(20, 32))
    eig = np.linspace(10, 1, 32)
    vf = visual_features(coef, eig, geo, vis)
    assert vf.matrix.shape == (20, 17) and len(vf.names) == 17
    np.testing.assert_allclose(vf.weights[:12].sum(), 1.0)
    np.testing.assert_allclose(vf.weights[:12], eig[:12] / eig[:12].sum())
    np.testing.assert_allclose(vf.matrix[:, 12] * vf.scales[12], geo.mouth_width, rtol=1e-5)
    f = visual_cost(vf.matrix[:, None], vf.matrix[None], vf.weights)
    assert f.shape == (20, 20) and np.allclose(np.diag(f), 0) and np.allclose(f, f.T)


def test_switching_matrix_counts_close_neighbours():
    coef = np.zeros((8, 12))
    coef[2:4] += 0.01  # smiles of viseme 1 near the neutral ones
    coef[4:6] += 5.0  # smiles of viseme 7 far away
    coef[6:8] += 5.01  # neutral viseme 7 close to them
    vis = [1, 1, 1, 1, 7, 7, 7, 7]
    expr = ["neutral", "neutral", "smile", "smile", "smile", "smile", "neutral", "neutral"]
    s = switching_matrix(coef, vis, expr, threshold=0.5)
    assert s.forward.shape == (22, 22)
    assert s.forward[0, 0] == 1.0 and s.forward[0, 6] == 0.0 and s.forward[6, 6] == 1.0
    assert s.backward[0, 0] == 1.0 and s.backward[6, 0] == 0.0
    np.testing.assert_array_equal(s.source_counts[[0, 6]], [2, 2])


# --------------------------------------------------------------------------------------------------
# the speaker database


MW, MH = 32, 24  # small mouths keep the store tests fast


def make_result(utt: str, n: int, expression: str = "neutral", seed: int = 0, alpha=None) -> UtteranceResult:
    rng = np.random.default_rng(seed)
    fps = 25.0
    seq = ["sil", "hh", "ae", "l", "ow", "m", "iy", "sil"]
    edges = np.linspace(0, n / fps, len(seq) + 1)
    timing = Timing(
        duration=n / fps,
        words=(Segment("hello", edges[1], edges[5]), Segment("me", edges[5], edges[7])),
        phones=tuple(Segment(p, edges[i], edges[i + 1]) for i, p in enumerate(seq)),
    )
    phone = np.array(timing.phones_at_frames(fps))
    t = np.arange(n) / fps
    word = np.where((t + 0.02 >= edges[1]) & (t + 0.02 < edges[7]), "hello", "")
    mouths = rng.integers(0, 256, size=(n, MH, MW, 3), dtype=np.uint8)
    if alpha is None:
        alpha = np.full((n, MH, MW), 255, np.uint8)
    return UtteranceResult(
        utterance=utt,
        source=f"/rec/{utt}.mp4",
        expression=expression,
        kind="speech",
        fps=fps,
        time=t,
        phone=phone,
        word=word,
        valid=rng.random(n) > 0.1,
        pose=rng.normal(size=(n, 6)),
        landmarks=rng.normal(size=(n, 20, 2)).astype(np.float32),
        mouths=mouths,
        alpha=alpha,
        timing=timing.to_dict(),
    )


def fill_features(w: SpeakerWriter) -> None:
    """What the analysis adds after the utterances: features and the selection's models."""
    pca = fit_mouth_pca(w.images, w.alpha, n_components=14, downsample=2)
    n = w.rows
    lm = np.stack([lips(cx=16, cy=12, a=10, b=5, ia=7, ib=(i % 5) * 0.8) for i in range(n)])
    geo = lip_geometry(lm, LAYOUT)
    vis = teeth_tongue(w.images, lm, LAYOUT, alphas=w.alpha)
    coeffs = pca.transform(w.images, w.alpha)
    w.set_features(pca=coeffs, geometry=geo, visibility=vis, landmarks=lm)
    valid = np.concatenate([np.asarray(u.columns["valid"]) for u in w.utterance_rows])
    w.set_models(pca, *selection_models(w.utterance_rows, coeffs, valid))


def build(target: Path, results: list[UtteranceResult]) -> Path:
    with SpeakerWriter(target, fps=25, mouth_size=(MW, MH), analysis={"aam": "test"}) as w:
        for r in results:
            w.add_utterance(utterance_rows(r))
        fill_features(w)
        return w.commit()


def litter(folder: Path, keep: set[str]) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name not in keep)


def test_store_write_open_equal(tmp_path: Path):
    results = [make_result("u1", 30, "neutral", 1), make_result("u2", 25, "smile", 2)]
    target = build(tmp_path / "anna", results)
    assert litter(tmp_path, {"anna"}) == []
    sp = open_speaker(target)
    f = sp.frames
    assert len(sp) == 55 and sp.utterances == ("u1", "u2") and sp.fps == 25.0 and sp.mouth_size == (MW, MH)
    np.testing.assert_array_equal(f.phone, np.concatenate([r.phone for r in results]))
    np.testing.assert_array_equal(f.word, np.concatenate([r.word for r in results]))
    np.testing.assert_array_equal(f.valid, np.concatenate([r.valid for r in results]))
    np.testing.assert_array_equal(f.pose, np.concatenate([r.pose for r in results]))
    np.testing.assert_array_equal(f.viseme, [PHONE_VISEME[p] for p in f.phone])
    assert list(f.expression[[0, 30]]) == ["neutral", "smile"]
    assert np.all(f.phone_seg >= 0)
    timing = sp.timing("u1")
    assert timing == results[0].timing_value()
    assert all(timing.phones[s].label == p for s, p in zip(f.phone_seg[:30], f.phone[:30], strict=True))
    assert f.phone_prev[0] == "sil" and f.phone_next[0] == "hh"
    images, alpha = sp.mouths(np.array([31, 2, 0]))
    np.testing.assert_array_equal(images[0], results[1].mouths[1])
    np.testing.assert_array_equal(images[1:], results[0].mouths[[2, 0]])
    assert alpha.shape == (3, MH, MW) and sp.meta.mouths["alpha"] == "shared"
    pca = sp.pca()
    np.testing.assert_allclose(f.pca, pca.transform(sp.images, sp.alpha), atol=1e-5)
    assert f.landmarks.shape == (55, 20, 2)
    m = sp.phone_distance().matrix
    assert m.shape == (43, 43) and np.allclose(m, m.T)
    assert sp.switching() is not None  # neutral and smile were both recorded
    assert sp.backgrounds().num_rows == 55 and sp.patterns().num_rows == 0
    d = info(sp)
    assert d["format_version"] == FORMAT_VERSION and d["frames"] == 55 and d["utterances"] == 2
    assert d["mouth_size"] == [MW, MH] and d["fps"] == 25.0
    assert sum(d["phones"].values()) == int(f.valid.sum()) == sum(d["visemes"].values())
    assert "aa" in d["missing_phones"] and "ae" not in d["missing_phones"]
    assert len(d["pca_explained_variance"]) == 14
    json.dumps(d)


def test_per_image_alpha_is_kept_when_masks_differ(tmp_path: Path):
    a2 = np.full((20, MH, MW), 255, np.uint8)
    a2[5:, :4] = 0
    results = [make_result("u1", 12, seed=1), make_result("u2", 20, seed=2, alpha=a2)]
    sp = open_speaker(build(tmp_path / "bob", results))
    assert sp.meta.mouths["alpha"] == "per_image" and sp.alpha.shape == (32, MH, MW)
    _, alpha = sp.mouths(np.arange(32))
    np.testing.assert_array_equal(alpha, np.concatenate([results[0].alpha, a2]))
    assert sp.switching() is None  # one expression only


def test_commit_is_atomic(tmp_path: Path):
    target = tmp_path / "anna"
    with pytest.raises(RuntimeError, match="boom"), SpeakerWriter(target, fps=25, mouth_size=(MW, MH)) as w:
        w.add_utterance(utterance_rows(make_result("u1", 10)))
        raise RuntimeError("boom")
    assert not target.exists() and litter(tmp_path, set()) == []

    build(target, [make_result("u1", 10), make_result("u2", 10)])
    with SpeakerWriter(target, fps=25, mouth_size=(MW, MH)) as w:
        for u in ("v1", "v2", "v3"):
            w.add_utterance(utterance_rows(make_result(u, 8)))
        fill_features(w)
        assert open_speaker(target).utterances == ("u1", "u2")  # the old one until commit
        w.commit()
    assert open_speaker(target).utterances == ("v1", "v2", "v3")
    assert litter(tmp_path, {"anna"}) == []

    with pytest.raises(KeyError), SpeakerWriter(target, fps=25, mouth_size=(MW, MH)) as w:
        w.add_utterance(utterance_rows(make_result("x", 8)))
        raise KeyError("crash while replacing")
    assert open_speaker(target).utterances == ("v1", "v2", "v3") and litter(tmp_path, {"anna"}) == []

    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not a speaker database"):
        SpeakerWriter(tmp_path / "docs", fps=25)


def test_replacing_without_rename_exchange(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    import talkinghead.database.writer as writer

    target = build(tmp_path / "anna", [make_result("u1", 6)])
    monkeypatch.setattr(writer, "_exchange", lambda a, b: False)  # e.g. a filesystem without renameat2
    build(target, [make_result("v1", 6), make_result("v2", 6)])
    assert open_speaker(target).utterances == ("v1", "v2") and litter(tmp_path, {"anna"}) == []


def test_bad_utterances_are_refused(tmp_path: Path):
    with (
        SpeakerWriter(tmp_path / "c", fps=30, mouth_size=(MW, MH)) as w,
        pytest.raises(InputError, match="fps"),
    ):
        w.add_utterance(utterance_rows(make_result("u1", 5)))
    with (
        SpeakerWriter(tmp_path / "c", fps=25, mouth_size=(64, 48)) as w,
        pytest.raises(InputError, match="32×24"),
    ):
        w.add_utterance(utterance_rows(make_result("u1", 5)))
    with SpeakerWriter(tmp_path / "c", fps=25, mouth_size=(MW, MH)) as w:
        w.add_utterance(utterance_rows(make_result("u1", 5)))
        with pytest.raises(InputError, match="twice"):
            w.add_utterance(utterance_rows(make_result("u1", 5)))
    assert litter(tmp_path, set()) == []


@pytest.fixture
def db(tmp_path: Path) -> Path:
    return build(tmp_path / "anna", [make_result("u1", 12, seed=3), make_result("u2", 9, seed=4)])


def edit_json(db: Path, **changes) -> None:
    meta = json.loads((db / "speaker.json").read_text())
    meta.update(changes)
    (db / "speaker.json").write_text(json.dumps(meta))


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (
            lambda db: (db / "frames.parquet").write_bytes((db / "frames.parquet").read_bytes()[:200]),
            "frames.parquet is unreadable",
        ),
        (lambda db: __import__("shutil").rmtree(db / "mouths.zarr"), "mouths.zarr is missing"),
        (
            lambda db: (db / "mouths.zarr" / "images" / "zarr.json").unlink(),
            "mouths.zarr/images/zarr.json is missing",
        ),
        (lambda db: edit_json(db, format_version=0), "older than"),
        (lambda db: edit_json(db, format_version=FORMAT_VERSION + 1), "upgrade talkinghead"),
        (lambda db: (db / "speaker.json").write_text("{not json"), "speaker.json is unreadable"),
        (lambda db: (db / "speaker.json").unlink(), "speaker.json is missing"),
        (lambda db: edit_json(db, frames=20), "rows"),
        (lambda db: (db / "models" / "pca.npz").unlink(), "pca model"),
        (
            lambda db: pq.write_table(
                pq.read_table(db / "frames.parquet").slice(0, 20), db / "frames.parquet"
            ),
            "20 rows",
        ),
    ],
)
def test_damaged_databases_say_what_to_do(db: Path, damage, message: str):
    damage(db)
    with pytest.raises(InputError, match=message) as e:
        open_speaker(db)
    assert str(db) in str(e.value)
    assert "talkinghead build" in str(e.value) or "upgrade" in str(e.value)


def test_missing_database(tmp_path: Path):
    with pytest.raises(InputError, match="no speaker database here"):
        open_speaker(tmp_path / "nobody")


def test_utterance_cache_round_trip(tmp_path: Path):
    cache = tmp_path / "cache"
    r = make_result("s1_bbaf2n", 14, "smile", seed=5)
    settings = {"mouth_size": [MW, MH], "aam": 3}
    path = save_utterance(cache, r, settings)
    assert path == cache_path(cache, r.source, settings) and path.name.startswith("s1_bbaf2n-")
    assert [p.name for p in cache.iterdir()] == [path.name]  # no temporary litter
    back = load_utterance(cache, r.source, settings)
    assert back is not None and back.utterance == r.utterance and back.expression == "smile"
    for name in ("time", "phone", "word", "valid", "pose", "landmarks", "mouths", "alpha", "frame"):
        np.testing.assert_array_equal(getattr(back, name), getattr(r, name))
    assert back.timing_value() == r.timing_value() and back.fps == r.fps
    assert load_utterance(cache, r.source, {**settings, "aam": 4}) is None
    (entry,) = list_finished(cache)
    assert entry.utterance == "s1_bbaf2n" and entry.frames == 14 and entry.path == path
    path.write_bytes(path.read_bytes()[:100])
    assert list_finished(cache) == ()
    with pytest.raises(InputError, match="delete it"):
        read_utterance(path)
