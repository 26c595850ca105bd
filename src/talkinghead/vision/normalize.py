"""The "textured 3D mask" normalization of the lower face, and its inverse (thesis sec. 2.2.1).

The thesis projects each frame onto the speaker's 3D face mask at the frame's head pose, moves the
textured mask to a normalized position and re-projects it with bilinear interpolation: "the
resulting image is a frontal, normalized view of the facial part". At synthesis time the selected
normalized mouth images are projected back onto background frames at *their* poses (Fig. 2.4),
alpha-blended at the mask's edge.

Implementation: a per-pixel mapping. The *view* is an orthographic, frontal picture of the mask
(:class:`ViewSpec`: size, scale, placement). For every view pixel the 3D point of the mask surface
behind it is precomputed once (the mask's triangulated face mesh, rasterized into a depth map). Per
frame, those points are moved by the pose and projected into the frame, and ``cv2.remap`` samples
the frame there (bilinear). The inverse (``paste``, ``to_view``) intersects the frame's pixel rays
with the posed mask surface by a short fixed-point iteration on the same depth map.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.vision.landmarks import CHIN, MOUTH_CORNERS, NOSE_BASE, NOSTRILS, mesh_triangles
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.pose import Pose

PASTE_STRIDE = 2
"""Pixel spacing of the rays cast by :meth:`Normalizer.paste` (interpolated in between)."""
NORMAL_SMOOTHING = 2.0
"""Gaussian blur (view pixels) of the mask's depth before its normals are taken."""


@dataclass(frozen=True)
class ViewSpec:
    """Geometry of the normalized mouth view.

    ``width`` × ``height`` pixels (default 128 × 96). ``mouth_width``: pixels between the mouth
    corners of the speaker's closed neutral mouth (:attr:`FaceMask.mouth_width`) — this fixes the
    view's scale, ``mouth_width / mask.mouth_width`` view pixels per mask unit; 60 at the default
    size. Placement: the mouth centre is at the horizontal centre, and the span from the nose base
    to the chin is centred vertically, so the mouth, cheeks and chin are in view for any face
    proportions. ``feather``: width in view pixels of the alpha mask's soft edge.
    ``nose_margin``: the alpha mask starts this many view pixels below the nostrils (the nose, whose
    appearance changes with pose, is not part of the pasted region).
    """

    width: int = 128
    height: int = 96
    mouth_width: float = 60.0
    feather: float = 8.0
    nose_margin: float = 3.0

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise InputError(f"mouth image size: {self.width}×{self.height} is too small; use at least 8×8")
        if not self.mouth_width > 0:
            raise InputError(f"mouth_width: expected a positive number of pixels, got {self.mouth_width}")


def _rasterize_depth(uv: np.ndarray, z: np.ndarray, tris: np.ndarray, w: int, h: int) -> np.ndarray:
    """Depth map (h, w) of a triangle mesh seen frontally: the nearest (smallest z) surface at each
    pixel centre, NaN where no triangle covers it. ``uv`` (V, 2) vertex positions in view pixels.

    All triangles at once: every pixel of every triangle's bounding box is tested with its
    barycentric coordinates, and the nearest depth kept per pixel (a z-buffer)."""
    p = np.asarray(uv, dtype=np.float64)[tris]  # (T, 3, 2)
    lo = np.maximum(np.floor(p.min(axis=1)).astype(np.int64), 0)
    hi = np.minimum(np.ceil(p.max(axis=1)).astype(np.int64), [w - 1, h - 1])
    a, b = p[:, 0] - p[:, 2], p[:, 1] - p[:, 2]  # the columns of the barycentric matrix
    det = a[:, 0] * b[:, 1] - b[:, 0] * a[:, 1]
    ok = (hi >= lo).all(axis=1) & (np.abs(det) >= 1e-9)
    nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    counts = np.where(ok, nx * ny, 0)
    t = np.repeat(np.arange(len(tris)), counts)
    local = np.arange(t.size) - np.repeat(np.cumsum(counts) - counts, counts)
    gx, gy = lo[t, 0] + local % nx[t], lo[t, 1] + local // nx[t]
    dx, dy = gx - p[t, 2, 0], gy - p[t, 2, 1]
    l0 = (b[t, 1] * dx - b[t, 0] * dy) / det[t]
    l1 = (a[t, 0] * dy - a[t, 1] * dx) / det[t]
    l2 = 1.0 - l0 - l1
    inside = (l0 >= -1e-6) & (l1 >= -1e-6) & (l2 >= -1e-6)
    zt = np.asarray(z, dtype=np.float64)[tris]
    zz = l0 * zt[t, 0] + l1 * zt[t, 1] + l2 * zt[t, 2]
    depth = np.full(h * w, np.inf)
    np.minimum.at(depth, (gy * w + gx)[inside], zz[inside])
    depth = depth.reshape(h, w)
    depth[~np.isfinite(depth)] = np.nan
    return depth


def _fill_holes(depth: np.ndarray) -> np.ndarray:
    """Depth everywhere in the view: pixels no triangle covers (the mouth opening, the outside of
    the face) are inpainted from the covered ones (Telea's fast marching, on float depth)."""
    holes = np.isnan(depth)
    if not holes.any():
        return depth
    lo = float(np.nanmin(depth))
    src = np.where(holes, 0.0, depth - lo).astype(np.float32)
    filled = cv2.inpaint(src, holes.astype(np.uint8), 5, cv2.INPAINT_TELEA)
    return filled.astype(np.float64) + lo


@dataclass(frozen=True)
class _Precomputed:
    surface: np.ndarray  # (h·w, 3) float32 mask points behind the view pixels
    normals: np.ndarray  # (h·w, 3) float32 outward unit normals (towards the camera when frontal)
    depth: np.ndarray  # (h + 2m, w + 2m) float32 z of the surface, view pixel (u, v) at (v + m, u + m)
    margin: int  # m
    coverage: np.ndarray  # (h + 2m, w + 2m) float32 1 on the face mesh (mouth opening included), else 0
    base_alpha: np.ndarray  # (h, w) float32 lower-face region with a soft edge
    support: np.ndarray  # (M, 3) float32 surface points where base_alpha > 0 (for frame ROIs)
    scale: float  # view pixels per mask unit
    origin: np.ndarray  # (2,) view pixel of the mask origin
    nose_y: float  # view row where the lower-face region begins (below the nostrils)


class Normalizer:
    """Normalizes frames of one speaker (one :class:`FaceMask`) to a :class:`ViewSpec` view.

    Built once (rasterizes the mask, ~0.1 s); then :meth:`normalize` costs one projection of the
    view's precomputed surface points and one ``cv2.remap`` per frame. Stateless after
    construction: safe to share between threads.
    """

    def __init__(self, mask: FaceMask, spec: ViewSpec | None = None):
        self.mask = mask
        self.spec = spec or ViewSpec()
        self._pre = self._precompute()

    # --- construction ---------------------------------------------------------------------------

    def _precompute(self) -> _Precomputed:
        spec, pts = self.spec, self.mask.points.astype(np.float64)
        w, h = spec.width, spec.height
        scale = spec.mouth_width / self.mask.mouth_width
        mouth_x = float(pts[MOUTH_CORNERS, 0].mean())
        span_y = 0.5 * float(pts[NOSE_BASE, 1] + pts[CHIN, 1])
        # pixel centres at integer coordinates (cv2.remap's convention)
        origin = np.array([(w - 1) / 2.0 - scale * mouth_x, (h - 1) / 2.0 - scale * span_y])
        mesh = pts[:468]
        # the depth map extends beyond the view by `margin` on every side, so that rays of frame
        # points outside the view (the nose, landmarks passed to to_view) still meet the surface
        margin = max(w, h) // 2
        uv = mesh[:, :2] * scale + origin + margin
        raw = _rasterize_depth(uv, mesh[:, 2], mesh_triangles(), w + 2 * margin, h + 2 * margin)
        # heavy: SciPy loads only where this is computed; local: rendering never needs scipy
        from scipy.ndimage import binary_fill_holes

        coverage = binary_fill_holes(np.isfinite(raw))
        covered = coverage[margin : margin + h, margin : margin + w]
        depth_ext = _fill_holes(raw)  # the mesh has no triangles across the lips: filled
        depth = depth_ext[margin : margin + h, margin : margin + w]
        gx, gy = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        surface = np.stack([(gx - origin[0]) / scale, (gy - origin[1]) / scale, depth], axis=-1)
        # the surface's turn from a smoothed depth: visibility is about the face turning away, not
        # about the mesh's small steps (under the nose they left see-through dots in the upper lip)
        smooth = cv2.GaussianBlur(depth_ext, (0, 0), NORMAL_SMOOTHING)[
            margin : margin + h, margin : margin + w
        ]
        dzdy, dzdx = np.gradient(smooth * scale)  # z per view pixel → slope per mask unit
        normals = np.stack([dzdx, dzdy, -np.ones_like(depth)], axis=-1)
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        # lower face: mesh-covered, below the nostrils, feathered towards every edge
        nose_y = float(pts[[NOSE_BASE, *NOSTRILS], 1].max()) * scale + origin[1] + spec.nose_margin
        region = covered & (gy >= nose_y)
        region[[0, -1], :] = False
        region[:, [0, -1]] = False
        if not region.any():
            raise InputError(
                f"mouth view {w}×{h} with mouth_width {spec.mouth_width}: the lower face is not in view; "
                "use a larger image or a smaller mouth_width"
            )
        dist = cv2.distanceTransform(region.astype(np.uint8), cv2.DIST_L2, 5)
        t = np.clip(dist / max(spec.feather, 1e-6), 0.0, 1.0)
        base_alpha = (t * t * (3.0 - 2.0 * t)).astype(np.float32)  # smoothstep
        flat = surface.reshape(-1, 3)
        return _Precomputed(
            surface=np.ascontiguousarray(flat, np.float32),
            normals=np.ascontiguousarray(normals.reshape(-1, 3), np.float32),
            depth=depth_ext.astype(np.float32),
            margin=margin,
            coverage=coverage.astype(np.float32),
            base_alpha=base_alpha,
            support=np.ascontiguousarray(flat[base_alpha.ravel() > 0], np.float32),
            scale=float(scale),
            origin=origin,
            nose_y=nose_y,
        )

    # --- geometry -------------------------------------------------------------------------------

    @property
    def scale(self) -> float:
        """View pixels per mask unit."""
        return self._pre.scale

    @property
    def base_alpha(self) -> np.ndarray:
        """(h, w) float32 the lower-face region of the view, soft-edged (pose independent)."""
        return self._pre.base_alpha

    @property
    def nose_y(self) -> float:
        """The view row where the lower face begins: :attr:`ViewSpec.nose_margin` below the nostrils."""
        return self._pre.nose_y

    @property
    def face(self) -> np.ndarray:
        """(h, w) bool the view pixels on the face mesh (the mouth opening included)."""
        m, h, w = self._pre.margin, self.spec.height, self.spec.width
        return self._pre.coverage[m : m + h, m : m + w] > 0.5

    def mask_to_view(self, points: np.ndarray) -> np.ndarray:
        """(K, ≥2) mask coordinates → (K, 2) view pixels (the orthographic frontal projection)."""
        return np.asarray(points, np.float64)[:, :2] * self._pre.scale + self._pre.origin

    def _frame_xy(self, points: np.ndarray, pose: Pose) -> np.ndarray:
        """(K, 3) mask points → (K, 2) float32 frame pixels (the hot path: float32 throughout)."""
        r = pose.matrix.astype(np.float32)
        q = points @ r.T + pose.translation.astype(np.float32)
        if pose.perspective:
            xy = q[:, :2] * (np.float32(pose.focal) / q[:, 2:3])
        else:
            xy = q[:, :2] * np.float32(pose.focal / pose.translation[2])
        return xy + pose.center.astype(np.float32)

    def facing(self, pose: Pose) -> np.ndarray:
        """(h, w) float32 visibility of the view's surface at ``pose``: 1 where the mask faces the
        camera, ramping to 0 at grazing view (what :meth:`normalize` and :meth:`paste` apply)."""
        return self._facing(pose, self._pre.normals).reshape(self.spec.height, self.spec.width)

    def _facing(self, pose: Pose, normals: np.ndarray) -> np.ndarray:
        """Visibility weight per surface point: 1 facing the camera, ramping to 0 at grazing view."""
        n_z = normals @ pose.matrix[2].astype(np.float32)  # z of the rotated outward normal
        return np.clip(-n_z / np.float32(0.25), 0.0, 1.0)

    def from_view(self, uv: np.ndarray, pose: Pose) -> np.ndarray:
        """(K, 2) view pixels → (K, 2) frame pixels at ``pose`` (through the mask surface)."""
        uv = np.asarray(uv, np.float64)
        z = self._depth_at(uv)
        p = np.concatenate([(uv - self._pre.origin) / self._pre.scale, z[:, None]], axis=1)
        return self._frame_xy(p.astype(np.float32), pose).astype(np.float64)

    def _sample(self, image: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Bilinear samples of an extended-grid map (depth or coverage) at view pixels ``uv`` (…, 2)."""
        shape = uv.shape[:-1]
        flat = np.ascontiguousarray(uv.reshape(-1, 2) + self._pre.margin, np.float32)
        n = len(flat)
        cols = 4096  # cv2.remap maps must stay below 32767 in each dimension
        rows = -(-n // cols)
        m = np.zeros((rows * cols, 2), np.float32)
        m[:n] = flat
        m = m.reshape(rows, cols, 2)
        z = cv2.remap(image, m[..., 0], m[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return z.reshape(-1)[:n].reshape(shape).astype(np.float64)

    def _depth_at(self, uv: np.ndarray) -> np.ndarray:
        """Mask depth z of the surface at view pixels ``uv`` (…, 2)."""
        return self._sample(self._pre.depth, uv)

    def _rays(self, xy: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """The pixel rays of frame points ``xy`` (M, 2) in mask coordinates, parametrized by mask
        depth z: ``P_xy(z) = base + z · slope`` (both (M, 2), mask units). Under weak perspective
        all rays are parallel (``slope`` is the same for every pixel)."""
        r = np.asarray(pose.matrix, np.float64)
        t = np.asarray(pose.translation, np.float64)
        xy = np.asarray(xy, np.float64)
        if pose.perspective:
            d = np.concatenate([(xy - pose.center) / pose.focal, np.ones((len(xy), 1))], axis=1)
            rd = d @ r  # R^T d per row: the ray direction in mask coordinates
            rt = r.T @ t
            # P(λ) = λ R^T d − R^T T;  P_z = z  ⇒  λ = (z + (R^T T)_z) / (R^T d)_z
            slope = rd[:, :2] / rd[:, 2:3]
            base = rt[2] * slope - rt[:2]
        else:
            a = (xy - pose.center) * (t[2] / pose.focal) - t[:2]  # (R P)_xy of the pixel
            minv = np.linalg.inv(r[:2, :2])
            base = a @ minv.T
            slope = np.broadcast_to(-(minv @ r[:2, 2]), base.shape)
        return base, slope

    def _invert(
        self, xy: np.ndarray, pose: Pose, *, on_face: bool = False, steps: int = 24, refine: int = 3
    ) -> np.ndarray:
        """(M, 2) frame pixels → (M, 2) view pixels: where each pixel's ray first meets the posed
        mask surface (the visible point). The ray is marched front to back in ``steps`` depth
        samples over the mask's depth range; the first crossing is refined by regula falsi.
        (A plain fixed-point iteration diverges on the nose's flanks beyond ~30° of yaw.)

        ``on_face``: only crossings on the face mesh count; a ray that passes the face without
        meeting it (a landmark MediaPipe places on or beyond the silhouette, e.g. the far mouth
        corner of a head turned ~50°) returns the face point it passes closest to, not the
        extrapolated surface beside the face."""
        pre = self._pre
        base, slope = self._rays(xy, pose)
        base_uv = base * pre.scale + pre.origin
        slope_uv = slope * pre.scale
        lo, hi = float(pre.depth.min()) - 1.0, float(pre.depth.max()) + 1.0
        zs = np.linspace(lo, hi, steps)
        samples = base_uv[None] + zs[:, None, None] * slope_uv[None]  # (S, M, 2)
        f = zs[:, None] - self._depth_at(samples)  # (S, M): > 0 behind the surface
        behind = f > 0  # the last sample is behind the surface everywhere
        cols = np.arange(len(base))
        if on_face:
            face = self._sample(pre.coverage, samples) > 0.5
            behind &= face
            missed = ~behind.any(axis=0)
            closest = np.argmax(np.where(face & (f <= 0), f, -np.inf), axis=0)  # grazes the face
        k = np.maximum(np.argmax(behind, axis=0), 1)
        za, zb = zs[k - 1], zs[k]
        fa, fb = f[k - 1, cols], f[k, cols]
        z = zb
        for _ in range(refine):
            denom = np.where(np.abs(fb - fa) > 1e-9, fb - fa, 1e-9)
            z = za - fa * (zb - za) / denom
            fz = z - self._depth_at(base_uv + z[:, None] * slope_uv)
            front = fz < 0
            za, fa = np.where(front, z, za), np.where(front, fz, fa)
            zb, fb = np.where(front, zb, z), np.where(front, fb, fz)
        if on_face:
            z = np.where(missed, zs[closest], z)
        return base_uv + z[:, None] * slope_uv

    def to_view(self, points: np.ndarray, pose: Pose) -> np.ndarray:
        """(K, 2) or (K, 3) frame landmarks → (K, 2) view pixels where the normalized image shows
        them (only x, y are used: the pixel ray is intersected with the mask surface, so a point
        lands exactly where :meth:`normalize` puts that pixel). A point hidden at this pose lands
        where the view shows its pixel (e.g. on the nose tip for the nose base of a bowed head);
        one beyond the face's silhouette on the face point nearest to its ray."""
        p = np.asarray(points, np.float64)
        if p.ndim != 2 or p.shape[1] not in (2, 3):
            raise InputError(f"points: expected a (K, 2) or (K, 3) array of frame pixels, got {p.shape}")
        return self._invert(p[:, :2], pose, on_face=True)

    # --- images ---------------------------------------------------------------------------------

    def maps(self, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """(h, w) float32 frame coordinates x, y sampled by each view pixel at ``pose``."""
        xy = self._frame_xy(self._pre.surface, pose)
        h, w = self.spec.height, self.spec.width
        return xy[:, 0].reshape(h, w), xy[:, 1].reshape(h, w)

    def normalize(self, frame: np.ndarray, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
        """The frontal normalized view of ``frame`` (H×W×3 uint8) at ``pose``: an (h, w, 3) uint8
        RGB image and an (h, w) float32 alpha in [0, 1] — the lower-face region, soft-edged, and 0
        where the mask surface turns away from the camera or falls outside the frame."""
        rgb, visible = self.view(frame, pose)
        return rgb, (self._pre.base_alpha * visible).astype(np.float32)

    def view(
        self, frame: np.ndarray, pose: Pose, interpolation: int = cv2.INTER_LINEAR
    ) -> tuple[np.ndarray, np.ndarray]:
        """The whole frontal view of ``frame`` at ``pose`` (not only the lower face): an (h, w, 3)
        uint8 RGB image and an (h, w) float32 visibility in [0, 1], 0 where the mask surface turns
        away from the camera or falls outside the frame."""
        _check_frame(frame)
        mx, my = self.maps(pose)
        rgb = cv2.remap(frame, mx, my, interpolation, borderMode=cv2.BORDER_REPLICATE)
        hf, wf = frame.shape[:2]
        inside = (mx >= 0) & (mx <= wf - 1) & (my >= 0) & (my <= hf - 1)
        visible = self._facing(pose, self._pre.normals).reshape(mx.shape) * inside
        return rgb, visible.astype(np.float32)

    def inverse_maps(
        self, pose: Pose, x0: int, y0: int, x1: int, y1: int, stride: int = PASTE_STRIDE
    ) -> tuple[np.ndarray, np.ndarray]:
        """View coordinates (u, v maps, float32) of the frame pixels [x0, x1] × [y0, y1] at ``pose``.
        The rays are cast on a grid of every ``stride``-th pixel and interpolated bilinearly in
        between (the mapping is smooth over the lower face): ``stride``² fewer rays."""
        k = stride
        xs = np.arange(x0, x1 + k, k, dtype=np.float64)
        ys = np.arange(y0, y1 + k, k, dtype=np.float64)
        gx, gy = np.meshgrid(xs, ys)
        uv = self._invert(np.stack([gx.ravel(), gy.ravel()], axis=1), pose).reshape(len(ys), len(xs), 2)
        fx, fy = np.meshgrid(
            np.arange(x1 - x0 + 1, dtype=np.float32) / k, np.arange(y1 - y0 + 1, dtype=np.float32) / k
        )
        coarse = uv.astype(np.float32)
        dense = cv2.remap(coarse, fx, fy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return dense[..., 0], dense[..., 1]

    def paste(self, frame: np.ndarray, rgb: np.ndarray, alpha: np.ndarray, pose: Pose) -> np.ndarray:
        """A copy of ``frame`` with the normalized image ``rgb`` (h, w, 3) uint8 composited onto it at
        ``pose`` through ``alpha`` (h, w) in [0, 1] — the inverse of :meth:`normalize` (Fig. 2.4).
        Parts of the mask facing away from the camera at ``pose`` are not pasted."""
        _check_frame(frame)
        h, w = self.spec.height, self.spec.width
        if rgb.shape != (h, w, 3) or alpha.shape != (h, w):
            raise InputError(
                f"mouth image: expected rgb ({h}, {w}, 3) and alpha ({h}, {w}) for this view, "
                f"got {rgb.shape} and {alpha.shape}"
            )
        hf, wf = frame.shape[:2]
        sup = self._frame_xy(self._pre.support, pose)
        x0, y0 = np.floor(sup.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(sup.max(axis=0)).astype(int) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, wf - 1), min(y1, hf - 1)
        out = frame.copy()
        if x1 < x0 or y1 < y0:
            return out  # the mouth is outside this frame
        mu, mv = self.inverse_maps(pose, x0, y0, x1, y1)
        a_view = (np.asarray(alpha, np.float32) * self._facing(pose, self._pre.normals).reshape(h, w)).astype(
            np.float32
        )
        a = cv2.remap(a_view, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        src = cv2.remap(rgb, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        roi = out[y0 : y1 + 1, x0 : x1 + 1].astype(np.float32)
        a3 = a[..., None]
        out[y0 : y1 + 1, x0 : x1 + 1] = np.clip(
            roi + a3 * (src.astype(np.float32) - roi) + 0.5, 0, 255
        ).astype(np.uint8)
        return out


def _check_frame(frame: np.ndarray) -> None:
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise InputError(
            f"frame: expected an H×W×3 uint8 RGB image, got shape {frame.shape} dtype {frame.dtype}"
        )
