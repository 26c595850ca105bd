"""Active Appearance Model of the lips: build, fit, training-set refinement (thesis sec. 2.3.1).

The model (Eq. 2.8–2.11) is a joint statistical model of lip shape and shape-free texture:

* shape  ``x = x̄ + P_s b_s`` (Eq. 2.8) over the 20 lip landmarks of Fig. 2.9, after Generalized Procrustes
  Analysis, in a model frame whose mean shape has the training set's pixel size and horizontal corners;
* texture ``g = ḡ + P_g b_g`` (Eq. 2.9): the image warped piecewise-affinely onto the mean shape (a fixed
  triangulation of the landmarks plus a ring of margin points outside the outer lip, so the skin around the
  lips is part of the texture), RGB, each channel normalized to zero mean and unit variance (lighting);
* combined ``b = (W_s b_s, b_g) = P_c c`` (Eq. 2.10), ``W_s = r I`` with ``r² = Σλ_g / Σλ_s``, and the
  appearance ``x = x̄ + P_s W_s⁻¹ P_cs c``, ``g = ḡ + P_g P_cg c`` (Eq. 2.11).

The image shape is the model shape under the similarity pose ``p = [t_x, t_y, s, θ]``. Internally the pose
is ``w = s·e^{iθ} = (1 + a) + i·b`` (linear in ``a, b``), so a point ``z`` of the model frame (as a
complex number) lands at ``w z + t`` in the image.

Search (sec. 2.3.1, "fixed Jacobian estimate"): the residual ``r = g_image(p, c) − g_model(c)`` is reduced
by the constant update ``δq = −R r`` with ``R = J⁺`` and ``J = ∂r/∂q`` estimated once at build time by
displacing the parameters ``q = (a, b, t_x, t_y, c)`` of every training image (Cootes et al. 2001); each
step is tried at 1, ½, ¼ of its length and kept only if the texture error ``mean(r²)`` drops. Warping is
one ``cv2.remap``: the barycentric coordinates of every reference pixel are precomputed, so the sampling
positions are a fixed linear map of the landmarks; a batch of images is stacked into one tall image and
sampled by one ``remap`` per step.

Closures (``settle_inner_lips``, after the search): the texture model sees the dark crease of touching lips
like a thin opening, so a fit may leave its inner contours a pixel or two apart at a closure, depending on
its training set; where the MediaPipe lips the search started from see contact, the fitted inner contours are
collapsed onto the crease in the image, so a closure reads inner height ≈ 0 (sec. 2.2.1).

Landmark scheme (Fig. 2.9), image coordinates (x right, y down), "left" = smaller x:

====== =====================================================================================
index  point
====== =====================================================================================
0      left mouth corner (outer contour; anatomical landmark)
1–2    outer lower lip, left half at ⅓ and ⅔ of its arc length
3      outer lower lip centre (mathematical landmark: lowest point of the outer lip)
4–5    outer lower lip, right half at ⅓ and ⅔
6      right mouth corner (outer contour)
7–8    outer upper lip, right half at ⅓ and ⅔ (from the corner towards the centre)
9      outer upper lip centre (between the peaks of the cupid's bow)
10–11  outer upper lip, left half at ⅓ and ⅔
12     left inner corner (where the lips part)
13     inner lower lip, left half at ½
14     inner lower lip centre
15     inner lower lip, right half at ½
16     right inner corner
17     inner upper lip, right half at ½
18     inner upper lip centre
19     inner upper lip, left half at ½
====== =====================================================================================

Both contours run from their left corner along the lower lip to the right corner and back along the upper
lip, like the MediaPipe contours they are taken from (``lips_from_mediapipe``). The mouth corners are the
outer ones (0, 6); the inner corners (12, 16) are separate points, close to them. Coordinates are OpenCV's:
the centre of pixel column i is x = i (MediaPipe's normalized x·W is half a pixel more: subtract 0.5).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from talkinghead.errors import InputError

N_POINTS = 20
OUTER = np.arange(12)
INNER = np.arange(12, 20)
LEFT_CORNER, RIGHT_CORNER = 0, 6
OUTER_LOWER_MID, OUTER_UPPER_MID = 3, 9
INNER_LEFT, INNER_RIGHT = 12, 16
INNER_LOWER_MID, INNER_UPPER_MID = 14, 18
N_POSE = 4
FORMAT_VERSION = 1

_ROT90 = np.array([[0.0, 1.0], [-1.0, 0.0]])  # v @ _ROT90 = (-v_y, v_x): v turned by +90° (image axes)


# --- landmark scheme ----------------------------------------------------------------------------------


def _resample(chains: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """Points at the given fractions of the arc length of polylines ``chains`` (B, n, 2) → (B, k, 2)."""
    seg = np.linalg.norm(np.diff(chains, axis=1), axis=2)  # (B, n-1)
    cum = np.concatenate([np.zeros((len(chains), 1)), np.cumsum(seg, axis=1)], axis=1)
    target = cum[:, -1:] * fractions[None, :]  # (B, k)
    idx = np.clip((cum[:, None, 1:-1] <= target[:, :, None]).sum(axis=2), 0, seg.shape[1] - 1)
    start = np.take_along_axis(cum, idx, axis=1)
    length = np.maximum(np.take_along_axis(seg, idx, axis=1), 1e-12)
    t = np.clip((target - start) / length, 0.0, 1.0)[..., None]
    p0 = np.take_along_axis(chains, idx[..., None], axis=1)
    p1 = np.take_along_axis(chains, idx[..., None] + 1, axis=1)
    return p0 + t * (p1 - p0)


def _ring(contour: np.ndarray, fractions: np.ndarray) -> np.ndarray:
    """A 20-point MediaPipe lip contour (B, 20, 2) → corner, half-lip samples, centre, … (one lip ring)."""
    halves = [
        contour[:, 0:6],  # left corner → lower centre
        contour[:, 5:11],  # lower centre → right corner
        contour[:, 10:16],  # right corner → upper centre
        np.concatenate([contour[:, 15:20], contour[:, :1]], axis=1),  # upper centre → left corner
    ]
    parts = []
    for half in halves:
        parts += [half[:, :1], _resample(half, fractions)]
    return np.concatenate(parts, axis=1)


def lips_from_mediapipe(outer20: np.ndarray, inner20: np.ndarray) -> np.ndarray:
    """The 20 AAM lip landmarks (Fig. 2.9 scheme, see module docstring) from MediaPipe's lip contours.

    ``outer20`` and ``inner20`` are (…, 20, 2): FaceMesh points 61, 146, 91, 181, 84, 17, 314, 405, 321,
    375, 291, 409, 270, 269, 267, 0, 37, 39, 40, 185 (outer) and 78, 95, 88, 178, 87, 14, 317, 402, 318,
    324, 308, 415, 310, 311, 312, 13, 82, 81, 80, 191 (inner), in that order. Corners and lip centres are
    kept; the other points are resampled at equal arc length on each half lip. Returns (…, 20, 2).
    """
    outer = np.asarray(outer20, float)
    inner = np.asarray(inner20, float)
    if outer.shape[-2:] != (20, 2) or inner.shape != outer.shape:
        raise InputError(
            f"lips_from_mediapipe: expected two (..., 20, 2) contours, got {outer.shape}, {inner.shape}"
        )
    lead = outer.shape[:-2]
    o = _ring(outer.reshape(-1, 20, 2), np.array([1 / 3, 2 / 3]))
    i = _ring(inner.reshape(-1, 20, 2), np.array([0.5]))
    return np.concatenate([o, i], axis=1).reshape(*lead, N_POINTS, 2)


def mouth_measures(landmarks: np.ndarray) -> np.ndarray:
    """Mouth width, outer lip height and inner lip height in pixels (…, 3) from landmarks (…, 20, 2).

    Width is the corner distance (0–6); heights are measured along the normal of the corner line, between
    the lip centres (3–9 outer, 14–18 inner); the inner height is clipped at 0, so a closure reads 0.
    """
    lm = np.asarray(landmarks, float)
    axis = lm[..., RIGHT_CORNER, :] - lm[..., LEFT_CORNER, :]
    width = np.linalg.norm(axis, axis=-1)
    normal = (axis @ _ROT90) / np.maximum(width, 1e-12)[..., None]  # points down (towards the chin)
    outer = np.einsum("...k,...k->...", lm[..., OUTER_LOWER_MID, :] - lm[..., OUTER_UPPER_MID, :], normal)
    inner = np.einsum("...k,...k->...", lm[..., INNER_LOWER_MID, :] - lm[..., INNER_UPPER_MID, :], normal)
    return np.stack([width, outer, np.maximum(inner, 0.0)], axis=-1)


# --- model --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class AAM:
    """An appearance model of the lips (Eq. 2.8–2.11) with its fixed search matrix.

    Shapes are (20, 2) arrays flattened row-major to 40-vectors (x0, y0, x1, …) in the model frame;
    textures are (n_pixels · 3) vectors of per-channel normalized RGB, pixel-major.
    """

    mean_shape: np.ndarray  # x̄ (20, 2), model frame: centred, corners horizontal, pixel scale
    shape_modes: np.ndarray  # P_s (40, n_s)
    shape_var: np.ndarray  # eigenvalues of b_s (n_s,)
    shape_weight: np.ndarray  # diagonal of W_s (n_s,)
    mean_texture: np.ndarray  # ḡ (n_tex,)
    texture_modes: np.ndarray  # P_g (n_tex, n_g)
    texture_var: np.ndarray  # eigenvalues of b_g (n_g,)
    combined_modes: np.ndarray  # P_c (n_s + n_g, n_c)
    combined_var: np.ndarray  # eigenvalues of c (n_c,)
    shape_from_c: np.ndarray  # P_s W_s⁻¹ P_cs (40, n_c), Eq. 2.11
    texture_from_c: np.ndarray  # P_g P_cg (n_tex, n_c), Eq. 2.11
    margin_matrix: np.ndarray  # (12, 20, 2): margin points = Σ_v M[:, v, 0] x_v + Σ_v M[:, v, 1] rot90(x_v)
    triangles: np.ndarray  # (n_tri, 3) indices into the 32 points (20 landmarks + 12 margin points)
    pixels: np.ndarray  # (n_pix, 2) int: reference-frame pixel (x, y) of every texture sample
    ref_size: np.ndarray  # (2,) int: width, height of the reference frame
    ref_origin: np.ndarray  # (2,) reference-frame position of the model-frame origin
    warp: np.ndarray  # (n_pix, 40) float32: sample positions = warp @ [X; X @ rot90] for an image shape X
    update: np.ndarray  # R (4 + n_c, n_tex) float32: δq = −R r, the fixed-Jacobian search matrix
    steps: np.ndarray  # (4 + n_c,) displacement scales used to estimate the Jacobian

    @property
    def n_params(self) -> int:
        """Length of q = (a, b, t_x, t_y, c)."""
        return N_POSE + self.combined_var.size

    def shape(self, c: np.ndarray, pose: np.ndarray | None = None) -> np.ndarray:
        """Landmarks (…, 20, 2) for combined parameters c (…, n_c) (Eq. 2.11), optionally posed (…, 4)."""
        c = np.asarray(c, float)
        x = (self.mean_shape.reshape(-1) + c @ self.shape_from_c.T).reshape(*c.shape[:-1], N_POINTS, 2)
        if pose is None:
            return x
        return _apply_pose(x, _pose_to_q(np.asarray(pose, float)))

    def texture(self, c: np.ndarray) -> np.ndarray:
        """Model texture g (…, n_tex) for combined parameters c (Eq. 2.11), float32."""
        return self.mean_texture + np.asarray(c, np.float32) @ self.texture_from_c.T

    def texture_image(self, g: np.ndarray) -> np.ndarray:
        """A texture vector drawn into the reference frame (h, w, 3) float, 0 outside the mouth region."""
        out = np.zeros((int(self.ref_size[1]), int(self.ref_size[0]), 3))
        out[self.pixels[:, 1], self.pixels[:, 0]] = np.asarray(g).reshape(-1, 3)
        return out

    def save(self, path: str | Path) -> None:
        """Write the model to an ``.npz`` file."""
        arrays = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        with open(path, "wb") as fh:
            np.savez(fh, format_version=np.array(FORMAT_VERSION), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> AAM:
        """Read a model written by :meth:`save`."""
        try:
            data = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(f"{path}: not a readable AAM file ({exc}); rebuild the model") from exc
        with data:
            version = int(data["format_version"]) if "format_version" in data else -1
            if version != FORMAT_VERSION:
                raise InputError(
                    f"{path}: AAM format {version}, expected {FORMAT_VERSION}; rebuild the model"
                )
            names = [f.name for f in dataclasses.fields(cls)]
            missing = [n for n in names if n not in data]
            if missing:
                raise InputError(f"{path}: damaged AAM file, missing {missing}; rebuild the model")
            return cls(**{n: data[n] for n in names})


@dataclass(frozen=True, eq=False)
class AAMFit:
    """Result of an AAM search, one row per image."""

    landmarks: np.ndarray  # (N, 20, 2) sub-pixel image positions
    pose: np.ndarray  # (N, 4): t_x, t_y, s, θ (model frame → image)
    c: np.ndarray  # (N, n_c) combined appearance parameters
    error: np.ndarray  # (N,) final texture error mean(r²) in normalized texture units
    iterations: np.ndarray  # (N,) accepted search steps


# --- geometry helpers -----------------------------------------------------------------------------------


def _apply_pose(x: np.ndarray, pose_q: np.ndarray) -> np.ndarray:
    """Model-frame shapes x (…, n, 2) under pose q = (a, b, t_x, t_y) (…, 4): (1 + a + ib)·z + t."""
    a = 1.0 + pose_q[..., 0, None]
    b = pose_q[..., 1, None]
    px = a * x[..., 0] - b * x[..., 1] + pose_q[..., 2, None]
    py = b * x[..., 0] + a * x[..., 1] + pose_q[..., 3, None]
    return np.stack([px, py], axis=-1)


def _q_to_pose(q: np.ndarray) -> np.ndarray:
    """(a, b, t_x, t_y) → the thesis' p = [t_x, t_y, s, θ]."""
    return np.stack(
        [q[..., 2], q[..., 3], np.hypot(1 + q[..., 0], q[..., 1]), np.arctan2(q[..., 1], 1 + q[..., 0])], -1
    )


def _pose_to_q(p: np.ndarray) -> np.ndarray:
    """p = [t_x, t_y, s, θ] → (a, b, t_x, t_y)."""
    return np.stack(
        [p[..., 2] * np.cos(p[..., 3]) - 1, p[..., 2] * np.sin(p[..., 3]), p[..., 0], p[..., 1]], -1
    )


def _align_to(shapes: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares similarity taking each shape (N, n, 2) onto ``target`` (n, 2).

    Returns the aligned shapes and the pose q (N, 4) of the inverse map (target frame → image), i.e. the
    image shape ≈ _apply_pose(aligned, q).
    """
    z = shapes[..., 0] + 1j * shapes[..., 1]
    m = target[:, 0] + 1j * target[:, 1]
    zc = z.mean(axis=-1, keepdims=True)
    mc = m.mean()
    dz = z - zc
    w = (np.conj(dz) * (m - mc)).sum(axis=-1, keepdims=True) / (np.abs(dz) ** 2).sum(axis=-1, keepdims=True)
    aligned = w * dz + mc
    winv = 1.0 / w[..., 0]
    t = zc[..., 0] - winv * mc
    q = np.stack([winv.real - 1.0, winv.imag, t.real, t.imag], axis=-1)
    return np.stack([aligned.real, aligned.imag], axis=-1), q


def generalized_procrustes(shapes: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """GPA of landmark sets (N, n, 2) (sec. 2.3.1, before Eq. 2.8).

    Returns the mean shape (centred, mouth corners on a horizontal line, scaled to the mean centroid size of
    the input, i.e. pixels) and the shapes aligned onto it by similarities.
    """
    centred = shapes - shapes.mean(axis=1, keepdims=True)
    size = np.sqrt((centred**2).sum(axis=(1, 2))).mean()
    mean = centred[0] / np.sqrt((centred[0] ** 2).sum())
    for _ in range(iterations):
        aligned, _ = _align_to(centred, mean)
        new = aligned.mean(axis=0)
        new, _ = _align_to(new[None], mean)
        new = new[0] - new[0].mean(axis=0)
        new /= np.sqrt((new**2).sum())
        done = np.abs(new - mean).max() < 1e-10
        mean = new
        if done:
            break
    axis = mean[RIGHT_CORNER] - mean[LEFT_CORNER]
    ang = np.arctan2(axis[1], axis[0])
    rot = np.array([[np.cos(ang), np.sin(ang)], [-np.sin(ang), np.cos(ang)]])
    mean = mean @ rot.T * size
    aligned, _ = _align_to(shapes, mean)
    return mean, aligned


def _margin_matrix(normal: float, radial: float) -> np.ndarray:
    """Margin point i = outer_i + κ₁·rot90(outer_{i+1} − outer_{i−1}) + κ₂·(outer_i − centroid(outer)).

    Linear in the landmarks, so it follows any similarity of the shape. Returns (12, 20, 2) with the
    coefficients of x_v ([..., 0]) and of rot90(x_v) ([..., 1]).
    """
    m = np.zeros((12, N_POINTS, 2))
    for i in range(12):
        m[i, OUTER[i], 0] += 1.0 + radial
        m[i, OUTER, 0] -= radial / 12
        m[i, OUTER[(i + 1) % 12], 1] += normal
        m[i, OUTER[(i - 1) % 12], 1] -= normal
    return m


def _all_points(x: np.ndarray, margin_matrix: np.ndarray) -> np.ndarray:
    """Landmarks (…, 20, 2) plus margin points → (…, 32, 2)."""
    margin = np.einsum("mv,...vk->...mk", margin_matrix[..., 0], x) + np.einsum(
        "mv,...vk->...mk", margin_matrix[..., 1], x @ _ROT90
    )
    return np.concatenate([x, margin], axis=-2)


def zipper(a: list[int], ta: np.ndarray, b: list[int], tb: np.ndarray) -> list[tuple[int, int, int]]:
    """Triangle strip between two polylines a, b with monotone parameters ta, tb (same start and end);
    degenerate triangles (a repeated vertex) are dropped."""
    tris = []
    i = j = 0
    while i < len(a) - 1 or j < len(b) - 1:
        if j == len(b) - 1 or (i < len(a) - 1 and ta[i + 1] <= tb[j + 1]):
            tris.append((a[i], a[i + 1], b[j]))
            i += 1
        else:
            tris.append((a[i], b[j + 1], b[j]))
            j += 1
    return [t for t in tris if len(set(t)) == 3]


def lip_triangles() -> np.ndarray:
    """Fixed triangulation (n_tri, 3) of the 20 landmarks and 12 margin points (indices 20–31).

    Three bands: margin ring ↔ outer contour (skin), outer ↔ inner contour (lips), inner lower ↔ inner
    upper lip (mouth opening: teeth, tongue; zero area when the mouth is closed).
    """
    outer = [*range(12), 0]
    margin = [*range(20, 32), 20]
    inner = [*range(12, 20), 12]
    t12 = np.arange(13) / 12
    t8 = np.arange(9) / 8
    tris = zipper(margin, t12, outer, t12)
    tris += zipper(outer, t12, inner, t8)
    lower = [12, 13, 14, 15, 16]
    upper = [12, 19, 18, 17, 16]
    tris += zipper(lower, np.arange(5) / 4, upper, np.arange(5) / 4 + 1e-9)
    return np.array(tris, np.intp)


def _reference_frame(
    mean_shape: np.ndarray, margin_matrix: np.ndarray, triangles: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of the mean shape's triangulated region, their warp matrix, frame size and origin."""
    pts = _all_points(mean_shape, margin_matrix)
    origin = -np.floor(pts.min(axis=0)) + 1.0
    ref = pts + origin
    size = np.ceil(ref.max(axis=0)).astype(int) + 2
    gx, gy = np.meshgrid(np.arange(size[0]), np.arange(size[1]))
    grid = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(float)
    v0, v1, v2 = ref[triangles[:, 0]], ref[triangles[:, 1]], ref[triangles[:, 2]]
    e1, e2 = v1 - v0, v2 - v0
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # (T,)
    good = np.abs(det) > 1e-9
    d = grid[:, None, :] - v0[None]  # (P, T, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
        l2 = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
    l0 = 1.0 - l1 - l2
    inside = (l0 >= -1e-9) & (l1 >= -1e-9) & (l2 >= -1e-9) & good[None]
    has = inside.any(axis=1)
    tri = inside.argmax(axis=1)[has]
    pix = grid[has].astype(int)
    rows = np.arange(len(pix))
    bary = np.stack([l0[has, tri], l1[has, tri], l2[has, tri]], axis=1)
    # sample position = Σ_k bary_k · point_{tri_k}; points = landmarks + margin_matrix · landmarks
    point_w = np.zeros((len(pix), 32))
    for k in range(3):
        np.add.at(point_w, (rows, triangles[tri, k]), bary[:, k])
    lin = point_w[:, :N_POINTS] + point_w[:, N_POINTS:] @ margin_matrix[..., 0]
    rot = point_w[:, N_POINTS:] @ margin_matrix[..., 1]
    warp = np.concatenate([lin, rot], axis=1).astype(np.float32)
    return pix, warp, size, origin


# --- sampling -------------------------------------------------------------------------------------------


def _max_batch(height: int) -> int:
    """Images of this height that fit in one stacked image (OpenCV's remap needs fewer than 32767 rows)."""
    return max(1, (32766 // max(height, 1)))


def _stack(images: np.ndarray) -> np.ndarray:
    """Images (N, H, W, 3) → one tall float32 image (N·H, W, 3) for a single remap per step."""
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise InputError(f"AAM: expected RGB images (N, H, W, 3), got shape {images.shape}")
    return np.ascontiguousarray(images, dtype=np.float32).reshape(-1, images.shape[2], 3)


def _normalize(samples: np.ndarray) -> np.ndarray:
    """Per-channel zero mean, unit variance: (m, n_pix, 3) → (m, n_pix·3) texture vectors."""
    n = samples.shape[1]
    d = samples - (np.einsum("mpc->mc", samples) / n)[:, None, :]
    sd = np.sqrt(np.einsum("mpc,mpc->mc", d, d) / n) + 1e-3
    d *= (1.0 / sd)[:, None, :]
    return d.reshape(len(samples), -1)


def _sample(
    warp: np.ndarray, tall: np.ndarray, height: int, idx: np.ndarray, shapes: np.ndarray
) -> np.ndarray:
    """Normalized textures (m, n_tex) of images ``idx`` of a stacked batch at image shapes (m, 20, 2)."""
    m = len(shapes)
    xs = np.concatenate([shapes, shapes @ _ROT90], axis=1).astype(np.float32)  # (m, 40, 2)
    pos = warp @ xs.transpose(1, 2, 0).reshape(2 * N_POINTS, 2 * m)  # (n_pix, [x of m shapes, y of m shapes])
    mx = np.clip(pos[:, :m].T, 0, tall.shape[1] - 1)
    my = np.clip(pos[:, m:].T, 0, height - 1) + (np.asarray(idx, np.float32) * height)[:, None]
    out = cv2.remap(tall, mx, my, cv2.INTER_LINEAR)
    return _normalize(out.reshape(len(shapes), -1, 3))


def _pca(data: np.ndarray, variance: float, modes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (d, k) and eigenvalues (k,) of centred rows ``data``: the fewest axes keeping
    ``variance`` of the total, or exactly ``modes`` axes when given (at most the rank)."""
    _, sv, vt = np.linalg.svd(data, full_matrices=False)
    lam = sv**2 / max(len(data) - 1, 1)
    frac = np.cumsum(lam) / max(lam.sum(), 1e-300)
    k = int(np.searchsorted(frac, variance) + 1) if modes is None else modes
    k = max(1, min(k, int((lam > lam[0] * 1e-10).sum())))
    return vt[:k].T, lam[:k]


# --- build ----------------------------------------------------------------------------------------------


def build(
    images: np.ndarray,
    landmarks: np.ndarray,
    *,
    variance: float = 0.97,
    margin: tuple[float, float] = (0.3, 0.08),
    texture_scale: float = 1.0,
    modes: tuple[int, int, int] | None = None,
) -> AAM:
    """Build an AAM (Eq. 2.8–2.11) from mouth images (N, H, W, 3) and their landmarks (N, 20, 2).

    ``variance`` is the fraction kept by each of the three PCAs; ``margin`` = (κ₁, κ₂) shapes the ring of
    margin points (see ``_margin_matrix``); ``texture_scale`` scales the reference frame (1 = the training
    set's pixel size); ``modes`` fixes the numbers of shape, texture and combined modes instead (``refine``
    keeps those of its first model, so the model does not change size between iterations). Also estimates
    the fixed search matrix R (the Jacobian averaged over training images and displacements, inverted).
    """
    images = np.asarray(images)
    landmarks = np.asarray(landmarks, float)
    n = len(images)
    if landmarks.shape != (n, N_POINTS, 2):
        raise InputError(f"AAM build: landmarks must be ({n}, 20, 2), got {landmarks.shape}")
    if n < 3:
        raise InputError(f"AAM build: needs at least 3 training images, got {n}")
    mean_shape, aligned = generalized_procrustes(landmarks)
    # Eq. 2.8: shape PCA in the model frame
    shape_vecs = aligned.reshape(n, -1) - mean_shape.reshape(-1)
    n_modes = modes or (None, None, None)
    p_s, lam_s = _pca(shape_vecs, variance, n_modes[0])
    b_s = shape_vecs @ p_s
    # reference frame and warp over the fixed triangulation
    margin_m = _margin_matrix(*margin)
    triangles = lip_triangles()
    pixels, warp, size, origin = _reference_frame(mean_shape * texture_scale, margin_m, triangles)
    # Eq. 2.9: texture PCA of the shape-free patches
    textures = _textures(warp, images, landmarks)
    g_mean = textures.mean(axis=0)
    p_g, lam_g = _pca(textures - g_mean, variance, n_modes[1])
    b_g = (textures - g_mean) @ p_g
    # Eq. 2.10: combined PCA with W_s = r I
    r = np.sqrt(lam_g.sum() / max(lam_s.sum(), 1e-300))
    w_s = np.full(len(lam_s), r)
    b = np.concatenate([b_s * w_s, b_g], axis=1)
    p_c, lam_c = _pca(b, variance, n_modes[2])
    n_s = len(lam_s)
    q_s = p_s @ (p_c[:n_s] / w_s[:, None])
    q_g = p_g @ p_c[n_s:]
    model = AAM(
        mean_shape=mean_shape,
        shape_modes=p_s,
        shape_var=lam_s,
        shape_weight=w_s,
        mean_texture=g_mean.astype(np.float32),
        texture_modes=p_g,
        texture_var=lam_g,
        combined_modes=p_c,
        combined_var=lam_c,
        shape_from_c=q_s,
        texture_from_c=q_g.astype(np.float32),
        margin_matrix=margin_m,
        triangles=triangles,
        pixels=pixels,
        ref_size=size,
        ref_origin=origin,
        warp=warp,
        update=np.zeros((N_POSE + len(lam_c), len(g_mean)), np.float32),
        steps=np.zeros(N_POSE + len(lam_c)),
    )
    # Eq. 2.10 for the training images: their parameters, then the averaged Jacobian ∂r/∂q
    c_train = b @ p_c
    _, pose_q = _align_to(landmarks, mean_shape)
    q_train = np.concatenate([pose_q, c_train], axis=1)
    return _with_search_matrix(model, images, q_train)


def _textures(warp: np.ndarray, images: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """Normalized textures (N, n_tex) float64 of images (N, H, W, 3) at their shapes (N, 20, 2)."""
    step = _max_batch(images.shape[1])
    parts = [
        _sample(
            warp,
            _stack(images[s : s + step]),
            images.shape[1],
            np.arange(len(images[s : s + step])),
            shapes[s : s + step],
        )
        for s in range(0, len(images), step)
    ]
    return np.concatenate(parts).astype(float)


def _with_search_matrix(model: AAM, images: np.ndarray, q_train: np.ndarray) -> AAM:
    """Estimate J = ∂r/∂q by displacing every parameter of every training image; R = J⁺ (fixed Jacobian)."""
    scale = float(np.sqrt((model.mean_shape**2).sum(axis=1).mean()))  # ~ distance of a point from the centre
    sd = np.sqrt(model.combined_var)
    steps = np.concatenate([[0.6 / scale, 0.6 / scale, 0.6, 0.6], 0.3 * sd])
    factors = np.array([-2.0, -1.0, 1.0, 2.0])
    n_q = model.n_params
    n = len(q_train)
    disp = (np.eye(n_q)[:, None, :] * (factors[None, :, None] * steps[:, None, None])).reshape(-1, n_q)
    jac = np.zeros((model.mean_texture.size, n_q))
    for i in range(n):
        q = np.concatenate([q_train[i : i + 1], q_train[i] + disp])
        r = _residual(model, _stack(images[i : i + 1]), images.shape[1], np.zeros(len(q), np.intp), q)
        dr = (r[1:] - r[0]).reshape(n_q, len(factors), -1) / (factors[None, :, None] * steps[:, None, None])
        jac += dr.mean(axis=1).T
    jac /= n
    update = np.linalg.pinv(jac).astype(np.float32)
    return dataclasses.replace(model, update=update, steps=steps)


def _shapes(model: AAM, q: np.ndarray) -> np.ndarray:
    """Image shapes (m, 20, 2) of parameters q (m, 4 + n_c)."""
    return _apply_pose(model.shape(q[:, N_POSE:]), q[:, :N_POSE])


def _residual(model: AAM, tall: np.ndarray, height: int, idx: np.ndarray, q: np.ndarray) -> np.ndarray:
    """r = g_image − g_model (m, n_tex) at parameters q (m, 4 + n_c)."""
    g = _sample(model.warp, tall, height, idx, _shapes(model, q))
    return g - model.texture(q[:, N_POSE:])


# --- fit ------------------------------------------------------------------------------------------------


def initial_params(model: AAM, images: np.ndarray, init_shapes: np.ndarray) -> np.ndarray:
    """Search start q (N, 4 + n_c) from initial landmarks: pose by Procrustes, c by Eq. 2.10."""
    images = np.asarray(images)
    init_shapes = np.asarray(init_shapes, float)
    step = _max_batch(images.shape[1])
    parts = [
        _initial_q(model, _stack(images[s : s + step]), images.shape[1], init_shapes[s : s + step])
        for s in range(0, len(images), step)
    ]
    return np.concatenate(parts)


def _initial_q(model: AAM, tall: np.ndarray, height: int, init_shapes: np.ndarray) -> np.ndarray:
    """``initial_params`` for one stacked batch; b_s, b_g and c are clipped at ±3 standard deviations."""
    aligned, pose_q = _align_to(init_shapes, model.mean_shape)
    sd_s = np.sqrt(model.shape_var)
    b_s = (aligned.reshape(len(aligned), -1) - model.mean_shape.reshape(-1)) @ model.shape_modes
    g = _sample(model.warp, tall, height, np.arange(len(init_shapes)), init_shapes).astype(float)
    sd_g = np.sqrt(model.texture_var)
    b_g = np.clip((g - model.mean_texture) @ model.texture_modes, -3 * sd_g, 3 * sd_g)
    b = np.concatenate([np.clip(b_s, -3 * sd_s, 3 * sd_s) * model.shape_weight, b_g], axis=1)
    sd_c = np.sqrt(model.combined_var)
    return np.concatenate([pose_q, np.clip(b @ model.combined_modes, -3 * sd_c, 3 * sd_c)], axis=1)


def fit_many(
    model: AAM,
    images: np.ndarray,
    init_shapes: np.ndarray,
    *,
    max_iter: int = 20,
    tol: float = 0.01,
    batch: int = 256,
) -> AAMFit:
    """AAM search (sec. 2.3.1) on images (N, H, W, 3) from initial landmarks (N, 20, 2).

    Each step applies δq = −R r and keeps the first of 1, ½, ¼ × δq that lowers the texture error; an image
    stops when no step helps, when its landmarks move less than ``tol`` pixels, or after ``max_iter`` steps.
    Batches of ``batch`` images are processed together (one remap per step for the whole batch).
    """
    images = np.asarray(images)
    init_shapes = np.asarray(init_shapes, float)
    if init_shapes.shape != (len(images), N_POINTS, 2):
        raise InputError(f"AAM fit: init shapes must be ({len(images)}, 20, 2), got {init_shapes.shape}")
    if len(images) == 0:
        n_c = model.combined_var.size
        return AAMFit(
            np.zeros((0, N_POINTS, 2)), np.zeros((0, 4)), np.zeros((0, n_c)), np.zeros(0), np.zeros(0, int)
        )
    batch = max(1, min(batch, _max_batch(images.shape[1])))
    parts = [
        _fit_batch(model, images[s : s + batch], init_shapes[s : s + batch], max_iter, tol)
        for s in range(0, len(images), batch)
    ]
    return AAMFit(*(np.concatenate([getattr(p, f.name) for p in parts]) for f in dataclasses.fields(AAMFit)))


def fit_lips(model: AAM, images: np.ndarray, mediapipe: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The analysis' lip landmarks (N, 20, 2) float32 of a recording's normalized mouths: the AAM
    search from MediaPipe's lips (:func:`fit_many`) on every ``valid`` frame with finite MediaPipe
    landmarks, then the closure step (:func:`settle_inner_lips`, MediaPipe deciding contact, so
    closures read 0 whatever the AAM's training set); NaN on the other frames."""
    out = np.full((len(images), N_POINTS, 2), np.nan, np.float32)
    ok = np.asarray(valid, bool) & np.isfinite(mediapipe).all(axis=(1, 2))
    if ok.any():
        fitted = fit_many(model, images[ok], mediapipe[ok]).landmarks
        out[ok] = settle_inner_lips(images[ok], fitted, mediapipe[ok])
    return out


def fit(
    model: AAM, image: np.ndarray, init_shape: np.ndarray, *, max_iter: int = 20, tol: float = 0.01
) -> AAMFit:
    """AAM search on one image (H, W, 3) from initial landmarks (20, 2); an AAMFit with one row."""
    return fit_many(model, np.asarray(image)[None], np.asarray(init_shape)[None], max_iter=max_iter, tol=tol)


def _fit_batch(model: AAM, images: np.ndarray, init_shapes: np.ndarray, max_iter: int, tol: float) -> AAMFit:
    n = len(images)
    tall = _stack(images)
    height = images.shape[1]
    q = _initial_q(model, tall, height, init_shapes)
    sd_c = np.sqrt(model.combined_var)
    lo = np.concatenate([np.full(N_POSE, -np.inf), -3 * sd_c])
    hi = -lo
    idx_all = np.arange(n)
    r = _residual(model, tall, height, idx_all, q)
    err = (r**2).mean(axis=1)
    iters = np.zeros(n, int)
    active = np.ones(n, bool)
    update = model.update
    for _ in range(max_iter):
        act = np.flatnonzero(active)
        if act.size == 0:
            break
        dq = -(r[act] @ update.T).astype(float)
        pending = act
        pend_dq = dq
        moved = np.zeros(n, bool)
        for frac in (1.0, 0.5, 0.25):
            cand = np.clip(q[pending] + frac * pend_dq, lo, hi)
            rc = _residual(model, tall, height, pending, cand)
            ec = (rc**2).mean(axis=1)
            better = ec < err[pending]
            if better.any():
                ok = pending[better]
                shift = np.abs(_shapes(model, cand[better]) - _shapes(model, q[ok])).max(axis=(1, 2))
                q[ok] = cand[better]
                r[ok] = rc[better]
                err[ok] = ec[better]
                iters[ok] += 1
                moved[ok] = shift >= tol
            pending = pending[~better]
            pend_dq = pend_dq[~better]
            if pending.size == 0:
                break
        active &= moved
    return AAMFit(
        landmarks=_shapes(model, q),
        pose=_q_to_pose(q[:, :N_POSE]),
        c=q[:, N_POSE:],
        error=err,
        iterations=iters,
    )


# --- inner-lip contact (closures) -------------------------------------------------------------------------

INNER_UPPER_COLS = np.array([19, 18, 17])  # inner upper lip, left → right (pairs with INNER_LOWER_COLS)
INNER_LOWER_COLS = np.array([13, 14, 15])
_LUMA = np.array([0.299, 0.587, 0.114], np.float32)


def inner_gaps(landmarks: np.ndarray) -> np.ndarray:
    """Gap (…, 3) between the inner lips at their three column pairs (19–13, 18–14, 17–15), in pixels.

    Measured along the normal of the corner line (0 → 6, pointing down), so positive when the lower inner
    point is below the upper one; the inner height of ``mouth_measures`` is the centre column, clipped at 0.
    """
    lm = np.asarray(landmarks, float)
    axis = lm[..., RIGHT_CORNER, :] - lm[..., LEFT_CORNER, :]
    normal = (axis @ _ROT90) / np.maximum(np.linalg.norm(axis, axis=-1), 1e-12)[..., None]
    d = lm[..., INNER_LOWER_COLS, :] - lm[..., INNER_UPPER_COLS, :]
    return np.einsum("...ck,...k->...c", d, normal)


def _darkest_points(images: np.ndarray, upper: np.ndarray, lower: np.ndarray, samples: int) -> np.ndarray:
    """Darkest point (N, 3, 2) of every segment upper → lower (N, 3, 2) in the images (N, H, W, 3).

    Luminance (BT.601) is sampled at ``samples`` equidistant points of each segment (bicubic: bilinear
    samples of a blurred line have their minimum at a pixel centre, biased by up to ⅓ px); the minimum
    is refined to sub-sample precision by the parabola through it and its neighbours. At a closure the
    segment crosses the lips' contact line, a dark crease; this is where both inner contours belong.
    """
    n, height, width = images.shape[:3]
    t = np.linspace(0.0, 1.0, samples)
    pts = upper[:, :, None] + t[None, None, :, None] * (lower - upper)[:, :, None]  # (N, 3, S, 2)
    lum = np.empty(pts.shape[:3], np.float32)
    step = _max_batch(height)
    for s in range(0, n, step):
        part = pts[s : s + step].reshape(min(step, n - s), -1, 2)
        mx = np.clip(part[..., 0], 0, width - 1).astype(np.float32)
        my = (np.clip(part[..., 1], 0, height - 1) + np.arange(len(part))[:, None] * height).astype(
            np.float32
        )
        rgb = cv2.remap(_stack(images[s : s + step]), mx, my, cv2.INTER_CUBIC)
        lum[s : s + step] = (rgb @ _LUMA).reshape(-1, *pts.shape[1:3])
    k = np.clip(lum.argmin(axis=2), 1, samples - 2)
    y0, y1, y2 = (np.take_along_axis(lum, (k + o)[..., None], axis=2)[..., 0] for o in (-1, 0, 1))
    curv = y0 - 2 * y1 + y2
    offset = np.where(curv > 1e-6, 0.5 * (y0 - y2) / np.maximum(curv, 1e-6), 0.0)
    at = np.clip((k + np.clip(offset, -1.0, 1.0)) / (samples - 1), 0.0, 1.0)
    at = np.where(lum.min(axis=2) == lum.max(axis=2), 0.5, at)  # a flat profile: the middle
    return upper + at[..., None] * (lower - upper)


def settle_inner_lips(
    images: np.ndarray,
    fitted: np.ndarray,
    reference: np.ndarray,
    *,
    ratio: float = 0.5,
    samples: int = 17,
) -> np.ndarray:
    """Inner lip contours of AAM fits (N, 20, 2) that close where an independent detector sees contact.

    Why: the AAM's texture model cannot tell the dark crease where closed lips touch from a thin mouth
    opening (both are a dark band between the lips), so whether a fitted closure reads 0 depends on how the
    refinement of sec. 2.3.1 happened to label the closed mouths of its 40 training images. On GRID s1 an
    AAM trained on ``train`` left its inner contours ~1.4 px apart at p/b/m (55 % read closed), one trained
    on ``dev`` closed them (87 %). ``reference`` (N, 20, 2) are landmarks from a detector that does not
    depend on that training set (the MediaPipe lips the fit started from): its inner contours meet at
    contact.

    What: at each of the three inner column pairs where the reference sees less than ``ratio`` of the
    fitted gap g (``inner_gaps``), i.e. where the two detectors disagree on whether there is an opening
    rather than on its size, the gap is reduced to the reference gap g_ref: both points move towards the
    darkest point of the image on the segment between them (``_darkest_points``, the contact line) by the
    factor g_ref / g, so a closure collapses onto the crease. Elsewhere (openings both detectors see, where
    the AAM's sub-pixel contours are the better measurement) and for all other landmarks the fit is kept. The
    result feeds the inner height of ``features.lip_geometry`` (closure = inner height ≈ 0, sec. 2.2.1).
    """
    images = np.asarray(images)
    out = np.array(fitted, float, copy=True)
    ref = np.asarray(reference, float)
    if out.shape != (len(images), N_POINTS, 2) or ref.shape != out.shape:
        raise InputError(
            f"settle_inner_lips: fitted and reference must be ({len(images)}, 20, 2), "
            f"got {out.shape}, {ref.shape}"
        )
    if len(out) == 0:
        return out
    gap = inner_gaps(out)
    gap_ref = np.maximum(inner_gaps(ref), 0.0)
    shrink = (gap > 0) & (gap_ref < ratio * gap)
    factor = np.where(shrink, gap_ref / np.where(gap > 0, gap, 1.0), 1.0)[..., None]  # (N, 3, 1)
    upper, lower = out[:, INNER_UPPER_COLS], out[:, INNER_LOWER_COLS]
    centre = _darkest_points(images, upper, lower, samples)
    out[:, INNER_UPPER_COLS] = np.where(shrink[..., None], centre + factor * (upper - centre), upper)
    out[:, INNER_LOWER_COLS] = np.where(shrink[..., None], centre + factor * (lower - centre), lower)
    return out


# --- training-set selection -------------------------------------------------------------------------------


def selection_features(images: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
    """Per-image features (N, 6) for choosing a diverse training set: geometry plus coarse appearance.

    Columns: mouth width, outer height, inner height (``mouth_measures``), and inside the mouth opening
    (nine points between the inner lips) relative to the lips: mean luminance, maximum luminance (teeth)
    and mean redness r/(r+g+b) (tongue).
    """
    images = np.asarray(images)
    lm = np.asarray(landmarks, float)
    geom = mouth_measures(lm)
    pairs_lo = lm[:, [13, 14, 15]]
    pairs_up = lm[:, [19, 18, 17]]
    t = np.array([0.25, 0.5, 0.75])[None, None, :, None]
    inside = (pairs_up[:, :, None] + t * (pairs_lo - pairs_up)[:, :, None]).reshape(len(lm), -1, 2)
    lips = np.concatenate(
        [(lm[:, [2, 3, 4]] + lm[:, [13, 14, 15]]) / 2, (lm[:, [8, 9, 10]] + lm[:, [17, 18, 19]]) / 2], axis=1
    )
    pts = np.concatenate([inside, lips], axis=1)
    height, width = images.shape[1:3]
    step = _max_batch(height)
    rgb = np.empty((*pts.shape[:2], 3))
    for s in range(0, len(lm), step):
        part = pts[s : s + step]
        mx = np.clip(part[..., 0], 0, width - 1).astype(np.float32)
        my = (np.clip(part[..., 1], 0, height - 1) + np.arange(len(part))[:, None] * height).astype(
            np.float32
        )
        rgb[s : s + step] = cv2.remap(_stack(images[s : s + step]), mx, my, cv2.INTER_LINEAR)
    lum = rgb @ np.array([0.299, 0.587, 0.114])
    red = rgb[..., 0] / np.maximum(rgb.sum(axis=-1), 1.0)
    n_in = inside.shape[1]
    lip_lum = lum[:, n_in:].mean(axis=1)
    return np.column_stack(
        [
            geom,
            lum[:, :n_in].mean(axis=1) - lip_lum,
            lum[:, :n_in].max(axis=1) - lip_lum,
            red[:, :n_in].mean(axis=1) - red[:, n_in:].mean(axis=1),
        ]
    )


def select_training_images(features: np.ndarray, k: int = 40, *, clip: float = 3.0) -> np.ndarray:
    """Indices of ``k`` diverse images (sec. 2.3.1: "about 40 mouth images … according to lip open size,
    teeth and tongue") by farthest-point sampling of robustly standardized features (N, F).

    Features are centred on their median, scaled by their interquartile range and clipped at ±``clip``
    so that a few failed detections do not dominate; sampling starts at the most typical image (nearest the
    median) and then repeatedly adds the image farthest from all chosen ones. Deterministic.
    """
    f = np.asarray(features, float)
    if f.ndim != 2 or len(f) == 0:
        raise InputError(f"select_training_images: features must be (N, F), got {f.shape}")
    k = min(k, len(f))
    f = np.where(np.isfinite(f), f, np.nanmedian(f, axis=0))
    med = np.median(f, axis=0)
    iqr = np.subtract(*np.percentile(f, [75, 25], axis=0))
    z = np.clip((f - med) / np.where(iqr > 1e-12, iqr / 1.349, 1.0), -clip, clip)
    chosen = [int(np.argmin((z**2).sum(axis=1)))]
    dist = ((z - z[chosen[0]]) ** 2).sum(axis=1)
    for _ in range(k - 1):
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, ((z - z[nxt]) ** 2).sum(axis=1))
    return np.array(chosen, np.intp)


# --- iterative refinement of the training landmarks (sec. 2.3.1, Fig. 2.10) ------------------------------


@dataclass(frozen=True, eq=False)
class Refinement:
    """Outcome of the iterative training-set refinement."""

    model: AAM  # built on the final landmarks
    landmarks: np.ndarray  # (N, 20, 2) refined training landmarks
    corrections: np.ndarray  # (n_iter, 3): mean landmark correction per iteration: euclidean, |dx|, |dy|
    trajectories: np.ndarray  # (n_iter + 1, N, 20, 2): landmarks before the first and after every iteration
    converged: bool


def refine(
    images: np.ndarray,
    init_landmarks: np.ndarray,
    max_iter: int = 10,
    tol: float = 0.05,
    *,
    fit_iter: int = 20,
    **build_options: float | tuple[float, ...],
) -> Refinement:
    """Reduce the "manual" errors of training landmarks (sec. 2.3.1, steps 1–3, Fig. 2.10).

    Step 1: build the AAM from the training set; step 2: fit it to every training image, starting from the
    current landmarks; stop when the mean correction is below ``tol`` pixels; step 3: replace the landmarks
    by the fitted ones and repeat. The returned model is built on the final landmarks.
    """
    images = np.asarray(images)
    current = np.asarray(init_landmarks, float)
    track = [current]
    corrections = []
    converged = False
    model = build(images, current, **build_options)
    build_options = {
        "modes": (model.shape_var.size, model.texture_var.size, model.combined_var.size),
        **build_options,
    }
    for _ in range(max_iter):
        fitted = fit_many(model, images, current, max_iter=fit_iter).landmarks
        delta = fitted - current
        corrections.append([np.linalg.norm(delta, axis=2).mean(), *np.abs(delta).mean(axis=(0, 1))])
        current = fitted
        track.append(current)
        model = build(images, current, **build_options)
        if corrections[-1][0] < tol:
            converged = True
            break
    return Refinement(
        model=model,
        landmarks=current,
        corrections=np.array(corrections).reshape(-1, 3),
        trajectories=np.stack(track),
        converged=converged,
    )


# --- evaluation protocol (sec. 2.3.1, "Sub-pel accurate feature detection") -----------------------------


def _error_stats(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Point-to-point distances (pixels) between landmark sets: mean, std, max, and mean per axis."""
    d = a - b
    e = np.linalg.norm(d, axis=-1)
    per_image = e.mean(axis=-1)
    return {
        "mean": float(e.mean()),
        "std": float(e.std()),
        "max": float(e.max()),
        "image_std": float(per_image.std()),
        "mean_x": float(np.abs(d[..., 0]).mean()),
        "mean_y": float(np.abs(d[..., 1]).mean()),
    }


@dataclass(frozen=True, eq=False)
class ProtocolResult:
    """The figures of the thesis' accuracy study, plus what produced them."""

    train: np.ndarray  # indices of the 40 training images
    test: np.ndarray  # indices of the 100 test images
    manual_error: dict[str, float]  # manual (initial) vs ground-truth landmarks of the test images
    detection_error: dict[str, float]  # refined 40-image AAM on the test images vs ground truth
    detection_error_unrefined: dict[str, float]  # non-refined 40-image AAM vs ground truth
    refinement: Refinement  # of the 40-image model
    extended: Refinement  # of the 140-image model (ground truth)
    ground_truth: np.ndarray  # (n_test, 20, 2)
    detected: np.ndarray  # (n_test, 20, 2) refined model
    detected_unrefined: np.ndarray  # (n_test, 20, 2)
    fit_ms: float  # wall time of fitting the refined model, per test image


def protocol(
    images: np.ndarray,
    landmarks: np.ndarray,
    *,
    n_train: int = 40,
    n_test: int = 100,
    seed: int = 0,
    max_iter: int = 10,
    tol: float = 0.05,
    **build_options: float | tuple[float, ...],
) -> ProtocolResult:
    """The accuracy study of sec. 2.3.1 on a database of mouth images (N, H, W, 3) with initial landmarks.

    ``n_train`` diverse training images are selected (``select_training_images``) and ``n_test`` test images
    drawn at random from the rest; the initial ("manual") landmarks of both are refined: the 40-image model
    alone, and the extended model on all 140, whose fit to the test images is the ground truth. Reported:
    manual error (manual vs ground truth) and detection error (40-image model fitted from the manual marks vs
    ground truth), for the refined and the non-refined model.
    """
    import time

    images = np.asarray(images)
    landmarks = np.asarray(landmarks, float)
    if len(images) < n_train + n_test:
        raise InputError(f"protocol: needs {n_train + n_test} images, got {len(images)}")
    train = select_training_images(selection_features(images, landmarks), n_train)
    rest = np.setdiff1d(np.arange(len(images)), train)
    test = np.sort(np.random.default_rng(seed).choice(rest, n_test, replace=False))
    both = np.concatenate([train, test])
    opts = {"max_iter": max_iter, "tol": tol, **build_options}
    unrefined = build(images[train], landmarks[train], **build_options)
    refined = refine(images[train], landmarks[train], **opts)
    extended = refine(images[both], landmarks[both], **opts)
    manual = landmarks[test]
    truth = fit_many(extended.model, images[test], manual).landmarks
    t0 = time.perf_counter()
    detected = fit_many(refined.model, images[test], manual).landmarks
    fit_ms = (time.perf_counter() - t0) * 1e3 / n_test
    detected_un = fit_many(unrefined, images[test], manual).landmarks
    return ProtocolResult(
        train=train,
        test=test,
        manual_error=_error_stats(manual, truth),
        detection_error=_error_stats(detected, truth),
        detection_error_unrefined=_error_stats(detected_un, truth),
        refinement=refined,
        extended=extended,
        ground_truth=truth,
        detected=detected,
        detected_unrefined=detected_un,
        fit_ms=fit_ms,
    )
