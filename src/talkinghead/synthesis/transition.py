"""Transitions between head-motion patterns: optical-flow morphs of whole frames (thesis sec. 4.2.2, 4.3).

Where one selected window of background frames ends and the next begins, the head is in two slightly
different poses. :func:`morph_frames` morphs the last frame of one into the first of the next with
dense optical flow: the first frame is pushed along the flow by ``α`` (Eq. 4.15–4.17), the second
pulled back along its own flow by ``1 − α`` (Eq. 4.18–4.20), and the two cross-dissolved (Eq. 4.21).
The warps sample the source frames at ``x − α·d(x)`` (the flow taken at the pixel drawn, not splatted
from its origin): exact for the smooth flow of a moving head, and one ``cv2.remap`` each.

How good a flow is: :func:`local_consistency_error` (Eq. 4.22–4.24: a pixel sent forward and back
should come home) and :func:`psnr` (Eq. 4.25) of the first frame warped onto the second.

The schedule of ``α`` over the ``N`` frames of a transition: linear (Eq. 4.26), sine (Eq. 4.27) or
cubic Hermite from the pose trajectories (Eq. 4.28–4.39), which starts and ends at the speeds of the
two patterns, so the head neither jumps nor stops at the join. Where the joins are and between which
frames is decided by :mod:`talkinghead.synthesis.backdrop`.
"""

from __future__ import annotations

import cv2
import numpy as np

from talkinghead.errors import InputError
from talkinghead.synthesis.morph import detail_preserving_blend, pixel_grid
from talkinghead.synthesis.render import cross_dissolve

SCHEDULES = ("hermite", "sine", "linear")
"""The ``α`` schedules of :func:`alpha_schedule`, the default first."""
OVERSHOOT = 0.25
"""How far a Hermite ``α`` may leave [0, 1]: a head moving away from where a join must take it goes on
a little (α < 0) before it turns, as a recorded head does, instead of stopping dead."""


FLOWS = {"fine": 0, "fast": 1}
"""How much detail a join is morphed with, by name: DIS medium's finest pyramid scale for
:func:`optical_flow`, and for :func:`morph_frames` whether the fine texture is kept. ``fine`` refines
the flow down to full resolution (at the joins of real renders 1.1–1.9 dB more PSNR than half
resolution, at about four times the time: `benchmarks/flows.py`) and keeps each frame's detail
(:func:`~talkinghead.synthesis.morph.detail_preserving_blend`: 21 ms of the 25 a morphed 320×352
frame takes); ``fast`` stops at half resolution and cross-dissolves plainly (4 ms a frame; softer
where the two frames' texture does not line up). A video made in one go can afford ``fine``; a live
stream, which must make its frames as fast as it shows them on a machine it shares with other
sessions, uses ``fast``."""


def check_flow(detail: str) -> None:
    """Refuse an optical-flow detail that is not one of :data:`FLOWS`."""
    if detail not in FLOWS:
        raise InputError(f"optical flow detail {detail!r}: give one of {', '.join(FLOWS)}")


def optical_flow(a: np.ndarray, b: np.ndarray, detail: str = "fine") -> np.ndarray:
    """Dense flow ``(H, W, 2)`` float32 from frame ``a`` to frame ``b`` (RGB uint8, one size): pixel
    ``x`` of ``a`` shows what ``x + d(x)`` of ``b`` shows (OpenCV's DIS, medium preset, down to the
    finest scale ``detail`` names in :data:`FLOWS`)."""
    if a.shape != b.shape or a.ndim != 3 or a.dtype != np.uint8:
        raise InputError(
            f"optical flow: expected two RGB uint8 frames of one size, got {a.shape} and {b.shape}"
        )
    check_flow(detail)
    ga, gb = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY) for x in (a, b))
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    dis.setFinestScale(FLOWS[detail])
    return dis.calc(ga, gb, None)


def _sample(img: np.ndarray, flow: np.ndarray, scale: float) -> np.ndarray:
    """``img`` sampled at ``x − scale·flow(x)``: ``img`` moved along ``flow`` by ``scale`` (bicubic:
    bilinear sampling at a fractional shift averages neighbouring pixels and visibly softens the frame)."""
    xs, ys = pixel_grid(img.shape[0], img.shape[1])
    return cv2.remap(img, xs - scale * flow[..., 0], ys - scale * flow[..., 1], cv2.INTER_CUBIC,
                     borderMode=cv2.BORDER_REPLICATE)  # fmt: skip


def morph_frames(
    a: np.ndarray, b: np.ndarray, alpha: float, forward: np.ndarray, backward: np.ndarray, detail: str = "fine"
) -> np.ndarray:
    """The frame at ``alpha`` between ``a`` and ``b`` (Eq. 4.21): ``a`` moved by ``alpha`` along
    ``forward`` (a → b), ``b`` moved by ``1 − alpha`` along ``backward`` (b → a), blended (by ``alpha``
    within [0, 1]; a Hermite ``alpha`` a little outside it, :data:`OVERSHOOT`, carries the head on
    past an end along the flow, as its speed there says) with
    each frame's fine detail kept (:func:`~talkinghead.synthesis.morph.detail_preserving_blend`: a
    plain cross-dissolve of two frames whose skin grain and hair do not line up exactly leaves a
    morphed frame visibly softer than the recorded ones around it); plainly with ``detail`` ``fast``
    (:data:`FLOWS`)."""
    if not -OVERSHOOT <= alpha <= 1.0 + OVERSHOOT:
        raise InputError(f"transition: alpha must be in [{-OVERSHOOT}, {1 + OVERSHOOT}], got {alpha}")
    check_flow(detail)
    fa = _sample(a, forward, alpha)
    fb = _sample(b, backward, 1.0 - alpha)
    t = min(max(alpha, 0.0), 1.0)
    if detail == "fast":
        return cross_dissolve(fa, fb, t)
    return detail_preserving_blend(fa, fb, t)


def local_consistency_error(forward: np.ndarray, backward: np.ndarray) -> np.ndarray:
    """Eq. 4.22–4.24 per pixel ``(H, W)``: how far ``x`` lands from itself sent along ``forward`` and
    then along ``backward`` taken where it arrived."""
    xs, ys = pixel_grid(forward.shape[0], forward.shape[1])
    ax, ay = xs + forward[..., 0], ys + forward[..., 1]
    back = cv2.remap(backward, ax, ay, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.hypot(ax + back[..., 0] - xs, ay + back[..., 1] - ys)


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Eq. 4.25 of two uint8 images (over ``mask`` when given), in dB; inf when they are equal."""
    d = a.astype(np.float64) - b.astype(np.float64)
    if mask is not None:
        d = d[np.asarray(mask, bool)]
    mse = float(np.mean(d**2)) if d.size else 0.0
    return float("inf") if mse == 0.0 else 10.0 * np.log10(255.0**2 / mse)


def warped_onto(a: np.ndarray, b: np.ndarray, forward: np.ndarray) -> np.ndarray:
    """``b`` drawn at the pixels of ``a`` through the flow ``forward`` (a → b): compare it with ``a``."""
    return _sample(b, forward, -1.0)


def alpha_schedule(
    frames: int,
    schedule: str = "hermite",
    *,
    y0: float = 0.0,
    y1: float = 1.0,
    t0: float = 1.0,
    t1: float = 1.0,
) -> np.ndarray:
    """``α`` of the ``frames`` frames strictly inside a transition (n = 1 … N − 1 of N = frames + 1).

    ``linear``: n / N (Eq. 4.26). ``sine``: ½(1 + sin(πn/N − π/2)) (Eq. 4.27). ``hermite``: the cubic
    ``p`` through the pose value ``y0`` of the last frame before and ``y1`` of the first after, with
    slopes ``t0`` and ``t1`` there (pose per transition, i.e. speed × the transition's duration;
    Eq. 4.28–4.37), read at ``x = n/N`` (Eq. 4.39) as ``α = (p(x) − y0) / (y1 − y0)`` (Eq. 4.38),
    kept within :data:`OVERSHOOT` of [0, 1]; linear when the pose does not change."""
    if frames < 0:
        raise InputError(f"transition: {frames} frames; give 0 or more")
    if schedule not in SCHEDULES:
        raise InputError(f"transition schedule {schedule!r}: give one of {', '.join(SCHEDULES)}")
    n = np.arange(1, frames + 1, dtype=np.float64)
    big_n = frames + 1
    if schedule == "linear" or (schedule == "hermite" and abs(y1 - y0) < 1e-9):
        return n / big_n
    if schedule == "sine":
        return 0.5 * (1.0 + np.sin(np.pi * n / big_n - np.pi / 2))
    # Eq. 4.36–4.37 on x0 = 0, x1 = 1: p(x) − y0 = (y1 − y0)·h01 + t0·h10 + t1·h11
    h01, h10, h11 = hermite_basis(n / big_n)
    return np.clip(h01 + (t0 * h10 + t1 * h11) / (y1 - y0), -OVERSHOOT, 1.0 + OVERSHOOT)


def hermite_basis(x: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cubic Hermite basis at ``x`` on [0, 1] (Eq. 4.36–4.37): ``h01`` (the weight of the end's
    value; the start's is ``1 − h01``) and ``h10``, ``h11`` (of the start's and the end's slopes)."""
    x = np.asarray(x, np.float64)
    return 3 * x**2 - 2 * x**3, x**3 - 2 * x**2 + x, x**3 - x**2


TRANSITION_MOST = 12
"""The most frames a transition takes (half a second at 25 fps): a longer morph of two frames is seen
as a dissolve, not a movement."""

