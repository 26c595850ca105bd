"""Smile patterns (thesis sec. 3.3, case 4): a smile without speaking, ``<smilepattern size="…"/>``.

A database's smile patterns are the smiles its speaker recorded after speaking (the ``smile_after``
takes: neutral while reading, then a smile held in the silence after): in every recording, the run of
frames of one expression other than neutral that ends it, after its last spoken phone, with neutral
frames before it. Their *size* is measured, not taken from a label: the mean mouth width of the
pattern's second half over the median width of the speaker's neutral frames, of all its recordings (a
pattern is shown after any speech, so it looks as wide as it is against the speaker's usual mouth, not
against the one of the take it was cut from). The patterns of one
expression are ranked by it and cut in three equal groups: small, medium and large (with fewer than
three patterns, the sizes share them: the smallest is small, the largest large).

The tag pauses the speech for :data:`~talkinghead.markup.SMILE_PATTERN_PAUSE`; the pause's frames show
the pattern's recorded mouths in order from its first frame (from the last neutral mouth into the held
smile), pinned in the unit selection (:func:`pinned_rows`), so the junction into it is chosen by the
Viterbi like any other and the speech before it may already switch to smiling mouths
(:mod:`talkinghead.synthesis.expressive`; the thesis saw smiles start before the last syllable).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL, SMILE_SIZES
from talkinghead.speech.timing import SILENCE, Timing


@dataclass(frozen=True, eq=False)
class SmilePattern:
    """One recorded smile without speaking: database ``rows`` in frame order, its ``expression``, its
    ``gain`` (mouth width over the speaker's neutral one) and ``size`` (:data:`SMILE_SIZES`)."""

    utterance: str
    rows: np.ndarray
    expression: str
    gain: float
    size: str = ""


def smile_patterns(speaker: Speaker) -> list[SmilePattern]:
    """The smile patterns of ``speaker``'s recordings, sized (see the module's docstring)."""
    f = speaker.frames
    found: list[SmilePattern] = []
    neutral = (f.expression.astype(str) == NEUTRAL) & f.valid
    if not neutral.any():
        return []
    typical = float(np.median(f.mouth_width[neutral]))
    ends = np.flatnonzero(np.r_[f.utterance[1:] != f.utterance[:-1], True])
    starts = np.r_[0, ends[:-1] + 1]
    for a, b in zip(starts.tolist(), (ends + 1).tolist(), strict=True):
        expr = f.expression[a:b].astype(str)
        last = str(expr[-1])
        speech = np.flatnonzero(f.phone[a:b].astype(str) != SILENCE)
        if last == NEUTRAL or not len(speech) or NEUTRAL not in expr:
            continue
        first = b - a
        while first > 0 and expr[first - 1] == last:
            first -= 1
        if first <= speech[-1] or first >= b - a:
            continue
        rows = np.arange(a + first, b)
        rows = rows[f.valid[rows]]
        if len(rows) < 4:
            continue
        gain = float(np.mean(f.mouth_width[rows[len(rows) // 2 :]]) / typical)
        found.append(SmilePattern(str(f.utterance[a]), rows, last, gain))
    return _sized(found)


def _sized(patterns: list[SmilePattern]) -> list[SmilePattern]:
    """Each pattern with its size: by rank of its gain among its expression's, in three equal groups."""
    out = []
    for expression in sorted({p.expression for p in patterns}):
        mine = sorted((p for p in patterns if p.expression == expression), key=lambda p: p.gain)
        for rank, p in enumerate(mine):
            k = 1 if len(mine) == 1 else round(rank * (len(SMILE_SIZES) - 1) / (len(mine) - 1))
            out.append(SmilePattern(p.utterance, p.rows, p.expression, p.gain, SMILE_SIZES[k]))
    return out


def choose_pattern(patterns: Sequence[SmilePattern], size: str, expression: str = "smile") -> SmilePattern:
    """The pattern of ``size`` (the one of median gain among several): an :class:`InputError` naming
    the sizes there are when the database has none of it."""
    if size not in SMILE_SIZES:
        raise InputError(f'smile pattern size "{size}": give one of {", ".join(SMILE_SIZES)}')
    mine = [p for p in patterns if p.expression == expression]
    if not mine:
        raise InputError("<smilepattern/>: the speaker database holds no smile recorded after speaking "
                         "(a smile_after take); remove the tag or build the database with such takes")  # fmt: skip
    fit = sorted((p for p in mine if p.size == size), key=lambda p: p.gain)
    if not fit:
        raise InputError(f'smile pattern size "{size}": the speaker database has only '
                         f"{', '.join(sorted({p.size for p in mine}))}")  # fmt: skip
    return fit[len(fit) // 2]


def pinned_rows(
    timing: Timing,
    events: Sequence[tuple[int, str]],
    patterns: Sequence[SmilePattern],
    fps: float,
    count: int,
) -> tuple[np.ndarray, dict[int, str]]:
    """``(count,)`` the database row every output frame must show (-1: free for selection) for the
    smile patterns ``events`` ``(spoken word index it stands before, size)``, and the expression of
    the pinned frames: each pattern from the end of the word before its tag (the start of the speech)
    over the pause the tag made, as long as both last."""
    pinned = np.full(count, -1, np.int64)
    shown: dict[int, str] = {}
    words = timing.words
    for before, size in events:
        p = choose_pattern(patterns, size)
        start = 0 if before == 0 or not words else round(words[min(before, len(words)) - 1].end * fps)
        stop = count if before >= len(words) else round(words[before].start * fps)
        n = max(0, min(stop - start, len(p.rows), count - start))
        pinned[start : start + n] = p.rows[:n]
        shown.update({t: p.expression for t in range(start, start + n)})
    return pinned, shown
