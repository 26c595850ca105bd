"""Pose-correct compositing of normalized mouth images onto background frames (thesis 2.2.1, Fig. 2.4).

Each selected mouth image is a frontal, normalized view of the lower face. To show it, it is
projected back onto a recorded *background* frame at that frame's head pose (the inverse of
:meth:`~talkinghead.vision.normalize.Normalizer.normalize`) and alpha-blended through the soft edge
of the pasting region, which stays on skin at every pose, with its light matched to the frame's
own (:mod:`talkinghead.synthesis.composite`).

Per background frame, everything that does not depend on the mouth is computed once and cached
(:class:`_FrameCache`: the frame's region of interest, the fixed-point inverse maps view → frame,
the visibility of the mask at that pose and the frame's own normalized view). The hot path of
:meth:`Renderer.render_frame` is then the light match on a 4× reduced grid, two bicubic ``cv2.remap``
of a 128 × 96 image into the region of interest, and one ``cv2.blendLinear``.
:meth:`Renderer.render` reads the mouths and fills the caches of the next batch in a worker thread.
:meth:`Renderer.frame_alpha` and :meth:`Renderer.region` expose the pasted opacity and region (for
seam measurements); :func:`cross_dissolve` is the plain blend of two mouth images.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.synthesis.composite import Lighting
from talkinghead.vision.normalize import Normalizer, ViewSpec
from talkinghead.vision.pose import Pose, focal_length
from talkinghead.vision.region import lip_zone, paste_region
from talkinghead.vision.rigid import euler_to_matrix
from talkinghead.vision.video import read_frames_at

BATCH = 32
"""Mouth images read from the database at a time by :meth:`Renderer.render`."""
INVERSE_STRIDE = 4
"""Pixel spacing of the rays cast per background frame for the inverse maps (interpolated between)."""


# --------------------------------------------------------------------------------------------------
# background sequences


@dataclass(frozen=True, eq=False)
class Background:
    """A recorded background sequence: ``frames`` (F, H, W, 3) uint8 RGB decoded once from the
    source video, ``poses`` (F, 6) ``rx ry rz tx ty tz`` and ``valid`` (F,) per frame (NaN poses where
    no face was found), the pinhole camera the poses were estimated with, and ``skin``, where each
    frame's own face lets a mouth be pasted (its mouth image's alpha in the database; ``None``:
    anywhere in the pasting region)."""

    utterance: str
    frames: np.ndarray
    poses: np.ndarray
    valid: np.ndarray
    focal: float
    center: np.ndarray
    perspective: bool = False
    skin: np.ndarray | None = None  # (F, h, w) uint8 each frame's own skin region in the mouth view

    def __post_init__(self) -> None:
        f = self.frames
        if f.ndim != 4 or f.shape[3] != 3 or f.dtype != np.uint8 or len(f) == 0:
            raise InputError(
                f"background {self.utterance!r}: expected (F, H, W, 3) uint8 frames, got {f.shape} {f.dtype}"
            )
        if self.poses.shape != (len(f), 6) or self.valid.shape != (len(f),):
            raise InputError(
                f"background {self.utterance!r}: expected poses ({len(f)}, 6) and valid ({len(f)},), "
                f"got {self.poses.shape} and {self.valid.shape}"
            )
        if self.skin is not None and (
            self.skin.ndim != 3 or len(self.skin) != len(f) or self.skin.dtype != np.uint8
        ):
            raise InputError(
                f"background {self.utterance!r}: expected skin ({len(f)}, h, w) uint8, got {self.skin.shape} {self.skin.dtype}"
            )

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)`` of the frames."""
        return int(self.frames.shape[2]), int(self.frames.shape[1])

    def pose(self, i: int) -> Pose | None:
        """The head pose of frame ``i``, ``None`` where no face was found."""
        if not self.valid[i]:
            return None
        return Pose(
            matrix=euler_to_matrix(self.poses[i, :3]),
            translation=np.asarray(self.poses[i, 3:], np.float64),
            focal=self.focal,
            center=self.center,
            perspective=self.perspective,
        )


def background_frame_index(i: int, count: int) -> int:
    """The background frame shown at output frame ``i`` of a sequence of ``count`` frames: forward,
    then backward, then forward again (ping-pong, the end frames are not repeated)."""
    if count <= 0:
        raise InputError(f"background: expected at least one frame, got {count}")
    if i < 0:
        raise InputError(f"output frame index: expected >= 0, got {i}")
    if count == 1:
        return 0
    k = i % (2 * count - 2)
    return k if k < count else 2 * count - 2 - k


def _longest_valid(speaker: Speaker, rows: dict[str, tuple[np.ndarray, np.ndarray, int]]) -> str:
    if not rows:
        raise InputError(f"{speaker.path}: the speaker database has no background sequences; rebuild it")
    return max(rows, key=lambda u: (bool(rows[u][1].all()), int(rows[u][1].sum()), len(rows[u][1])))


def default_background(speaker: Speaker) -> str:
    """The utterance :func:`load_background` takes by default (without decoding it): the one with a
    face in every frame and the most frames (else the one with the most frames with a face)."""
    return _longest_valid(speaker, speaker.background_rows())


def background_video(speaker: Speaker, utterance: str) -> str:
    """The video the background sequence of ``utterance`` is read from."""
    video = next((b.get("video") for b in speaker.meta.backgrounds if b.get("utterance") == utterance), None)
    source = speaker.meta.source(utterance)
    video = video or (source.source if source is not None else None)
    if video is None:
        raise InputError(
            f"{speaker.path}: speaker.json names no video for utterance {utterance!r}; rebuild it"
        )
    return str(video)


def load_background(
    speaker: Speaker,
    utterance: str | None = None,
    first: int = 0,
    count: int | None = None,
) -> Background:
    """The background sequence of ``utterance`` (decoded from its source video), or by default the
    longest valid one: the utterance with a face in every frame and the most frames (else the one
    with the most frames with a face). ``first`` and ``count``: only ``count`` frames (None: to the
    end) from the utterance's frame ``first`` on (a head-motion pattern's window). Its frames are read
    as the build read them (at the database's frame rate from the utterance's first frame,
    :func:`read_frames_at`), so each shows the picture its pose was measured on, whatever the video's
    own rate."""
    if utterance is None:
        utterance = _longest_valid(speaker, speaker.background_rows())
    *_, whole = read_background(speaker, utterance, first, count)
    return whole


def read_background(
    speaker: Speaker, utterance: str, first: int = 0, count: int | None = None
) -> Iterator[Background]:
    """:func:`load_background` of ``utterance`` in two goes from one decoding: its first frame (a
    background of one), then all ``count`` frames (the first not decoded twice; one background only
    when ``count`` is 1). A head-motion join morphs into a window's first frame before the window is
    shown, and the window's video is decoded from the keyframe before it once, not twice."""
    rows = speaker.background_rows()
    if utterance not in rows:
        raise InputError(
            f"{speaker.path}: no background sequence {utterance!r}; see `talkinghead info {speaker.path}`"
        )
    video = background_video(speaker, utterance)
    poses, _, start = rows[utterance]
    stop = len(poses) if count is None else min(len(poses), first + count)
    if not 0 <= first < stop:
        raise InputError(f"background {utterance!r}: no frames from {first} on (it has {len(poses)})")
    n = stop - first
    frames: np.ndarray | None = None
    got = 0
    decoding = read_frames_at(video, speaker.fps, (start + first) / speaker.fps)
    try:
        for frame in decoding:
            if frames is None:
                frames = np.empty((n, *frame.shape), np.uint8)
            frames[got] = frame
            got += 1
            if got == 1 and n > 1:
                yield _background(speaker, utterance, frames[:1].copy(), first)
            if got >= n:
                break
    finally:
        decoding.close()
    if frames is None or got == 0:
        raise InputError(f"{video}: holds no frames; the background of {utterance!r} is unusable")
    yield _background(speaker, utterance, frames[:got], first)


def _background(speaker: Speaker, utterance: str, frames: np.ndarray, first: int) -> Background:
    """``frames`` of ``utterance`` from its frame ``first`` on, with their poses and skin."""
    poses, valid, start = speaker.background_rows()[utterance]
    got = len(frames)
    h, w = frames.shape[1:3]
    return Background(
        utterance=utterance,
        frames=frames,
        poses=poses[first : first + got],
        valid=valid[first : first + got],
        focal=focal_length((w, h)),
        center=np.array([w / 2.0, h / 2.0]),
        skin=_background_skin(speaker, utterance, got, start + first),
    )


def _background_skin(speaker: Speaker, utterance: str, count: int, first: int = 0) -> np.ndarray | None:
    """The mouth-view alpha of the ``count`` frames of ``utterance`` from its video's frame
    ``first`` on (their rows of the database), ``None`` when the database does not hold all of them."""
    f = speaker.frames
    rows = np.flatnonzero(f.utterance == utterance)
    rows = rows[np.argsort(f.frame[rows], kind="stable")]
    rows = rows[f.frame[rows] >= first]
    if len(rows) < count or not np.array_equal(f.frame[rows[:count]], np.arange(first, first + count)):
        return None
    return speaker.alphas(rows[:count])


# --------------------------------------------------------------------------------------------------
# pure image functions


def cross_dissolve(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """``(1 − t)·a + t·b`` of two images of the same shape and dtype (uint8 mouth images or float
    alphas), rounded for integer images: the plain blend of two mouth images, for comparison with
    morphing."""
    if a.shape != b.shape or a.dtype != b.dtype:
        raise InputError(f"cross_dissolve: images differ: {a.shape} {a.dtype} and {b.shape} {b.dtype}")
    if not 0.0 <= t <= 1.0:
        raise InputError(f"cross_dissolve: t must be in [0, 1], got {t}")
    return cv2.addWeighted(a, 1.0 - t, b, t, 0.0)


# --------------------------------------------------------------------------------------------------
# the renderer


@dataclass(frozen=True, eq=False)
class _FrameCache:
    """What one background frame contributes to every mouth pasted onto it."""

    roi: tuple[int, int, int, int]  # y0, y1, x0, x1 (exclusive ends) of the pasted region
    map1: np.ndarray  # fixed-point inverse maps frame ROI → view (cv2.convertMaps, CV_16SC2)
    map2: np.ndarray
    limit: np.ndarray  # (h, w) float32 the most a mouth may cover: region, this frame's skin, facing
    view: np.ndarray  # (h, w, 3) float32 the frame's own normalized view
    visible: np.ndarray  # (h, w) float32 where that view shows this frame's skin


@dataclass(frozen=True, eq=False)
class CompositeParts:
    """What went into one output frame, for whoever chases an artefact (``say --debug-composite``):
    in the mouth view, the background frame's own ``view``, the ``mouth`` as selected, the ``relit``
    mouth, the light match's ``gain`` (h, w, 3; ``None`` when it was off or saw nothing) and the
    pasting ``alpha`` (h, w); in the frame, ``frame_alpha`` (H, W), the opacity the mouth covered it
    with, and ``background_frame``, the recorded frame it was pasted on."""

    view: np.ndarray
    mouth: np.ndarray
    relit: np.ndarray
    gain: np.ndarray | None
    alpha: np.ndarray
    frame_alpha: np.ndarray
    background_frame: int


def _normalizer(speaker: Speaker) -> Normalizer:
    """The speaker's :class:`Normalizer`, as the build made it (3D mask and view from the database)."""
    w, h = speaker.mouth_size
    return Normalizer(speaker.mask(), ViewSpec(width=w, height=h, mouth_width=speaker.view_mouth_width))


class Renderer:
    """Renders mouth images of one speaker database onto its background sequences.

    Rebuilds the speaker's 3D mask and :class:`Normalizer` from the database; ``background`` is the
    default :class:`Background` (by default the longest valid one, decoded on first use).
    ``match_colour`` turns the lighting match on (default) or off.
    Not thread-safe (per-background-frame caches and work buffers are reused).
    """

    def __init__(self, speaker: Speaker, background: Background | None = None, *, match_colour: bool = True):
        self.speaker = speaker
        self.normalizer = _normalizer(speaker)
        h, w = self.normalizer.base_alpha.shape
        self.match_colour = match_colour
        self._background = background
        zone = lip_zone(speaker.frames.landmarks[speaker.frames.valid], (h, w))
        self._region = paste_region(self.normalizer, zone)
        self.lighting = Lighting.for_region(self._region, zone)
        self._support = self._region > 0
        self._caches: dict[Background, list[_FrameCache | None]] = {}  # by identity
        self._alpha = np.empty((h, w), np.float32)
        self._mouth = np.empty((h, w, 3), np.float32)

    @property
    def paste_alpha(self) -> np.ndarray:
        """(h, w) float32 the pasting region in the mouth view: where, and how opaquely, a mouth
        image covers the background (before the mouth's own alpha and the pose's visibility)."""
        return self._region

    @property
    def background_utterance(self) -> str:
        """The utterance of the default background sequence (without decoding it)."""
        return (
            self._background.utterance if self._background is not None else default_background(self.speaker)
        )

    @property
    def background(self) -> Background:
        """The default background sequence (decoded on first use)."""
        if self._background is None:
            self._background = load_background(self.speaker)
        return self._background

    def _cache(self, bg: Background, j: int) -> _FrameCache | None:
        """The cached per-frame data of background frame ``j`` (computed on first use)."""
        slots = self._caches.setdefault(bg, [None] * len(bg))
        c = slots[j]
        if c is not None or not bg.valid[j]:
            return c
        pose = bg.pose(j)
        assert pose is not None
        norm = self.normalizer
        frame = bg.frames[j]
        hf, wf = frame.shape[:2]
        # one projection of the view's surface gives the frame's normalized view and the region
        mx, my = norm.maps(pose)
        facing = norm.facing(pose).astype(np.float32)
        view = cv2.remap(frame, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        inside = (mx >= 0) & (mx <= wf - 1) & (my >= 0) & (my <= hf - 1)
        sx, sy = mx[self._support], my[self._support]
        x0, y0 = int(np.floor(sx.min())) - 1, int(np.floor(sy.min())) - 1
        x1, y1 = int(np.ceil(sx.max())) + 1, int(np.ceil(sy.max())) + 1
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, wf - 1), min(y1, hf - 1)
        if x1 < x0 or y1 < y0:
            return None
        map1, map2 = cv2.convertMaps(*norm.inverse_maps(pose, x0, y0, x1, y1, INVERSE_STRIDE), cv2.CV_16SC2)
        visible = facing * inside
        if bg.skin is not None:
            visible = np.minimum(visible, bg.skin[j] * np.float32(1.0 / 255.0))
        c = _FrameCache(
            roi=(y0, y1 + 1, x0, x1 + 1),
            map1=map1,
            map2=map2,
            limit=np.minimum(np.minimum(self._region, facing), visible).astype(np.float32),
            view=view.astype(np.float32),
            visible=visible.astype(np.float32),
        )
        slots[j] = c
        return c

    def prepare(self, background: Background) -> None:
        """Compute the per-frame data of every frame of ``background`` now (e.g. in a worker thread,
        ahead of :meth:`render_frame`; slots are filled idempotently)."""
        for j in range(len(background)):
            self._cache(background, j)

    def forget(self, background: Background) -> None:
        """Drop the per-frame data cached for ``background`` (a piece of a head-motion track, shown
        once)."""
        self._caches.pop(background, None)

    def forget_pieces(self) -> None:
        """Drop the per-frame data of every head-motion piece (those of plans left unfinished: a
        finished piece forgets its own), keeping the default background's."""
        for bg in [b for b in list(self._caches) if b is not self._background]:  # a copy: a piece being
            # prepared aside (a stream left part-way) may add its own meanwhile
            self._caches.pop(bg, None)

    def region(self, out_index: int, background: Background | None = None) -> tuple[slice, slice] | None:
        """Rows and columns of the output frame ``out_index`` that pasting may change (the lower
        face's bounding box at that background frame's pose), ``None`` when nothing is pasted."""
        bg = self.background if background is None else background
        c = self._cache(bg, background_frame_index(out_index, len(bg)))
        if c is None:
            return None
        y0, y1, x0, x1 = c.roi
        return slice(y0, y1), slice(x0, x1)

    def _view_alpha(self, mouth_alpha: np.ndarray) -> np.ndarray:
        """The opacity of a mouth of alpha ``mouth_alpha`` in the view: float32 in [0, 1], no more
        than the pasting region's, in the reused work buffer."""
        alpha = self._alpha
        if mouth_alpha.dtype == np.uint8:
            np.multiply(mouth_alpha, np.float32(1.0 / 255.0), out=alpha, dtype=np.float32)
        elif np.issubdtype(mouth_alpha.dtype, np.floating):
            np.copyto(alpha, mouth_alpha, casting="same_kind")
        else:
            raise InputError(f"mouth alpha: expected uint8 (0–255) or float (0–1), got {mouth_alpha.dtype}")
        return alpha

    def frame_alpha(
        self, out_index: int, mouth_alpha: np.ndarray, background: Background | None = None
    ) -> np.ndarray:
        """(H, W) float32 opacity with which a mouth of alpha ``mouth_alpha`` covers output frame
        ``out_index`` (0 outside the pasted region; for seam measurements)."""
        bg = self.background if background is None else background
        j = background_frame_index(out_index, len(bg))
        full = np.zeros(bg.frames.shape[1:3], np.float32)
        c = self._cache(bg, j)
        if c is None:
            return full
        alpha = np.minimum(self._view_alpha(mouth_alpha), c.limit)
        y0, y1, x0, x1 = c.roi
        full[y0:y1, x0:x1] = cv2.remap(
            alpha, c.map1, c.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        return full

    def composite_parts(
        self,
        out_index: int,
        mouth_rgb: np.ndarray,
        mouth_alpha: np.ndarray,
        background: Background | None = None,
    ) -> CompositeParts | None:
        """The :class:`CompositeParts` of output frame ``out_index`` with this mouth (as
        :meth:`render_frame` pastes it), ``None`` where its background frame shows no face."""
        bg = self.background if background is None else background
        j = background_frame_index(out_index, len(bg))
        c = self._cache(bg, j)
        if c is None:
            return None
        alpha = self._view_alpha(mouth_alpha).copy()
        relit, gain = (
            self.lighting.correct(mouth_rgb, c.view, alpha * c.visible, self._mouth)
            if self.match_colour
            else (mouth_rgb, None)
        )
        return CompositeParts(
            view=np.rint(c.view).astype(np.uint8),
            mouth=mouth_rgb.copy(),
            relit=relit.copy(),
            gain=gain,
            alpha=np.minimum(alpha, c.limit),
            frame_alpha=self.frame_alpha(out_index, mouth_alpha, bg),
            background_frame=j,
        )

    def render_frame(
        self,
        out_index: int,
        mouth_rgb: np.ndarray,
        mouth_alpha: np.ndarray,
        *,
        background: Background | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Output frame ``out_index``: the normalized mouth image ``mouth_rgb`` (h, w, 3) uint8 with
        alpha ``mouth_alpha`` (h, w; uint8 0–255 or float 0–1) pasted onto background frame
        :func:`background_frame_index` ``(out_index)`` at that frame's pose, colour-matched to it.
        A background frame without a face is returned unchanged. ``out``: an (H, W, 3) uint8
        buffer to write the frame into (returned), else a new array."""
        bg = self.background if background is None else background
        h, w = self.normalizer.base_alpha.shape
        if mouth_rgb.shape != (h, w, 3) or mouth_rgb.dtype != np.uint8 or mouth_alpha.shape != (h, w):
            raise InputError(
                f"mouth image: expected rgb ({h}, {w}, 3) uint8 and alpha ({h}, {w}), "
                f"got {mouth_rgb.shape} {mouth_rgb.dtype} and {mouth_alpha.shape}"
            )
        j = background_frame_index(out_index, len(bg))
        frame = bg.frames[j]
        if out is None:
            out = frame.copy()
        elif out.shape != frame.shape or out.dtype != np.uint8:
            raise InputError(f"out: expected a {frame.shape} uint8 buffer, got {out.shape} {out.dtype}")
        else:
            np.copyto(out, frame)
        c = self._cache(bg, j)
        if c is None:
            return out
        alpha = self._view_alpha(mouth_alpha)
        if self.match_colour:
            src_view = self.lighting.correct(mouth_rgb, c.view, alpha * c.visible, self._mouth)[0]
        else:
            src_view = mouth_rgb
        np.minimum(alpha, c.limit, out=alpha)
        y0, y1, x0, x1 = c.roi
        a = cv2.remap(alpha, c.map1, c.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        # bicubic: the mouth was resampled once already (normalized); bilinear again blurs it visibly
        src = cv2.remap(src_view, c.map1, c.map2, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        roi = out[y0:y1, x0:x1]
        roi[...] = cv2.blendLinear(src, roi, a, 1.0 - a)
        return out

    def render(
        self,
        selected_rows: Sequence[int] | np.ndarray,
        background: Background | None = None,
        *,
        start: int = 0,
    ) -> Iterator[np.ndarray]:
        """Output frames (H, W, 3) uint8, one per database row of ``selected_rows`` (the unit
        selection's result): each row's mouth image on the next background frame (ping-pong),
        the first on output frame ``start`` (a video rendered in parts continues its background).
        Mouths are read from the database :data:`BATCH` at a time, the next batch in a
        background thread while the current one renders; each frame is a new array."""
        rows = np.asarray(selected_rows, np.int64).reshape(-1)
        n = len(self.speaker)
        if len(rows) and (rows.min() < 0 or rows.max() >= n):
            raise InputError(
                f"selected rows: expected database rows in [0, {n}), got {rows.min()}…{rows.max()}"
            )
        bg = self.background if background is None else background

        def prepare(lo: int) -> tuple[np.ndarray, np.ndarray]:
            """The mouths of one batch, and the caches of the background frames it lands on."""
            batch = rows[lo : lo + BATCH]
            for i in range(lo, lo + len(batch)):
                self._cache(bg, background_frame_index(start + i, len(bg)))
            return self.speaker.mouths(batch)

        # a worker prepares the next batch while this one renders (cache slots are filled
        # idempotently, so a frame the main thread reaches first is merely computed twice)
        with ThreadPoolExecutor(max_workers=1) as pool:
            pending = pool.submit(prepare, 0) if len(rows) else None
            for lo in range(0, len(rows), BATCH):
                assert pending is not None
                images, alphas = pending.result()
                nxt = lo + BATCH
                pending = pool.submit(prepare, nxt) if nxt < len(rows) else None
                for k in range(len(images)):
                    yield self.render_frame(start + lo + k, images[k], alphas[k], background=bg)
