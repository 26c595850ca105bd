"""The speaker's 3D face mask (thesis sec. 2.2.1).

The thesis scans the speaker's head (Cyberware) and solves the perspective-n-point problem between
the scan's feature points and the detected 2D points. We have no scanner, but MediaPipe's face mesh
is a dense 3D shape per frame, so the *mask* is the speaker's own mean face mesh: the average of
many near-frontal frames after Procrustes alignment on points that do not move with speech
(:data:`~talkinghead.vision.landmarks.RIGID`), turned to a canonical frontal orientation, with its
depth then refined from the 2D landmarks of all frames (structure from motion: MediaPipe's own
depth guess is off by several pixels, which matters once the head turns).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import N_LANDMARKS, RIGID, FaceTrack, closed_mouth
from talkinghead.vision.rigid import fit_frames, rotation_angle, similarity_fit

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
       observable from the image positions alone (on VidTIMIT's head turns this corrects MediaPipe's
       depth guess and steadies the nose base in the view, ``benchmarks/normalize_stability.py``).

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
