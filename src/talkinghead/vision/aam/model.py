"""The lip AAM's model and its building (thesis Eq. 2.8–2.11).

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
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.npz import DamagedFile, read_npz, write_npz
from talkinghead.vision.aam.scheme import LEFT_CORNER, N_POINTS, OUTER, RIGHT_CORNER, ROT90, lip_triangles

N_POSE = 4


FORMAT_VERSION = 1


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
        write_npz(path, {"format_version": np.array(FORMAT_VERSION), **arrays})

    @classmethod
    def load(cls, path: str | Path) -> AAM:
        """Read a model written by :meth:`save` (:class:`~talkinghead.npz.DamagedFile` when the file
        is unreadable, :class:`InputError` when it is of another format or incomplete)."""
        try:
            return cls.from_arrays(read_npz(path))
        except DamagedFile:
            raise
        except InputError as exc:
            raise InputError(f"{path}: {exc}; rebuild the model") from None

    @classmethod
    def from_arrays(cls, data: Mapping[str, np.ndarray]) -> AAM:
        """The model of the arrays :meth:`save` writes; :class:`InputError` saying what is wrong
        when they are of another format version or incomplete."""
        version = int(data["format_version"]) if "format_version" in data else -1
        if version != FORMAT_VERSION:
            raise InputError(f"AAM format {version}, expected {FORMAT_VERSION}")
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in data]
        if missing:
            raise InputError(f"a damaged AAM, missing {missing}")
        return cls(**{n: np.asarray(data[n]) for n in names})


@dataclass(frozen=True, eq=False)
class AAMFit:
    """Result of an AAM search, one row per image."""

    landmarks: np.ndarray  # (N, 20, 2) sub-pixel image positions
    pose: np.ndarray  # (N, 4): t_x, t_y, s, θ (model frame → image)
    c: np.ndarray  # (N, n_c) combined appearance parameters
    error: np.ndarray  # (N,) final texture error mean(r²) in normalized texture units
    iterations: np.ndarray  # (N,) accepted search steps


def _apply_pose(x: np.ndarray, pose_q: np.ndarray) -> np.ndarray:
    """Model-frame shapes x (…, n, 2) under pose q = (a, b, t_x, t_y) (…, 4): (1 + a + ib)·z + t."""
    a = 1.0 + pose_q[..., 0, None]
    b = pose_q[..., 1, None]
    px = a * x[..., 0] - b * x[..., 1] + pose_q[..., 2, None]
    py = b * x[..., 0] + a * x[..., 1] + pose_q[..., 3, None]
    return np.stack([px, py], axis=-1)


def q_to_pose(q: np.ndarray) -> np.ndarray:
    """(a, b, t_x, t_y) → the thesis' p = [t_x, t_y, s, θ]."""
    return np.stack(
        [q[..., 2], q[..., 3], np.hypot(1 + q[..., 0], q[..., 1]), np.arctan2(q[..., 1], 1 + q[..., 0])], -1
    )


def _pose_to_q(p: np.ndarray) -> np.ndarray:
    """p = [t_x, t_y, s, θ] → (a, b, t_x, t_y)."""
    return np.stack(
        [p[..., 2] * np.cos(p[..., 3]) - 1, p[..., 2] * np.sin(p[..., 3]), p[..., 0], p[..., 1]], -1
    )


def align_to(shapes: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
        aligned, _ = align_to(centred, mean)
        new = aligned.mean(axis=0)
        new, _ = align_to(new[None], mean)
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
    aligned, _ = align_to(shapes, mean)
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
        "mv,...vk->...mk", margin_matrix[..., 1], x @ ROT90
    )
    return np.concatenate([x, margin], axis=-2)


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


def max_batch(height: int) -> int:
    """Images of this height that fit in one stacked image (OpenCV's remap needs fewer than 32767 rows)."""
    return max(1, (32766 // max(height, 1)))


def stack_tall(images: np.ndarray) -> np.ndarray:
    """Images (N, H, W, 3) → one tall float32 image (N·H, W, 3) for a single remap per step."""
    images = np.asarray(images)
    if images.ndim != 4 or images.shape[-1] != 3:
        raise InputError(f"AAM: expected RGB images (N, H, W, 3), got shape {images.shape}")
    return np.ascontiguousarray(images, dtype=np.float32).reshape(-1, images.shape[2], 3)


def normalize_textures(samples: np.ndarray) -> np.ndarray:
    """Per-channel zero mean, unit variance: (m, n_pix, 3) → (m, n_pix·3) texture vectors."""
    n = samples.shape[1]
    d = samples - (np.einsum("mpc->mc", samples) / n)[:, None, :]
    sd = np.sqrt(np.einsum("mpc,mpc->mc", d, d) / n) + 1e-3
    d *= (1.0 / sd)[:, None, :]
    return d.reshape(len(samples), -1)


def sample_textures(
    warp: np.ndarray, tall: np.ndarray, height: int, idx: np.ndarray, shapes: np.ndarray
) -> np.ndarray:
    """Normalized textures (m, n_tex) of images ``idx`` of a stacked batch at image shapes (m, 20, 2)."""
    m = len(shapes)
    xs = np.concatenate([shapes, shapes @ ROT90], axis=1).astype(np.float32)  # (m, 40, 2)
    pos = warp @ xs.transpose(1, 2, 0).reshape(2 * N_POINTS, 2 * m)  # (n_pix, [x of m shapes, y of m shapes])
    mx = np.clip(pos[:, :m].T, 0, tall.shape[1] - 1)
    my = np.clip(pos[:, m:].T, 0, height - 1) + (np.asarray(idx, np.float32) * height)[:, None]
    out = cv2.remap(tall, mx, my, cv2.INTER_LINEAR)
    return normalize_textures(out.reshape(len(shapes), -1, 3))


def _pca(data: np.ndarray, variance: float, modes: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes (d, k) and eigenvalues (k,) of centred rows ``data``: the fewest axes keeping
    ``variance`` of the total, or exactly ``modes`` axes when given (at most the rank)."""
    _, sv, vt = np.linalg.svd(data, full_matrices=False)
    lam = sv**2 / max(len(data) - 1, 1)
    frac = np.cumsum(lam) / max(lam.sum(), 1e-300)
    k = int(np.searchsorted(frac, variance) + 1) if modes is None else modes
    k = max(1, min(k, int((lam > lam[0] * 1e-10).sum())))
    return vt[:k].T, lam[:k]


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
    _, pose_q = align_to(landmarks, mean_shape)
    q_train = np.concatenate([pose_q, c_train], axis=1)
    return _with_search_matrix(model, images, q_train)


def _textures(warp: np.ndarray, images: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """Normalized textures (N, n_tex) float64 of images (N, H, W, 3) at their shapes (N, 20, 2)."""
    step = max_batch(images.shape[1])
    parts = [
        sample_textures(
            warp,
            stack_tall(images[s : s + step]),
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
        r = texture_residual(
            model, stack_tall(images[i : i + 1]), images.shape[1], np.zeros(len(q), np.intp), q
        )
        dr = (r[1:] - r[0]).reshape(n_q, len(factors), -1) / (factors[None, :, None] * steps[:, None, None])
        jac += dr.mean(axis=1).T
    jac /= n
    update = np.linalg.pinv(jac).astype(np.float32)
    return dataclasses.replace(model, update=update, steps=steps)


def model_shapes(model: AAM, q: np.ndarray) -> np.ndarray:
    """Image shapes (m, 20, 2) of parameters q (m, 4 + n_c)."""
    return _apply_pose(model.shape(q[:, N_POSE:]), q[:, :N_POSE])


def texture_residual(model: AAM, tall: np.ndarray, height: int, idx: np.ndarray, q: np.ndarray) -> np.ndarray:
    """r = g_image − g_model (m, n_tex) at parameters q (m, 4 + n_c)."""
    g = sample_textures(model.warp, tall, height, idx, model_shapes(model, q))
    return g - model.texture(q[:, N_POSE:])
