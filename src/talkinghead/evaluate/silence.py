"""The mouth in silence and the speaking part of an utterance (thesis sec. 5.1, Fig. 2.18).

**Mouth-open rate in silence**: the share of valid frames labelled silence (``sil``) whose inner lip
height is at or above the closure threshold (Fig. 2.18 discusses a real mouth open in silence
against a closed synthesized one); reported for both sequences. The **speaking part**
(:func:`speech_span`, Fig. 5.2) bounds the turning points that are counted.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from talkinghead.errors import InputError
from talkinghead.series import as_1d, check_positive, frame_mask
from talkinghead.speech.timing import SILENCE
from talkinghead.vision.geometry import CLOSURE_THRESHOLD


def frame_phones(phones: Any, n: int) -> np.ndarray | None:
    """``phones`` as one label per frame of ``n`` frames (None stays None; else :class:`InputError`)."""
    if phones is None:
        return None
    p = np.asarray(phones, dtype=object)
    if p.shape != (n,):
        raise InputError(f"phones must hold one label per frame ({n}), got shape {p.shape}")
    return p


def silence_open_counts(
    inner_height: Any,
    phones: Any,
    mouth_width: float,
    *,
    threshold: float = CLOSURE_THRESHOLD,
    valid: Any = None,
    silence: str = SILENCE,
) -> tuple[int, int]:
    """``(silent frames, open silent frames)``: valid frames labelled ``silence`` and those among
    them whose inner lip height is at or above the closure threshold."""
    x = as_1d(inner_height, "inner_height")
    p = frame_phones(phones, x.size)
    assert p is not None
    sil = (p == silence) & frame_mask(valid, x.size) & np.isfinite(x)
    level = threshold * check_positive(mouth_width, "mouth_width")
    return int(sil.sum()), int((sil & (x >= level)).sum())


def silence_open_rate(inner_height: Any, phones: Any, mouth_width: float, **kwargs: Any) -> float:
    """Share of silent frames with an open mouth (see :func:`silence_open_counts`); NaN without silence."""
    n, n_open = silence_open_counts(inner_height, phones, mouth_width, **kwargs)
    return n_open / n if n else math.nan


def speech_span(phones: Any, silence: str = SILENCE) -> tuple[int, int] | None:
    """First and last frame not labelled ``silence`` (the "speaking part"), or None if all silent."""
    p = np.asarray(phones, dtype=object).ravel()
    speech = np.flatnonzero(p != silence)
    return (int(speech[0]), int(speech[-1])) if speech.size else None
