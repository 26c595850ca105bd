"""The synthetic actor's face rig: a public-domain photo turned into a 2.5D, controllable face.

The actor is the real face in scikit-image's ``data.astronaut()`` (Eileen Collins, NASA, public
domain), which ships inside an installed package, so no download is needed. MediaPipe FaceMesh (the
project's :mod:`talkinghead.vision.landmarks`) gives 478 points with depth on the photo; they are
the vertices of a triangle mesh extended by *anchors* (hair, neck, image border) so that every pixel
of the frame belongs to a triangle. A frame is the photo warped piecewise-affinely from the photo's
mesh to a deformed and posed mesh (:mod:`talkinghead.studio.warp`).

Deformation is a linear blend of displacement *bases*, one per control (:data:`CONTROLS`), computed
once from the photo's geometry in a face-local frame (origin at the mouth centre, unit = the rest
mouth width ``W``):

* ``upper``: the upper lip rises (per unit: ``W`` at the lip centre, tapering to the corners and up
  to the nose); ``lower``: the lower lip drops (fading towards the chin); ``jaw``: the chin, the
  lower face and the lower teeth drop, but not the lips' contact line, so the lips can stay closed
  with an open jaw; the inner-lip gap at the centre is exactly ``(upper + lower) · W``.
* ``spread`` (> 0 wider, < 0 narrower) and ``round`` (narrowing and protrusion) of the lips.
* ``smile``: the corners go up and out, the cheeks and lower lids rise; 1 is the photo's own smile.
* ``blink``: the upper lids come down onto the lower lids (1 = closed).
* ``tongue``: the tongue tip rises behind the teeth (inner mouth only).

The photo smiles with parted lips; the *rest* shape is the photo with its smile taken away and the
lips closed, so a neutral closed mouth is the rig's zero. Head pose rotates every point about a
pivot behind the face (``R = Rz·Ry·Rx``, :func:`talkinghead.vision.rigid.euler_to_matrix`, the
convention of the build's pose estimate) and translates it; anchors follow the head by their weight
(hair 1, neck and border less), so the hair moves with the head and the frame edges stay put.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import (
    EYE_OUTER,
    LIPS_INNER,
    LIPS_OUTER,
    N_LANDMARKS,
    N_MESH,
    RIGID,
    LandmarkDetector,
    mesh_triangles,
)
from talkinghead.vision.rigid import euler_to_matrix

CONTROLS = ("upper", "lower", "jaw", "spread", "round", "smile", "blink", "tongue")
"""Names of the rig's linear controls, in the column order of a controls array."""
C = {name: k for k, name in enumerate(CONTROLS)}

SOURCE_CROP = (145, 30, 305, 206)
"""(x0, y0, x1, y1) of ``astronaut()`` that frames the head, hair and neck."""
SOURCE_SCALE = 2
"""The crop is enlarged this much (cubic), so the mouth is ~85 px wide in the 320×352 frame."""

# Eyelid margins (MediaPipe topology), each from the outer to the inner corner.
LEFT_EYE_UPPER = np.array([33, 246, 161, 160, 159, 158, 157, 173, 133], np.intp)
LEFT_EYE_LOWER = np.array([33, 7, 163, 144, 145, 153, 154, 155, 133], np.intp)
RIGHT_EYE_UPPER = np.array([263, 466, 388, 387, 386, 385, 384, 398, 362], np.intp)
RIGHT_EYE_LOWER = np.array([263, 249, 390, 373, 374, 380, 381, 382, 362], np.intp)
FACE_OVAL = np.array(
    [10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400, 377, 152,
     148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67, 109],
    np.intp,
)  # fmt: skip
"""The mesh's outer boundary, clockwise from the forehead top (10)."""

TEETH_POINTS = 7
"""Virtual points along each tooth row's visible edge (upper, lower)."""
VIRTUAL = 2 * TEETH_POINTS + 2
"""Rows after the 478 landmarks in a shape: upper-teeth edge, lower-teeth edge, tongue body, tip."""
UPPER_TEETH = slice(N_LANDMARKS, N_LANDMARKS + TEETH_POINTS)
LOWER_TEETH = slice(N_LANDMARKS + TEETH_POINTS, N_LANDMARKS + 2 * TEETH_POINTS)
TONGUE = N_LANDMARKS + 2 * TEETH_POINTS
TONGUE_TIP = TONGUE + 1


@dataclass(frozen=True, eq=False)
class Face:
    """The rigged photo.

    ``image`` (H, W, 3) uint8 is the texture. ``photo`` (478, 3) are MediaPipe's landmarks on it
    (x, y pixels, z depth in the same scale, larger = farther). ``rest`` (478 + :data:`VIRTUAL`, 3)
    is the neutral closed-mouth shape plus the inner mouth's virtual points; ``basis`` (C, P, 3)
    the displacement (pixels) per unit of each control. ``anchors`` (A, 3), ``anchor_weight`` (A,) and
    ``anchor_lock`` (A, 2) bool (border anchors keep their x and/or y) are the extra warp vertices; ``triangles`` (T, 3) index ``photo[:468]`` followed by ``anchors``.
    ``pivot`` is the head's centre of rotation; ``mouth_width`` the rest mouth width ``W`` (px).
    """

    image: np.ndarray
    photo: np.ndarray
    rest: np.ndarray
    basis: np.ndarray
    anchors: np.ndarray
    anchor_weight: np.ndarray
    anchor_lock: np.ndarray
    triangles: np.ndarray
    pivot: np.ndarray
    mouth_width: float
    teeth_colour: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the frames the rig renders."""
        return int(self.image.shape[1]), int(self.image.shape[0])

    @property
    def source_vertices(self) -> np.ndarray:
        """(V, 2) warp vertices on the photo (texture coordinates)."""
        return np.concatenate([self.photo[:N_MESH, :2], self.anchors[:, :2]])


# --- the photo ------------------------------------------------------------------------------------


def source_image() -> np.ndarray:
    """The actor's texture: :data:`SOURCE_CROP` of ``astronaut()`` enlarged :data:`SOURCE_SCALE` times."""
    # heavy: scikit-image loads only for the synthetic actor's photo
    from skimage import data

    x0, y0, x1, y1 = SOURCE_CROP
    crop = np.ascontiguousarray(data.astronaut()[y0:y1, x0:x1])
    return cv2.resize(crop, None, fx=SOURCE_SCALE, fy=SOURCE_SCALE, interpolation=cv2.INTER_CUBIC)


def detect_photo(image: np.ndarray) -> np.ndarray:
    """MediaPipe's 478 landmarks of the one face in ``image`` (InputError if none is found)."""

    with LandmarkDetector() as detector:
        points, _ = detector.detect(image)
    if points is None:
        raise InputError("the synthetic actor's photo shows no face MediaPipe can find")
    return points.astype(np.float64)


@functools.lru_cache(maxsize=1)
def load_face() -> Face:
    """The actor's rig, built once per process (MediaPipe on the photo, then pure geometry)."""
    image = source_image()
    photo = detect_photo(image)
    return rig_face(clean_mouth(image, photo), photo, teeth=_teeth_colour(image, photo))


SHADOW = 0.8
"""Pixels on the lips darker than this fraction of the lips' median grey are mouth-corner shadow."""
HIGHLIGHT = 1.08
"""Lip pixels brighter than this fraction of the lips' median grey are highlights, toned down."""


def clean_mouth(image: np.ndarray, photo: np.ndarray, shadow: float = SHADOW) -> np.ndarray:
    """The photo with its open smile's teeth and dark mouth corners painted over with lip colour
    (``cv2.inpaint``): the rest mouth is closed, and the inner mouth is drawn, so neither may show
    through the lips' texture (MediaPipe reads such shadows as an open mouth)."""
    outer = np.zeros(image.shape[:2], np.uint8)
    cv2.fillPoly(outer, [np.round(photo[LIPS_OUTER, :2]).astype(np.int32)], 255)
    outer = cv2.dilate(outer, np.ones((3, 3), np.uint8), iterations=2)
    grey = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY).astype(np.float64)
    dark = (outer > 0) & (grey < shadow * np.median(grey[outer > 0]))
    inner = np.zeros(image.shape[:2], np.uint8)
    cv2.fillPoly(inner, [np.round(photo[LIPS_INNER, :2]).astype(np.int32)], 255)
    mask = cv2.dilate(((dark | (inner > 0)) * 255).astype(np.uint8), np.ones((3, 3), np.uint8))
    out = cv2.inpaint(image, mask, 4, cv2.INPAINT_TELEA).astype(np.float64)
    # tone down the lips' specular highlights (a glint on the lower lip reads as teeth)
    lips = (outer > 0)[..., None]
    grey = cv2.cvtColor(out.astype(np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float64)
    ref = np.median(grey[outer > 0])
    excess = np.clip(grey - HIGHLIGHT * ref, 0.0, None)[..., None]
    soft = cv2.GaussianBlur((outer > 0).astype(np.float64), (0, 0), 1.5)[..., None]
    out = np.where(lips | (soft > 0.05), out - 0.8 * excess * soft, out)
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


# --- face-local geometry --------------------------------------------------------------------------


@dataclass(frozen=True)
class Frame2D:
    """A face-local 2D frame: ``origin`` (mouth centre), unit axes ``ex`` (eye line) and ``ey``
    (down the face), and the length unit ``W`` (rest mouth width, px)."""

    origin: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    unit: float

    def local(self, xy: np.ndarray) -> np.ndarray:
        """(…, 2) image pixels → (…, 2) local ``(u, v)`` in mouth widths."""
        d = np.asarray(xy, np.float64) - self.origin
        return np.stack([d @ self.ex, d @ self.ey], axis=-1) / self.unit

    def image_vector(self, duv: np.ndarray) -> np.ndarray:
        """(…, 2) local displacement in mouth widths → (…, 2) image pixels."""
        d = np.asarray(duv, np.float64) * self.unit
        return d[..., :1] * self.ex + d[..., 1:] * self.ey


PRESS = 0.012
"""At rest the lips overlap by this much (mouth widths): closed lips are pressed, not touching
at a seam, so the photo's parted-lip edge never shows. Articulation adds it back before opening."""
LOWER_BEHIND = 0.04
"""The lower lip sits this much (mouth widths) behind the upper one, so pressed lips overlap with
the upper lip in front, as they do."""
INNER_PAIRS = (
    (191, 95),
    (80, 88),
    (81, 178),
    (82, 87),
    (13, 14),
    (312, 317),
    (311, 402),
    (310, 318),
    (415, 324),
)
"""(upper, lower) inner-lip landmarks that face each other across the mouth slit."""

REST_WIDTH = 0.84
"""The rest (neutral) mouth is this fraction of the photo's smiling mouth width."""


def face_frame(photo: np.ndarray) -> Frame2D:
    """The face-local frame of the photo: eye line as x, mouth centre as origin."""
    eyes = photo[EYE_OUTER, :2]
    ex = (eyes[1] - eyes[0]) / np.linalg.norm(eyes[1] - eyes[0])
    ey = np.array([-ex[1], ex[0]])
    corners = photo[[61, 291], :2]
    origin = 0.5 * corners.mean(axis=0) + 0.25 * (photo[13, :2] + photo[14, :2])
    width = float(np.linalg.norm(corners[1] - corners[0])) * REST_WIDTH
    return Frame2D(origin=origin, ex=ex, ey=ey, unit=width)


def _interp(x: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """Linear interpolation with sorted ``xs`` and constant extension at the ends."""
    order = np.argsort(xs)
    return np.interp(x, xs[order], ys[order])


def _lip_lines(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """(upper inner lip v at u, lower inner lip v at u) as sample arrays, and the inner half-width."""
    inner = uv[LIPS_INNER]
    lower = inner[0:11]  # 78 … 14 … 308
    upper = inner[[10, *range(11, 20), 0]]  # 308 … 13 … 78
    half = 0.5 * abs(float(inner[10, 0] - inner[0, 0]))
    return upper, lower, half


def _smooth_clip(x: np.ndarray) -> np.ndarray:
    """Smoothstep of ``x`` clipped to [0, 1] (C¹ ramps for weights)."""
    t = np.clip(x, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


# --- bases ----------------------------------------------------------------------------------------


def _mouth_bases(uv: np.ndarray, z: np.ndarray, unit: float) -> tuple[np.ndarray, np.ndarray]:
    """Local (u, v, z) displacement bases of the mouth controls and the lip-closing correction.

    Returns ``(bases (C, P, 3), close (P, 3))`` in mouth widths, where ``close`` shuts the photo's
    parted lips (each inner-lip pair meets at its midpoint) and removes nothing else."""
    n = len(uv)
    u, v = uv[:, 0], uv[:, 1]
    upper, lower, half = _lip_lines(uv)
    up_v = _interp(u, upper[:, 0], upper[:, 1])
    lo_v = _interp(u, lower[:, 0], lower[:, 1])
    slit = 0.5 * (up_v + lo_v)
    gap = np.clip(lo_v - up_v, 0.0, None)
    inside = np.abs(u) <= half
    gap = np.where(inside, gap, 0.0)
    # which side of the mouth slit a point is on (−1 upper, +1 lower; ~0 at the corners)
    side = np.clip((v - slit) / 0.02, -1.0, 1.0)
    up_side = np.clip(-side, 0.0, 1.0)
    lo_side = np.clip(side, 0.0, 1.0)
    prof = np.clip(1.0 - (u / max(half, 1e-6)) ** 2, 0.0, 1.0) ** 0.6
    h_up, h_lo = 0.42, 0.5
    # full weight on the lip's inner edge, fading with the distance beyond it
    f_up = _smooth_clip(1.0 - np.clip(up_v - v, 0.0, None) / h_up) * up_side
    f_lo = _smooth_clip(1.0 - np.clip(v - lo_v, 0.0, None) / h_lo) * lo_side
    beyond = np.clip(np.abs(u) - half, 0.0, None)
    lateral = np.exp(-((np.abs(u) / 0.95) ** 3))
    above = np.clip(slit - v - 0.1, 0.0, None)  # how far above the upper lip (the nose stays put)
    below = np.clip(v - slit - 0.15, 0.0, None)
    near_lips = np.exp(-((beyond / 0.3) ** 2)) * np.exp(-((above / 0.15) ** 2) - (below / 0.3) ** 2)
    bases = np.zeros((len(CONTROLS), n, 3))
    bases[C["upper"], :, 1] = -prof * f_up
    bases[C["lower"], :, 1] = prof * f_lo
    chin_drop = lo_side * lateral * np.clip((v - slit) / 0.05, 0.0, 1.0)
    bases[C["jaw"], :, 1] = chin_drop * (1.0 - f_lo * prof)
    bases[C["jaw"], :, 2] = 0.15 * chin_drop * (1.0 - f_lo * prof)
    bases[C["spread"], :, 0] = u * near_lips
    bases[C["round"], :, 0] = -0.3 * u * near_lips
    bases[C["round"], :, 1] = 0.06 * np.sign(v - slit) * near_lips * np.clip(np.abs(v - slit) / 0.12, 0, 1)
    bases[C["round"], :, 2] = -0.12 * near_lips
    corner = np.exp(-(((np.abs(u) - half * 1.05) ** 2 + (v - slit) ** 2) / (2 * 0.2**2)))
    cheek = np.exp(-(((np.abs(u) - 0.8) ** 2 + (v + 0.5) ** 2) / (2 * 0.3**2)))
    bases[C["smile"], :, 0] = 0.085 * np.sign(u) * corner + 0.02 * np.sign(u) * cheek
    bases[C["smile"], :, 1] = -0.07 * corner - 0.05 * cheek
    close = np.zeros((n, 3))
    shut = gap + PRESS * prof  # the rest lips overlap by PRESS: no slit of the photo's teeth shows
    close[:, 1] = 0.5 * shut * (f_up - f_lo) * np.where(inside, 1.0, 0.0)
    close[:, 2] = LOWER_BEHIND * f_lo * prof  # drawn behind the upper lip where they overlap
    # the inner-lip pairs meet exactly (interpolation along u would leave a sliver)
    for up_i, lo_i in INNER_PAIRS:
        d = max(float(uv[lo_i, 1] - uv[up_i, 1]), 0.0) + PRESS * float(prof[up_i])
        close[up_i, 1], close[lo_i, 1] = 0.5 * d, -0.5 * d
    return bases, close


def _blink_basis(photo: np.ndarray, frame: Frame2D) -> np.ndarray:
    """(478, 2) image displacement that closes both eyes (upper lids onto the lower lids)."""
    out = np.zeros((N_LANDMARKS, 2))
    uv = frame.local(photo[:, :2])
    for upper_idx, lower_idx in ((LEFT_EYE_UPPER, LEFT_EYE_LOWER), (RIGHT_EYE_UPPER, RIGHT_EYE_LOWER)):
        up, lo = uv[upper_idx], uv[lower_idx]
        left, right = sorted((up[0, 0], up[-1, 0]))
        width = right - left
        u, v = uv[:, 0], uv[:, 1]
        up_v = _interp(u, up[:, 0], up[:, 1])
        lo_v = _interp(u, lo[:, 0], lo[:, 1])
        gap = np.clip(lo_v - up_v, 0.0, None)
        inside = np.clip(1.0 - np.clip(np.maximum(left - u, u - right), 0.0, None) / (0.15 * width), 0, 1)
        above = up_v - v  # > 0 above the upper margin
        w_up = _smooth_clip(1.0 - np.clip(above, 0.0, None) / (0.45 * width)) * (above > -1e-6)
        below = v - lo_v
        w_lo = _smooth_clip(1.0 - np.clip(below, 0.0, None) / (0.25 * width)) * (below > -1e-6)
        dv = gap * inside * (0.85 * w_up - 0.15 * w_lo)
        dv[upper_idx[[0, -1]]] = 0.0  # the corners stay
        dv[468:] = 0.0  # irises are hidden by the lids, not moved
        out += frame.image_vector(np.stack([np.zeros_like(dv), dv], -1))
    return out


def _virtual_points(photo: np.ndarray, frame: Frame2D) -> tuple[np.ndarray, np.ndarray]:
    """Rest positions (VIRTUAL, 3) of the inner mouth's reference points and their bases (C, VIRTUAL, 3)
    in local units: upper-teeth edge (rigid), lower-teeth edge and tongue (with the jaw), tongue tip."""
    uv = frame.local(photo[:, :2])
    upper, lower, half = _lip_lines(uv)
    slit = 0.5 * (_interp(0.0, upper[:, 0], upper[:, 1]) + _interp(0.0, lower[:, 0], lower[:, 1]))
    us = np.linspace(-0.8 * half, 0.8 * half, TEETH_POINTS)
    drop = 0.035 * (us / half) ** 2  # the tooth rows curve back at the sides
    z_lips = float(np.mean(photo[LIPS_INNER, 2])) / frame.unit
    pts = np.zeros((VIRTUAL, 3))
    pts[:TEETH_POINTS, 0] = us
    pts[:TEETH_POINTS, 1] = slit + 0.1 - drop
    pts[TEETH_POINTS : 2 * TEETH_POINTS, 0] = us * 0.92
    pts[TEETH_POINTS : 2 * TEETH_POINTS, 1] = slit + 0.07 + drop
    pts[-2] = (0.0, slit + 0.2, 0.0)
    pts[-1] = (0.0, slit + 0.12, 0.0)
    pts[:, 2] = z_lips + 0.08
    bases = np.zeros((len(CONTROLS), VIRTUAL, 3))
    bases[C["jaw"], TEETH_POINTS:, 1] = 1.0
    bases[C["tongue"], -1, 1] = -0.16
    bases[C["tongue"], -2, 1] = -0.05
    return pts, bases


def _to_image(frame: Frame2D, local: np.ndarray) -> np.ndarray:
    """(…, 3) local displacements (u, v, z in mouth widths) → image pixels (x, y, z)."""
    xy = frame.image_vector(local[..., :2])
    return np.concatenate([xy, local[..., 2:] * frame.unit], axis=-1)


# --- anchors and triangles ------------------------------------------------------------------------


def _anchors(photo: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Extra warp vertices (A, 3), how much each follows the head (A,) and which coordinates stay
    (A, 2): a ring on the hair, the neck below the chin, and the image border (its top, where the
    hair leaves the frame, follows half, sliding along the edge so the frame stays covered)."""
    w, h = size
    oval = photo[FACE_OVAL]
    centre = oval[:, :2].mean(axis=0)
    chin_y = float(photo[152, 1])
    pts, weights, locks = [], [], []
    for p in oval:
        d = p[:2] - centre
        if d[1] > 0.55 * np.linalg.norm(d):
            continue  # the jaw line: below it is neck, handled apart
        q = centre + d * 1.42
        pts.append((*q, p[2]))
        weights.append(1.0)
        locks.append((False, False))
    face_w = float(np.ptp(oval[:, 0]))
    for dx in (-0.45, -0.2, 0.0, 0.2, 0.45):
        pts.append((centre[0] + dx * face_w, chin_y + 0.32 * face_w, float(photo[152, 2]) + 10))
        weights.append(0.2)
        locks.append((False, False))
    step = 40
    xs = np.linspace(0, w - 1, max(2, round(w / step) + 1))
    ys = np.linspace(0, h - 1, max(2, round(h / step) + 1))
    border = [(x, 0.0) for x in xs] + [(x, h - 1.0) for x in xs]
    border += [(0.0, y) for y in ys[1:-1]] + [(w - 1.0, y) for y in ys[1:-1]]
    for x, y in border:
        pts.append((x, y, float(np.mean(oval[:, 2]))))
        weights.append(0.5 * (1.0 - y / (h - 1.0)) ** 2)
        locks.append((x in (0.0, w - 1.0), y in (0.0, h - 1.0)))
    return np.array(pts, np.float64), np.array(weights, np.float64), np.array(locks, bool)


def _inside(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(M,) bool: points (M, 2) inside the polygon (K, 2)."""
    contour = poly.astype(np.float32).reshape(-1, 1, 2)
    return np.array([cv2.pointPolygonTest(contour, (float(x), float(y)), False) > 0 for x, y in pts])


def _fill(points: np.ndarray, ring: np.ndarray, keep_inside: bool) -> np.ndarray:
    """Delaunay triangles of ``points[ring]`` (plus, outside, all other ``points``) that lie inside
    (or outside) the polygon ``points[ring]``; indices into ``points``."""
    # heavy: SciPy loads only where this is computed
    from scipy.spatial import Delaunay

    idx = np.asarray(ring) if keep_inside else np.arange(len(points))
    tri = Delaunay(points[idx, :2]).simplices
    tri = idx[tri]
    centroids = points[tri, :2].mean(axis=1)
    inside = _inside(points[ring, :2], centroids)
    return tri[inside if keep_inside else ~inside]


def warp_triangles(photo: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """(T, 3) triangles over ``photo[:468]`` + ``anchors``: MediaPipe's mesh (its mouth stays a hole:
    the inner mouth shows there), the two eyes filled, and the ring from the face outline to the
    anchors."""
    verts = np.concatenate([photo[:N_MESH], anchors])
    parts = [mesh_triangles()]
    for upper, lower in ((LEFT_EYE_UPPER, LEFT_EYE_LOWER), (RIGHT_EYE_UPPER, RIGHT_EYE_LOWER)):
        ring = np.concatenate([upper, lower[-2:0:-1]])
        parts.append(_fill(verts, ring, keep_inside=True))
    outer_idx = np.concatenate([FACE_OVAL, np.arange(N_MESH, len(verts))])
    sub = verts[outer_idx]
    ring_local = np.arange(len(FACE_OVAL))
    parts.append(outer_idx[_fill(sub, ring_local, keep_inside=False)])
    return np.concatenate(parts).astype(np.intp)


def rig_face(image: np.ndarray, photo: np.ndarray, teeth: np.ndarray | None = None) -> Face:
    """Rig the photo ``image`` with its landmarks ``photo`` (478, 3): rest shape, bases, mesh.
    ``teeth``: RGB of the teeth drawn in the inner mouth (default: sampled from ``image``)."""
    if photo.shape != (N_LANDMARKS, 3):
        raise InputError(f"rig: expected (478, 3) landmarks, got {photo.shape}")
    frame = face_frame(photo)
    uv = frame.local(photo[:, :2])
    bases_local, close = _mouth_bases(uv, photo[:, 2], frame.unit)
    bases = _to_image(frame, bases_local)
    # the points that define the head pose (nose, eye corners, forehead) never move with the face
    bases[:, RIGID] = 0.0
    bases[C["blink"], :, :2] = _blink_basis(photo, frame)
    # the rest shape: the photo without its smile, lips closed
    rest = photo + _to_image(frame, close) - bases[C["smile"]]
    vpts, vbases = _virtual_points(photo, frame)
    rest_v = np.concatenate([frame.origin + frame.image_vector(vpts[:, :2]), vpts[:, 2:] * frame.unit], -1)
    rest = np.concatenate([rest, rest_v])
    bases = np.concatenate([bases, _to_image(frame, vbases)], axis=1)
    anchors, weights, locks = _anchors(photo, (image.shape[1], image.shape[0]))
    triangles = warp_triangles(photo, anchors)
    oval = photo[FACE_OVAL]
    face_w = float(np.ptp(oval[:, 0]))
    pivot = np.array(
        [
            oval[:, 0].mean(),
            0.5 * (oval[:, 1].mean() + photo[152, 1]),
            float(oval[:, 2].mean()) + 0.45 * face_w,
        ]
    )
    return Face(
        image=image,
        photo=photo,
        rest=rest,
        basis=bases,
        anchors=anchors,
        anchor_weight=weights,
        anchor_lock=locks,
        triangles=triangles,
        pivot=pivot,
        mouth_width=frame.unit,
        teeth_colour=_teeth_colour(image, photo) if teeth is None else np.asarray(teeth, np.float64),
    )


def _teeth_colour(image: np.ndarray, photo: np.ndarray) -> np.ndarray:
    """Median RGB of the bright pixels between the photo's parted lips (its real teeth)."""
    mask = np.zeros(image.shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(photo[LIPS_INNER, :2]).astype(np.int32)], 1)
    px = image[mask > 0].reshape(-1, 3).astype(np.float64)
    if len(px) < 10:
        return np.array([225.0, 218.0, 205.0])
    bright = px[px.sum(axis=1) >= np.percentile(px.sum(axis=1), 60)]
    return np.median(bright, axis=0)


# --- shapes and poses -----------------------------------------------------------------------------


def shapes(face: Face, controls: np.ndarray) -> np.ndarray:
    """(N, P, 3) deformed face-local shapes for controls (N, C): ``rest + Σ c_k · basis_k``."""
    c = np.asarray(controls, np.float64)
    if c.ndim != 2 or c.shape[1] != len(CONTROLS):
        raise InputError(f"rig controls: expected (N, {len(CONTROLS)}), got {c.shape}")
    return face.rest[None] + np.einsum("nc,cpk->npk", c, face.basis)


def pose_points(
    points: np.ndarray, angles: np.ndarray, translation: np.ndarray, pivot: np.ndarray
) -> np.ndarray:
    """Rotate (N, P, 3) points by Euler angles (N, 3) rad about ``pivot`` and translate them (N, 3)."""
    r = euler_to_matrix(np.asarray(angles, np.float64))
    return np.einsum("nij,npj->npi", r, points - pivot) + pivot + np.asarray(translation)[:, None, :]


def posed_anchors(face: Face, angles: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """(N, A, 3) anchors: each moves by its weight times the head's rigid motion."""
    a = face.anchors[None].repeat(len(angles), axis=0)
    moved = pose_points(a, angles, translation, face.pivot)
    out = a + face.anchor_weight[None, :, None] * (moved - a)
    out[:, :, :2] = np.where(face.anchor_lock[None], a[:, :, :2], out[:, :, :2])
    return out


__all__ = [
    "CONTROLS",
    "LOWER_TEETH",
    "TONGUE",
    "TONGUE_TIP",
    "UPPER_TEETH",
    "VIRTUAL",
    "Face",
    "load_face",
    "pose_points",
    "posed_anchors",
    "rig_face",
    "shapes",
    "source_image",
    "warp_triangles",
]
