"""Parameters of normalized mouth images (thesis sec. 2.2.1, "Parameterization of Normalized Mouth Images").

Every mouth image of the database gets

* **appearance**: its coefficients in a PCA space of mouth images (:class:`MouthPCA`),
* **geometry**: mouth width, outer and inner lip height, from the lip landmarks (:func:`lip_geometry`),
* **articulators**: the visible share of teeth and tongue in the mouth opening (:func:`teeth_tongue`).

From these the unit selection gets its tables: the phone distance matrix ``M`` of the target cost
(Eq. 2.1–2.2, :func:`phone_distance_matrix`), the feature vectors ``U`` and weights ``k_d`` of the
visual cost (Eq. 2.3–2.4, :func:`visual_features`) and the switching ability between neutral and
smiling visemes (Eq. 3.1–3.2, :func:`switching_matrix`).

Conventions: images are RGB ``uint8`` arrays ``(N, H, W, 3)`` with an alpha mask ``(N, H, W)`` (or one
shared ``(H, W)`` mask); landmarks are pixel coordinates ``(x, y)`` of the normalized image, with
``(0, 0)`` the centre of the top-left pixel (OpenCV's convention) and ``y`` pointing down. Array-likes
of images may be numpy arrays or zarr arrays: they are read in batches, never whole.

``vision`` never imports ``speech`` (DESIGN.md, import rules): the phone set and the phone → viseme
map (``talkinghead.speech.phones.SAPI_PHONES``, ``PHONE_VISEME``) are parameters; ``database``
passes them.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path

CLOSURE_THRESHOLD = 0.025
"""Lips are closed when the inner lip height is below this share of the mouth width (1.5 px at the
view's 60 px closed-mouth width): the closure of sec. 5.1 for evaluation, and for selection."""
DEFAULT_COMPONENTS = 32
"""PCA components stored per image; Eq. 2.2 uses the first ``K = 12``, the rest are for later use."""
M_COMPONENTS = 12
"""``K`` of Eq. 2.2."""
BETA2 = 0.1
"""``β2`` of Eq. 2.2."""
N_VISEMES = 22
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
"""ITU-R BT.601 luma weights of R, G, B (grayscale PCA input)."""
PCA_FORMAT = "talkinghead.mouth_pca/1"


# --------------------------------------------------------------------------------------------------
# batched access to images (numpy or zarr)


def _take(array: Any, index: np.ndarray) -> np.ndarray:
    """Rows ``index`` (sorted ints) of a numpy or zarr array, as numpy."""
    if isinstance(array, np.ndarray):
        return array[index]
    if len(index) and np.all(np.diff(index) == 1):
        return np.asarray(array[int(index[0]) : int(index[-1]) + 1])
    if hasattr(array, "oindex"):
        return np.asarray(array.oindex[index])
    return np.asarray(array[index])


def _alpha_rows(alphas: Any, index: np.ndarray, shape: tuple[int, int]) -> np.ndarray | None:
    """Alpha of rows ``index``: ``None``, a shared ``(H, W)`` mask or per-image masks ``(n, H, W)``."""
    if alphas is None:
        return None
    if getattr(alphas, "ndim", None) == 2:
        a = np.asarray(alphas)
        if a.shape != shape:
            raise InputError(f"alpha mask is {a.shape[1]}×{a.shape[0]}, images are {shape[1]}×{shape[0]}")
        return a[None]
    a = _take(alphas, index)
    if a.shape[1:] != shape:
        raise InputError(f"alpha masks are {a.shape[2]}×{a.shape[1]}, images are {shape[1]}×{shape[0]}")
    return a


def _check_images(images: Any) -> tuple[int, int, int]:
    shape = tuple(getattr(images, "shape", ()))
    if len(shape) != 4 or shape[3] != 3:
        raise InputError(f"mouth images must be an (N, H, W, 3) RGB array, got shape {shape}")
    if np.dtype(images.dtype) != np.uint8:
        raise InputError(f"mouth images must be uint8, got {images.dtype}")
    return int(shape[0]), int(shape[1]), int(shape[2])


# --------------------------------------------------------------------------------------------------
# PCA of mouth images


@dataclass(frozen=True)
class PCAInput:
    """How a mouth image becomes a PCA input vector (the "input transform").

    The image (``width`` × ``height``) is scaled to [0, 1], multiplied by its alpha mask (when
    ``use_alpha``: pixels outside the mouth region count as black, so the background does not enter
    the appearance), converted to BT.601 luma unless ``color``, averaged over ``downsample`` ×
    ``downsample`` pixel blocks and flattened row-major (``y``, ``x``, channel).
    """

    width: int
    height: int
    downsample: int = 2
    color: bool = True
    use_alpha: bool = True
    box: tuple[int, int, int, int] | None = None
    """``(x0, y0, x1, y1)``: only this part of the image enters the PCA (``None``: all of it). The
    build uses the lips' bounding box plus a margin: the normalized image also shows cheeks and chin,
    whose shading varies with pose and light, and a PCA of the whole image spends its first
    components on that instead of on articulation (on GRID, r_pca of the first component against real
    trajectories went from 0.56 to 0.85 with the lip box)."""

    def __post_init__(self) -> None:
        if self.box is not None:
            x0, y0, x1, y1 = (int(v) for v in self.box)
            d = self.downsample
            if (
                not (0 <= x0 < x1 <= self.width and 0 <= y0 < y1 <= self.height)
                or (x1 - x0) % d
                or (y1 - y0) % d
            ):
                raise InputError(
                    f"PCA box {self.box} must lie inside the {self.width}×{self.height} image with sides "
                    f"divisible by downsample={d}"
                )
            object.__setattr__(self, "box", (x0, y0, x1, y1))

    @property
    def size(self) -> tuple[int, int]:
        """``(w, h)`` of the part of the image that is used."""
        if self.box is None:
            return self.width, self.height
        x0, y0, x1, y1 = self.box
        return x1 - x0, y1 - y0

    @property
    def shape(self) -> tuple[int, int, int]:
        """Shape ``(h, w, c)`` of an input vector viewed as an image."""
        w, h = self.size
        return (h // self.downsample, w // self.downsample, 3 if self.color else 1)

    @property
    def dims(self) -> int:
        h, w, c = self.shape
        return h * w * c

    def vectors(self, images: np.ndarray, alphas: np.ndarray | None = None) -> np.ndarray:
        """Input vectors ``(n, dims)`` float32 of a batch of images ``(n, H, W, 3)`` uint8."""
        n, h, w, _ = images.shape
        if (w, h) != (self.width, self.height):
            raise InputError(f"mouth images are {w}×{h}; this PCA was fitted on {self.width}×{self.height}")
        if self.box is not None:
            x0, y0, x1, y1 = self.box
            images = images[:, y0:y1, x0:x1]
            if alphas is not None:
                alphas = alphas[..., y0:y1, x0:x1]
            h, w = y1 - y0, x1 - x0
        x = images.astype(np.float32)
        x *= np.float32(1 / 255)
        if self.use_alpha and alphas is not None:
            x *= (alphas.astype(np.float32) * np.float32(1 / 255))[..., None]
        if not self.color:
            x = (x @ LUMA)[..., None]
        d = self.downsample
        if d > 1:
            x = x.reshape(n, h // d, d, w // d, d, x.shape[-1]).mean(axis=(2, 4), dtype=np.float32)
        return x.reshape(n, -1)


@dataclass(frozen=True, eq=False)
class MouthPCA:
    """A PCA space of mouth images (appearance parameters, sec. 2.2.1).

    ``components`` are orthonormal rows ``(C, dims)``; ``eigenvalues`` the variance of the training
    images along each (descending); ``explained_variance_ratio`` the share of the total variance of
    the training images. Coefficients are ``(x - mean) @ components.T`` of the input vectors ``x``.
    """

    mean: np.ndarray
    components: np.ndarray
    eigenvalues: np.ndarray
    explained_variance_ratio: np.ndarray
    input: PCAInput
    samples: int = 0
    """Number of images the space was fitted on."""

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    def transform(
        self, images: Any, alphas: Any = None, *, n_components: int | None = None, batch_size: int = 512
    ) -> np.ndarray:
        """PCA coefficients ``(N, K)`` float32 of mouth images (numpy or zarr), read in batches."""
        n, h, w = _check_images(images)
        k = self.n_components if n_components is None else min(n_components, self.n_components)
        comps = self.components[:k]
        out = np.empty((n, k), dtype=np.float32)
        for s in range(0, n, batch_size):
            idx = np.arange(s, min(n, s + batch_size))
            a = _alpha_rows(alphas, idx, (h, w)) if self.input.use_alpha else None
            x = self.input.vectors(_take(images, idx), a)
            x -= self.mean
            out[idx] = x @ comps.T
        return out

    def reconstruct(self, coefficients: np.ndarray) -> np.ndarray:
        """Input vectors back from coefficients, as images ``(N, h, w, c)`` float32 (in [0, 1])."""
        c = np.atleast_2d(np.asarray(coefficients, dtype=np.float32))
        x = c @ self.components[: c.shape[1]] + self.mean
        return x.reshape(len(c), *self.input.shape)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The npz form (see :func:`save_pca`)."""
        i = self.input
        return {
            "format": np.array(PCA_FORMAT),
            "mean": self.mean,
            "components": self.components,
            "eigenvalues": self.eigenvalues,
            "explained_variance_ratio": self.explained_variance_ratio,
            "input": np.array([i.width, i.height, i.downsample, int(i.color), int(i.use_alpha)], np.int64),
            "box": np.array(i.box if i.box is not None else (-1, -1, -1, -1), np.int64),
            "samples": np.array(self.samples, np.int64),
        }

    @staticmethod
    def from_arrays(arrays: Any) -> MouthPCA:
        """Inverse of :meth:`to_arrays`; raises :class:`InputError` when the arrays are not a PCA."""
        try:
            if str(arrays["format"]) != PCA_FORMAT:
                raise InputError(f"not a talkinghead mouth PCA (format {arrays['format']!s})")
            w, h, d, color, alpha = (int(v) for v in arrays["input"])
            pca = MouthPCA(
                mean=np.asarray(arrays["mean"], np.float32),
                components=np.asarray(arrays["components"], np.float32),
                eigenvalues=np.asarray(arrays["eigenvalues"], np.float64),
                explained_variance_ratio=np.asarray(arrays["explained_variance_ratio"], np.float64),
                input=PCAInput(w, h, d, bool(color), bool(alpha), _box(arrays)),
                samples=int(arrays["samples"]),
            )
        except KeyError as e:
            raise InputError(f"mouth PCA file lacks the array {e}; rebuild the speaker database") from None
        if pca.components.shape[1] != pca.input.dims or pca.mean.shape != (pca.input.dims,):
            raise InputError("mouth PCA arrays do not match its input size; rebuild the speaker database")
        return pca


def _box(arrays: Any) -> tuple[int, int, int, int] | None:
    """The PCA box of an npz (absent in files written before it existed: the whole image)."""
    if "box" not in arrays:
        return None
    box = tuple(int(v) for v in arrays["box"])
    return None if box[0] < 0 else box  # type: ignore[return-value]


def fit_mouth_pca(
    images: Any,
    alphas: Any = None,
    *,
    n_components: int = DEFAULT_COMPONENTS,
    downsample: int = 2,
    color: bool = True,
    use_alpha: bool = True,
    box: tuple[int, int, int, int] | None = None,
    max_samples: int | None = 10_000,
    batch_size: int = 512,
    max_memory: int = 512 << 20,
    seed: int = 0,
) -> MouthPCA:
    """Fit the PCA space of mouth images (sec. 2.2.1).

    ``images`` ``(N, H, W, 3)`` uint8 (numpy or zarr) with ``alphas`` (``(N, H, W)``, one shared
    ``(H, W)`` mask or ``None``); see :class:`PCAInput` for ``downsample``, ``color``, ``use_alpha``.
    At most ``max_samples`` images (a seeded random subset, ``None`` = all) are used. When their
    input vectors fit in ``max_memory`` bytes they are loaded (in batches) and decomposed by a
    randomized SVD; otherwise an :class:`~sklearn.decomposition.IncrementalPCA` streams over them
    in batches of ``batch_size``. 22,500 images of 128×96×3 at ``downsample=2`` are 9216-dimensional
    vectors: 10,000 of them take 369 MB.
    """
    n, h, w = _check_images(images)
    if downsample < 1 or h % downsample or w % downsample:
        raise InputError(f"downsample={downsample} must divide the mouth image size {w}×{h}")
    if n < 2:
        raise InputError(f"a mouth PCA needs at least 2 images, got {n}; record more video")
    spec = PCAInput(w, h, downsample, color, use_alpha, box)
    rng = np.random.default_rng(seed)
    index = np.arange(n)
    if max_samples is not None and n > max_samples:
        index = np.sort(rng.choice(n, size=max_samples, replace=False))
    m = len(index)
    k = max(1, min(n_components, m - 1, spec.dims))
    batches = [index[s : s + batch_size] for s in range(0, m, batch_size)]

    def vectors(rows: np.ndarray) -> np.ndarray:
        return spec.vectors(_take(images, rows), _alpha_rows(alphas if use_alpha else None, rows, (h, w)))

    # scikit-learn is imported here, not at module level: reading a database needs no PCA fit
    from sklearn.decomposition import IncrementalPCA
    from sklearn.utils.extmath import randomized_svd

    if m * spec.dims * 4 <= max_memory:
        x = np.empty((m, spec.dims), dtype=np.float32)
        pos = 0
        for rows in batches:
            x[pos : pos + len(rows)] = vectors(rows)
            pos += len(rows)
        mean = x.mean(axis=0, dtype=np.float64).astype(np.float32)
        x -= mean
        total = float(np.einsum("ij,ij->", x, x, dtype=np.float64)) / (m - 1)
        _, s, vt = randomized_svd(x, k, n_oversamples=max(10, k), n_iter=6, random_state=seed)
        eig = s.astype(np.float64) ** 2 / (m - 1)
        comps = vt.astype(np.float32)
        ratio = eig / total if total > 0 else np.zeros_like(eig)
    else:
        if len(batches) > 1 and len(batches[-1]) < k + 1:  # IncrementalPCA needs batches ≥ k
            batches[-2:] = [np.concatenate(batches[-2:])]
        ipca = IncrementalPCA(n_components=k)
        for rows in batches:
            ipca.partial_fit(vectors(rows))
        mean = ipca.mean_.astype(np.float32)
        comps = ipca.components_.astype(np.float32)
        eig = ipca.explained_variance_.astype(np.float64)
        ratio = ipca.explained_variance_ratio_.astype(np.float64)
    return MouthPCA(mean, comps, eig, ratio, spec, samples=m)


def save_pca(path: str | os.PathLike, pca: MouthPCA) -> None:
    """Write a :class:`MouthPCA` to an ``.npz`` file atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez(f, **pca.to_arrays())


def load_pca(path: str | os.PathLike) -> MouthPCA:
    """Read a :class:`MouthPCA` written by :func:`save_pca`."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return MouthPCA.from_arrays({k: z[k] for k in z.files})
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(f"{path}: cannot read the mouth PCA ({e}); rebuild the speaker database") from None


# --------------------------------------------------------------------------------------------------
# geometry from lip landmarks


def _as_index(a: Any, name: str) -> np.ndarray:
    idx = np.asarray(a, dtype=np.int64).ravel()
    if idx.size < 2:
        raise InputError(f"lip layout: {name} needs at least 2 points, got {idx.size}")
    return idx


@dataclass(frozen=True, eq=False)
class LipLayout:
    """Which landmarks are which: four lip chains, each ordered from the left to the right corner.

    ``outer_upper``/``outer_lower`` run along the outer lip contour, ``inner_upper``/``inner_lower``
    along the inner one (the mouth opening); chains may share their end points. ``corners`` are
    the two mouth corners (their distance is the mouth width; heights are measured perpendicular
    to the line through them).
    Build it from closed contours with :meth:`from_contours`.
    """

    outer_upper: np.ndarray
    outer_lower: np.ndarray
    inner_upper: np.ndarray
    inner_lower: np.ndarray
    corners: np.ndarray

    def __post_init__(self) -> None:
        for name in ("outer_upper", "outer_lower", "inner_upper", "inner_lower", "corners"):
            object.__setattr__(self, name, _as_index(getattr(self, name), name))
        if self.corners.size != 2:
            raise InputError(f"lip layout: corners must be 2 landmark indices, got {self.corners.size}")

    @property
    def outer(self) -> np.ndarray:
        """The outer lip polygon (upper chain, then the lower chain backwards)."""
        return _polygon(self.outer_upper, self.outer_lower)

    @property
    def inner(self) -> np.ndarray:
        """The inner lip polygon: the outline of the mouth opening."""
        return _polygon(self.inner_upper, self.inner_lower)

    @property
    def size(self) -> int:
        """Smallest landmark count this layout fits."""
        return int(
            max(
                a.max()
                for a in (
                    self.outer_upper,
                    self.outer_lower,
                    self.inner_upper,
                    self.inner_lower,
                    self.corners,
                )
            )
            + 1
        )

    @staticmethod
    def from_contours(
        outer: Sequence[int], inner: Sequence[int], corners: Sequence[int], reference: np.ndarray
    ) -> LipLayout:
        """Split closed outer and inner contours (landmark indices in order around the lips, either
        direction) into upper and lower chains, using a reference shape ``(L, 2)`` (e.g. an AAM's
        mean shape) to tell left from right and up from down. The outer contour is split at the
        ``corners``, the inner one at its points nearest the left and right corners along the
        mouth axis.
        """
        ref = np.asarray(reference, dtype=np.float64)[..., :2]
        c = _as_index(corners, "corners")
        if ref.ndim != 2 or c.size != 2:
            raise InputError("lip layout: reference must be (L, 2) points and corners 2 indices")
        if ref[c[0], 0] > ref[c[1], 0]:
            c = c[::-1]
        axis = ref[c[1]] - ref[c[0]]
        axis /= max(float(np.linalg.norm(axis)), 1e-12)
        normal = np.array([-axis[1], axis[0]])
        mid = (ref[c[0]] + ref[c[1]]) / 2

        def split(loop_in: Sequence[int], name: str) -> tuple[np.ndarray, np.ndarray]:
            loop = _as_index(loop_in, name)
            if loop.size < 3:
                raise InputError(f"lip layout: the {name} contour needs at least 3 points")
            u = (ref[loop] - mid) @ axis
            pos = [int(np.flatnonzero(loop == ci)[0]) if np.any(loop == ci) else -1 for ci in c]
            a = pos[0] if pos[0] >= 0 else int(np.argmin(u))
            b = pos[1] if pos[1] >= 0 else int(np.argmax(u))
            n = loop.size
            one = loop[(a + np.arange((b - a) % n + 1)) % n]
            two = loop[(b + np.arange((a - b) % n + 1)) % n][::-1]
            if ((ref[one] - mid) @ normal).mean() <= ((ref[two] - mid) @ normal).mean():
                return one, two
            return two, one

        ou, ol = split(outer, "outer")
        iu, il = split(inner, "inner")
        return LipLayout(ou, ol, iu, il, c)


def _polygon(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    low = lower[::-1]
    if low[0] == upper[-1]:
        low = low[1:]
    if low.size and low[-1] == upper[0]:
        low = low[:-1]
    return np.concatenate([upper, low])


@dataclass(frozen=True, eq=False)
class LipGeometry:
    """Geometric features per image, in pixels of the normalized mouth image (sec. 2.2.1).

    ``mouth_width``: distance of the corners; ``outer_height``: extent of the outer lip contour
    perpendicular to the corner line; ``inner_height``: the widest gap between the inner lip
    chains (0 at a closure, never negative).
    """

    mouth_width: np.ndarray
    outer_height: np.ndarray
    inner_height: np.ndarray

    def __len__(self) -> int:
        return len(self.mouth_width)


def _check_landmarks(landmarks: Any, layout: LipLayout) -> np.ndarray:
    p = np.asarray(landmarks, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] < 2 or p.shape[1] < layout.size:
        raise InputError(
            f"lip landmarks must be an (N, L, 2) array with L ≥ {layout.size}, got shape {p.shape}"
        )
    if not np.all(np.isfinite(p[..., :2])):
        raise InputError("lip landmarks contain NaN or infinite values; mark those frames invalid instead")
    return p[..., :2]


def _mouth_frame(p: np.ndarray, layout: LipLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per image: width, and the mouth's axes (origin between the corners, u → right, v → down)."""
    left, right = p[:, layout.corners[0]], p[:, layout.corners[1]]
    d = right - left
    width = np.linalg.norm(d, axis=1)
    axis = np.where(width[:, None] > 1e-9, d / np.maximum(width, 1e-9)[:, None], [1.0, 0.0])
    axis *= np.where(axis[:, :1] < 0, -1.0, 1.0)  # u → right in the (frontal) image, so v → down
    normal = np.stack([-axis[:, 1], axis[:, 0]], axis=1)
    return width, (left + right) / 2, axis, normal


def _uv(p: np.ndarray, idx: np.ndarray, mid: np.ndarray, axis: np.ndarray, normal: np.ndarray):
    q = p[:, idx] - mid[:, None]
    return np.einsum("nlk,nk->nl", q, axis), np.einsum("nlk,nk->nl", q, normal)


def _profile(u: np.ndarray, v: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Piecewise-linear ``v(u)`` of each row's chain, evaluated at ``q`` ``(N, S)``."""
    order = np.argsort(u, axis=1)
    u = np.take_along_axis(u, order, axis=1)
    v = np.take_along_axis(v, order, axis=1)
    j = np.clip((u[:, None, :] <= q[:, :, None]).sum(axis=2) - 1, 0, u.shape[1] - 2)
    u0, u1 = np.take_along_axis(u, j, 1), np.take_along_axis(u, j + 1, 1)
    v0, v1 = np.take_along_axis(v, j, 1), np.take_along_axis(v, j + 1, 1)
    du = u1 - u0
    t = np.clip(np.divide(q - u0, du, out=np.zeros_like(du), where=du > 1e-9), 0.0, 1.0)
    return v0 + t * (v1 - v0)


def lip_geometry(landmarks: Any, layout: LipLayout) -> LipGeometry:
    """Mouth width, outer and inner lip height of every image (sec. 2.2.1), vectorised.

    ``landmarks`` ``(N, L, 2)`` pixel coordinates (extra coordinates beyond ``x, y`` are ignored).
    Heights are measured perpendicular to the line through the corners, so a tilted mouth
    measures the same. The inner height is the largest gap ``lower(u) - upper(u)`` between the
    piecewise-linear inner chains over their common ``u`` range; it is exact (the maximum of a
    difference of piecewise-linear functions lies at a vertex) and clipped at 0, so lips pressed
    together (or crossing landmark chains) give 0.
    """
    p = _check_landmarks(landmarks, layout)
    width, mid, axis, normal = _mouth_frame(p, layout)
    _, vou = _uv(p, layout.outer_upper, mid, axis, normal)
    _, vol = _uv(p, layout.outer_lower, mid, axis, normal)
    outer = np.clip(vol.max(axis=1) - vou.min(axis=1), 0.0, None)
    uu, vu = _uv(p, layout.inner_upper, mid, axis, normal)
    ul, vl = _uv(p, layout.inner_lower, mid, axis, normal)
    lo = np.maximum(uu.min(axis=1), ul.min(axis=1))
    hi = np.minimum(uu.max(axis=1), ul.max(axis=1))
    q = np.clip(np.concatenate([uu, ul], axis=1), lo[:, None], hi[:, None])
    gap = (_profile(ul, vl, q) - _profile(uu, vu, q)).max(axis=1)
    inner = np.where(hi > lo, np.clip(gap, 0.0, None), 0.0)
    return LipGeometry(width.astype(np.float32), outer.astype(np.float32), inner.astype(np.float32))


# --------------------------------------------------------------------------------------------------
# teeth and tongue


@dataclass(frozen=True)
class ColourRules:
    """Colour rules for teeth and tongue pixels inside the mouth opening, in CIELAB.

    CIELAB (``L*`` 0–100, ``a*`` red–green, ``b*`` yellow–blue) separates lightness from colour, and
    every threshold is *relative to the image's own lip colour* (the median ``L*, a*, b*`` of the lip
    ring between the outer and inner polygon), so a global change of illumination or a speaker's
    skin tone does not move the decisions.

    * **teeth**: lighter than the lips by ``teeth_min_dl`` and nearly grey: chroma
      ``C* = hypot(a*, b*)`` at most ``max(teeth_max_chroma × C*_lips, teeth_abs_chroma)``.
    * **tongue** (not teeth): lip-like colour (hue within ``tongue_max_hue`` degrees of the lip hue,
      chroma at least ``tongue_min_chroma × C*_lips``), not the dark oral cavity (``L*`` at least
      ``tongue_min_l × L*_lips``) and not much lighter than the lips (``tongue_max_dl``).

    A mouth whose inner height is below ``closed_px`` has neither (0, 0). Pixels with alpha below
    ``min_alpha`` are ignored.
    """

    teeth_min_dl: float = 10.0
    teeth_max_chroma: float = 0.6
    teeth_abs_chroma: float = 12.0
    tongue_min_chroma: float = 0.5
    tongue_max_hue: float = 30.0
    tongue_min_l: float = 0.4
    tongue_max_dl: float = 12.0
    closed_px: float = 1.0
    min_alpha: int = 128


@dataclass(frozen=True, eq=False)
class Visibility:
    """Share (0–1) of the mouth opening (inner lip polygon) showing teeth and tongue (sec. 2.2.1)."""

    teeth: np.ndarray
    tongue: np.ndarray


def _fill(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    mask = np.zeros(shape, dtype=np.uint8)
    cv2.fillPoly(mask, [np.round(points * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def _masked_median(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Per row median of ``values`` ``(b, P, c)`` over the pixels where ``mask`` ``(b, P)``; 0 if none."""
    v = np.sort(np.where(mask[..., None], values, np.inf), axis=1)
    k = mask.sum(axis=1)
    lo = np.clip((k - 1) // 2, 0, None)[:, None, None]
    hi = np.clip(k // 2, 0, None)[:, None, None]
    med = (np.take_along_axis(v, lo, 1) + np.take_along_axis(v, hi, 1))[:, 0] / 2
    return np.where(k[:, None] > 0, med, 0.0)


def teeth_tongue(
    images: Any,
    landmarks: Any,
    layout: LipLayout,
    *,
    alphas: Any = None,
    inner_height: np.ndarray | None = None,
    rules: ColourRules = ColourRules(),
    batch_size: int = 256,
) -> Visibility:
    """Visibility of teeth and tongue per image (sec. 2.2.1), with :class:`ColourRules`.

    ``images`` ``(N, H, W, 3)`` RGB uint8 (numpy or zarr), ``landmarks`` ``(N, L, 2)``, ``alphas``
    as in :func:`fit_mouth_pca`. ``inner_height`` is computed from the landmarks unless given.
    """
    n, h, w = _check_images(images)
    p = _check_landmarks(landmarks, layout)
    if len(p) != n:
        raise InputError(f"{n} mouth images but {len(p)} landmark sets; give one per image")
    inner_h = lip_geometry(p, layout).inner_height if inner_height is None else np.asarray(inner_height)
    teeth = np.zeros(n, dtype=np.float32)
    tongue = np.zeros(n, dtype=np.float32)
    inner_idx, outer_idx = layout.inner, layout.outer
    cos_hue = np.cos(np.deg2rad(rules.tongue_max_hue))
    for s in range(0, n, batch_size):
        idx = np.arange(s, min(n, s + batch_size))
        open_ = inner_h[idx] >= rules.closed_px
        if not open_.any():
            continue
        idx = idx[open_]
        b = len(idx)
        # work on the box around this batch's lips only (the rest of the image never counts)
        box = p[idx][:, outer_idx]
        x0, y0 = np.clip(np.floor(box.min(axis=(0, 1))).astype(int) - 1, 0, [w, h])
        x1, y1 = np.clip(np.ceil(box.max(axis=(0, 1))).astype(int) + 2, 0, [w, h])
        if x1 <= x0 or y1 <= y0:
            continue
        bh, bw = y1 - y0, x1 - x0
        rgb = _take(images, idx)[:, y0:y1, x0:x1].astype(np.float32) * np.float32(1 / 255)
        lab = cv2.cvtColor(rgb.reshape(b * bh, bw, 3), cv2.COLOR_RGB2Lab).reshape(b, bh * bw, 3)
        shift = np.array([x0, y0], dtype=np.float64)
        inner = np.stack([_fill(p[i, inner_idx] - shift, (bh, bw)) for i in idx]).reshape(b, -1)
        outer = np.stack([_fill(p[i, outer_idx] - shift, (bh, bw)) for i in idx]).reshape(b, -1)
        alpha = _alpha_rows(alphas, idx, (h, w))
        if alpha is not None:
            ok = (alpha[:, y0:y1, x0:x1] >= rules.min_alpha).reshape(len(alpha), -1)
            inner &= ok
            outer &= ok
        ring = outer & ~inner
        ring = np.where(ring.sum(axis=1, keepdims=True) >= 8, ring, outer)
        ref = _masked_median(lab, ring)  # no lip pixels at all: 0 (black), nothing will match
        big_l, a, bb = lab[..., 0], lab[..., 1], lab[..., 2]
        lip_l, lip_a, lip_b = ref[:, :1], ref[:, 1:2], ref[:, 2:3]
        lip_c = np.hypot(lip_a, lip_b)
        chroma = np.hypot(a, bb)
        is_teeth = (big_l >= lip_l + rules.teeth_min_dl) & (
            chroma <= np.maximum(rules.teeth_max_chroma * lip_c, rules.teeth_abs_chroma)
        )
        same_hue = (a * lip_a + bb * lip_b) >= cos_hue * chroma * lip_c
        is_tongue = (
            ~is_teeth
            & same_hue
            & (chroma >= rules.tongue_min_chroma * lip_c)
            & (big_l >= rules.tongue_min_l * lip_l)
            & (big_l <= lip_l + rules.tongue_max_dl)
        )
        area = inner.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            teeth[idx] = np.where(area > 0, (is_teeth & inner).sum(axis=1) / area, 0.0)
            tongue[idx] = np.where(area > 0, (is_tongue & inner).sum(axis=1) / area, 0.0)
    return Visibility(teeth, tongue)


# --------------------------------------------------------------------------------------------------
# phone distance matrix M (Eq. 2.2)


def gamma_weights(k: int = M_COMPONENTS, beta2: float = BETA2) -> np.ndarray:
    """``γ_k = e^(β2 |k − K|)``, ``k = 1 … K`` (Eq. 2.2): the first components weigh most."""
    kk = np.arange(1, k + 1)
    return np.exp(beta2 * np.abs(kk - k))


@dataclass(frozen=True, eq=False)
class PhoneDistances:
    """The phone distance matrix ``M`` of the target cost (Eq. 2.1–2.2), rows in ``phones`` order.

    ``means`` are the average PCA weights per phone (``\\overline{PCA}_{Ph}``); for a phone with no
    frames (``counts == 0``, listed in ``missing``) they are filled from the frames of the other
    phones of its viseme (``filled_from`` = ``"viseme"``) or, when the viseme has none either, from
    all frames (``"global"``); present phones have ``""``.
    """

    phones: tuple[str, ...]
    matrix: np.ndarray
    means: np.ndarray
    counts: np.ndarray
    filled_from: tuple[str, ...]
    gamma: np.ndarray
    beta2: float

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(p for p, c in zip(self.phones, self.counts, strict=True) if c == 0)

    def distance(self, a: str, b: str) -> float:
        i, j = self.phones.index(a), self.phones.index(b)
        return float(self.matrix[i, j])

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "phones": np.array(self.phones),
            "matrix": self.matrix,
            "means": self.means,
            "counts": self.counts,
            "filled_from": np.array(self.filled_from),
            "gamma": self.gamma,
            "beta2": np.array(self.beta2),
        }

    @staticmethod
    def from_arrays(arrays: Any) -> PhoneDistances:
        try:
            return PhoneDistances(
                phones=tuple(str(p) for p in arrays["phones"]),
                matrix=np.asarray(arrays["matrix"], np.float64),
                means=np.asarray(arrays["means"], np.float64),
                counts=np.asarray(arrays["counts"], np.int64),
                filled_from=tuple(str(p) for p in arrays["filled_from"]),
                gamma=np.asarray(arrays["gamma"], np.float64),
                beta2=float(arrays["beta2"]),
            )
        except KeyError as e:
            raise InputError(
                f"phone distance file lacks the array {e}; rebuild the speaker database"
            ) from None


def phone_distance_matrix(
    phones: Any,
    coefficients: np.ndarray,
    phone_set: Sequence[str],
    phone_viseme: dict[str, int],
    *,
    valid: np.ndarray | None = None,
    n_components: int = M_COMPONENTS,
    beta2: float = BETA2,
) -> PhoneDistances:
    """``M(Ph_i, Ph_j) = sqrt(Σ_k γ_k² (PCA̅_{Ph_i,k} − PCA̅_{Ph_j,k})²) / Σ_k γ_k`` (Eq. 2.2).

    ``phones`` ``(N,)`` per-frame labels, ``coefficients`` ``(N, C ≥ K)`` PCA weights, ``phone_set``
    the row order (``SAPI_PHONES``), ``phone_viseme`` phone → viseme (``PHONE_VISEME``) for filling
    missing phones. Only ``valid`` frames count. The result is symmetric with a zero diagonal. With
    fewer than ``K`` PCA components (a database of a handful of frames) all of them are used.
    """
    labels = np.asarray(phones).astype(str)
    coef = np.asarray(coefficients, dtype=np.float64)
    if coef.ndim != 2 or len(coef) != len(labels):
        raise InputError(f"{len(labels)} phone labels but PCA coefficients of shape {coef.shape}")
    n_components = min(n_components, coef.shape[1])  # a tiny database may have fewer than K
    if valid is not None:
        keep = np.asarray(valid, dtype=bool)
        labels, coef = labels[keep], coef[keep]
    if len(labels) == 0:
        raise InputError("no valid frames to compute the phone distance matrix from; check the recordings")
    coef = coef[:, :n_components]
    order = {p: i for i, p in enumerate(phone_set)}
    uniq, inverse = np.unique(labels, return_inverse=True)
    unknown = [u for u in uniq if u not in order]
    if unknown:
        raise InputError(f"unknown phone labels {unknown}; the phone set is: {' '.join(phone_set)}")
    idx = np.array([order[u] for u in uniq], dtype=np.int64)[inverse]
    n_ph = len(phone_set)
    counts = np.bincount(idx, minlength=n_ph)
    sums = np.zeros((n_ph, n_components))
    np.add.at(sums, idx, coef)
    means = np.divide(sums, counts[:, None], out=np.zeros_like(sums), where=counts[:, None] > 0)
    vis = np.array([phone_viseme[p] for p in phone_set])
    v_counts = np.bincount(vis, weights=counts, minlength=vis.max() + 1)
    v_sums = np.zeros((vis.max() + 1, n_components))
    np.add.at(v_sums, vis, sums)
    global_mean = coef.mean(axis=0)
    filled = []
    for i in range(n_ph):
        if counts[i] > 0:
            filled.append("")
        elif v_counts[vis[i]] > 0:
            means[i] = v_sums[vis[i]] / v_counts[vis[i]]
            filled.append("viseme")
        else:
            means[i] = global_mean
            filled.append("global")
    gamma = gamma_weights(n_components, beta2)
    weighted = means * gamma
    from scipy.spatial.distance import cdist  # here: synthesis reads a database without scipy.spatial

    matrix = cdist(weighted, weighted) / gamma.sum()
    np.fill_diagonal(matrix, 0.0)
    matrix = (matrix + matrix.T) / 2
    return PhoneDistances(tuple(phone_set), matrix, means, counts, tuple(filled), gamma, beta2)


# --------------------------------------------------------------------------------------------------
# visual feature vector U and weights k_d (Eq. 2.3–2.4)


@dataclass(frozen=True)
class VisualWeights:
    """Weights ``k_d`` of the visual cost (Eq. 2.4) by feature group.

    ``pca`` is the total weight of the PCA block, spread over its ``n_pca`` components in proportion
    to their eigenvalues (``k_d = pca · λ_d / Σ_{j≤n_pca} λ_j``, as the thesis prescribes); the other
    weights apply to one feature each.
    """

    pca: float = 1.0
    mouth_width: float = 1.0
    outer_height: float = 1.0
    inner_height: float = 1.0
    teeth: float = 0.5
    tongue: float = 0.5
    n_pca: int = M_COMPONENTS


@dataclass(frozen=True, eq=False)
class VisualFeatures:
    """Feature vectors ``U`` ``(N, D)`` float32, weights ``k_d`` ``(D,)`` and column ``names``.

    Columns: ``pca1 … pcaK`` (coefficients divided by ``sqrt(λ_1)``, so the first has unit variance
    and the rest keep their relative spread), ``mouth_width``, ``outer_height``, ``inner_height``
    (divided by ``length_scale``, the median mouth width in pixels: fractions of a mouth width),
    ``teeth``, ``tongue`` (0–1 as they are). ``scales`` maps a column back to its raw unit
    (``raw = U · scale``).
    """

    matrix: np.ndarray
    weights: np.ndarray
    names: tuple[str, ...]
    scales: np.ndarray = field(repr=False)


def visual_features(
    coefficients: np.ndarray,
    eigenvalues: np.ndarray,
    geometry: LipGeometry,
    visibility: Visibility,
    weights: VisualWeights = VisualWeights(),
    *,
    length_scale: float | None = None,
) -> VisualFeatures:
    """The articulator feature vectors of Eq. 2.3–2.4 (see :class:`VisualFeatures`, :class:`VisualWeights`).

    Pass the same ``length_scale`` (e.g. from the whole database) when computing features of a
    subset, so the units agree; by default it is the median positive mouth width of these frames.
    """
    coef = np.asarray(coefficients, dtype=np.float64)
    lam = np.asarray(eigenvalues, dtype=np.float64)
    k = min(weights.n_pca, coef.shape[1], lam.size)
    n = len(coef)
    if not (len(geometry) == len(visibility.teeth) == n):
        raise InputError(f"feature lengths differ: {n} PCA rows, {len(geometry)} geometry rows")
    if length_scale is None:
        w = geometry.mouth_width[geometry.mouth_width > 0]
        length_scale = float(np.median(w)) if w.size else 1.0
    pca_scale = float(np.sqrt(lam[0])) if lam.size and lam[0] > 0 else 1.0
    lam_k = lam[:k]
    k_pca = weights.pca * lam_k / lam_k.sum() if lam_k.sum() > 0 else np.full(k, weights.pca / max(k, 1))
    names = (
        *(f"pca{i + 1}" for i in range(k)),
        "mouth_width",
        "outer_height",
        "inner_height",
        "teeth",
        "tongue",
    )
    scales = np.array([pca_scale] * k + [length_scale] * 3 + [1.0, 1.0])
    raw = np.column_stack(
        [
            coef[:, :k],
            geometry.mouth_width,
            geometry.outer_height,
            geometry.inner_height,
            visibility.teeth,
            visibility.tongue,
        ]
    )
    kd = np.concatenate(
        [
            k_pca,
            [weights.mouth_width, weights.outer_height, weights.inner_height, weights.teeth, weights.tongue],
        ]
    )
    return VisualFeatures((raw / scales).astype(np.float32), kd, names, scales)


def visual_cost(u1: np.ndarray, u2: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``f(U_1, U_2) = Σ_d k_d |U_1^d − U_2^d|`` (Eq. 2.4), broadcasting over leading axes."""
    return np.abs(np.asarray(u1) - np.asarray(u2)) @ np.asarray(weights)


# --------------------------------------------------------------------------------------------------
# switching ability between expressions (Eq. 3.1–3.2)


@dataclass(frozen=True, eq=False)
class SwitchingMatrix:
    """Switching ability between visemes of two expressions (Eq. 3.1–3.2, Fig. 3.7).

    ``forward[i-1, j-1] = p_{v_i,v_j} = m_ij / N_{v_i}``: the share of ``source``-expression images of
    viseme ``i`` that have a ``target``-expression image of viseme ``j`` closer than ``threshold`` in
    the space of the first ``n_pca`` PCA coefficients; ``backward`` is the same from ``target`` to
    ``source``. ``source_counts``/``target_counts`` are ``N_v`` per viseme (index ``v − 1``).
    """

    forward: np.ndarray
    backward: np.ndarray
    source_counts: np.ndarray
    target_counts: np.ndarray
    threshold: float
    source: str
    target: str
    n_pca: int

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "forward": self.forward,
            "backward": self.backward,
            "source_counts": self.source_counts,
            "target_counts": self.target_counts,
            "threshold": np.array(self.threshold),
            "expressions": np.array([self.source, self.target]),
            "n_pca": np.array(self.n_pca),
        }

    @staticmethod
    def from_arrays(arrays: Any) -> SwitchingMatrix:
        try:
            src, tgt = (str(e) for e in arrays["expressions"])
            return SwitchingMatrix(
                forward=np.asarray(arrays["forward"], np.float64),
                backward=np.asarray(arrays["backward"], np.float64),
                source_counts=np.asarray(arrays["source_counts"], np.int64),
                target_counts=np.asarray(arrays["target_counts"], np.int64),
                threshold=float(arrays["threshold"]),
                source=src,
                target=tgt,
                n_pca=int(arrays["n_pca"]),
            )
        except KeyError as e:
            raise InputError(
                f"switching matrix file lacks the array {e}; rebuild the speaker database"
            ) from None


def natural_step(
    coefficients: np.ndarray, utterances: Any, frames: Any, *, n_pca: int = M_COMPONENTS
) -> float:
    """Median PCA distance between consecutive recorded frames (same utterance, frame numbers 1 apart):
    the size of a transition that is smooth by definition. The default threshold of Eq. 3.1."""
    c = np.asarray(coefficients, dtype=np.float64)[:, :n_pca]
    u = np.asarray(utterances)
    f = np.asarray(frames, dtype=np.int64)
    order = np.lexsort((f, u))
    c, u, f = c[order], u[order], f[order]
    pair = (u[1:] == u[:-1]) & (f[1:] - f[:-1] == 1)
    if not pair.any():
        raise InputError("no consecutive frames to derive the switching threshold from; give threshold=")
    return float(np.median(np.linalg.norm(c[1:][pair] - c[:-1][pair], axis=1)))


def switching_matrix(
    coefficients: np.ndarray,
    visemes: Any,
    expressions: Any,
    *,
    source: str = "neutral",
    target: str = "smile",
    threshold: float | None = None,
    utterances: Any = None,
    frames: Any = None,
    valid: Any = None,
    n_pca: int = M_COMPONENTS,
) -> SwitchingMatrix:
    """Eq. 3.1–3.2: ``p_{v_i,v_j} = m_ij / N_{v_i}`` in both directions between two expressions.

    The thesis picks the threshold by a subjective test; without ``threshold`` we use
    :func:`natural_step` over ``utterances`` and ``frames`` (a switch as smooth as a natural frame
    step). Visemes are 1–22.
    """
    c = np.asarray(coefficients, dtype=np.float64)[:, :n_pca]
    vis = np.asarray(visemes, dtype=np.int64)
    expr = np.asarray(expressions).astype(str)
    keep = np.ones(len(c), bool) if valid is None else np.asarray(valid, bool)
    if threshold is None:
        if utterances is None or frames is None:
            raise InputError("switching_matrix needs threshold= or utterances= and frames=")
        threshold = natural_step(c[keep], np.asarray(utterances)[keep], np.asarray(frames)[keep], n_pca=n_pca)
    if np.any((vis < 1) | (vis > N_VISEMES)):
        raise InputError(f"visemes must be 1–{N_VISEMES}")
    src = keep & (expr == source)
    tgt = keep & (expr == target)

    from scipy.spatial import cKDTree  # here: synthesis reads a database without scipy.spatial

    def ability(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        counts = np.bincount(vis[a] - 1, minlength=N_VISEMES)
        m = np.zeros((N_VISEMES, N_VISEMES))
        pts, pv = c[a], vis[a] - 1
        for j in range(N_VISEMES):
            cand = c[b & (vis == j + 1)]
            if len(cand) == 0 or len(pts) == 0:
                continue
            d, _ = cKDTree(cand).query(pts, k=1, distance_upper_bound=np.nextafter(threshold, np.inf))
            m[:, j] = np.bincount(pv[d < threshold], minlength=N_VISEMES)
        p = np.divide(m, counts[:, None], out=np.zeros_like(m), where=counts[:, None] > 0)
        return p, counts

    fwd, n_src = ability(src, tgt)
    bwd, n_tgt = ability(tgt, src)
    return SwitchingMatrix(fwd, bwd, n_src, n_tgt, float(threshold), source, target, n_pca)
