"""Rigid head pose per frame against a per-speaker 3D face mask (thesis sec. 2.2.1, 2.2.3, 4.2).

Pose estimation (:func:`estimate_poses`) has three methods; the default was chosen with
``benchmarks/normalize_stability.py`` (``--method``; figures in benchmarks/RESULTS.md).
``"weak-pnp"`` (the default) is a weak-perspective 2D reprojection fit (scaled orthographic PnP,
Gauss–Newton) started from the 3D Procrustes fit of MediaPipe's points: it uses the image
positions MediaPipe measures rather than its depth guess, matches the landmarks' camera model and
the mask's (whose depth is refined under the same model), and is vectorised over frames.
``"pnp"`` (``cv2.solvePnP``, full perspective) is a little steadier on strong head turns but worse
on GRID's frontal mouths, and depends on the assumed focal length. ``"procrustes"`` (the 3D fit
alone) is about as steady on frontal faces but less so on head turns.

Coordinates and conventions
---------------------------
* Mask coordinates: x to the right of the image, y down, z away from the camera (MediaPipe's and
  OpenCV's camera axes); origin at the centroid of the rigid points; units are pixels of a typical
  build frame (the median face size of the build), so a pose scale of 1 means "as large as usual".
* A pose maps a mask point ``P`` to camera coordinates ``Q = R P + T``. The camera is a pinhole
  with focal length ``f = max(width, height)`` pixels (≈ 53° horizontal field of view for a landscape
  frame; the focal length of real recordings is unknown, and at the distances of talking-head
  footage its value only trades depth ``T_z`` against scale) and principal point at the frame centre.
* Projection (see :func:`project`) is *weak perspective* by default: ``x = f Q_xy / T_z + c``,
  i.e. the whole face is scaled by the depth of its centre (the face is shallow next to its
  distance from the camera). MediaPipe's landmarks are themselves a weak-perspective shape.
  Full perspective (``x = f Q_xy / Q_z + c``) is used by the ``"pnp"`` estimator only.
* Euler angles: ``R = Rz(rz) · Ry(ry) · Rx(rx)``, right-handed about the camera axes, radians,
  0 = the mask's frontal orientation: ``rx`` nod (pitch; > 0 the head bows, chin down), ``ry`` turn
  (yaw; > 0 the nose turns to the image's left), ``rz`` tilt (roll; > 0 clockwise in the image).
* Known limit: a weak-perspective model cannot follow the perspective foreshortening of a close
  camera when the head nods strongly: on a strong bow (VidTIMIT's head turns) the rigid points still
  fit, but the mouth and chin are seen several pixels higher than the rigid mask predicts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.series import true_runs
from talkinghead.vision.landmarks import FaceTrack
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.rigid import euler_to_matrix, fit_frames, matrix_to_euler, similarity_fit

Method = Literal["weak-pnp", "procrustes", "pnp"]


def focal_length(frame_size: tuple[int, int]) -> float:
    """The assumed pinhole focal length in pixels: ``max(width, height)`` (≈ 53° horizontal field of
    view for landscape frames; see the module docstring)."""
    return float(max(frame_size))


@dataclass(frozen=True)
class Pose:
    """The head pose of one frame: ``Q = R P + T`` and the camera it projects through."""

    matrix: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)
    focal: float
    center: np.ndarray  # (2,) principal point, pixels
    perspective: bool = False

    @property
    def scale(self) -> float:
        """Pixels per mask unit at the face centre (``f / T_z``)."""
        return self.focal / float(self.translation[2])


@dataclass(frozen=True)
class Poses:
    """Head poses of the frames of one track.

    ``rotation`` (N, 3) Euler angles rx, ry, rz (rad, ``R = Rz Ry Rx``), ``matrix`` (N, 3, 3) the
    same rotations, ``translation`` (N, 3) ``T`` in mask units (``T_z = f / scale``: the depth at
    which the mask appears at the frame's size), ``valid`` (N,) bool; invalid frames are NaN.
    ``focal`` and ``center`` describe the pinhole camera; ``perspective`` says whether points project
    with their own depth (PnP) or the depth of the face centre (weak perspective, the default).
    ``residual`` (N,) RMS reprojection error of the rigid points in pixels (before smoothing).
    """

    rotation: np.ndarray
    matrix: np.ndarray
    translation: np.ndarray
    valid: np.ndarray
    focal: float
    center: np.ndarray
    perspective: bool
    residual: np.ndarray

    def __len__(self) -> int:
        return len(self.valid)

    def __getitem__(self, i: int) -> Pose:
        """The pose of frame ``i`` (raises InputError for a frame without a face)."""
        if not self.valid[i]:
            raise InputError(f"pose of frame {i}: no face was found in that frame")
        return Pose(
            matrix=self.matrix[i],
            translation=self.translation[i],
            focal=self.focal,
            center=self.center,
            perspective=self.perspective,
        )

    def take(self, index: slice | np.ndarray) -> Poses:
        """The poses of a subset of frames (slice, index or boolean array)."""
        return Poses(
            rotation=self.rotation[index],
            matrix=self.matrix[index],
            translation=self.translation[index],
            valid=self.valid[index],
            focal=self.focal,
            center=self.center,
            perspective=self.perspective,
            residual=self.residual[index],
        )

    @property
    def vector(self) -> np.ndarray:
        """(N, 6) pose parameters (rx, ry, rz, tx, ty, tz) as the thesis uses them (sec. 4.2)."""
        return np.concatenate([self.rotation, self.translation], axis=1)


def project(points: np.ndarray, pose: Pose) -> np.ndarray:
    """(K, 3) mask points → (K, 2) frame pixels under ``pose``."""
    q = np.asarray(points, np.float64) @ pose.matrix.T + pose.translation
    depth = q[:, 2:3] if pose.perspective else pose.translation[2]
    return pose.focal * q[:, :2] / depth + pose.center


def _frame_fits(
    track: FaceTrack, mask: FaceMask, method: Method
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weak-perspective fits (s, R, t_xy) of the frames with all rigid points, NaN elsewhere."""
    n = len(track)
    s = np.full(n, np.nan)
    rot = np.full((n, 3, 3), np.nan)
    t = np.full((n, 2), np.nan)
    ok = track.valid & np.isfinite(track.points[:, mask.rigid]).all(axis=(1, 2))
    if ok.any():
        src = mask.rigid_points.astype(np.float64)
        dst = track.points[ok][:, mask.rigid].astype(np.float64)
        if method == "procrustes":
            s[ok], rot[ok], t3 = similarity_fit(src, dst)
            t[ok] = t3[:, :2]
        else:
            s[ok], rot[ok], t[ok] = fit_frames(src, dst)
    return s, rot, t


def _pnp_poses(
    track: FaceTrack, mask: FaceMask, focal: float, center: np.ndarray, rot: np.ndarray, trans: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """cv2.solvePnP (Levenberg–Marquardt) of the mask's rigid points onto each frame's 2D rigid
    landmarks with a full-perspective pinhole camera, started from the weak-perspective pose."""

    k = np.array([[focal, 0, center[0]], [0, focal, center[1]], [0, 0, 1]], np.float64)
    obj = mask.rigid_points.astype(np.float64)
    rot, trans = rot.copy(), trans.copy()
    for i in np.flatnonzero(np.isfinite(trans[:, 0])):
        img = np.ascontiguousarray(track.points[i, mask.rigid, :2], np.float64)
        rvec, _ = cv2.Rodrigues(rot[i])
        ok, rvec, tvec = cv2.solvePnP(
            obj, img, k, None, rvec, trans[i].copy(), useExtrinsicGuess=True, flags=cv2.SOLVEPNP_ITERATIVE
        )
        if ok:
            rot[i] = cv2.Rodrigues(rvec)[0]
            trans[i] = tvec.ravel()
    return rot, trans


GATE = 3.0
"""Innovation gate (in standard deviations) of :func:`rts_smooth`: a measurement further than this
from the prediction is taken as real motion and the process noise is raised to follow it."""


def _noise_levels(x: np.ndarray, smoothness: float) -> tuple[np.ndarray, np.ndarray]:
    """Measurement variance r (robust spread of the second difference: 6 σ² for white noise) and
    process variance q = r / smoothness, per column."""
    d2 = x[2:] - 2 * x[1:-1] + x[:-2]
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0) * 1.4826
    r = np.maximum(mad**2 / 6.0, 1e-12)
    return r, r / smoothness


def rts_smooth(x: np.ndarray, smoothness: float, gate: float | None = GATE) -> np.ndarray:
    """Zero-lag smoothing of (N, D) signals: a constant-velocity Kalman filter and its
    Rauch–Tung–Striebel backward pass, independently per column.

    The measurement noise of each column is estimated from the data (robust spread of the
    second difference); ``smoothness`` = measurement variance / process (acceleration) variance,
    so larger is smoother; 0 returns ``x``. Being a forward–backward smoother it does not lag.
    Measurements beyond ``gate`` standard deviations of the prediction raise the process noise for
    that step (a manoeuvre: the head really moved), so fast turns are followed, not flattened.

    The default smoothness 2 was chosen with ``benchmarks/normalize_stability.py`` (``--smoothness``;
    figures in benchmarks/RESULTS.md): it reduces the image jitter of the normalized view on GRID s1
    and VidTIMIT. Footage converted to another frame rate by repeating frames (HDTF: 25 to 30 fps,
    every sixth frame twice) really stops and jumps, and smoothing adds jitter there; use
    ``smoothness=0`` for it.
    """
    x = np.asarray(x, np.float64)
    n, dim = x.shape
    if smoothness <= 0 or n < 3:
        return x.copy()
    r, q = _noise_levels(x, smoothness)
    f = np.array([[1.0, 1.0], [0.0, 1.0]])
    qm = np.array([[1 / 3, 1 / 2], [1 / 2, 1.0]])[None] * q[:, None, None]  # (D, 2, 2)
    xs = np.zeros((n, dim, 2))
    ps = np.zeros((n, dim, 2, 2))
    xp_all = np.zeros((n, dim, 2))
    pp_all = np.zeros((n, dim, 2, 2))
    state = np.stack([x[0], np.zeros(dim)], axis=1)
    cov = np.zeros((dim, 2, 2))
    cov[:, 0, 0] = r
    cov[:, 1, 1] = r * 10.0
    for i in range(n):
        if i > 0:
            state = state @ f.T
            prior = f @ cov @ f.T
            cov = prior + qm
            if gate is not None:  # manoeuvre: inflate the process noise where the data jumps
                nis = (x[i] - state[:, 0]) ** 2 / (cov[:, 0, 0] + r)
                cov = prior + qm * np.maximum(1.0, nis / gate**2)[:, None, None]
        xp_all[i], pp_all[i] = state, cov
        gain = cov[:, :, 0] / (cov[:, 0, 0] + r)[:, None]  # (D, 2)
        state = state + gain * (x[i] - state[:, 0])[:, None]
        cov = cov - gain[:, :, None] * cov[:, 0, None, :]
        xs[i], ps[i] = state, cov
    out = xs.copy()
    for i in range(n - 2, -1, -1):
        c = ps[i] @ f.T @ np.linalg.inv(pp_all[i + 1])
        out[i] = xs[i] + np.einsum("dij,dj->di", c, out[i + 1] - xp_all[i + 1])
    return out[:, :, 0]


def estimate_poses(
    track: FaceTrack,
    mask: FaceMask,
    frame_size: tuple[int, int],
    *,
    method: Method = "weak-pnp",
    smoothness: float = 2.0,
) -> Poses:
    """Head pose of every frame of ``track`` (``frame_size`` = (width, height) of its video).

    ``method``: ``"weak-pnp"`` (default) robust weak-perspective 2D reprojection fit of the mask's
    rigid points (:func:`fit_frames`); ``"procrustes"`` robust 3D similarity fit of MediaPipe's 3D
    points only; ``"pnp"`` cv2.solvePnP on the 2D points with full perspective (focal length
    :func:`focal_length`). Then each run of consecutive valid frames is smoothed without lag
    (:func:`rts_smooth` on the six pose parameters; ``smoothness=0`` switches it off).
    """
    w, h = frame_size
    if w <= 0 or h <= 0:
        raise InputError(f"frame_size: expected positive (width, height), got {frame_size}")
    if method not in ("weak-pnp", "procrustes", "pnp"):
        raise InputError(f"pose method: unknown {method!r}; use 'weak-pnp', 'procrustes' or 'pnp'")
    focal = focal_length(frame_size)
    center = np.array([w / 2.0, h / 2.0])
    s, rot, t = _frame_fits(track, mask, method)
    trans = np.concatenate([(t - center) / s[:, None], (focal / s)[:, None]], axis=1)
    if method == "pnp":
        rot, trans = _pnp_poses(track, mask, focal, center, rot, trans)
    valid = np.isfinite(trans).all(axis=1)
    resid = _residuals(track, mask, rot, trans, focal, center, method == "pnp")
    euler = np.full((len(track), 3), np.nan)
    euler[valid] = matrix_to_euler(rot[valid])
    params = np.concatenate([euler, trans], axis=1)
    for a, b in true_runs(valid):
        params[a:b] = rts_smooth(params[a:b], smoothness)
    matrix = np.full((len(track), 3, 3), np.nan)
    matrix[valid] = euler_to_matrix(params[valid, :3])
    return Poses(
        rotation=params[:, :3],
        matrix=matrix,
        translation=params[:, 3:],
        valid=valid,
        focal=focal,
        center=center,
        perspective=method == "pnp",
        residual=resid,
    )


def _residuals(
    track: FaceTrack,
    mask: FaceMask,
    rot: np.ndarray,
    trans: np.ndarray,
    focal: float,
    center: np.ndarray,
    perspective: bool,
) -> np.ndarray:
    """(N,) RMS 2D reprojection error of the rigid points (pixels), NaN without a pose."""
    q = np.einsum("nij,kj->nki", rot, mask.rigid_points.astype(np.float64)) + trans[:, None, :]
    depth = q[..., 2:3] if perspective else trans[:, None, 2:3]
    proj = focal * q[..., :2] / depth + center
    err = proj - track.points[:, mask.rigid, :2]
    return np.sqrt(np.mean(np.sum(err**2, axis=2), axis=1))


def motion(poses: Poses, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Speed and acceleration of the six pose parameters (thesis Eq. 4.2–4.13).

    Forward differences with Δt = 1/fps: ``v(i) = (p(i+1) − p(i)) / Δt`` and
    ``a(i) = (v(i+1) − v(i)) / Δt``, columns (rx, ry, rz, tx, ty, tz). Both are (N, 6); the last
    frame's speed and the last two frames' acceleration are undefined (NaN), as is anything next to
    a frame without a face.
    """
    if fps <= 0:
        raise InputError(f"fps: expected a positive frame rate, got {fps}")
    p = poses.vector
    dt = 1.0 / fps
    v = np.full_like(p, np.nan)
    a = np.full_like(p, np.nan)
    v[:-1] = (p[1:] - p[:-1]) / dt
    a[:-1] = (v[1:] - v[:-1]) / dt
    return v, a
