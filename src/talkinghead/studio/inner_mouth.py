"""The actor's inner mouth: dark cavity, tongue, lower and upper teeth, seen through the parted lips.

The photo's mouth is a hole in the warp mesh (:mod:`talkinghead.studio.warp`); whatever the lips
uncover is drawn here, in the frame's coordinates, from the rig's virtual points (posed with the
head): the upper tooth row hangs from the skull (it shows more as the upper lip rises), the lower
row and the tongue ride on the jaw, the tongue tip rises for t/d/n/l/th. Drawing order is back to
front — cavity, tongue, lower teeth, upper teeth — each darkened towards the mouth corners, and the
result is laid into the opening the warp leaves between the lips, with an anti-aliased edge.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

CAVITY = np.array([48.0, 14.0, 18.0])
"""RGB of the mouth cavity near the lips (deeper parts are darker)."""
TONGUE_RGB = np.array([168.0, 78.0, 86.0])
SEAM = np.array([96.0, 42.0, 48.0])
"""RGB of the line where closed lips meet."""
SEAM_ALPHA = 0.6
SHIFT = 3
"""Sub-pixel bits for the polygon drawing."""


@dataclass(frozen=True)
class MouthPoints:
    """Posed 2D positions of what the inner mouth needs, in frame pixels.

    ``lips`` (20, 2) the inner-lip contour (MediaPipe's LIPS_INNER order), ``upper_teeth`` and
    ``lower_teeth`` (K, 2) the visible edges of the tooth rows from left to right, ``tongue`` and
    ``tip`` (2,) the tongue body's centre and its tip; ``width`` the mouth width in pixels."""

    lips: np.ndarray
    upper_teeth: np.ndarray
    lower_teeth: np.ndarray
    tongue: np.ndarray
    tip: np.ndarray
    width: float


def _poly(points: np.ndarray, offset: np.ndarray) -> np.ndarray:
    return np.round((points - offset) * (1 << SHIFT)).astype(np.int32)


def _teeth_polygon(edge: np.ndarray, depth: float) -> np.ndarray:
    """A tooth row as a polygon: its visible edge and the same edge moved ``depth`` px (up < 0)."""
    return np.concatenate([edge, edge[::-1] + np.array([0.0, depth])])


def draw_inner_mouth(
    frame: np.ndarray, covered: np.ndarray, mouth: MouthPoints, teeth_rgb: np.ndarray
) -> np.ndarray:
    """``frame`` with the inner mouth laid into the opening between the lips: the pixels near the
    inner-lip contour that the warp left uncovered (``covered`` (H, W) bool), with a soft edge.
    Returns a new array."""
    h, w = frame.shape[:2]
    lo = np.floor(mouth.lips.min(axis=0) - 3).astype(int)
    hi = np.ceil(mouth.lips.max(axis=0) + 3).astype(int)
    x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    x1, y1 = min(int(hi[0]), w), min(int(hi[1]), h)
    out = frame.copy()
    if x1 - x0 < 2 or y1 - y0 < 2:
        return out
    rw, rh = x1 - x0, y1 - y0
    offset = np.array([x0, y0], np.float64)
    width = max(mouth.width, 1.0)
    # cavity, tongue and teeth darken towards the mouth corners (they recede into the mouth)
    centre = mouth.lips.mean(axis=0) - offset
    dx = (np.arange(rw, dtype=np.float32) - centre[0]) / (0.5 * width)
    shade = np.clip(1.0 - 0.45 * dx * dx, 0.45, 1.0)[None, :, None]
    canvas = np.empty((rh, rw, 3), np.float32)
    canvas[:] = CAVITY * 0.7
    tongue = np.zeros((rh, rw), np.uint8)
    body = mouth.tongue - offset
    tip = mouth.tip - offset
    for centre, (rx, ry) in ((body, (0.34, 0.13)), (tip, (0.17, 0.08))):  # the tongue's body and tip
        cv2.ellipse(
            tongue,
            (round(centre[0] * 8), round(centre[1] * 8)),
            (round(rx * width * 8), round(ry * width * 8)),
            0, 0, 360, 255, -1, cv2.LINE_AA, SHIFT,
        )  # fmt: skip
    t = (tongue.astype(np.float32) / 255.0)[..., None]
    canvas = canvas * (1 - t) + TONGUE_RGB * t
    tooth_h = 0.16 * width
    for edge, depth, tint in (
        (mouth.lower_teeth, tooth_h, 0.82),
        (mouth.upper_teeth, -tooth_h * 1.6, 1.0),
    ):
        layer = np.zeros((rh, rw), np.uint8)
        cv2.fillPoly(layer, [_poly(_teeth_polygon(edge, depth), offset)], 255, cv2.LINE_AA, SHIFT)
        # gaps between the front teeth: faint dark lines across the row
        a = (layer.astype(np.float32) / 255.0)[..., None]
        tooth = np.empty_like(canvas)
        tooth[:] = np.asarray(teeth_rgb, np.float32) * tint
        for k in range(2, len(edge) - 2):
            p = edge[k] - offset
            cv2.line(
                tooth, (round(p[0]), round(p[1] - 2 * depth)), (round(p[0]), round(p[1] + 2 * depth)),
                tuple(float(c) for c in np.asarray(teeth_rgb) * tint * 0.96), 1, cv2.LINE_AA,
            )  # fmt: skip
        canvas = canvas * (1 - a) + tooth * a
    canvas *= shade
    # where the lips part, the mesh leaves pixels uncovered: exactly the opening; a slight blur
    # gives it an anti-aliased edge
    hole = (~covered[y0:y1, x0:x1]).astype(np.float32)
    m = np.maximum(hole, cv2.GaussianBlur(hole, (0, 0), 0.7) * 1.6)
    m = np.clip(m, 0.0, 1.0)[..., None]
    # the lips' contact line: a thin darker seam along the upper inner lip (closed lips show one)
    seam = np.zeros((rh, rw), np.uint8)
    upper = mouth.lips[[0, 19, 18, 17, 16, 15, 14, 13, 12, 11, 10]]
    cv2.polylines(seam, [_poly(upper, offset)], False, 255, 1, cv2.LINE_AA, SHIFT)
    s = (seam.astype(np.float32) / 255.0 * SEAM_ALPHA)[..., None] * (1 - m)
    roi = out[y0:y1, x0:x1].astype(np.float32)
    roi = roi * (1 - s) + SEAM * s
    out[y0:y1, x0:x1] = np.clip(roi * (1 - m) + canvas * m + 0.5, 0, 255).astype(np.uint8)
    return out
