"""Appearance of mouth images: their PCA (thesis sec. 2.2.1, "Parameterization of Normalized Mouth
Images"; the weights ``PCA_Ph`` of Eq. 2.2).

Landmarks and images follow OpenCV's conventions: ``(0, 0)`` the centre of the top-left pixel, ``y``
down. Array-likes of images may be numpy or zarr arrays: they are read in batches, never whole.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.npz import DamagedFile, read_npz, write_npz
from talkinghead.vision.images import alpha_rows, check_images, take_rows

DEFAULT_COMPONENTS = 32
"""PCA components stored per image; Eq. 2.2 uses the first ``K = 12``, the rest are for later use."""
LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)
"""ITU-R BT.601 luma weights of R, G, B (grayscale PCA input)."""
PCA_FORMAT = "talkinghead.mouth_pca/1"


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
    components on that instead of on articulation (with the lip box, the first component follows the
    real trajectories far more closely: r_pca, Eq. 2.16, as ``benchmarks/evaluate_grid.py`` reports it)."""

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
        n, h, w = check_images(images)
        k = self.n_components if n_components is None else min(n_components, self.n_components)
        comps = self.components[:k]
        out = np.empty((n, k), dtype=np.float32)
        for s in range(0, n, batch_size):
            idx = np.arange(s, min(n, s + batch_size))
            a = alpha_rows(alphas, idx, (h, w)) if self.input.use_alpha else None
            x = self.input.vectors(take_rows(images, idx), a)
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
    n, h, w = check_images(images)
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
        return spec.vectors(take_rows(images, rows), alpha_rows(alphas if use_alpha else None, rows, (h, w)))

    # scikit-learn is imported here, not at module level: reading a database needs no PCA fit
    # heavy: scikit-learn loads only to fit a PCA
    from sklearn.decomposition import IncrementalPCA

    # heavy: scikit-learn loads only to fit a PCA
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
    with atomic_path(path) as tmp:
        write_npz(tmp, pca.to_arrays())


def load_pca(path: str | os.PathLike) -> MouthPCA:
    """Read a :class:`MouthPCA` written by :func:`save_pca`."""
    try:
        return MouthPCA.from_arrays(read_npz(path))
    except DamagedFile as e:
        raise InputError(f"{path}: cannot read the mouth PCA ({e.reason}); make it again") from None


# --------------------------------------------------------------------------------------------------
