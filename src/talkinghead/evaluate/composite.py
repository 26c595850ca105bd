"""How the pasted mouth looks, measured on video alone: the seam, its flicker, the mouth's sharpness.

A viewer spots a pasted mouth by a colour or brightness step where the pasted skin meets the
surrounding skin, by that step changing from frame to frame, and by a mouth softer than the rest
of the face. These figures measure exactly that from the frames of any video of the speaker, real
or synthesized, with no knowledge of how it was made: each frame's face is found (MediaPipe), its
head pose estimated with the speaker's 3D mask, and the frame normalized to the speaker's mouth view
(:mod:`talkinghead.vision.normalize`), where the pasting region of the renderer is a fixed alpha map.
The same measurement of the speaker's real recordings (where nothing is pasted, so their steps are
the face's own shading) is the reference a synthesized video is held to.

* **seam** (:attr:`CompositeFigures.seam_delta_e`): per frame and per angular sector of the region's
  edge, the CIELAB distance (ΔE, CIE76) between the mean colour of the skin just inside the edge and
  just outside it; sectors are compared separately, so a reddened cheek on one side is not averaged
  away by the other. :attr:`~CompositeFigures.seam_delta_l` is the same for lightness L* alone. A
  face has such steps of its own (the chin is lit, the jaw's underside is not), so
  :attr:`~CompositeFigures.seam_excess` measures what a viewer notices: how far each frame's step
  departs from the mean step of a reference recording (the background's own, for a synthesized
  video), sector by sector.
* **patches** (:attr:`~CompositeFigures.skin_excess`): the same for the colour of the pasted skin
  itself, in the cells of a grid over the region beside the lips, against the reference's mean
  colour there: a smear or a lighter chin inside the region, away from its edge.
* **flicker** (:attr:`~CompositeFigures.seam_flicker`): the frame-to-frame change of that
  inside − outside colour difference (ΔE per sector), mean over consecutive measured frames.
* **sharpness** (:attr:`~CompositeFigures.sharpness`): the variance of the Laplacian of the log grey
  mouth image (× 1000) in a box around the lips (the lips' extent over the database), where the
  region is opaque and the face seen, mean over the frames turned less than 20°; on log intensities, so relighting the mouth
  does not change it. Its reference is the recorded frames a video shows (:func:`shown_sharpness`):
  an open mouth with teeth is sharper than a closed one.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from itertools import islice
from typing import Any

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.render import Renderer
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.normalize import Normalizer
from talkinghead.vision.pose import estimate_poses
from talkinghead.vision.region import lip_zone
from talkinghead.vision.rigid import rotation_angle
from talkinghead.vision.video import read_frames, read_frames_at

BAND = 4
"""Width (view pixels) of the bands just inside and just outside the pasting region's edge."""
SECTORS = 8
"""Angular sectors of the edge, about the region's centre, compared separately."""
MIN_PIXELS = 12
"""A sector counts in a frame only where both of its bands have this many visible pixels."""
MEASURE_INTER = cv2.INTER_CUBIC
"""The measure normalizes frames as the build does (bicubic), so a recorded frame measures as stored."""
SKIN_GRID = (4, 3)
"""Columns × rows of the skin cells over the view: a patch of another colour shows in its cell."""
SHARP_MAX_TURN = 20.0
"""Degrees: the sharpness is measured on frames turned less than this from frontal (the frontal view
of a turned face is resampled unevenly, which changes its Laplacian whatever the mouth)."""
SHARP_OFFSET = 8.0
"""Grey levels added before the logarithm of the sharpness figure (the dark mouth cavity is noise)."""


@dataclass(frozen=True, eq=False)
class SeamBands:
    """Where the figures are measured, in view pixels: ``inner`` and ``outer`` (h, w) bool bands
    along the edge of the pasting region, ``sector`` (h, w) int the angular sector of every band
    pixel (−1 elsewhere), and ``mouth_box`` ``(y0, y1, x0, x1)`` the box of the sharpness figure."""

    inner: np.ndarray
    outer: np.ndarray
    sector: np.ndarray
    mouth_box: tuple[int, int, int, int]
    opaque: np.ndarray  # (h, w) bool where the region is opaque: the sharpness looks only there
    cell: np.ndarray  # (h, w) int the skin cell of every opaque pixel beside the lips (−1 elsewhere)
    sectors: int = SECTORS

    @property
    def cells(self) -> int:
        return int(self.cell.max()) + 1


def seam_bands(
    region: np.ndarray,
    face: np.ndarray,
    lips: np.ndarray,
    *,
    band: int = BAND,
    sectors: int = SECTORS,
) -> SeamBands:
    """The bands of a pasting ``region`` (h, w) alpha in [0, 1]: ``inner`` where it is opaque and
    within ``band`` px of its soft edge, ``outer`` where it is 0 and within ``band`` px of it, on the
    ``face`` (h, w bool: the face mesh in the view). ``lips`` (N, L, 2) lip landmarks of the
    database in view pixels give the mouth box (their 2–98 % extent, 4 px beyond) and the lip zone,
    which the skin cells (a grid over the opaque region) leave out."""
    a = np.asarray(region, np.float32)
    if a.ndim != 2 or face.shape != a.shape:
        raise InputError(f"seam bands: region {a.shape} and face {face.shape} must be one (h, w) view")
    opaque = a >= 0.99
    empty = a <= 0.01
    if not opaque.any() or not empty.any():
        raise InputError("seam bands: the pasting region has no opaque interior or no outside in the view")
    to_edge_in = cv2.distanceTransform(opaque.astype(np.uint8), cv2.DIST_L2, 5)
    to_edge_out = cv2.distanceTransform(empty.astype(np.uint8), cv2.DIST_L2, 5)
    face_core = cv2.erode(face.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    inner = opaque & (to_edge_in <= band)
    outer = empty & (to_edge_out <= band) & face_core
    ys, xs = np.nonzero(a > 0.5)
    cy, cx = float(ys.mean()), float(xs.mean())
    gy, gx = np.mgrid[0 : a.shape[0], 0 : a.shape[1]]
    angle = np.arctan2(gy - cy, gx - cx)  # −π … π
    k = np.minimum(((angle + np.pi) / (2 * np.pi) * sectors).astype(np.int64), sectors - 1)
    sector = np.where(inner | outer, k, -1)
    pts = np.asarray(lips, np.float64).reshape(-1, np.asarray(lips).shape[-2], 2)
    pts = pts[np.isfinite(pts).all(axis=(1, 2))]
    if len(pts) == 0:
        raise InputError("seam bands: the database holds no lip landmarks for the mouth box")
    h, w = a.shape
    x0 = int(np.clip(np.floor(np.percentile(pts[..., 0].min(axis=1), 2)) - 4, 0, w - 1))
    x1 = int(np.clip(np.ceil(np.percentile(pts[..., 0].max(axis=1), 98)) + 5, x0 + 1, w))
    y0 = int(np.clip(np.floor(np.percentile(pts[..., 1].min(axis=1), 2)) - 4, 0, h - 1))
    y1 = int(np.clip(np.ceil(np.percentile(pts[..., 1].max(axis=1), 98)) + 5, y0 + 1, h))
    gx_cells, gy_cells = SKIN_GRID
    grid = (gy * gy_cells // h) * gx_cells + (gx * gx_cells // w)
    cell = np.where(opaque & ~lip_zone(pts, (h, w)), grid, -1)
    return SeamBands(
        inner=inner, outer=outer, sector=sector, mouth_box=(y0, y1, x0, x1), opaque=opaque, cell=cell,
        sectors=sectors,
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class FrameMeasures:
    """Per frame: ``seam`` (F, K, 3) mean CIELAB inside − outside per sector (NaN where a sector is
    hidden or the frame has no face), ``skin`` (F, C, 3) mean CIELAB of each skin cell (NaN alike),
    ``sharpness`` (F,) (NaN without a face or turned too far)."""

    seam: np.ndarray
    sharpness: np.ndarray
    skin: np.ndarray | None = None


def _label_means(lab: np.ndarray, label: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) mean CIELAB of the pixels of each label (``label`` (h, w), −1: none); NaN where a
    label has fewer than :data:`MIN_PIXELS` pixels."""
    flat = label.ravel()
    use = flat >= 0
    lab_flat = lab.reshape(-1, 3)[use]
    flat = flat[use]
    n = np.bincount(flat, minlength=count).astype(np.float64)
    sums = np.stack([np.bincount(flat, weights=lab_flat[:, c], minlength=count) for c in range(3)], 1)
    means = sums / np.maximum(n, 1.0)[:, None]
    means[n < MIN_PIXELS] = np.nan
    return means


def measure_view(
    rgb: np.ndarray, alpha: np.ndarray, bands: SeamBands
) -> tuple[np.ndarray, float, np.ndarray]:
    """The seam vector (K, 3), the sharpness and the skin cells' colours (C, 3) of one normalized
    view ``rgb`` (h, w, 3) uint8 with its visibility ``alpha`` (h, w; below 0.5 hidden at this pose)."""
    lab = cv2.cvtColor(rgb.astype(np.float32) * np.float32(1.0 / 255.0), cv2.COLOR_RGB2Lab)
    seen = alpha >= 0.5
    means = _label_means(
        lab, np.where(seen & (bands.sector >= 0), bands.sector * 2 + bands.outer, -1), 2 * bands.sectors
    )
    seam = means[0::2] - means[1::2]  # NaN where either band is hidden
    skin = _label_means(lab, np.where(seen, bands.cell, -1), bands.cells)
    y0, y1, x0, x1 = bands.mouth_box
    grey = cv2.cvtColor(rgb[y0:y1, x0:x1], cv2.COLOR_RGB2GRAY).astype(np.float32)
    # of log intensity, so a lighting gain does not change it; only in the region, where the face is
    # seen (at a turned pose the box reaches past the silhouette, whose edge is not the mouth's)
    lap = cv2.Laplacian(np.log(grey + np.float32(SHARP_OFFSET)), cv2.CV_32F)
    inside = (seen & bands.opaque)[y0:y1, x0:x1].astype(np.uint8)
    shown = cv2.erode(inside, np.ones((3, 3), np.uint8)) > 0
    sharp = (
        float(lap[shown].var()) * 1000.0
        if shown.sum() >= 0.5 * bands.opaque[y0:y1, x0:x1].sum()
        else float("nan")
    )
    return seam, sharp, skin


def measure_frames(
    frames: Iterable[np.ndarray], normalizer: Normalizer, mask: FaceMask, bands: SeamBands
) -> FrameMeasures:
    """Seam vectors and sharpness of every frame of a video given as ``frames`` (H, W, 3) uint8 RGB
    (an iterable read twice would decode twice: pass a list, or use :func:`measure_video`)."""
    frames = list(frames)
    if not frames:
        raise InputError("composite measure: no frames to measure")
    return _measure(lambda: iter(frames), normalizer, mask, bands)


def measure_video(
    path: str | os.PathLike,
    normalizer: Normalizer,
    mask: FaceMask,
    bands: SeamBands,
    *,
    max_frames: int | None = None,
    fps: float | None = None,
    start: float = 0.0,
) -> FrameMeasures:
    """:func:`measure_frames` of the video file ``path`` (its first ``max_frames`` frames), decoded
    twice (landmarks, then the views) so memory does not grow with its length. With ``fps``, its
    frames from ``start`` (s) on that clock, as the build reads a database's recordings
    (:func:`read_frames_at`); else every decoded frame."""

    def frames() -> Iterator[np.ndarray]:
        decoded = read_frames(path) if fps is None else read_frames_at(path, fps, start)
        return islice(decoded, max_frames)

    return _measure(frames, normalizer, mask, bands)


def _measure(
    frames: Callable[[], Iterator[np.ndarray]], normalizer: Normalizer, mask: FaceMask, bands: SeamBands
) -> FrameMeasures:
    """Track the face in ``frames()``, estimate poses, then measure every normalized frame."""
    with LandmarkDetector() as detector:
        track = detector.track(frames())
    n = len(track)
    if n == 0:
        raise InputError("composite measure: the video holds no frames")
    size = _frame_size(frames())
    poses = estimate_poses(track, mask, size)
    seam = np.full((n, bands.sectors, 3), np.nan)
    skin = np.full((n, bands.cells, 3), np.nan)
    sharp = np.full(n, np.nan)
    ok = poses.valid & track.valid
    frontal = np.zeros(n, bool)
    frontal[ok] = rotation_angle(poses.matrix[ok]) <= np.radians(SHARP_MAX_TURN)
    for i, frame in enumerate(frames()):
        if i >= n:
            break
        if ok[i]:
            rgb, alpha = normalizer.view(frame, poses[i], MEASURE_INTER)
            seam[i], sharp[i], skin[i] = measure_view(rgb, alpha, bands)
            if not frontal[i]:
                sharp[i] = np.nan
    return FrameMeasures(seam=seam, sharpness=sharp, skin=skin)


def shown_sharpness(
    speaker: Speaker, rows: np.ndarray, normalizer: Normalizer, mask: FaceMask, bands: SeamBands
) -> float:
    """The mean sharpness of the recorded frames behind database ``rows`` (e.g. the rows a
    synthesized video shows, from ``say --timeline``), each measured in its source video exactly as
    :func:`measure_video` measures any video: the reference of a video's sharpness with the same
    mouths in it (an open mouth with teeth is sharper than a closed one, so another recording's mean
    would not do)."""
    f = speaker.frames
    rows = np.asarray(rows, np.int64)
    sources = {s.utterance: s.source for s in speaker.meta.sources}
    values = []
    for utt in np.unique(f.utterance[rows]):
        frames = f.frame[rows[f.utterance[rows] == utt]].astype(np.int64)
        first = int(f.frame[f.utterance == utt].min())  # its first frame: read as the build read it
        measured = measure_video(sources[str(utt)], normalizer, mask, bands, max_frames=int(frames.max()) - first + 1,
                                 fps=speaker.fps, start=first / speaker.fps)  # fmt: skip
        seen = frames - first
        values.append(measured.sharpness[seen[seen < len(measured.sharpness)]])
    return _mean(values)


def _frame_size(frames: Iterator[np.ndarray]) -> tuple[int, int]:
    first = next(iter(frames))
    return int(first.shape[1]), int(first.shape[0])


@dataclass(frozen=True)
class CompositeFigures:
    """The figures of one video (or several, pooled): see the module docstring. ``seam_excess``:
    the mean ΔE between each frame's inside − outside difference and the reference's mean one, per
    sector, and ``skin_excess`` the same of each skin cell's colour (a recording measured against
    itself gives the face's natural variation). ``frames``: frames with a face measured."""

    seam_delta_e: float
    seam_delta_l: float
    seam_excess: float
    skin_excess: float
    seam_flicker: float
    sharpness: float
    frames: int

    def as_dict(self, digits: int = 3) -> dict[str, float | int]:
        return {
            "seam_delta_e": round(self.seam_delta_e, digits),
            "seam_delta_l": round(self.seam_delta_l, digits),
            "seam_excess": round(self.seam_excess, digits),
            "skin_excess": round(self.skin_excess, digits),
            "seam_flicker": round(self.seam_flicker, digits),
            "sharpness": round(self.sharpness, 2),
            "frames": self.frames,
        }


@dataclass(frozen=True, eq=False)
class Reference:
    """What a face shows of its own, from a reference video (or several): the mean inside − outside
    difference per sector ``seam`` (K, 3) (its shading across the region's edge) and the mean colour
    of each skin cell ``skin`` (C, 3): where a synthesized video should show the same."""

    seam: np.ndarray
    skin: np.ndarray


def look_reference(measures: Iterable[FrameMeasures]) -> Reference:
    """The :class:`Reference` of ``measures`` (their means; NaN where never seen)."""
    measures = list(measures)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # sectors or cells never seen: NaN
        return Reference(
            seam=np.nanmean(np.concatenate([m.seam for m in measures]), axis=0),
            skin=np.nanmean(np.concatenate([_skin(m) for m in measures]), axis=0),
        )


def _skin(m: FrameMeasures) -> np.ndarray:
    return m.skin if m.skin is not None else np.full((len(m.seam), 1, 3), np.nan)


def summarise(measures: Iterable[FrameMeasures], reference: Reference | None = None) -> CompositeFigures:
    """Means over every measured frame (and every pair of consecutive measured frames, for the
    flicker) of one or more videos; the excesses against ``reference`` (:func:`look_reference`;
    by default the videos' own means)."""
    measures = list(measures)
    ref = look_reference(measures) if reference is None else reference
    de, dl, ex, sk, fl, sh = [], [], [], [], [], []
    for m in measures:
        skin = _skin(m)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN rows: frames without a face
            de.append(np.nanmean(np.linalg.norm(m.seam, axis=2), axis=1))  # ΔE per sector, per frame
            dl.append(np.nanmean(np.abs(m.seam[..., 0]), axis=1))
            ex.append(np.nanmean(np.linalg.norm(m.seam - ref.seam[None], axis=2), axis=1))
            if skin.shape[1] == len(ref.skin):
                sk.append(np.nanmean(np.linalg.norm(skin - ref.skin[None], axis=2), axis=1))
            fl.append(np.nanmean(np.linalg.norm(np.diff(m.seam, axis=0), axis=2), axis=1))
        sh.append(m.sharpness)
    frames = int(
        sum((np.isfinite(m.seam).any(axis=(1, 2)) | np.isfinite(m.sharpness)).sum() for m in measures)
    )
    if frames == 0:
        raise InputError("composite measure: no frame of the video shows a face")
    return CompositeFigures(
        seam_delta_e=_mean(de),
        seam_delta_l=_mean(dl),
        seam_excess=_mean(ex),
        skin_excess=_mean(sk),
        seam_flicker=_mean(fl),
        sharpness=_mean(sh),
        frames=frames,
    )


def _mean(parts: list[np.ndarray]) -> float:
    """Mean of the finite values of ``parts`` (NaN when there are none)."""
    x = np.concatenate([np.ravel(p) for p in parts]) if parts else np.zeros(0)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else float("nan")


class RenderedLook:
    """The composite figures of an evaluation: every left-out recording's unit selection rendered as
    ``say`` renders it (morphed junctions, the default background), measured beside the recording
    itself, whose seams are the reference (:meth:`report`)."""

    def __init__(self, speaker: Speaker) -> None:

        self.speaker = speaker
        self.renderer = Renderer(speaker)
        norm = self.renderer.normalizer
        f = speaker.frames
        self.bands = seam_bands(self.renderer.paste_alpha, norm.face, f.landmarks[f.valid])
        self.mask = speaker.mask()
        self.real: list[FrameMeasures] = []
        self.synth: list[FrameMeasures] = []

    def add(self, mouths: Iterable[tuple[np.ndarray, np.ndarray]], video: str | os.PathLike) -> None:
        """Paste ``mouths`` (the ``(rgb, alpha)`` of every output frame of a selection, as ``say``
        renders them) and measure the result, and the real ``video`` it was selected for."""

        frames = [self.renderer.render_frame(i, rgb, alpha) for i, (rgb, alpha) in enumerate(mouths)]
        norm = self.renderer.normalizer
        self.synth.append(measure_frames(frames, norm, self.mask, self.bands))
        self.real.append(measure_video(video, norm, self.mask, self.bands))

    def report(self) -> dict[str, Any] | None:
        """``{"real", "synthesized", "ratio"}``: the recordings' figures, the renderings' (seam
        excess against the recordings' mean seams) and their ratios; ``None`` before any."""
        if not self.real:
            return None
        real = summarise(self.real)
        synth = summarise(self.synth, look_reference(self.real))
        keys = ("seam_excess", "skin_excess", "seam_flicker", "sharpness")
        return {
            "real": real.as_dict(),
            "synthesized": synth.as_dict(),
            "ratio": {k: round(getattr(synth, k) / max(getattr(real, k), 1e-9), 3) for k in keys},
        }
