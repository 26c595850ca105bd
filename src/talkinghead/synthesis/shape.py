"""Shape-corrected mouths (not in the thesis): each selected mouth warped, within a bound, toward the
lip shape its output frame should show.

Unit selection pastes recorded mouths as they were recorded, and a mouth that is nearly right is still
wrong where it matters most: lips a pixel or two apart on the frame of a /p/, a mouth a little too
open or too closed for what the sound says. The correction moves the two lips toward or away from
each other along the mouth's normal (the upper lip by :attr:`ShapeBounds.upper_share` of the change,
the lower lip, which the jaw carries, by the rest; the corners stay) and warps the mouth image with the
junction morph's piecewise-affine warp (:func:`~talkinghead.synthesis.morph.feature_warp`), so the lips'
own pixels move: nothing is painted.

Two rules give the target of an output frame, the first winning:

1. **Hold**: a frame that must show closed lips (:func:`~talkinghead.synthesis.targets.bilabial_holds`)
   and whose mouth is nearly closed (inner gap at most :attr:`ShapeBounds.close_gap` of the mouth
   width) is closed. A wider mouth is left as selected: squeezing an open mouth shut would fold its
   teeth and cavity into a dark seam. Where recorded speech drives the selection, so is a speaking
   frame whose sound says the lips touch (a heard inner height under :attr:`ShapeBounds.heard_close`
   of the mouth width: an /f/ or /v/, or a brief closure the phones do not mark) and whose mouth is
   closer still (at most :attr:`ShapeBounds.heard_gap`): the sound is weaker evidence than a /p/, so
   it closes only the mouths that are nearly shut already. Silences keep the resting mouths selected
   for them; ``heard_close`` 0 turns the rule off.
2. **Heard**: where recorded speech drives the selection, the inner gap moves a share
   (:attr:`ShapeBounds.follow`) of the way to the height its sound predicts, never losing more than
   :attr:`ShapeBounds.max_close` of itself and never growing by more than :attr:`ShapeBounds.max_open`
   of itself; a mouth closed in its recording (gap under :attr:`ShapeBounds.open_from` of the width) is
   never opened, since opening only stretches the teeth and cavity pixels the image holds, and a closed
   mouth holds none.

The bounds and their effect (the warp's largest local stretch, the lip-sync figures of the
re-analysed mouths) are measured with ``benchmarks/shape_correction.py``; figures in
benchmarks/RESULTS.md.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, fields

import cv2
import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.speech.lipmodel import OUTPUTS
from talkinghead.speech.timing import SILENCE
from talkinghead.synthesis.morph import feature_warp, junction_plan, linked_rows, morphed_features, warp_maps
from talkinghead.synthesis.mouth import Selection
from talkinghead.synthesis.targets import bilabial_holds
from talkinghead.vision.aam.scheme import INNER, LEFT_CORNER, N_POINTS, RIGHT_CORNER, lip_layout
from talkinghead.vision.geometry import lip_geometry

INNER_PAIRS = np.array([[19, 13], [18, 14], [17, 15]], np.intp)
"""The inner lip points that face each other (upper, lower), left to right."""
OUTER_FOLLOW = (
    (np.array([11, 10, 9, 8, 7]), np.array([0.5, 1.0, 1.0, 1.0, 0.5]), np.array([0, 0, 1, 2, 2])),
    (np.array([1, 2, 3, 4, 5]), np.array([0.5, 1.0, 1.0, 1.0, 0.5]), np.array([0, 0, 1, 2, 2])),
)
"""For the upper and the lower lip: the outer points that move with the inner ones, the share of the
move each takes (half near the corners, where the lips join), and the inner pair each follows: a lip
moves as a whole, so its thickness stays."""


@dataclass(frozen=True)
class ShapeBounds:
    """How far a selected mouth may be reshaped (see the module docstring for the rules and why).

    ``heard_gap`` (0.07 of the width) closes the heard /f/ and /v/ frames whose mouth is a few pixels
    apart: on the default speaker's dev takes it closes more of them than 0.05 and as many as 0.08; on
    GRID s1 dev 0.05–0.1 give the same figures. A larger ``heard_close`` (0.05) closes mouths the
    recordings do not close (GRID: more closures than real, one at p/b/m lost). Measured with
    ``benchmarks/shape_correction.py`` and ``benchmarks/expressive_eval.py --skip 12 --sentences 12``."""

    close_gap: float = 0.1
    follow: float = 0.5
    max_close: float = 0.5
    max_open: float = 0.25
    open_from: float = 0.025
    upper_share: float = 0.3
    heard_close: float = 0.04
    heard_gap: float = 0.07

    def __post_init__(self) -> None:
        for name in (f.name for f in fields(self)):
            v = getattr(self, name)
            if not (
                np.isfinite(v)
                and 0.0 <= v <= (1.0 if name in ("follow", "max_close", "upper_share") else 10.0)
            ):
                raise InputError(f"shape bounds: {name}={v!r} is out of range")


DEFAULT_BOUNDS = ShapeBounds()
"""The bounds ``say`` and ``evaluate`` use."""


@dataclass(frozen=True, eq=False)
class ShapePlan:
    """What every output frame shows before (``source``) and after (``target``) the correction, lip
    landmarks ``(T, 20, 2)`` in view pixels; ``corrected`` ``(T,)`` the frames whose shape changes,
    ``inner`` ``(T, 2)`` their inner lip height before and after."""

    source: np.ndarray
    target: np.ndarray
    corrected: np.ndarray
    inner: np.ndarray

    def __len__(self) -> int:
        return len(self.corrected)


def shown_landmarks(
    landmarks: np.ndarray, selection: Selection, linked: np.ndarray | None, morphed: bool = True
) -> np.ndarray:
    """``(T, 20, 2)`` the lip landmarks of what each output frame of ``selection`` shows: the selected
    row's, or at a morphed junction (:func:`~talkinghead.synthesis.morph.junction_plan`; none when not
    ``morphed``: every junction cut) their blend, which is the shape the morph warps both images to."""
    lm = np.asarray(landmarks, dtype=np.float64)[:, :N_POINTS]
    plan = junction_plan(selection, linked=linked) if morphed else []
    flat = morphed_features(lm.reshape(len(lm), -1), selection.rows, plan)
    return flat.reshape(len(flat), N_POINTS, 2)


def _normals(lm: np.ndarray) -> np.ndarray:
    """``(T, 2)`` the unit normal of each mouth's corner line, pointing down the face."""
    axis = lm[:, RIGHT_CORNER] - lm[:, LEFT_CORNER]
    axis /= np.maximum(np.linalg.norm(axis, axis=1, keepdims=True), 1e-9)
    return np.column_stack([-axis[:, 1], axis[:, 0]])


def reshaped(landmarks: np.ndarray, scale: np.ndarray, upper_share: float) -> np.ndarray:
    """``landmarks`` ``(T, 20, 2)`` with each inner gap (the facing pairs :data:`INNER_PAIRS`, along
    the mouth's normal) times ``scale`` ``(T,)``: 0 closes the lips, 1 leaves them; the outer contour
    follows (:data:`OUTER_FOLLOW`), the corners stay."""
    lm = np.array(landmarks, dtype=np.float64)
    n = _normals(lm)
    upper, lower = INNER_PAIRS[:, 0], INNER_PAIRS[:, 1]
    gaps = np.clip(np.einsum("tkd,td->tk", lm[:, lower] - lm[:, upper], n), 0.0, None)  # (T, 3)
    change = gaps * (1.0 - np.asarray(scale, dtype=np.float64))[:, None]  # > 0: the lips come together
    moves = (upper_share * change, -(1.0 - upper_share) * change)  # along n: upper down, lower up
    out = lm.copy()
    for (points, share, pair), inner, move in zip(OUTER_FOLLOW, (upper, lower), moves, strict=True):
        out[:, inner] += move[:, :, None] * n[:, None, :]
        out[:, points] += (move[:, pair] * share)[:, :, None] * n[:, None, :]
    return out


def shape_plan(
    shown: np.ndarray,
    holds: np.ndarray,
    heard_inner: np.ndarray | None,
    mouth_width: float,
    bounds: ShapeBounds = DEFAULT_BOUNDS,
    speaking: np.ndarray | None = None,
) -> ShapePlan:
    """The corrections of the output frames showing ``shown`` ``(T, 20, 2)`` (:func:`shown_landmarks`):
    closed at the ``holds`` ``(T,)`` that are nearly closed, and with ``heard_inner`` ``(T,)`` (the
    inner lip heights predicted from recorded speech, view pixels; None for text) followed within
    the bounds, and closed where it says the lips touch on the ``speaking`` ``(T,)`` frames (default:
    all; module docstring)."""
    lm = np.asarray(shown, dtype=np.float64)
    holds = np.asarray(holds, bool)
    if lm.shape[1:] != (N_POINTS, 2) or holds.shape != (len(lm),):
        raise InputError(f"shape plan: landmarks {lm.shape} and holds {holds.shape} do not match")
    w = float(mouth_width)
    gap = np.asarray(lip_geometry(lm, lip_layout()).inner_height, dtype=np.float64)
    wanted = gap.copy()
    if heard_inner is not None:
        h = np.asarray(heard_inner, dtype=np.float64)
        if h.shape != gap.shape:
            raise InputError(f"shape plan: {h.shape} heard heights for {gap.shape} frames")
        follow = gap + bounds.follow * (np.where(np.isfinite(h), h, gap) - gap)
        top = np.where(gap < bounds.open_from * w, gap, gap * (1.0 + bounds.max_open))
        wanted = np.clip(follow, gap * (1.0 - bounds.max_close), top)
        touching = (bounds.heard_close > 0) & (h < bounds.heard_close * w) & (gap <= bounds.heard_gap * w)
        heard_closed = touching if speaking is None else touching & np.asarray(speaking, bool)
    else:
        heard_closed = np.zeros(len(gap), bool)
    closing = (holds & (gap <= bounds.close_gap * w)) | heard_closed
    wanted[closing] = 0.0
    scale = np.where(gap > 1e-6, wanted / np.maximum(gap, 1e-6), 1.0)
    corrected = np.abs(wanted - gap) > 0.05  # under a twentieth of a pixel: not worth a warp
    scale = np.where(corrected, scale, 1.0)
    target = reshaped(lm, scale, bounds.upper_share)
    after = np.where(corrected, wanted, gap)
    return ShapePlan(lm, target, corrected, np.column_stack([gap, after]))


def selection_shape_plan(
    speaker: Speaker,
    selection: Selection,
    phones: Sequence[str],
    heard: np.ndarray | None,
    bounds: ShapeBounds = DEFAULT_BOUNDS,
    morphed: bool = True,
    *,
    linked: np.ndarray | None = None,
) -> ShapePlan:
    """The :func:`shape_plan` of ``selection`` of ``speaker``'s mouths for the phone track ``phones``
    (its bilabial holds) and the lip heights ``heard`` in recorded speech (``(T, len(OUTPUTS))`` as
    :meth:`~talkinghead.speech.lipmodel.LipModel.predict` gives them; None for text): what the
    renderer applies and the evaluation re-measures (``morphed``: large junctions are morphed, as by
    default; else cut). ``linked``: the speaker's :func:`linked_rows`, when the caller has them."""
    linked = linked_rows(speaker) if linked is None else linked
    shown = shown_landmarks(speaker.frames.landmarks, selection, linked, morphed)
    heard_inner = None if heard is None else np.asarray(heard)[:, OUTPUTS.index("inner_height")]
    speaking = np.array([p != SILENCE for p in phones], bool)
    return shape_plan(shown, bilabial_holds(list(phones)), heard_inner, speaker.view_mouth_width, bounds, speaking)


def corrected_mouth(image: np.ndarray, plan: ShapePlan, k: int) -> np.ndarray:
    """Output frame ``k``'s mouth ``image`` (``(H, W, C)``, the alpha stacked as a channel to warp it
    too) reshaped as ``plan`` says (the image itself where frame ``k`` is not corrected)."""
    if not plan.corrected[k]:
        return image
    return feature_warp(image, plan.source[k], plan.target[k])


def reshaped_mouths(
    mouths: Iterable[tuple[np.ndarray, np.ndarray]], plan: ShapePlan | None
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """The ``(rgb, alpha)`` mouths of the output frames (e.g.
    :func:`~talkinghead.synthesis.morph.morphed_mouths`), each corrected as ``plan`` says (all as they
    are without a plan)."""
    for k, (rgb, alpha) in enumerate(mouths):
        if plan is None or not plan.corrected[k]:
            yield rgb, alpha
            continue
        warped = corrected_mouth(np.dstack([rgb, alpha]), plan, k)
        yield np.ascontiguousarray(warped[..., :3]), np.ascontiguousarray(warped[..., 3])


def largest_stretch(plan: ShapePlan, size: tuple[int, int], alpha: np.ndarray | None = None) -> np.ndarray:
    """``(T,)`` each frame's largest local stretch of its warp: over the pixels of the warped image,
    the largest of ``σ_max`` and ``1/σ_min`` of the warp's Jacobian (1: no distortion; 2: some part of
    the image is twice or half as long as before). The mouth opening of the target shape is left out
    (closing a mouth makes it vanish by design), and so are pixels outside ``alpha`` ``(T, H, W)``
    (what is pasted) when it is given. ``size`` is the mouth image's ``(width, height)``."""
    out = np.ones(len(plan))
    width, height = size
    for k in np.flatnonzero(plan.corrected):
        map_x, map_y = warp_maps(height, width, plan.source[k], plan.target[k])
        # the backward map's Jacobian (destination → source); the forward one is its inverse
        jxx, jxy = np.gradient(map_x, axis=1), np.gradient(map_x, axis=0)
        jyx, jyy = np.gradient(map_y, axis=1), np.gradient(map_y, axis=0)
        jac = np.stack([np.stack([jxx, jxy], -1), np.stack([jyx, jyy], -1)], -2)  # (H, W, 2, 2)
        keep = np.ones((height, width), bool)
        opening = np.round(plan.target[k][INNER] * 16).astype(np.int32)
        mask = np.zeros((height, width), np.uint8)
        cv2.fillPoly(mask, [opening], 1, shift=4)
        keep &= cv2.dilate(mask, np.ones((3, 3), np.uint8)) == 0
        if alpha is not None:
            keep &= np.asarray(alpha[k]) > 0
        sv = np.linalg.svd(jac[keep], compute_uv=False)
        if len(sv):
            out[k] = float(np.max(np.maximum(1.0 / np.maximum(sv[:, 1], 1e-9), sv[:, 0])))
    return out
