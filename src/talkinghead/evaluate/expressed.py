"""The expression a real recording was spoken with, as tags would place it (thesis sec. 5.1 with ch. 3).

A recording left out of the database is driven by its real audio; its expression becomes the tags a
user would write for it: a take smiling while speaking is all inside ``<prosody
expression="smile">``; a take smiling after speaking (``smile_after``) is neutral speech followed by a
``<smilepattern/>`` in the silence after its last word, as ``say`` shows it
(:mod:`talkinghead.synthesis.smiles`); any other take is its label throughout, and a take whose
manifest gives ``changes`` has each stretch inside tags of its expression. The truth the selection
is scored against is the build's labelling of the same recording
(:func:`~talkinghead.analysis.write.frame_expressions`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.analysis.expressions import AFTER, frame_expressions
from talkinghead.speech.timing import Timing
from talkinghead.synthesis.expressive import NEUTRAL, ExpressionStages, expression_stages
from talkinghead.synthesis.labels import word_frames
from talkinghead.synthesis.smiles import SmilePattern, pinned_rows


@dataclass(frozen=True, eq=False)
class RecordingTags:
    """What the selection of one recording is given (``stages``, ``pinned`` rows) and scored against
    (``truth``: the expression of every frame)."""

    stages: ExpressionStages
    pinned: np.ndarray
    truth: np.ndarray


def recording_tags(
    expression: str | None,
    timing: Timing,
    count: int,
    fps: float,
    patterns: Sequence[SmilePattern],
    window: int = 1,
    changes: Sequence[tuple[float, str]] = (),
    first_frame: int = 0,
) -> RecordingTags:
    """The tags of a recording of ``expression`` (its manifest's; None: unlabelled, spoken untagged)
    over ``count`` frames at ``fps``, with the manifest's ``changes`` (seconds on the recording's clock;
    ``first_frame`` the number of its first frame there)."""
    expression = expression or NEUTRAL
    frames = first_frame + np.arange(count)
    truth = np.asarray(frame_expressions(expression, timing, count, fps, changes, frames)).astype(str)
    pinned = np.full(count, -1, np.int64)
    if expression.endswith(AFTER):
        tagged = [NEUTRAL] * count
        pinned, shown = pinned_rows(timing, [(len(timing.words), "medium")], patterns, fps, count)
        for t, e in shown.items():
            tagged[t] = e
    else:
        tagged = [str(x) for x in truth]
    stages = expression_stages(tagged, count, word_frames(timing, fps, count), window)
    return RecordingTags(stages, pinned, truth)


def expression_right(expressions: Sequence[str], truth: np.ndarray) -> float:
    """The share of frames whose selected mouth has the expression the recording shows."""
    return float(np.mean(np.asarray(expressions).astype(str) == truth)) if len(truth) else float("nan")
