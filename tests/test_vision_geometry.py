"""The analysis geometry chain on small slices of real recordings: video → landmarks → pose → normalize.

Skipped with a reason when the shared recordings are absent (see conftest.py). Landmark tracks are
computed once per clip slice (cached by path and length) so the whole file stays well under a minute.
"""

from __future__ import annotations

import itertools
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import pytest

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import (
    LIPS_INNER,
    LIPS_OUTER,
    MOUTH_CORNERS,
    N_LANDMARKS,
    NOSE_BASE,
    RIGID,
    FaceTrack,
    LandmarkDetector,
    closed_mouth,
    eye_openness,
)
from talkinghead.vision.mask import build_mask
from talkinghead.vision.normalize import Normalizer, ViewSpec
from talkinghead.vision.pose import Poses, estimate_poses, motion, rts_smooth
from talkinghead.vision.rigid import euler_to_matrix, matrix_to_euler
from talkinghead.vision.video import probe, read_frames

GRID_CLIP = "bbaz4n.mpg"


@lru_cache(maxsize=8)
def _frames(path: Path, n: int) -> tuple[np.ndarray, ...]:
    return tuple(itertools.islice(read_frames(path), n))


@lru_cache(maxsize=8)
def _track(path: Path, n: int) -> FaceTrack:
    with LandmarkDetector() as det:
        return det.track(_frames(path, n))


def _chain(path: Path, n: int) -> tuple[FaceTrack, Normalizer, Poses, tuple[np.ndarray, ...]]:
    frames = _frames(path, n)
    track = _track(path, n)
    mask = build_mask([track])
    h, w = frames[0].shape[:2]
    return track, Normalizer(mask), estimate_poses(track, mask, (w, h)), frames


# --- video ----------------------------------------------------------------------------------------


def test_probe_and_decode_grid(grid_dev: Path) -> None:
    path = grid_dev / GRID_CLIP
    info = probe(path)
    assert (info.width, info.height, info.fps, info.has_audio) == (360, 288, 25.0, True)
    assert 70 <= info.frames <= 80 and info.duration == pytest.approx(3.0, abs=0.2)
    frames = _frames(path, 10)
    assert len(frames) == 10
    assert frames[0].shape == (288, 360, 3) and frames[0].dtype == np.uint8


def test_bad_video_inputs_raise_input_error(tmp_path: Path, vidtimit: Path) -> None:
    with pytest.raises(InputError, match="no such video"):
        probe(tmp_path / "missing.mp4")
    with pytest.raises(InputError, match="no such video"):
        next(read_frames(tmp_path / "missing.mp4"))
    with pytest.raises(InputError, match="folder"):
        probe(tmp_path)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(np.random.default_rng(0).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="not a readable video"):
        probe(junk)
    # a real H.264 file with garbage in the middle of its stream: decodes, then fails mid-way
    data = bytearray((vidtimit / "head.mp4").read_bytes())
    start = len(data) // 3
    data[start : start + 20000] = np.random.default_rng(1).integers(0, 256, 20000, dtype=np.uint8).tobytes()
    corrupt = tmp_path / "corrupt.mp4"
    corrupt.write_bytes(bytes(data))
    with pytest.raises(InputError, match="corrupt"):
        for _ in read_frames(corrupt):
            pass


def test_audio_only_file_has_no_video_stream(tmp_path: Path, vidtimit: Path) -> None:
    with pytest.raises(InputError, match="no video stream"):
        probe(vidtimit / "sa1.wav")


# --- landmarks ------------------------------------------------------------------------------------


def test_landmarks_found_on_grid(grid_dev: Path) -> None:
    track = _track(grid_dev / GRID_CLIP, 30)
    assert track.points.shape == (30, N_LANDMARKS, 3) and track.points.dtype == np.float32
    assert track.valid.all() and (track.faces == 1).all()
    p = track.points
    assert (p[..., 0] > 0).all() and (p[..., 0] < 360).all()
    assert (p[..., 1] > 0).all() and (p[..., 1] < 288).all()
    # contours start at the left mouth corner; the mouth lies below the nose, inside the face
    assert (p[:, LIPS_OUTER[0], 0] < p[:, LIPS_OUTER[10], 0]).all()
    assert (p[:, LIPS_INNER[0], 0] < p[:, LIPS_INNER[10], 0]).all()
    assert (p[:, MOUTH_CORNERS, 1].mean(axis=1) > p[:, NOSE_BASE, 1]).all()
    width = np.linalg.norm(p[:, 291, :2] - p[:, 61, :2], axis=1)
    assert 25 < np.median(width) < 60  # GRID s1: a ~40 px mouth
    # the tracker is smooth on a steady head: rigid points move < 2 px frame to frame
    assert np.median(np.abs(np.diff(p[:, RIGID, :2], axis=0))) < 1.0


def test_eye_openness_falls_in_a_blink(vidtimit: Path) -> None:
    """VidTIMIT fadg0 blinks at the start of sa1 (frames 5–8, lids shut at 6–7): there the openness
    falls to under a third of her open eyes' (frames 0–3, 11–13), and it is free of the face's size."""
    track = _track(vidtimit / "sa1.mp4", 14)
    eyes = eye_openness(track.points)
    open_eyes = np.median(eyes[[0, 1, 2, 3, 11, 12, 13]])
    assert 0.2 < open_eyes < 0.5 and eyes[6] < open_eyes / 3 and eyes[7] < open_eyes / 3
    assert np.allclose(eye_openness(track.points * 2.0), eyes)
    assert np.isnan(eye_openness(np.full((1, N_LANDMARKS, 3), np.nan))).all()


def test_frames_without_a_face_are_invalid_not_fatal(grid_dev: Path) -> None:
    face = _frames(grid_dev / GRID_CLIP, 3)
    black = np.zeros_like(face[0])
    blank = np.full_like(face[0], 200)
    with LandmarkDetector() as det:
        track = det.track([black, face[0], face[1], blank, face[2]])
    assert track.valid.tolist() == [False, True, True, False, True]
    assert track.faces.tolist() == [0, 1, 1, 0, 1]
    assert np.isnan(track.points[~track.valid]).all() and np.isfinite(track.points[track.valid]).all()
    # a track with such gaps still gets poses; the gap frames have none
    mask = build_mask([_track(grid_dev / GRID_CLIP, 30)])
    poses = estimate_poses(track, mask, (360, 288))
    assert poses.valid.tolist() == track.valid.tolist()
    with pytest.raises(InputError, match="no face"):
        poses[0]


def test_two_faces_keep_the_largest(grid_dev: Path) -> None:
    frames = _frames(grid_dev / GRID_CLIP, 3)
    canvas = []
    for f in frames:
        small = cv2.resize(f, None, fx=0.6, fy=0.6)[:, :220]
        c = np.zeros((288, 580, 3), np.uint8)
        c[:, :360] = f
        c[50 : 50 + small.shape[0], 360 : 360 + small.shape[1]] = small
        canvas.append(c)
    with LandmarkDetector() as det:
        track = det.track(canvas)
    assert (track.faces == 2).all() and track.valid.all()
    assert (track.points[:, :, 0].mean(axis=1) < 300).all()  # the full-size face on the left


def test_detector_rejects_non_rgb_frames() -> None:
    with LandmarkDetector() as det, pytest.raises(InputError, match="RGB"):
        det.detect(np.zeros((10, 10), np.uint8))


# --- pose -----------------------------------------------------------------------------------------


def test_pose_of_frontal_grid_frames_is_near_zero(grid_dev: Path) -> None:
    _, _, poses, _ = _chain(grid_dev / GRID_CLIP, 30)
    assert poses.valid.all()
    assert poses.rotation.shape == (30, 3) and poses.matrix.shape == (30, 3, 3)
    assert np.abs(np.rad2deg(poses.rotation)).max() < 10.0
    assert np.allclose(poses.matrix, euler_to_matrix(poses.rotation))
    assert np.nanmedian(poses.residual) < 1.0  # px: the mask fits the rigid points
    # T_z is the depth at which the mask appears at the frame's size: f / scale, scale ≈ 1
    assert 0.8 < poses.focal / np.median(poses.translation[:, 2]) < 1.25


def test_vidtimit_head_rotation_yaw_range(vidtimit: Path) -> None:
    _, _, poses, _ = _chain(vidtimit / "head.mp4", 100)  # looks ahead, then turns ~45°
    assert poses.valid.mean() > 0.95
    yaw = np.rad2deg(poses.rotation[poses.valid, 1])
    assert np.ptp(yaw) > 15.0
    assert np.abs(yaw[:10]).max() < 10.0  # starts frontal
    # the estimate is smooth: frame-to-frame yaw steps stay well below the turn's size
    assert np.abs(np.diff(yaw)).max() < 8.0


def test_motion_is_forward_differences() -> None:
    n, fps = 6, 25.0
    rot = np.stack([np.arange(n) * 0.01, np.arange(n) ** 2 * 0.001, np.zeros(n)], axis=1)
    trans = np.stack([np.arange(n) * 2.0, np.zeros(n), np.full(n, 300.0)], axis=1)
    poses = Poses(
        rotation=rot,
        matrix=euler_to_matrix(rot),
        translation=trans,
        valid=np.ones(n, bool),
        focal=360.0,
        center=np.array([180.0, 144.0]),
        perspective=False,
        residual=np.zeros(n),
    )
    v, a = motion(poses, fps)
    assert v.shape == a.shape == (n, 6)
    assert np.allclose(v[:-1, 0], 0.01 * fps) and np.allclose(v[:-1, 3], 2.0 * fps)  # Eq. 4.2, 4.8
    assert np.allclose(v[:-1, 1], (2 * np.arange(n - 1) + 1) * 0.001 * fps)  # Eq. 4.3
    assert np.allclose(a[:-2, 1], 0.002 * fps**2) and np.allclose(a[:-2, 0], 0.0)  # Eq. 4.6, 4.5
    assert np.isnan(v[-1]).all() and np.isnan(a[-2:]).all()
    with pytest.raises(InputError, match="fps"):
        motion(poses, 0)


def test_euler_round_trip_and_zero_lag_smoothing() -> None:
    rng = np.random.default_rng(0)
    angles = rng.uniform(-0.8, 0.8, (50, 3))
    assert np.allclose(matrix_to_euler(euler_to_matrix(angles)), angles)
    ramp = np.stack([np.linspace(0, 10, 80), np.linspace(5, -5, 80)], axis=1)
    noisy = ramp + rng.normal(0, 0.3, ramp.shape)
    smooth = rts_smooth(noisy, 2.0)
    assert np.abs(np.mean(smooth - ramp, axis=0)).max() < 0.1  # no lag on a constant velocity
    assert np.std(smooth - ramp) < 0.6 * np.std(noisy - ramp)
    assert np.array_equal(rts_smooth(noisy, 0.0), noisy)


def test_bad_pose_inputs_raise_input_error(grid_dev: Path) -> None:
    track = _track(grid_dev / GRID_CLIP, 30)
    mask = build_mask([track])
    with pytest.raises(InputError, match="frame_size"):
        estimate_poses(track, mask, (0, 288))
    with pytest.raises(InputError, match="method"):
        estimate_poses(track, mask, (360, 288), method="magic")  # type: ignore[arg-type]
    empty = track[np.zeros(len(track), bool)]
    with pytest.raises(InputError, match="mask"):
        build_mask([empty])


# --- normalize ------------------------------------------------------------------------------------


def test_normalized_view_geometry(grid_dev: Path) -> None:
    track, nz, poses, frames = _chain(grid_dev / GRID_CLIP, 30)
    rgb, alpha = nz.normalize(frames[0], poses[0])
    assert rgb.shape == (96, 128, 3) and rgb.dtype == np.uint8
    assert alpha.shape == (96, 128) and alpha.dtype == np.float32
    assert alpha.min() >= 0.0 and alpha.max() == pytest.approx(1.0)
    assert alpha[0].max() == 0 and alpha[:, 0].max() == 0  # soft edge, nose not included
    # landmarks in view coordinates: closed neutral mouth ~60 px wide, nose base above the mouth
    corners = []
    for i in np.flatnonzero(closed_mouth(track.points)):
        corners.append(nz.to_view(track.points[i, MOUTH_CORNERS], poses[i]))
    if corners:
        width = np.median([np.linalg.norm(c[1] - c[0]) for c in corners])
        assert 50 < width < 70
    nose = np.array([nz.to_view(track.points[i, [NOSE_BASE]], poses[i])[0] for i in range(30)])
    assert (nose[:, 1] < 48).all() and np.abs(nose[:, 0] - 63.5).max() < 8
    assert nose.std(axis=0).max() < 1.0  # a rigid point stays put in the view


def test_normalize_paste_round_trip(grid_dev: Path, hdtf: Path) -> None:
    for path, n in ((grid_dev / GRID_CLIP, 30), (hdtf / "Obama_clip1.mp4", 30)):
        _, nz, poses, frames = _chain(path, n)
        for i in (0, n // 2, n - 1):
            frame = frames[i]
            rgb, alpha = nz.normalize(frame, poses[i])
            back = nz.paste(frame, rgb, alpha, poses[i])
            assert back.shape == frame.shape and back.dtype == np.uint8
            err = np.abs(back.astype(np.int16) - frame).max(axis=2)
            touched = err > 0
            assert touched.any()
            assert err.mean() < 0.3 and np.percentile(err[touched], 95) < 12, path.name
            # only the lower face is pasted: nothing above the nose base, nothing far below the mouth
            ys, _ = np.nonzero(touched)
            track = _track(path, n)
            assert ys.min() >= track.points[i, NOSE_BASE, 1] - 2
            assert ys.max() <= track.points[i, 152, 1] + 10


def test_paste_puts_another_mouth_where_the_mouth_is(grid_dev: Path) -> None:
    track, nz, poses, frames = _chain(grid_dev / GRID_CLIP, 30)
    rgb, alpha = nz.normalize(frames[5], poses[5])
    marked = rgb.copy()
    marked[:] = (255, 0, 255)
    out = nz.paste(frames[20], marked, alpha, poses[20])
    changed = np.abs(out.astype(np.int16) - frames[20]).max(axis=2) > 100
    ys, xs = np.nonzero(changed)
    mouth = track.points[20, MOUTH_CORNERS, :2].mean(axis=0)
    assert abs(np.median(xs) - mouth[0]) < 6 and abs(np.median(ys) - mouth[1]) < 15
    # view → frame → view is the identity for points of the lower face
    uv = np.array([[64.0, 40.0], [40.0, 60.0], [90.0, 70.0]])
    xy = nz.from_view(uv, poses[20])
    assert np.allclose(nz.to_view(xy, poses[20]), uv, atol=0.3)


def test_normalize_follows_a_head_turn(vidtimit: Path) -> None:
    """On the VidTIMIT turn, the nose base stays within a few px in the view while the head turns."""
    track, nz, poses, frames = _chain(vidtimit / "head.mp4", 100)
    ok = np.flatnonzero(poses.valid)
    nose = np.array([nz.to_view(track.points[i, [NOSE_BASE]], poses[i])[0] for i in ok])
    frame_nose = track.points[ok, NOSE_BASE, :2]
    assert np.ptp(frame_nose[:, 0]) > 20  # it moves in the frame
    assert np.sqrt(np.mean(np.sum((nose - np.median(nose, axis=0)) ** 2, axis=1))) < 2.5
    _, alpha = nz.normalize(frames[ok[-1]], poses[ok[-1]])
    assert alpha.max() > 0.9


def test_bad_normalize_inputs_raise_input_error(grid_dev: Path) -> None:
    _, nz, poses, frames = _chain(grid_dev / GRID_CLIP, 30)
    with pytest.raises(InputError, match="frame"):
        nz.normalize(frames[0].astype(np.float32), poses[0])
    rgb, alpha = nz.normalize(frames[0], poses[0])
    with pytest.raises(InputError, match="mouth image"):
        nz.paste(frames[0], rgb[:, :64], alpha, poses[0])
    with pytest.raises(InputError, match="points"):
        nz.to_view(np.zeros((3, 4)), poses[0])
    with pytest.raises(InputError, match="too small"):
        ViewSpec(width=4, height=4)
    with pytest.raises(InputError, match="lower face"):
        Normalizer(nz.mask, ViewSpec(width=8, height=8, mouth_width=1.0))
