"""The weights and parameters of the unit selection (thesis Eq. 2.1–2.7), with their checked ranges,
and how a speaker database stores them (``speaker.json`` ``weights``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.models.visual import VisualWeights

REFERENCE_FPS = 25.0
"""Frame rate at which the thesis' context length ``n = 5`` holds (``n = 10`` at 50 Hz)."""


REFERENCE_CONTEXT = 5


@dataclass(frozen=True)
class Weights:
    """Weights and parameters of the unit selection (Eq. 2.1–2.7).

    The thesis fixes ``β1 = −0.3`` and ``n = 5`` at 25 fps (Eq. 2.1), ``β3 = 0.6`` and ``p = 5``
    (Eq. 2.5). It gives **no numbers** for ``wtc``, ``wcc``, ``wccf`` and ``wccg`` (they are found by
    Pareto optimisation, sec. 2.3.2) nor for the number of candidates. The defaults here suit the
    scale of our costs: ``M`` and ``f`` stay below 1 while ``g_s`` reaches ``e^(β3·p) ≈ 20``, so the
    skip cost gets a small weight ``wccg`` (without it, segments get much shorter), and
    ``wtc = wccf = 1``. ``wcc = 0.25`` moves along the Pareto front (Eq. 2.12–2.14) toward the lips:
    against 1, segments are shorter and the joins jump further (``SL_avg`` and ``VC_avg`` of the
    thesis), while closures, turning points and the lip-height correlation of held-out recordings
    rise, from the phones alone as well as with recorded speech, and the rendered mouth still changes
    less from frame to frame than a recorded one (``benchmarks/mouth_motion.py``). Fewer candidates
    than ``K = 40`` lose sync; more are slower and no better. Chosen with
    ``benchmarks/unit_selection.py`` and ``benchmarks/evaluate_grid.py``; figures in
    benchmarks/RESULTS.md.

    ``candidates`` (``K``) is how many candidates with the smallest target cost are kept per frame
    before the Viterbi search;
    ``successors`` (not in the thesis; 0 turns it off) adds up to that many more: the next recorded
    frames of the previous output frame's candidates, when they are valid frames of the right viseme
    (best target cost first). Without them, ties in the target cost (long silences, where thousands
    of frames have ``TC = 0``) make the pruned lists of neighbouring frames unrelated, and segments
    break for no reason.

    ``context`` is ``n``; ``None`` scales the thesis' value with the frame rate
    (:meth:`context_length`: 5 at 25 fps, 10 at 50 fps).
    """

    wtc: float = 1.0
    wcc: float = 0.25
    wccf: float = 1.0
    wccg: float = 0.02
    beta1: float = -0.3
    beta3: float = 0.6
    skip_p: int = 5
    context: int | None = None
    candidates: int = 40
    successors: int = 40
    visual: VisualWeights = field(default_factory=VisualWeights)
    """``k_d`` of the visual cost; used when an index is built (it fixes the feature matrix)."""
    wat: float = 0.3
    """Weight of the audio target (not in the thesis): when recorded speech drives the selection and
    the database has an audio lip model (:mod:`talkinghead.speech.lipmodel`), ``wat · ½ Σ_k |ĥ_t^k −
    h_u^k| / (0.1 · mouth width)`` over the outer and inner lip height is added to the target cost,
    ``ĥ_t`` the heights heard in the recording, ``h_u`` the candidate's
    (:func:`~talkinghead.synthesis.targets.audio_target`). 0 turns it off. Chosen together with
    :attr:`heard_concatenation` on the GRID s1 train database's sentences, each held out
    (``benchmarks/optimize_grid.py``); figures in benchmarks/RESULTS.md."""
    heard_concatenation: float = 0.7
    """Factor of ``wcc`` in the path cost (Eq. 2.7) when the audio target of transcribed speech is in
    the target cost (not in the thesis): following the heard lips needs shorter segments than the
    phones alone (on GRID s1 dev, 0.7 against 1 at ``wcc`` 0.25: R_TP 0.858 against 0.851, closures
    the same). Text, which has no audio target, keeps the full ``wcc``, and so does speech whose
    phones were recognised (:meth:`concatenation_factor`). Chosen with ``benchmarks/optimize_grid.py``
    and ``benchmarks/evaluate_grid.py`` (``--no-transcripts``); figures in benchmarks/RESULTS.md."""
    wat_recognised: float = 0.5
    """``wat`` for speech whose phones were recognised (no transcript), with the sound-only lip model:
    the phones are less reliable, the sound counts more; too large a weight loses closures again.
    Chosen with ``benchmarks/evaluate_grid.py --no-transcripts``; figures in benchmarks/RESULTS.md."""

    wbc: float = 1.0
    """Weight of the bilabial closure (not in the thesis): added to the target cost of a candidate whose
    lips are apart (inner lip height at or above the closure threshold) for an output frame that
    must show them closed: a p, b or m frame other than the release, the last frame of a bilabial
    held over two or more frames (:func:`~talkinghead.synthesis.targets.bilabial_holds`). "The timing of
    mouth closures is very critical … p, b and m" (sec. 2.3.2), and the target cost of Eq. 2.1 sees
    phone labels only: a p/b/m frame of the database may show the lips opening for the next sound.
    With 1 the closed frames win whenever the database has some of that context; 0 turns it off.
    It matters most on databases whose p/b/m frames often show open lips (HDTF); on GRID s1, whose
    p/b/m frames are nearly all closed, it changes little. Chosen with ``benchmarks/evaluate_grid.py``
    (``--others`` and ``--no-transcripts``); figures in benchmarks/RESULTS.md."""

    wlc: float = 10.0
    """Weight of the lighting match (not in the thesis): a candidate from a recording lit otherwise
    than the background it is pasted on costs ``wlc · max(0, d − 0.06)`` more, ``d`` the difference of
    their shading layouts (:func:`~talkinghead.synthesis.composite.lighting_costs`): a gain can match
    the overall light of a mouth, not a side light's highlights and shadows. Recordings of one session
    differ by less than 0.06, so it changes nothing there; another session's mouth can cost about as
    much as a missed bilabial closure (:attr:`wbc`). Takes effect when an index is built for a
    background; 0 turns it off. Its effect on the look is measured with ``benchmarks/composite.py``;
    figures in benchmarks/RESULTS.md."""

    wex: float = 0.3
    """Weight of the expression cost (sec. 3.3): inside the window around a change of expression, a
    mouth of the other side of the change costs this much more target cost per frame, so the switch
    stays near the tag unless a better junction lies further away. Chosen with
    ``benchmarks/expressive.py``; figures in benchmarks/RESULTS.md."""
    wsw: float = 0.5
    """Weight of the switching cost (sec. 3.3, Eq. 3.1–3.2): a junction from one expression's mouth of
    viseme ``v_i`` into another's of ``v_j`` costs ``wsw · (1 − p_{v_i,v_j})`` more, ``p`` the share of
    the database's ``v_i`` images with a ``v_j`` image of the other expression as close as a natural
    frame step: the switch goes where the database's images of the two expressions meet (the thesis
    saw it at near-closed mouths)."""
    wsc: float = 10.0
    """Factor of the concatenation cost (Eq. 2.3) of the junction where the mouths switch expression,
    added to it (not in the thesis): the two expressions' images differ more than two of one
    expression, and the rest of the path would otherwise decide where the switch goes; with it the
    switch lands at the best-matching junction of the window. Chosen with ``benchmarks/expressive.py``;
    figures in benchmarks/RESULTS.md."""

    def __post_init__(self) -> None:
        for name in (
            "wtc",
            "wcc",
            "wccf",
            "wccg",
            "wat",
            "wat_recognised",
            "heard_concatenation",
            "wbc",
            "wlc",
            "wex",
            "wsw",
            "wsc",
        ):
            value = getattr(self, name)
            if not _real(value) or not 0.0 <= value <= 1e6:
                raise InputError(f"unit-selection weight {name}={value!r}: give a number in [0, 1e6]")
        if self.wtc == 0 and (self.wcc == 0 or self.wccf + self.wccg == 0):
            raise InputError("unit-selection weights are all zero: give wtc > 0 or wcc > 0")
        if not _real(self.beta1) or not -10.0 <= self.beta1 <= 0.0:
            raise InputError(
                f"beta1={self.beta1!r}: give a number in [-10, 0] (context weights must not grow)"
            )
        if not _real(self.beta3) or not 0.0 < self.beta3 <= 10.0:
            raise InputError(f"beta3={self.beta3!r}: give a number in (0, 10] (longer skips cost more)")
        if not _integer(self.skip_p) or not 1 <= self.skip_p <= 100:
            raise InputError(f"skip_p={self.skip_p!r}: give an integer in [1, 100]")
        if self.context is not None and (not _integer(self.context) or not 0 <= self.context <= 100):
            raise InputError(f"context={self.context!r}: give an integer in [0, 100] or null (from fps)")
        if not _integer(self.candidates) or not 1 <= self.candidates <= 100_000:
            raise InputError(f"candidates={self.candidates!r}: give an integer in [1, 100000]")
        if not _integer(self.successors) or not 0 <= self.successors <= 100_000:
            raise InputError(f"successors={self.successors!r}: give an integer in [0, 100000]")
        if not isinstance(self.visual, VisualWeights):
            raise InputError(f"visual weights must be VisualWeights, got {type(self.visual).__name__}")

    def context_length(self, fps: float) -> int:
        """``n`` of Eq. 2.1: :attr:`context`, or ``round(5 · fps / 25)`` (thesis: 5 at 25 Hz, 10 at 50 Hz)."""
        if self.context is not None:
            return int(self.context)
        if not _real(fps) or fps <= 0:
            raise InputError(f"fps={fps!r}: give a positive frame rate")
        return max(1, round(REFERENCE_CONTEXT * fps / REFERENCE_FPS))

    def context_weights(self, n: int) -> np.ndarray:
        """``v_t = e^(β1 |t|)``, ``t = −n … n`` (Eq. 2.1), shape ``(2n+1,)``."""
        return np.exp(self.beta1 * np.abs(np.arange(-n, n + 1, dtype=np.float64)))

    def skip_table(self) -> np.ndarray:
        """``g_s`` by jump ``min(|Δf|, p)`` within an utterance (Eq. 2.5): ``[w_1, w_1, w_2, …, w_p]``.

        Index 0 (the same frame again) costs ``w_1``; index 1 is a *backward* step of one frame, also
        ``w_1`` (a forward step costs 0 and is handled by :func:`skip_costs`); ``i ≥ 2`` costs ``w_i``.
        """
        w = np.exp(self.beta3 * np.arange(1, self.skip_p + 1, dtype=np.float64))
        return np.concatenate([[w[0]], w])

    def candidate_key(self, fps: float) -> tuple[int, float, int, int, float, float, float]:
        """What the candidate lists of a phone track depend on: ``(n, β1, K, successors, wat,
        wat_recognised, wbc)``."""
        return (
            self.context_length(fps),
            float(self.beta1),
            int(self.candidates),
            int(self.successors),
            float(self.wat),
            float(self.wat_recognised),
            float(self.wbc),
        )

    def audio_weight(self, recognised: bool) -> float:
        """The audio target's weight: :attr:`wat_recognised` for recognised phones, else :attr:`wat`."""
        return self.wat_recognised if recognised else self.wat

    @property
    def terms(self) -> tuple[float, float, float]:
        """Factors of C1, C2, C3 in the path cost (Eq. 2.7): ``(wtc, wcc·wccf, wcc·wccg)``."""
        return self.path_terms()

    def path_terms(self, concatenation: float = 1.0) -> tuple[float, float, float]:
        """:attr:`terms` with ``wcc`` times ``concatenation`` (a feature target's factor)."""
        wcc = self.wcc * concatenation
        return (self.wtc, wcc * self.wccf, wcc * self.wccg)

    def concatenation_factor(self, recognised: bool) -> float:
        """The factor of ``wcc`` while the audio target follows the heard lips: :attr:`heard_concatenation`
        for transcribed speech, 1 for recognised phones (their selection leans on the sound already,
        through :attr:`wat_recognised`; a weaker concatenation cost lost p/b/m closures there)."""
        return 1.0 if recognised else self.heard_concatenation

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "visual"}
        out["visual"] = {f.name: getattr(self.visual, f.name) for f in fields(self.visual)}
        return out

    @staticmethod
    def from_dict(data: Mapping[str, Any]) -> Weights:
        """Weights from a mapping (unknown keys are errors); ``visual`` may be a mapping of
        :class:`VisualWeights` fields."""
        _check_fields(data, Weights, "unit-selection weights")
        kw = dict(data)
        if "visual" in kw and not isinstance(kw["visual"], VisualWeights):
            kw["visual"] = _visual_weights(kw["visual"])
        return Weights(**kw)

    @staticmethod
    def from_stored(stored: Any) -> Weights:
        """The weights a speaker database stores (``speaker.json`` ``weights``), defaults otherwise.

        Accepted layouts: ``{"unit_selection": {...}, "visual": {...}}`` or the fields of
        :class:`Weights` directly; other keys (other stages' settings) are ignored.
        """
        stored = stored or {}
        if not isinstance(stored, Mapping):
            raise InputError(f"speaker.json weights must be an object, got {type(stored).__name__}")
        known = {f.name for f in fields(Weights)}
        data = {k: v for k, v in stored.items() if k in known}
        us = stored.get("unit_selection")
        if us is not None:
            if not isinstance(us, Mapping):
                raise InputError("speaker.json weights.unit_selection must be an object")
            data.update(us)
        return Weights.from_dict(data)


def _real(x: Any) -> bool:
    return (
        isinstance(x, int | float | np.integer | np.floating) and not isinstance(x, bool) and math.isfinite(x)
    )


def _integer(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _check_fields(data: Any, cls: type, what: str) -> None:
    """``data`` must be a mapping whose keys are fields of the dataclass ``cls``."""
    if not isinstance(data, Mapping):
        raise InputError(f"{what} must be an object, got {type(data).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise InputError(f"unknown {what} {unknown}; known: {', '.join(sorted(known))}")


def _visual_weights(data: Any) -> VisualWeights:
    _check_fields(data, VisualWeights, "visual weights")
    for k, v in data.items():
        ok = _integer(v) and v >= 1 if k == "n_pca" else _real(v) and v >= 0
        if not ok:
            raise InputError(f"visual weight {k}={v!r}: give a non-negative number (n_pca: an integer ≥ 1)")
    return VisualWeights(**data)
