"""AAM of the lips (thesis sec. 2.3.1) on real mouth crops from GRID s1 dev.

Until ``vision.normalize`` exists the mouth images are stand-ins made here: similarity crops of GRID frames
(rotation and scale from the eye corners, the clip's median mouth centre, mouth ~60 px wide in 128x96) with
the MediaPipe FaceMesh lips mapped into them, 20 frames from each of three clips.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import data_path
from talkinghead.errors import InputError
from talkinghead.vision.aam import fitting, scheme, training
from talkinghead.vision.aam import model as aam_model

OUTER = [61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185]
INNER = [78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191]
CLIPS = ("bbaz4n", "pbbv7s", "lwbz4n")  # bilabial closures (b, p, m) and open vowels


def _crops(path, per_clip: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """``per_clip`` mouth crops (N, 96, 128, 3) of one video and their AAM landmarks (N, 20, 2)."""
    import av
    import cv2
    import mediapipe as mp

    frames = np.stack([f.to_ndarray(format="rgb24") for f in av.open(str(path)).decode(video=0)])
    wh = np.array([frames.shape[2], frames.shape[1]], float)
    pts = []
    with mp.solutions.face_mesh.FaceMesh(
        static_image_mode=False, refine_landmarks=True, max_num_faces=1
    ) as fm:
        for frame in frames:
            found = fm.process(frame).multi_face_landmarks
            pts.append(np.array([(q.x, q.y) for q in found[0].landmark]) * wh - 0.5 if found else None)
    keep = [t for t, p in enumerate(pts) if p is not None]
    pts_ok = np.stack([pts[t] for t in keep])
    left, right = pts_ok[:, [33, 133]].mean(1), pts_ok[:, [362, 263]].mean(1)
    dist = np.linalg.norm(right - left, axis=1)
    ux = (right - left) / dist[:, None]
    uy = np.stack([-ux[:, 1], ux[:, 0]], 1)
    rel = (pts_ok[:, 61] + pts_ok[:, 291]) / 2 - (left + right) / 2
    down = np.median(np.einsum("nk,nk->n", rel, uy) / dist)
    across = np.median(np.einsum("nk,nk->n", rel, ux) / dist)
    ratio = np.median(np.linalg.norm(pts_ok[:, 291] - pts_ok[:, 61], axis=1) / dist)
    images, lips = [], []
    for j in np.linspace(0, len(keep) - 1, per_clip).round().astype(int):
        s = 60.0 / (ratio * dist[j])
        origin = (left[j] + right[j]) / 2 + dist[j] * (across * ux[j] + down * uy[j])
        rot = np.stack([ux[j], uy[j]]) * s
        affine = np.hstack([rot, (np.array([64.0, 48.0]) - rot @ origin)[:, None]])
        images.append(cv2.warpAffine(frames[keep[j]], affine, (128, 96), flags=cv2.INTER_LINEAR))
        p = pts_ok[j] @ affine[:, :2].T + affine[:, 2]
        lips.append(scheme.lips_from_mediapipe(p[OUTER], p[INNER]))
    return np.stack(images), np.stack(lips)


@pytest.fixture(scope="module")
def mouths() -> tuple[np.ndarray, np.ndarray]:
    folder = data_path("grid_s1", "dev")
    parts = [_crops(folder / f"{name}.mpg") for name in CLIPS]
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


@pytest.fixture(scope="module")
def train(mouths) -> np.ndarray:
    images, lips = mouths
    return training.select_training_images(training.selection_features(images, lips), k=40)


@pytest.fixture(scope="module")
def model(mouths, train) -> aam_model.AAM:
    images, lips = mouths
    return aam_model.build(images[train], lips[train])


def _dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)


# --- no data needed ---------------------------------------------------------------------------------


def _ellipse_contour(cx: float, cy: float, a: float, b: float) -> np.ndarray:
    """A MediaPipe-ordered 20-point contour: left corner, lower lip, right corner, upper lip."""
    t = np.pi - np.arange(20) * (2 * np.pi / 20)  # from the left corner (angle π) along the lower lip first
    return np.stack([cx + a * np.cos(t), cy + b * np.sin(t)], axis=1)


def test_lips_from_mediapipe_keeps_corners_and_centres_in_scheme_order():
    outer = _ellipse_contour(64, 48, 30, 12)
    inner = _ellipse_contour(64, 48, 26, 4)
    lm = scheme.lips_from_mediapipe(outer, inner)
    assert lm.shape == (20, 2)
    np.testing.assert_allclose(lm[scheme.LEFT_CORNER], outer[0])
    np.testing.assert_allclose(lm[scheme.RIGHT_CORNER], outer[10])
    np.testing.assert_allclose(lm[scheme.OUTER_LOWER_MID], outer[5])
    np.testing.assert_allclose(lm[scheme.OUTER_UPPER_MID], outer[15])
    np.testing.assert_allclose(
        lm[[scheme.INNER_LEFT, scheme.INNER_LOWER_MID, scheme.INNER_RIGHT, scheme.INNER_UPPER_MID]],
        inner[[0, 5, 10, 15]],
    )
    assert (lm[1:6, 1] > 48).all() and (lm[7:12, 1] < 48).all()  # lower lip below, upper above (y down)
    assert (np.diff(lm[0:7, 0]) > 0).all() and (np.diff(lm[6:12, 0]) < 0).all()
    batch = scheme.lips_from_mediapipe(np.stack([outer, outer + 1]), np.stack([inner, inner + 1]))
    np.testing.assert_allclose(batch[1], lm + 1)
    w, h_out, h_in = scheme.mouth_measures(lm)
    assert w == pytest.approx(60) and h_out == pytest.approx(24) and h_in == pytest.approx(8)
    with pytest.raises(InputError):
        scheme.lips_from_mediapipe(outer[:10], inner[:10])


def test_triangulation_covers_the_mean_shape_without_flips():
    outer = _ellipse_contour(0, 0, 30, 12)
    lm = scheme.lips_from_mediapipe(outer, _ellipse_contour(0, 0, 26, 4))
    pts = aam_model._all_points(lm, aam_model._margin_matrix(0.3, 0.08))
    tri = pts[scheme.lip_triangles()]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    assert (np.sign(area) == np.sign(area[0])).all()
    hull = np.abs(area).sum() / 2
    margin = pts[20:]
    poly = 0.5 * abs(
        np.dot(margin[:, 0], np.roll(margin[:, 1], -1)) - np.dot(margin[:, 1], np.roll(margin[:, 0], -1))
    )
    assert hull == pytest.approx(poly, rel=1e-9)  # the triangles tile the margin polygon exactly


def test_selection_is_diverse_and_deterministic():
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(500, 4))
    feats[:5] += 50  # failed detections: clipped, so they cannot take every slot
    a = training.select_training_images(feats, k=40)
    assert len(set(a.tolist())) == 40
    np.testing.assert_array_equal(a, training.select_training_images(feats, k=40))
    assert np.isin(np.arange(5), a).sum() <= 1
    spread = feats[a, 1:].std(axis=0) / feats[5:, 1:].std(axis=0)
    assert (spread > 1.2).all()  # farther apart than a random draw


# --- on real mouth images -----------------------------------------------------------------------------


def test_selection_covers_open_and_closed_mouths(mouths, train):
    _, lips = mouths
    inner = scheme.mouth_measures(lips)[:, 2]
    assert inner[train].min() <= np.percentile(inner, 10)
    assert inner[train].max() >= np.percentile(inner, 90)


def test_fit_on_a_training_image_recovers_its_landmarks(mouths, train, model):
    images, lips = mouths
    res = fitting.fit_many(model, images[train], lips[train])
    err = _dist(res.landmarks, lips[train]).mean(axis=1)
    assert np.median(err) < 0.5
    assert res.landmarks.shape == (len(train), 20, 2) and res.pose.shape == (len(train), 4)
    assert np.isfinite(res.error).all() and (res.error < 0.1).all()
    one = fitting.fit(model, images[train[0]], lips[train[0]])
    np.testing.assert_allclose(one.landmarks[0], res.landmarks[0], atol=1e-3)
    assert one.pose[0, 2] == pytest.approx(1.0, abs=0.15)  # normalized images: scale ~1, angle ~0
    assert abs(one.pose[0, 3]) < 0.15


def test_fit_from_perturbed_shapes_converges(mouths, train, model):
    images, lips = mouths
    rng = np.random.default_rng(1)
    test = np.setdiff1d(np.arange(len(images)), train)
    ref = fitting.fit_many(model, images[test], lips[test]).landmarks
    centre = lips[test].mean(axis=1, keepdims=True)
    ang = rng.normal(0, 0.04, len(test))
    rot = np.stack([np.stack([np.cos(ang), -np.sin(ang)], -1), np.stack([np.sin(ang), np.cos(ang)], -1)], -2)
    scale = rng.uniform(0.95, 1.05, (len(test), 1, 1))
    start = centre + scale * np.einsum("nij,npj->npi", rot, lips[test] - centre)
    start += rng.normal(0, 1.5, (len(test), 1, 2)) + rng.normal(0, 0.7, start.shape)
    res = fitting.fit_many(model, images[test], start)
    before = _dist(start, ref).mean()
    after = _dist(res.landmarks, ref).mean()
    assert before > 1.5
    assert after < 0.25 * before


def test_refinement_corrections_decrease(mouths, train):
    images, lips = mouths
    ref = training.refine(images[train], lips[train], max_iter=6, tol=0.05)
    corr = ref.corrections[:, 0]
    assert corr[0] > 0.1
    assert corr[-1] < 0.5 * corr[0]
    assert ref.trajectories.shape == (len(corr) + 1, len(train), 20, 2)
    np.testing.assert_allclose(ref.trajectories[-1], ref.landmarks)
    # the refined model reproduces its (refined) training landmarks closely
    res = fitting.fit_many(ref.model, images[train], ref.landmarks)
    assert _dist(res.landmarks, ref.landmarks).mean() < 0.1


def test_save_load_round_trip(tmp_path, model, mouths):
    path = tmp_path / "lips.npz"
    model.save(path)
    back = aam_model.AAM.load(path)
    for field in (
        "mean_shape",
        "shape_modes",
        "texture_modes",
        "combined_modes",
        "warp",
        "update",
        "triangles",
    ):
        np.testing.assert_array_equal(getattr(back, field), getattr(model, field))
        assert getattr(back, field).dtype == getattr(model, field).dtype
    images, lips = mouths
    a = fitting.fit_many(model, images[:5], lips[:5])
    b = fitting.fit_many(back, images[:5], lips[:5])
    np.testing.assert_array_equal(a.landmarks, b.landmarks)
    (tmp_path / "bad.npz").write_bytes(b"not a model")
    with pytest.raises(InputError):
        aam_model.AAM.load(tmp_path / "bad.npz")


def test_open_and_closed_mouths_have_different_inner_heights(mouths, model):
    images, lips = mouths
    inner_mp = scheme.mouth_measures(lips)[:, 2]
    closed, opened = np.argsort(inner_mp)[:3], np.argsort(inner_mp)[-3:]
    res = fitting.fit_many(model, images[np.r_[closed, opened]], lips[np.r_[closed, opened]])
    inner = scheme.mouth_measures(res.landmarks)[:, 2]
    assert (inner[:3] < 1.5).all()
    assert (inner[3:] > 6.0).all()


def test_small_protocol_reports_errors(mouths):
    images, lips = mouths
    res = training.protocol(images, lips, n_train=20, n_test=20, max_iter=3)
    assert len(set(res.train.tolist()) | set(res.test.tolist())) == 40
    for stats in (res.manual_error, res.detection_error, res.detection_error_unrefined):
        assert 0 < stats["mean"] < 3 and stats["max"] >= stats["mean"]
    assert res.ground_truth.shape == (20, 20, 2)


# --- inner-lip contact (settle_inner_lips) ----------------------------------------------------------------


def _rotated(points: np.ndarray, degrees: float, centre=(64.0, 48.0)) -> np.ndarray:
    a = np.deg2rad(degrees)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (np.asarray(points) - centre) @ rot.T + centre


def test_inner_gaps_measure_along_the_mouth_normal():
    lm = scheme.lips_from_mediapipe(_ellipse_contour(64, 48, 30, 12), _ellipse_contour(64, 48, 26, 4))
    gaps = scheme.inner_gaps(lm)
    assert gaps[1] == pytest.approx(8.0, abs=1e-9)  # centre column: the inner ellipse's full height
    assert 0 < gaps[0] < 8 and gaps[0] == pytest.approx(gaps[2], abs=1e-9)  # half-lip columns, symmetric
    assert np.allclose(scheme.inner_gaps(_rotated(lm, 17.0)), gaps)  # a tilted mouth measures the same
    crossed = lm.copy()
    crossed[scheme.INNER_LOWER_COLS, 1] -= 10.0  # lower inner points above the upper ones
    assert (scheme.inner_gaps(crossed) < 0).all()


def test_darkest_point_finds_a_blurred_crease_to_a_tenth_of_a_pixel():
    import cv2

    y = np.arange(96, dtype=float)[:, None]
    crease = 47.3
    lum = 180.0 - 90.0 * np.exp(-0.5 * ((y - crease) / 1.2) ** 2)
    img = np.repeat(np.repeat(lum, 128, axis=1)[..., None], 3, axis=2)
    img = cv2.GaussianBlur(img, (0, 0), 0.5).clip(0, 255).astype(np.uint8)[None]
    upper = np.array([[[40.0, 45.1], [64.0, 44.0], [88.0, 46.2]]])
    lower = np.array([[[40.0, 50.0], [64.0, 51.5], [88.0, 48.0]]])
    found = fitting._darkest_points(img, upper, lower, samples=17)
    assert np.abs(found[0, :, 1] - crease).max() < 0.1
    assert np.allclose(found[0, :, 0], [40.0, 64.0, 88.0])


def test_settle_collapses_an_opened_closure_onto_the_crease(mouths):
    images, lips = mouths
    closed = np.argsort(scheme.mouth_measures(lips)[:, 2])[:6]  # MediaPipe: lips in contact
    assert (scheme.inner_gaps(lips[closed]) < 1.0).all()
    # the bias of an AAM whose training set labelled closures open: lower inner lip 2 px too low
    biased = lips[closed].copy()
    biased[:, scheme.INNER_LOWER_COLS, 1] += 2.0
    assert (scheme.mouth_measures(biased)[:, 2] > 1.5).all()
    settled = fitting.settle_inner_lips(images[closed], biased, lips[closed])
    assert (scheme.mouth_measures(settled)[:, 2] < 1.0).all()
    assert np.allclose(
        np.delete(settled, scheme.INNER_LOWER_COLS.tolist() + scheme.INNER_UPPER_COLS.tolist(), 1),
        np.delete(biased, scheme.INNER_LOWER_COLS.tolist() + scheme.INNER_UPPER_COLS.tolist(), 1),
    )
    # the collapsed contour lies on the crease: darker than where the biased lower lip was
    lum = images[closed].astype(float) @ np.array([0.299, 0.587, 0.114])

    def at(points: np.ndarray) -> np.ndarray:
        ij = np.rint(points).astype(int)
        return lum[np.arange(len(lum))[:, None], ij[..., 1], ij[..., 0]]

    centre = (settled[:, scheme.INNER_LOWER_COLS] + settled[:, scheme.INNER_UPPER_COLS]) / 2
    assert (at(centre) < at(biased[:, scheme.INNER_LOWER_COLS])).mean() >= 0.8
    # … and where MediaPipe has the lips meet (the biased pair's midpoint would be 1 px below it)
    contact = (lips[closed][:, scheme.INNER_LOWER_COLS] + lips[closed][:, scheme.INNER_UPPER_COLS]) / 2
    assert np.abs(centre - contact).max() < 0.8


def test_settle_keeps_open_mouths_and_a_more_open_reference(mouths, model):
    images, lips = mouths
    opened = np.argsort(scheme.mouth_measures(lips)[:, 2])[-6:]
    fitted = fitting.fit_many(model, images[opened], lips[opened]).landmarks
    assert np.array_equal(fitting.settle_inner_lips(images[opened], fitted, lips[opened]), fitted)
    wider = lips[opened].copy()
    wider[:, scheme.INNER_LOWER_COLS, 1] += 3.0
    assert np.array_equal(fitting.settle_inner_lips(images[opened], fitted, wider), fitted)
    # a reference that sees the lips meet closes them, whatever the fit says
    shut = lips[opened].copy()
    shut[:, scheme.INNER_LOWER_COLS] = shut[:, scheme.INNER_UPPER_COLS]
    assert (scheme.mouth_measures(fitting.settle_inner_lips(images[opened], fitted, shut))[:, 2] < 1e-6).all()


def test_settle_checks_its_inputs():
    img = np.zeros((2, 96, 128, 3), np.uint8)
    lm = np.zeros((2, 20, 2))
    with pytest.raises(InputError):
        fitting.settle_inner_lips(img, lm, lm[:1])
    with pytest.raises(InputError):
        fitting.settle_inner_lips(img, lm[:, :12], lm[:, :12])
    assert fitting.settle_inner_lips(img[:0], lm[:0], lm[:0]).shape == (0, 20, 2)
