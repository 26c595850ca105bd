"""Rigid head pose per frame against a per-speaker 3D face mask (thesis sec. 2.2.1, 2.2.3, 4.2).

The thesis scans the speaker's head (Cyberware) and solves the perspective-n-point problem between
the scan's feature points and the detected 2D points. We have no scanner, but MediaPipe's face mesh
is a dense 3D shape per frame, so the *mask* is the speaker's own mean face mesh: the average of
many near-frontal frames after Procrustes alignment on points that do not move with speech
(:data:`~talkinghead.vision.landmarks.RIGID`), turned to a canonical frontal orientation, with its
depth then refined from the 2D landmarks of all frames (structure from motion: MediaPipe's own
depth guess is off by several pixels, which matters once the head turns).

Pose estimation (:func:`estimate_poses`) was measured three ways with
``benchmarks/normalize_stability.py`` (20 GRID s1 training clips; the VidTIMIT fadg0 head turns),
all with the same mask and smoothing: nose-base spread in the view / image jitter of the nose /
closed-mouth corner spread (left, right), px of the 128×96 view:

    method       GRID: nose / jitter / corners L R     VidTIMIT: jitter
    weak-pnp     0.36 / 0.25 / 1.50 1.18               0.57
    procrustes   0.37 / 0.25 / 1.47 1.12               0.62
    pnp          0.39 / 0.25 / 1.57 1.30               0.53

``"weak-pnp"`` (the default) is a weak-perspective 2D reprojection fit (scaled orthographic PnP,
Gauss–Newton) started from the 3D Procrustes fit of MediaPipe's points: it uses the image
positions MediaPipe measures rather than its depth guess, matches the landmarks' camera model and
the mask's (whose depth is refined under the same model), and is vectorised over frames.
``"pnp"`` (``cv2.solvePnP``, full perspective) is a little steadier on strong head turns but worse
on GRID's frontal mouths, and depends on the assumed focal length.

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
  camera when the head nods strongly: on VidTIMIT at 25–30° of bow the rigid points fit to < 1 px
  but the mouth and chin are seen 7–9 px higher than the rigid mask predicts.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import N_LANDMARKS, RIGID, FaceTrack, closed_mouth

MIRROR_PAIRS = np.array(
    [
        (33, 263), (133, 362), (54, 284), (21, 251), (162, 389), (127, 356), (108, 337), (69, 299),
        (98, 327), (234, 454), (93, 323), (132, 361), (58, 288), (172, 397), (136, 365), (150, 379),
        (149, 378), (176, 400), (148, 377), (61, 291), (78, 308), (50, 280), (205, 425), (187, 411),
    ],
    np.intp,
)  # fmt: skip
"""Left/right mirror landmark pairs of the face mesh; their midpoints span the face's plane of
symmetry, which fixes the frontal yaw and roll of the mask."""

Method = Literal["weak-pnp", "procrustes", "pnp"]


# --- small rotation helpers (vectorised over frames) ----------------------------------------------


def euler_to_matrix(angles: np.ndarray) -> np.ndarray:
    """(…, 3) Euler angles rx, ry, rz (rad) → (…, 3, 3) rotation matrices ``Rz · Ry · Rx``."""
    a = np.asarray(angles, np.float64)
    cx, cy, cz = np.cos(a[..., 0]), np.cos(a[..., 1]), np.cos(a[..., 2])
    sx, sy, sz = np.sin(a[..., 0]), np.sin(a[..., 1]), np.sin(a[..., 2])
    m = np.empty((*a.shape[:-1], 3, 3))
    m[..., 0, 0] = cz * cy
    m[..., 0, 1] = cz * sy * sx - sz * cx
    m[..., 0, 2] = cz * sy * cx + sz * sx
    m[..., 1, 0] = sz * cy
    m[..., 1, 1] = sz * sy * sx + cz * cx
    m[..., 1, 2] = sz * sy * cx - cz * sx
    m[..., 2, 0] = -sy
    m[..., 2, 1] = cy * sx
    m[..., 2, 2] = cy * cx
    return m


def matrix_to_euler(m: np.ndarray) -> np.ndarray:
    """(…, 3, 3) rotation matrices → (…, 3) Euler angles rx, ry, rz (inverse of
    :func:`euler_to_matrix`; unique for |ry| < 90°, which head poses are)."""
    m = np.asarray(m, np.float64)
    rx = np.arctan2(m[..., 2, 1], m[..., 2, 2])
    ry = np.arcsin(np.clip(-m[..., 2, 0], -1.0, 1.0))
    rz = np.arctan2(m[..., 1, 0], m[..., 0, 0])
    return np.stack([rx, ry, rz], axis=-1)


def rotation_angle(m: np.ndarray) -> np.ndarray:
    """(…, 3, 3) → (…,) rotation angle (rad) of each matrix, i.e. how far from frontal."""
    tr = np.trace(np.asarray(m), axis1=-2, axis2=-1)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def similarity_fit(src: np.ndarray, dst: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares similarity ``dst ≈ s R src + t`` per frame (Umeyama 1991), batched.

    ``src`` (K, 3), ``dst`` (N, K, 3) → scale (N,), rotation (N, 3, 3), translation (N, 3).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    mu_s = src.mean(axis=0)
    mu_d = dst.mean(axis=1)
    a = src - mu_s
    b = dst - mu_d[:, None, :]
    cov = np.einsum("nki,kj->nij", b, a) / len(a)
    u, sig, vt = np.linalg.svd(cov)
    corr = np.ones((len(dst), 3))
    corr[:, 2] = np.sign(np.linalg.det(u @ vt))  # a rotation, never a reflection
    rot = u @ (corr[:, :, None] * vt)
    scale = np.sum(sig * corr, axis=1) / np.mean(np.sum(a * a, axis=1))
    trans = mu_d - scale[:, None] * (rot @ mu_s)
    return scale, rot, trans


def _skew(v: np.ndarray) -> np.ndarray:
    """(…, 3) → (…, 3, 3) cross-product matrices [v]×."""
    z = np.zeros(v.shape[:-1])
    return np.stack(
        [
            np.stack([z, -v[..., 2], v[..., 1]], axis=-1),
            np.stack([v[..., 2], z, -v[..., 0]], axis=-1),
            np.stack([-v[..., 1], v[..., 0], z], axis=-1),
        ],
        axis=-2,
    )


def _rotvec_to_matrix(w: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors → (N, 3, 3) matrices (Rodrigues' formula)."""
    th = np.linalg.norm(w, axis=-1)[:, None, None]
    k = _skew(w / np.maximum(th[:, 0], 1e-12))
    return np.eye(3) + np.sin(th) * k + (1.0 - np.cos(th)) * (k @ k)


def fit_frames(
    src: np.ndarray, dst: np.ndarray, iterations: int = 4
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weak-perspective pose of every frame, ``x ≈ s R[:2] P + t``, for mask points ``src`` (K, 3)
    and frame landmarks ``dst`` (N, K, 3): scaled orthographic PnP.

    The 3D similarity fit of MediaPipe's 3D points (:func:`similarity_fit`) starts it; Gauss–Newton
    on the 2D reprojection error alone finishes it (MediaPipe measures image positions; its depth is
    a guess, biased by several pixels). Plain least squares: robust re-weighting was measured to
    make poses jumpy on turned heads, where many points have similar, larger residuals. Returns
    scale (N,), rotation (N, 3, 3) and image translation (N, 2).
    """
    src = np.asarray(src, np.float64)
    dst = np.asarray(dst, np.float64)
    s, r, t3 = similarity_fit(src, dst)
    t = t3[:, :2]
    x = dst[..., :2]
    n, k = x.shape[:2]
    eye2 = np.broadcast_to(np.eye(2), (n, k, 2, 2))
    for _ in range(iterations):
        q = np.einsum("nij,kj->nki", r, src)  # rotated mask points (N, K, 3)
        res = (s[:, None, None] * q[..., :2] + t[:, None, :] - x).reshape(n, 2 * k)
        # d(R P) for R ← exp([ω]×) R is ω × (R P) = −[R P]× ω
        j_rot = -s[:, None, None, None] * _skew(q)[..., :2, :]
        jac = np.concatenate([j_rot, q[..., :2, None], eye2], axis=-1).reshape(n, 2 * k, 6)
        h = np.einsum("nki,nkj->nij", jac, jac) + 1e-9 * np.eye(6)
        g = np.einsum("nki,nk->ni", jac, res)
        step = -np.linalg.solve(h, g[..., None])[..., 0]
        r = _rotvec_to_matrix(step[:, :3]) @ r
        s = s + step[:, 3]
        t = t + step[:, 4:]
    return s, r, t


# --- the mask -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FaceMask:
    """A speaker's 3D face mask: the mean face mesh in canonical frontal orientation.

    ``points`` (478, 3) float32 in mask coordinates (see the module docstring: x right, y down,
    z away from the camera, origin at the rigid centroid, units = pixels of a median build frame).
    ``rigid`` (K,) indices used to align frames to the mask (and to estimate poses).
    ``frames`` how many frames were averaged. ``mouth_width`` the frontal distance between the
    mouth corners of the speaker's closed neutral mouth, in mask units (the median over the build's
    frames with closed lips; it sets the scale of the normalized mouth view).
    """

    points: np.ndarray
    rigid: np.ndarray
    frames: int
    mouth_width: float

    def __post_init__(self) -> None:
        if self.points.shape != (N_LANDMARKS, 3):
            raise ValueError(f"FaceMask.points: expected ({N_LANDMARKS}, 3), got {self.points.shape}")

    @property
    def rigid_points(self) -> np.ndarray:
        return self.points[self.rigid]


def _valid_points(tracks: list[FaceTrack], max_frames: int) -> np.ndarray:
    pts = [t.points[t.valid & np.isfinite(t.points).all(axis=(1, 2))] for t in tracks]
    allp = np.concatenate(pts) if pts else np.zeros((0, N_LANDMARKS, 3), np.float32)
    if len(allp) > max_frames:  # evenly spaced subset: the mean converges long before
        allp = allp[np.linspace(0, len(allp) - 1, max_frames).round().astype(np.intp)]
    return allp.astype(np.float64)


def _align_to(ref_rigid: np.ndarray, pts: np.ndarray, rigid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All points of every frame mapped into the reference's frame by the similarity that aligns
    their rigid points to ``ref_rigid``; also the rotations reference→frame."""
    s, r, t = similarity_fit(ref_rigid, pts[:, rigid])  # frame ≈ s R ref + t
    # reference coordinates of a frame point p: R^T (p − t) / s
    aligned = np.einsum("nji,nkj->nki", r, pts - t[:, None, :]) / s[:, None, None]
    return aligned, r


def _canonical_rotation(shape: np.ndarray) -> np.ndarray:
    """Rotation that turns ``shape`` frontal: x along the mean left→right mirror vector (fixes yaw
    and roll by symmetry); the forward axis is the shape's current z made orthogonal to x, i.e. the
    pitch stays the average pitch of the recordings (the speaker faces the camera on average)."""
    x = np.mean(shape[MIRROR_PAIRS[:, 1]] - shape[MIRROR_PAIRS[:, 0]], axis=0)
    x /= np.linalg.norm(x)
    z = np.array([0.0, 0.0, 1.0]) - x[2] * x
    z /= np.linalg.norm(z)
    y = np.cross(z, x)
    return np.stack([x, y, z])  # rows: new axes in old coordinates → p_new = M p_old


def _normalized(shape: np.ndarray, rigid: np.ndarray) -> np.ndarray:
    """Centred on the rigid centroid, unit RMS rigid radius, turned frontal."""
    shape = shape - shape[rigid].mean(axis=0)
    shape = shape / np.sqrt(np.mean(np.sum(shape[rigid] ** 2, axis=1)))
    return shape @ _canonical_rotation(shape).T


def _refine_depth(shape: np.ndarray, pts: np.ndarray, rigid: np.ndarray, prior: float) -> np.ndarray:
    """One round of structure from motion on a weak-perspective camera.

    With every frame's pose (:func:`fit_frames` on the rigid points), each mask point is the
    least-squares solution of its 2D observations ``x_i ≈ s_i R_i[:2] P + t_i`` over all frames: one
    3 × 3 normal matrix shared by all points. ``prior`` pulls each point towards ``shape`` (as a
    fraction of the frames' total weight) so that depth stays as it was where the frames do not
    observe it (a speaker who never turns).
    """
    s, r, t = fit_frames(shape[rigid], pts[:, rigid])
    m = s[:, None, None] * r[:, :2, :]  # (N, 2, 3)
    normal = np.einsum("nji,njk->ik", m, m)
    rhs = np.einsum("nji,nkj->ki", m, pts[..., :2] - t[:, None, :])  # (478, 3)
    lam = prior * np.trace(normal) / 3.0
    return np.linalg.solve(normal + lam * np.eye(3), (rhs + lam * shape).T).T


def build_mask(
    tracks: list[FaceTrack],
    *,
    max_angle: float = np.deg2rad(15.0),
    max_frames: int = 20_000,
    iterations: int = 3,
    depth_rounds: int = 2,
    depth_prior: float = 0.01,
    rigid: np.ndarray = RIGID,
) -> FaceMask:
    """The speaker's 3D mask from the landmarks of many utterances.

    1. Generalized Procrustes analysis of MediaPipe's 3D points on the rigid points (similarity
       alignment to the running mean, ``iterations`` rounds), the mean turned frontal
       (:func:`_canonical_rotation`).
    2. The mean recomputed from the near-frontal frames only (rotation from frontal ≤
       ``max_angle``; when fewer than 50 frames are, the most frontal fifth).
    3. ``depth_rounds`` rounds of :func:`_refine_depth` over *all* frames: turned heads make depth
       observable from the image positions alone (on the VidTIMIT head turns MediaPipe's mean depth
       moves by ~6 px RMS and the nose-base error in the view drops by a third).

    The non-rigid points (lips, jaw) average to the speaker's mean mouth, a half-closed neutral one
    for read speech; ``mouth_width`` is measured on closed-lip frames.
    """
    pts = _valid_points(tracks, max_frames)
    if len(pts) < 3:
        raise InputError(
            f"mask: {len(pts)} frames with a face in {len(tracks)} recordings; the 3D mask needs at "
            "least 3 (record the speaker facing the camera, face fully in view)"
        )
    rigid = np.asarray(rigid, np.intp)
    centred = pts - pts[:, rigid].mean(axis=1, keepdims=True)
    sizes = np.sqrt(np.mean(np.sum(centred[:, rigid] ** 2, axis=2), axis=1))
    ref = centred[0] / sizes[0]
    for _ in range(iterations):
        aligned, _ = _align_to(ref[rigid], centred, rigid)
        ref = _normalized(aligned.mean(axis=0), rigid)
    for _ in range(2):  # near-frontal subset, then re-canonicalise on it
        aligned, rot = _align_to(ref[rigid], centred, rigid)
        ang = rotation_angle(rot)
        keep = ang <= max_angle
        if keep.sum() < min(50, len(pts)):
            keep = ang <= np.quantile(ang, 0.2)
        ref = _normalized(aligned[keep].mean(axis=0), rigid)
    mouth = _closed_mouth_width(aligned[keep])
    size = float(np.median(sizes))
    shape = ref * size
    for _ in range(depth_rounds):
        shape = _normalized(_refine_depth(shape, pts, rigid, depth_prior), rigid) * size
    return FaceMask(
        points=shape.astype(np.float32),
        rigid=rigid.copy(),
        frames=int(keep.sum()),
        mouth_width=mouth * size,
    )


def _closed_mouth_width(aligned: np.ndarray) -> float:
    """Median frontal (x, y) mouth-corner distance of the closed-mouth frames of ``aligned``
    (all frames when none is closed)."""
    width = np.linalg.norm(aligned[:, 291, :2] - aligned[:, 61, :2], axis=1)
    closed = closed_mouth(aligned)
    return float(np.median(width[closed] if closed.any() else width))


# --- poses ----------------------------------------------------------------------------------------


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
    import cv2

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


def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) ranges of consecutive True values."""
    v = np.concatenate([[False], valid, [False]])
    edges = np.flatnonzero(np.diff(v.astype(np.int8)))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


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

    Measured (image jitter of the nose in the normalized view, ``benchmarks/normalize_stability.py``):
    smoothness 2 halves the jitter on GRID s1 (0.47 → 0.25 px) and VidTIMIT's head turns (1.04 →
    0.57 px). On the HDTF clips it raises it (0.71 → 1.06 px): they were converted from 25 to 30 fps
    by repeating every sixth frame, so the head really stops and jumps; use ``smoothness=0`` there.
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
    for a, b in _runs(valid):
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
