"""The events of one lip-height trajectory that the objective metrics count (thesis sec. 5.1):
mouth closures (Eq. 5.1) and turning points (Eq. 5.2–5.3).

* **Closure** (sec. 5.1, "whether the inner lips are touched"): a run of frames whose inner lip height
  is below ``closure_threshold · mouth_width`` (default 2.5 % of the mouth width in pixels of the
  view, so the measure does not depend on the image size). Closures are counted everywhere, also
  in silence.
* **Turning points** (sec. 5.1): the peaks and troughs of a lip-height trajectory. Noise is removed by
  the thesis' amplitude hysteresis: a succeeding peak and trough must differ by at least 2 pixels
  at a mouth width of ~123 pixels (Fig. 5.6), i.e. ``tp_hysteresis = 2 / 123`` of the mouth width.
  A flat run counts as one sample placed at its centre frame; the first and last frames are never
  turning points. Like the thesis (Fig. 5.2: "in the speaking part") only turning points from the
  first to the last non-silent frame (± the tolerance) are counted by
  :func:`~talkinghead.evaluate.objective.score_utterance`.

Invalid frames are interpolated from their valid neighbours first
(:func:`~talkinghead.evaluate.trajectories.fill_invalid`); the matching of these events between a
synthesized and a real sequence is :mod:`talkinghead.evaluate.matching`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from talkinghead.evaluate.trajectories import fill_invalid
from talkinghead.series import as_1d, check_positive, frame_mask
from talkinghead.vision.geometry import CLOSURE_THRESHOLD

TP_HYSTERESIS = 2.0 / 123.0
"""Default turning-point hysteresis: 2 pixels at a 123-pixel-wide mouth (sec. 5.1, Fig. 5.6)."""


# --------------------------------------------------------------------------- closures


@dataclass(frozen=True)
class Closures:
    """Mouth closures: runs of frames ``start[i] … end[i]`` (inclusive) with the inner lips touching."""

    start: np.ndarray
    end: np.ndarray

    def __len__(self) -> int:
        return int(self.start.size)

    @property
    def centre(self) -> np.ndarray:
        """Centre frame of every closure (may be a half frame)."""
        return (self.start + self.end) / 2.0


def find_closures(
    inner_height: Any,
    mouth_width: float,
    *,
    threshold: float = CLOSURE_THRESHOLD,
    valid: Any = None,
    min_frames: int = 1,
) -> Closures:
    """Closures (sec. 5.1): runs of at least ``min_frames`` frames with inner lip height below
    ``threshold · mouth_width``. Invalid frames are interpolated from their neighbours first."""
    x = fill_invalid(as_1d(inner_height, "inner_height"), valid)
    level = threshold * check_positive(mouth_width, "mouth_width")
    closed = (x < level).astype(np.int8)
    edges = np.diff(np.concatenate(([0], closed, [0])))
    start = np.flatnonzero(edges == 1)
    end = np.flatnonzero(edges == -1) - 1
    keep = end - start + 1 >= max(1, int(min_frames))
    return Closures(start=start[keep], end=end[keep])


# --------------------------------------------------------------------------- turning points


@dataclass(frozen=True)
class TurningPoints:
    """Turning points of a trajectory: frame ``index``, ``kind`` (+1 peak, −1 trough) and ``value``."""

    index: np.ndarray
    kind: np.ndarray
    value: np.ndarray

    def __len__(self) -> int:
        return int(self.index.size)

    def select(self, keep: np.ndarray) -> TurningPoints:
        """The turning points where the boolean ``keep`` is true."""
        return TurningPoints(index=self.index[keep], kind=self.kind[keep], value=self.value[keep])


def find_turning_points(
    trajectory: Any,
    mouth_width: float,
    *,
    hysteresis: float = TP_HYSTERESIS,
    valid: Any = None,
) -> TurningPoints:
    """Peaks and troughs of a lip-height trajectory (sec. 5.1) with amplitude hysteresis.

    A succeeding peak and trough must differ by at least ``hysteresis · mouth_width`` (the thesis:
    2 pixels); smaller wiggles are noise. A flat run is one sample at its centre frame; the first and
    last runs are never turning points, nor is an extremum not followed by a large enough reversal.
    """
    y = as_1d(trajectory, "trajectory")
    valid_mask = None if valid is None else frame_mask(valid, y.size)
    y = fill_invalid(y, valid_mask)
    delta = hysteresis * check_positive(mouth_width, "mouth_width")
    empty = TurningPoints(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int8), np.zeros(0))
    # Flat runs → one sample at the run's centre.
    new_run = np.concatenate(([True], y[1:] != y[:-1]))
    starts = np.flatnonzero(new_run)
    ends = np.concatenate((starts[1:] - 1, [y.size - 1]))
    v = y[starts]
    pos = (starts + ends) // 2
    if v.size < 3:
        return empty
    slope = np.sign(np.diff(v))
    cand = np.concatenate(([0], np.flatnonzero(slope[:-1] != slope[1:]) + 1, [v.size - 1]))
    cv = v[cand]
    # Zig-zag with hysteresis over the alternating local extrema.
    found: list[tuple[int, int]] = []
    hi = lo = 0
    direction = 0  # 0: not yet known, -1: falling (tracking a trough), +1: rising (tracking a peak)
    for k in range(1, cand.size):
        val = cv[k]
        if direction == 0:
            hi = k if val > cv[hi] else hi
            lo = k if val < cv[lo] else lo
            if cv[hi] - cv[lo] >= delta:
                if hi < lo:
                    if hi > 0:
                        found.append((hi, 1))
                    direction = -1
                else:
                    if lo > 0:
                        found.append((lo, -1))
                    direction = 1
        elif direction < 0:
            if val < cv[lo]:
                lo = k
            elif val - cv[lo] >= delta:
                found.append((lo, -1))
                hi, direction = k, 1
        else:
            if val > cv[hi]:
                hi = k
            elif cv[hi] - val >= delta:
                found.append((hi, 1))
                lo, direction = k, -1
    if not found:
        return empty
    at = np.array([f[0] for f in found])
    index = pos[cand[at]]
    tp = TurningPoints(
        index=index.astype(np.int64), kind=np.array([f[1] for f in found], dtype=np.int8), value=cv[at]
    )
    return tp if valid_mask is None else tp.select(valid_mask[index])
