"""What the synthetic actor does over time: articulation, smiles, blinks and head motion, per frame.

* **Articulation** follows Cohen and Massaro's coarticulation model (1993): every phone has a target
  for each mouth parameter (inner-lip gap, jaw, spread, rounding, tongue tip, in mouth widths) and a
  *dominance* over time, ``α · exp(−θ · max(|t − c| − hold · d / 2, 0))`` around its centre ``c``
  (flat over the middle ``hold`` of its duration ``d``); a parameter at time ``t`` is the
  dominance-weighted mean of the targets. Bilabials (p, b, m) are very dominant and aim *past*
  closure (a negative gap: pressed lips), so the lips close and part smoothly; on top of the blend
  they are held in contact over the whole of every p/b/m (and :data:`CLOSURE_MARGIN` around it),
  whatever the neighbours.
* **Smiles** of three sizes (``small``, ``medium``, ``large``: 0.35, 0.65, 1.0 of the photo's smile)
  for whole takes (smiling while speaking), rising after the last word (smiling after speaking), or
  rising or falling within a word (changes of expression while speaking).
* **Blinks** at random intervals (2–6 s), 70 ms closing and 130 ms opening.
* **Head motion**: idle sway (a few slow sinusoids per axis with random phases), small nods at word
  onsets while speaking, and the gestures of the conversation takes: nods (pitch oscillation under
  a Hann window), shakes (yaw) and slow turns.

Every function is pure: arrays in, arrays out, seeded by a :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.errors import InputError
from talkinghead.speech.timing import BILABIALS, SILENCE, Timing
from talkinghead.studio.rig import CONTROLS, PRESS, C
from talkinghead.vision.region import smoothstep

SMILE_SIZES = {"small": 0.35, "medium": 0.65, "large": 1.0}
"""Smile sizes of the tag language (``<smilepattern size=…>``) as fractions of the photo's smile."""

UPPER_SHARE = 0.3
"""Of the inner-lip gap, the share made by the upper lip rising (the rest: the lower lip dropping)."""


@dataclass(frozen=True)
class Target:
    """Articulatory target of a phone: inner-lip ``gap`` and ``jaw`` opening, lip ``spread`` and
    ``round``-ing, ``tongue`` tip raise (mouth widths or 0–1), with dominance ``alpha`` (strength)
    and ``theta`` (1/s: how fast it fades outside the phone)."""

    gap: float
    jaw: float
    spread: float = 0.0
    round: float = 0.0
    tongue: float = 0.0
    alpha: float = 1.0
    theta: float = 28.0


_V = Target
TARGETS: dict[str, Target] = {
    SILENCE: Target(-0.02, 0.0, alpha=0.6, theta=10.0),
    "aa": _V(0.30, 0.24), "ae": _V(0.26, 0.20, 0.06), "ah": _V(0.20, 0.15), "ax": _V(0.13, 0.10, alpha=0.6),
    "ao": _V(0.26, 0.21, round=0.45), "aw": _V(0.26, 0.20, round=0.2), "ay": _V(0.26, 0.20, 0.03),
    "eh": _V(0.18, 0.13, 0.06), "ey": _V(0.16, 0.12, 0.09), "ih": _V(0.12, 0.08, 0.08),
    "ix": _V(0.11, 0.08, 0.06, alpha=0.6), "iy": _V(0.08, 0.05, 0.13), "uh": _V(0.12, 0.09, round=0.45),
    "uw": _V(0.07, 0.06, -0.08, 1.0), "ow": _V(0.16, 0.12, round=0.75), "oy": _V(0.18, 0.13, round=0.5),
    "er": _V(0.12, 0.09, round=0.35), "w": _V(0.04, 0.04, -0.08, 1.0, alpha=1.3),
    "y": _V(0.06, 0.04, 0.10), "r": _V(0.08, 0.06, round=0.45), "l": _V(0.10, 0.08, tongue=1.0),
    "h": _V(0.14, 0.10, alpha=0.3), "hh": _V(0.14, 0.10, alpha=0.3),
    "s": _V(0.035, 0.03, 0.08, alpha=1.2, theta=34.0), "z": _V(0.035, 0.03, 0.08, alpha=1.2, theta=34.0),
    "sh": _V(0.05, 0.04, -0.04, 0.45, alpha=1.2), "zh": _V(0.05, 0.04, -0.04, 0.45, alpha=1.2),
    "ch": _V(0.05, 0.04, -0.04, 0.45, alpha=1.2), "jh": _V(0.05, 0.04, -0.04, 0.45, alpha=1.2),
    "th": _V(0.07, 0.06, tongue=0.8), "dh": _V(0.07, 0.06, tongue=0.8),
    "f": _V(0.015, 0.05, alpha=2.0, theta=40.0), "v": _V(0.015, 0.05, alpha=2.0, theta=40.0),
    "d": _V(0.07, 0.06, tongue=1.0, theta=32.0), "t": _V(0.07, 0.06, tongue=1.0, theta=32.0),
    "n": _V(0.07, 0.06, tongue=1.0, theta=32.0), "k": _V(0.09, 0.08), "g": _V(0.09, 0.08),
    "ng": _V(0.09, 0.08),
    "p": _V(-0.14, 0.06, alpha=6.0, theta=55.0), "b": _V(-0.14, 0.06, alpha=6.0, theta=55.0),
    "m": _V(-0.14, 0.05, alpha=6.0, theta=55.0),
}  # fmt: skip
"""Targets per SAPI phone. Unknown phones fall back to ``ah``."""

CLOSURE_MARGIN = 0.04
"""Seconds before and after a bilabial over which the lips are held closed as well: one video
frame, anticipation and release of the closure, and about a forced aligner's larger boundary errors
(``benchmarks/align_grid.py``), so every frame the analysis labels p/b/m shows closed lips."""
JAW_SCALE = 0.6
"""The jaw drops this fraction of :data:`TARGETS`' ``jaw`` values (the lips part by their full
``gap``): MediaPipe's rigid points (nose, eye corners, forehead) shift with a large jaw drop and bias
the estimated head pitch, so the full jaw drop misses the pose target of
``benchmarks/synthetic_recovery.py``; figures in benchmarks/RESULTS.md."""
HOLD = 0.6
"""Share of a phone's duration, around its centre, over which its dominance is full."""
SMILE_GAP = 0.04
"""Extra inner-lip gap of a full smile (smiling lips part a little), in mouth widths."""


def dominance(
    times: np.ndarray, centre: np.ndarray, duration: np.ndarray, alpha: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """(N, K) dominance of K phones at N times (Cohen–Massaro, exponent 1, flat middle)."""
    dist = np.abs(times[:, None] - centre[None, :]) - 0.5 * HOLD * duration[None, :]
    return alpha[None, :] * np.exp(-theta[None, :] * np.clip(dist, 0.0, None))


def articulation(timing: Timing, times: np.ndarray, smile: np.ndarray | None = None) -> np.ndarray:
    """(N, C) rig controls (:data:`~talkinghead.studio.rig.CONTROLS`) for the mouth at ``times``.

    ``smile`` (N,) adds its lip parting before the gap is clipped (bilabials still close)."""
    phones = [p for p in timing.phones if p.end > p.start]
    if not phones:
        raise InputError("articulation: the timing has no phones")
    targets = [TARGETS.get(p.label, TARGETS["ah"]) for p in phones]
    centre = np.array([0.5 * (p.start + p.end) for p in phones])
    duration = np.array([p.end - p.start for p in phones])
    alpha = np.array([t.alpha for t in targets])
    theta = np.array([t.theta for t in targets])
    d = dominance(np.asarray(times, np.float64), centre, duration, alpha, theta)
    d /= np.maximum(d.sum(axis=1, keepdims=True), 1e-12)

    def blend(name: str) -> np.ndarray:
        return d @ np.array([getattr(t, name) for t in targets])

    gap = blend("gap")
    if smile is not None:
        gap = gap + SMILE_GAP * np.asarray(smile)
    # the lips are in contact over the whole of every p/b/m (and CLOSURE_MARGIN around it: an
    # aligner's boundaries are that uncertain), whatever the blend says
    t = np.asarray(times, np.float64)
    for p in phones:
        if p.label in BILABIALS:
            gap[(t >= p.start - CLOSURE_MARGIN) & (t <= p.end + CLOSURE_MARGIN)] = -PRESS
    gap = np.clip(gap + PRESS, 0.0, None)  # the rest lips overlap by PRESS (see the rig)
    jaw = JAW_SCALE * np.clip(blend("jaw"), 0.0, None)
    out = np.zeros((len(times), len(CONTROLS)))
    out[:, C["upper"]] = UPPER_SHARE * gap
    out[:, C["lower"]] = gap - UPPER_SHARE * gap
    out[:, C["jaw"]] = jaw
    out[:, C["spread"]] = blend("spread")
    out[:, C["round"]] = blend("round")
    out[:, C["tongue"]] = blend("tongue")
    return out


def smile_track(
    times: np.ndarray,
    expression: str,
    size: float,
    speech_end: float,
    ramp: float = 0.3,
    spans: Sequence[tuple[float | None, float | None]] = (),
) -> np.ndarray:
    """(N,) smile level: 0 for ``neutral``; ``size`` throughout (after a ``ramp`` in) for ``smile``;
    for ``smile_after`` 0 while speaking, rising over ``ramp`` from ``speech_end`` to ``size``.
    ``spans`` ``((on, off), …)`` seconds (None: from the start, to the end): a ``smile`` only over
    them, each rise and fall a ramp centred at its time (changes of expression while speaking)."""
    t = np.asarray(times, np.float64)
    if expression == "neutral":
        return np.zeros_like(t)
    if spans:
        level = np.zeros_like(t)
        for on, off in spans:
            up = np.ones_like(t) if on is None else smoothstep((t - on) / ramp + 0.5)
            down = np.ones_like(t) if off is None else 1.0 - smoothstep((t - off) / ramp + 0.5)
            level = np.maximum(level, np.minimum(up, down))
        return size * level
    start = 0.0 if expression == "smile" else speech_end
    return size * smoothstep((t - start) / ramp)


def blink_track(
    times: np.ndarray, rng: np.random.Generator, close: float = 0.07, open_: float = 0.13
) -> np.ndarray:
    """(N,) eyelid closure 0–1: blinks every 2–6 s (the first 0.5–2.5 s in)."""
    t = np.asarray(times, np.float64)
    out = np.zeros_like(t)
    at = float(rng.uniform(0.5, 2.5))
    end = float(t[-1]) if len(t) else 0.0
    while at < end:
        rise = np.clip((t - (at - close)) / close, 0.0, 1.0)
        fall = np.clip(1.0 - (t - at) / open_, 0.0, 1.0)
        out = np.maximum(out, np.where(t < at, rise, fall) * ((t > at - close) & (t < at + open_)))
        at += float(rng.uniform(2.0, 6.0))
    return out


@dataclass(frozen=True)
class Gesture:
    """A head gesture of a conversation take: ``kind`` nod | shake | turn, from ``start`` for
    ``duration`` seconds, peak ``amplitude`` in degrees."""

    kind: str
    start: float
    duration: float
    amplitude: float


GESTURES = ("nod", "shake", "turn")


def head_motion(
    times: np.ndarray,
    rng: np.random.Generator,
    timing: Timing | None = None,
    gestures: Sequence[Gesture] = (),
    sway: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Head pose per frame: Euler angles (N, 3) in degrees (rx nod, ry turn, rz tilt, the
    convention of :mod:`talkinghead.vision.pose`) and translation (N, 3) in pixels."""
    t = np.asarray(times, np.float64)
    angles = np.zeros((len(t), 3))
    shift = np.zeros((len(t), 3))
    amp_a = np.array([1.2, 1.8, 0.8]) * sway
    amp_t = np.array([2.0, 1.5, 0.0]) * sway
    for axis in range(3):
        for k, f in enumerate(rng.uniform([0.08, 0.2, 0.4], [0.18, 0.35, 0.6])):
            w = (1.0, 0.5, 0.25)[k]
            angles[:, axis] += amp_a[axis] * w * np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
            shift[:, axis] += amp_t[axis] * w * np.sin(2 * np.pi * f * 0.7 * t + rng.uniform(0, 2 * np.pi))
    if timing is not None:
        for word in timing.words:
            bump = np.exp(-0.5 * ((t - word.start - 0.08) / 0.09) ** 2)
            angles[:, 0] += float(rng.uniform(0.4, 1.2)) * sway * bump
    for g in gestures:
        if g.kind not in GESTURES:
            raise InputError(f"gesture kind {g.kind!r} is not one of {', '.join(GESTURES)}")
        x = np.clip((t - g.start) / g.duration, 0.0, 1.0)
        window = np.sin(np.pi * x) ** 2 * ((t >= g.start) & (t <= g.start + g.duration))
        if g.kind == "nod":
            angles[:, 0] += g.amplitude * window * np.sin(2 * np.pi * 2.0 * x)
        elif g.kind == "shake":
            angles[:, 1] += g.amplitude * window * np.sin(2 * np.pi * 1.5 * x)
        else:
            angles[:, 1] += g.amplitude * np.sin(np.pi * x) * ((t >= g.start) & (t <= g.start + g.duration))
    return angles, shift
