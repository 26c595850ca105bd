"""Face landmarks per frame: MediaPipe FaceMesh (478 points with refined lips and irises), tracked.

This replaces the template matching of the reference system (thesis sec. 2.2.1 and 2.2.3): the face
mesh gives dense, temporally consistent feature points from which the head pose (``vision.pose``)
and the normalized mouth image (``vision.normalize``) are computed.

Coordinates: x, y in pixels of the frame; z in the same pixel scale (MediaPipe reports z relative
to the image width, with the head centre near 0 and smaller = closer to the camera), so the
points are a (weak-perspective) 3D shape that can be rigidly aligned.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.video import read_frames

N_LANDMARKS = 478
"""FaceMesh with ``refine_landmarks=True``: 468 mesh points + 2 × 5 iris points."""
N_MESH = 468
"""Points of the triangulated mesh (the iris points are not part of it)."""

# --- landmark index constants (MediaPipe FaceMesh topology) -----------------------------------------
# "left"/"right" are as seen in the image: LEFT = the subject's right side (smaller x when frontal).

LIPS_OUTER = np.array(
    [61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185], np.intp
)
"""Outer lip contour, 20 points, from the left mouth corner (61) along the lower lip to the right
corner (291), then back along the upper lip (0 = upper lip centre, 17 = lower lip centre)."""

LIPS_INNER = np.array(
    [78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191], np.intp
)
"""Inner lip contour, 20 points, from the left inner corner (78) along the lower lip to the right
inner corner (308), then back along the upper lip (13 upper / 14 lower inner-lip centre)."""

MOUTH_CORNERS = np.array([61, 291], np.intp)
"""Outer mouth corners (left, right)."""
MOUTH_CORNERS_INNER = np.array([78, 308], np.intp)
"""Inner mouth corners (left, right)."""
UPPER_LIP_INNER = 13
LOWER_LIP_INNER = 14
UPPER_LIP_OUTER = 0
LOWER_LIP_OUTER = 17

NOSE_TIP = 1
NOSE_BASE = 2
"""Base of the columella, just above the upper lip: the rigid point of the lower face."""
NOSTRILS = np.array([98, 327], np.intp)
"""Alar base (left, right): the outer ends of the nostrils."""
CHIN = 152
FACE_OVAL = np.array(
    [10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377,
     152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109],
    np.intp,
)  # fmt: skip
"""The face's outline, 36 points in order round the face from the top of the forehead (10) by the
right side of the image, the chin (152) and back: the jaw line is its lower half."""

EYE_OUTER = np.array([33, 263], np.intp)
"""Outer eye corners (left, right)."""
EYE_INNER = np.array([133, 362], np.intp)
"""Inner eye corners (left, right)."""

NOSE_BRIDGE = np.array([168, 6, 197, 195, 5], np.intp)
NOSE_FLANKS = np.array(
    [188, 412, 114, 343, 122, 351, 174, 399, 196, 419, 217, 437, 47, 277, 236, 456, 3, 248, 198, 420], np.intp
)
NOSE_RIGID = np.concatenate([NOSE_BRIDGE, [4, NOSE_TIP, NOSE_BASE], NOSE_FLANKS])
"""The nose: bridge (168 … 5), tip (4, 1), base (2) and both flanks: the most stable region of the
mesh over speech (smallest residual after alignment on GRID s1, VidTIMIT fadg0 and HDTF)."""
FOREHEAD = np.array([10, 151, 9, 108, 337, 69, 299], np.intp)
TEMPLES = np.array([54, 284, 21, 251], np.intp)
FACE_OUTLINE_EYE_LEVEL = np.array([162, 389, 127, 356], np.intp)

RIGID = np.concatenate([NOSE_RIGID, EYE_OUTER, EYE_INNER, FOREHEAD])
"""Points that do not move with speech or expression (no jaw, lips, cheeks, brows or eyelids):
they define the head pose and align the 3D mask — nose, eye corners, forehead.

The :data:`TEMPLES` and :data:`FACE_OUTLINE_EYE_LEVEL` points are left out: they lie on or near the
face's silhouette, where MediaPipe's points slide along the contour, so they bias the poses with a
head turn and the nose base wanders in the normalized view. Measured on the VidTIMIT fadg0 head turns
with ``benchmarks/normalize_stability.py``; figures in benchmarks/RESULTS.md."""


CLOSED_GAP = 0.01
"""Inner-lip gap (13–14) below this fraction of the outer eye-corner distance counts as closed lips
(on GRID s1, MediaPipe's gap at a bilabial closure lies well below it, at open vowels several times
above it)."""


EYELIDS = np.array([[33, 160, 158, 133, 153, 144], [362, 385, 387, 263, 373, 380]], np.intp)
"""Per eye (left, right): its corner, two upper-lid points, the other corner, two lower-lid points,
as :func:`eye_openness` reads them."""


def eye_openness(points: np.ndarray) -> np.ndarray:
    """(N, 478, ≥2) landmarks → (N,) how far the eyes are open: per eye the mean of its two lid gaps
    over its corner distance (in the image plane, so free of the face's size; a blink takes it toward
    0), the mean of the two eyes (NaN where undefined)."""
    p = np.asarray(points, np.float64)[..., :2]
    e = p[:, EYELIDS]  # (N, 2, 6, 2)
    gaps = np.linalg.norm(e[:, :, 1] - e[:, :, 5], axis=-1) + np.linalg.norm(e[:, :, 2] - e[:, :, 4], axis=-1)
    width = np.linalg.norm(e[:, :, 0] - e[:, :, 3], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = (gaps / (2.0 * width)).mean(axis=1)
    return np.where(np.isfinite(out), out, np.nan)


def closed_mouth(points: np.ndarray) -> np.ndarray:
    """(N, 478, ≥2) landmarks → (N,) bool: the lips are closed (inner gap < :data:`CLOSED_GAP`
    of the eye-corner distance; scale and pose free)."""
    return _per_eye_distance(np.asarray(points, np.float64), UPPER_LIP_INNER, LOWER_LIP_INNER) < CLOSED_GAP


def lip_opening(points: np.ndarray) -> np.ndarray:
    """(N, 478, ≥2) landmarks → (N,) outer lip height (0–17) as a fraction of the outer eye-corner
    distance in the image plane: how far the mouth is open, free of scale and roughly of pose (NaN
    where undefined)."""
    ratio = _per_eye_distance(np.asarray(points, np.float64)[..., :2], UPPER_LIP_OUTER, LOWER_LIP_OUTER)
    return np.where(np.isfinite(ratio), ratio, np.nan)


def lip_heights_by_width(points: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """(N, 478, 3) landmarks → (N, 2) outer (0–17) and inner (13–14) lip height in units of the
    recording's typical mouth width: comparable across people, cameras and face sizes.

    Each frame's heights are 3D distances per eye-corner distance (free of the face's size and mostly
    of its pose), divided by the median over the ``valid`` frames of the mouth width (61–291) per
    eye-corner distance. The width is a median, not the frame's own: a rounded /uw/ narrows the mouth,
    and dividing by its own width would call it more open. NaN where undefined."""
    p = np.asarray(points, np.float64)
    keep = np.ones(len(p), bool) if valid is None else np.asarray(valid, bool)
    width = _per_eye_distance(p, MOUTH_CORNERS[0], MOUTH_CORNERS[1])
    good = keep & np.isfinite(width) & (width > 0)
    if not good.any():
        return np.full((len(p), 2), np.nan)
    typical = float(np.median(width[good]))
    out = np.column_stack(
        [_per_eye_distance(p, a, b) / typical for a, b in
         ((UPPER_LIP_OUTER, LOWER_LIP_OUTER), (UPPER_LIP_INNER, LOWER_LIP_INNER))]
    )  # fmt: skip
    out[~keep] = np.nan
    return np.where(np.isfinite(out), out, np.nan)


def _per_eye_distance(p: np.ndarray, a: int, b: int) -> np.ndarray:
    """(N,) distance of points ``a`` and ``b`` in units of the outer eye-corner distance (scale
    free; inf or NaN where the eye corners coincide)."""
    d = np.linalg.norm(p[:, a] - p[:, b], axis=-1)
    eyes = np.linalg.norm(p[:, EYE_OUTER[0]] - p[:, EYE_OUTER[1]], axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return d / eyes


def _tesselation() -> frozenset[tuple[int, int]]:
    """MediaPipe's ``FACEMESH_TESSELATION`` edges, read from its plain-data module by path: importing
    ``mediapipe`` itself takes over a second, which rendering (no face tracking) need not pay."""

    spec = importlib.util.find_spec("mediapipe")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("mediapipe is not installed; run make install")
    path = (
        Path(next(iter(spec.submodule_search_locations)))
        / "python"
        / "solutions"
        / "face_mesh_connections.py"
    )
    module_spec = importlib.util.spec_from_file_location("_talkinghead_facemesh_connections", path)
    if module_spec is None or module_spec.loader is None:
        raise ImportError(f"cannot read MediaPipe's face mesh connections from {path}")
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module.FACEMESH_TESSELATION


@lru_cache(maxsize=1)
def mesh_triangles() -> np.ndarray:
    """(T, 3) vertex indices of the face mesh's triangles, recovered from MediaPipe's tesselation
    (which lists the triangles' edges): every 3-cycle of the edge graph."""
    n = N_MESH
    adj = np.zeros((n, n), bool)
    e = np.array(sorted(_tesselation()), np.intp)
    adj[e[:, 0], e[:, 1]] = adj[e[:, 1], e[:, 0]] = True
    a, b = np.nonzero(np.triu(adj))
    common = adj[a] & adj[b]
    tris = [(i, j, k) for i, j, row in zip(a, b, common, strict=True) for k in np.flatnonzero(row) if k > j]
    return np.array(tris, np.intp)


@dataclass(frozen=True)
class FaceTrack:
    """Landmarks of one face over the frames of a video.

    ``points`` (N, 478, 3) float32, x, y in pixels, z in the same pixel scale; NaN where the frame
    has no face. ``valid`` (N,) bool: a face was found. ``faces`` (N,) int8: how many faces
    MediaPipe saw (0, 1 or 2; with 2, the one continuing the track was kept).
    """

    points: np.ndarray
    valid: np.ndarray
    faces: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.valid)
        if self.points.shape != (n, N_LANDMARKS, 3) or self.faces.shape != (n,):
            raise ValueError(
                f"FaceTrack: inconsistent shapes points {self.points.shape}, valid {self.valid.shape}, "
                f"faces {self.faces.shape}"
            )

    def __len__(self) -> int:
        return len(self.valid)

    def __getitem__(self, index: slice | np.ndarray) -> FaceTrack:
        """A sub-track (slice or index array of frames)."""
        return FaceTrack(points=self.points[index], valid=self.valid[index], faces=self.faces[index])


def concat_tracks(tracks: Iterable[FaceTrack]) -> FaceTrack:
    """Frames of several tracks one after the other."""
    ts = list(tracks)
    if not ts:
        return FaceTrack(
            points=np.zeros((0, N_LANDMARKS, 3), np.float32),
            valid=np.zeros(0, bool),
            faces=np.zeros(0, np.int8),
        )
    return FaceTrack(
        points=np.concatenate([t.points for t in ts]),
        valid=np.concatenate([t.valid for t in ts]),
        faces=np.concatenate([t.faces for t in ts]),
    )


@contextlib.contextmanager
def _quiet_stderr() -> Iterator[None]:
    """Silence the C++ side's one-off log lines (TFLite delegate, glog warnings) written to fd 2.

    MediaPipe's native code ignores Python logging and ``GLOG_minloglevel`` once loaded, so the file
    descriptor itself is pointed at /dev/null for the duration (Python exceptions still propagate).
    """
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # no real stderr (e.g. captured): nothing to silence
        yield
        return
    sys.stderr.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def _face_size(p: np.ndarray) -> float:
    """Area of the 2D bounding box of a face's points (to pick the largest face)."""
    span = p[:, :2].max(axis=0) - p[:, :2].min(axis=0)
    return float(span[0] * span[1])


class LandmarkDetector:
    """MediaPipe FaceMesh in tracking (video) mode; holds the native graph, so use it with ``with``.

    One detector follows one face through consecutive frames: call :meth:`reset` (or use
    :meth:`track`, which does) before the frames of another video, so the tracker does not carry a
    region of interest across a cut. With two faces in view, the one nearest to the previous
    frame's face is kept (the largest when there is no previous face).
    """

    def __init__(self, *, min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5):
        self._conf = (min_detection_confidence, min_tracking_confidence)
        self._mesh = None  # the native graph, created on the first frame (see _open)
        self._previous: np.ndarray | None = None
        self._quiet = 0  # frames still to run with fd 2 silenced

    def _open(self) -> None:
        """Create the FaceMesh graph. Lazily, on the first frame: a graph created and closed unused
        still starts its calculators in background threads, whose log lines then leak."""
        os.environ.setdefault("GLOG_minloglevel", "2")
        os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")
        with _quiet_stderr():
            # heavy: MediaPipe (TensorFlow Lite) takes a second to load; only landmarks need it
            import mediapipe as mp

            self._mesh = mp.solutions.face_mesh.FaceMesh(
                static_image_mode=False,
                refine_landmarks=True,
                max_num_faces=2,
                min_detection_confidence=self._conf[0],
                min_tracking_confidence=self._conf[1],
            )
        self._quiet = 10  # native log lines come at creation and (asynchronously) on the first faces

    def close(self) -> None:
        """Free the native graph (idempotent; a later :meth:`detect` creates a new one)."""
        if self._mesh is not None:
            with _quiet_stderr():
                self._mesh.close()
            self._mesh = None
        self._previous = None

    def __enter__(self) -> LandmarkDetector:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def reset(self) -> None:
        """Forget the tracking state (a new video starts)."""
        self.close()

    def detect(self, frame: np.ndarray) -> tuple[np.ndarray | None, int]:
        """Landmarks (478, 3) float32 in pixels of the face continuing the track, or None; and the
        number of faces seen in ``frame`` (H×W×3 uint8 RGB)."""
        if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
            raise InputError(
                f"frame: expected an H×W×3 uint8 RGB image, got shape {frame.shape} dtype {frame.dtype}"
            )
        h, w = frame.shape[:2]
        if self._mesh is None:
            self._open()
        if self._quiet:
            with _quiet_stderr():
                result = self._mesh.process(frame)
        else:
            result = self._mesh.process(frame)
        found = result.multi_face_landmarks or []
        if not found:
            return None, 0
        self._quiet = max(self._quiet - 1, 0)
        scale = np.array([w, h, w], np.float32)
        faces = [np.array([(m.x, m.y, m.z) for m in f.landmark], np.float32) * scale for f in found]
        if len(faces) == 1:
            chosen = faces[0]
        elif self._previous is not None:
            prev = self._previous[:, :2]
            chosen = min(faces, key=lambda p: float(np.mean(np.linalg.norm(p[:, :2] - prev, axis=1))))
        else:
            chosen = max(faces, key=_face_size)
        self._previous = chosen
        return chosen, len(faces)

    def track(self, frames: Iterable[np.ndarray]) -> FaceTrack:
        """Landmarks of every frame of one video (tracking state reset first)."""
        self.reset()
        pts: list[np.ndarray] = []
        valid: list[bool] = []
        counts: list[int] = []
        nan = np.full((N_LANDMARKS, 3), np.nan, np.float32)
        for frame in frames:
            p, n = self.detect(frame)
            pts.append(nan if p is None else p)
            valid.append(p is not None)
            counts.append(n)
        if not pts:
            return concat_tracks([])
        return FaceTrack(points=np.stack(pts), valid=np.array(valid, bool), faces=np.array(counts, np.int8))


def track_video(path: str | os.PathLike) -> FaceTrack:
    """Landmarks of every frame of the video file ``path`` (InputError if it is unreadable)."""

    with LandmarkDetector() as detector:
        return detector.track(read_frames(path))
