"""Mouth cues in Rhubarb Lip Sync's formats, from our visemes.

Rhubarb's nine mouth shapes: A (closed: p b m), B (slightly open, teeth together: most consonants,
ee), C (open: eh, ae), D (wide open: aa), E (slightly rounded: ao, er), F (puckered: uw, ow, w),
G (upper teeth on the lower lip: f v), H (tongue raised: l), X (idle, at rest: silence). Each of
the 22 visemes of Table 2.1 maps to one of them; consecutive equal shapes merge into one cue.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from talkinghead.speech.phones import PHONE_VISEME
from talkinghead.speech.timing import Timing

VISEME_SHAPE: dict[int, str] = {
    1: "X", 2: "C", 3: "D", 4: "E", 5: "C", 6: "E", 7: "B", 8: "F", 9: "F", 10: "D", 11: "E",
    12: "D", 13: "C", 14: "E", 15: "H", 16: "B", 17: "B", 18: "B", 19: "G", 20: "B", 21: "B", 22: "A",
}  # fmt: skip
"""Table 2.1 viseme → Rhubarb shape."""


@dataclass(frozen=True)
class Cue:
    start: float
    end: float
    shape: str


def mouth_cues(timing: Timing) -> list[Cue]:
    """One cue per run of phones with the same Rhubarb shape, covering the whole duration."""
    cues: list[Cue] = []
    for p in timing.phones:
        shape = VISEME_SHAPE[PHONE_VISEME[p.label]]
        if cues and cues[-1].shape == shape:
            cues[-1] = Cue(cues[-1].start, p.end, shape)
        else:
            cues.append(Cue(p.start, p.end, shape))
    return cues


def cues_data(cues: list[Cue], duration: float, sound_file: str = "") -> dict[str, Any]:
    """Rhubarb's JSON export as data: ``{"metadata": {...}, "mouthCues": [{"start", "end", "value"}]}``."""
    return {
        "metadata": {"soundFile": sound_file, "duration": round(duration, 2)},
        "mouthCues": [{"start": round(c.start, 2), "end": round(c.end, 2), "value": c.shape} for c in cues],
    }


def cues_json(cues: list[Cue], duration: float, sound_file: str = "") -> str:
    """Rhubarb's JSON export (:func:`cues_data`) as text."""
    return json.dumps(cues_data(cues, duration, sound_file), indent=2) + "\n"


def cues_tsv(cues: list[Cue]) -> str:
    """Rhubarb's TSV export: ``start<TAB>shape`` per cue, then the end time with ``X``."""
    lines = [f"{c.start:.2f}\t{c.shape}" for c in cues]
    if cues:
        lines.append(f"{cues[-1].end:.2f}\tX")
    return "\n".join(lines) + "\n"
