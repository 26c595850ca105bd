"""The analysis' settings and its report: what a build is asked to do, and what it did."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from talkinghead.errors import InputError
from talkinghead.vision.region import OUTLINE_MARGIN


@dataclass(frozen=True)
class BuildSettings:
    """Analysis settings; they are part of every cache key, so changing one redoes what it touches."""

    mouth_size: tuple[int, int] = (128, 96)
    mouth_width: float = 60.0  # view pixels between the corners of a closed neutral mouth
    pca_components: int = 32
    aam_training: int = 40
    aam_max_iter: int = 10
    aam_candidates: int = 4000  # frames sampled (evenly) to choose the AAM training set from
    av_sync: bool = True  # find and correct a recording's audio–video offset (analysis.avsync)
    outline_margin: float = (
        OUTLINE_MARGIN  # × mouth width: a mouth image's alpha stays this far inside its face outline
    )

    def as_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


EXPRESSION_MODES = ("auto", "manifest", "neutral")
"""What ``build --expressions`` gives every frame: ``auto`` the manifest's label where it has one and
the smile detector's (:mod:`talkinghead.models.smiles`) elsewhere; ``manifest`` the manifest's label,
neutral where it has none; ``neutral`` neutral everywhere, the labels ignored (a one-expression
database). Not part of :class:`BuildSettings`: the labels are made at the store stage, so changing
the mode analyses nothing again."""


def check_expression_mode(mode: str) -> str:
    """``mode`` when it is one of :data:`EXPRESSION_MODES`, else an :class:`InputError` naming them."""
    if mode not in EXPRESSION_MODES:
        raise InputError(f"expressions {mode!r}: choose one of {', '.join(EXPRESSION_MODES)}")
    return mode


@dataclass(frozen=True)
class Skip:
    """A recording left out of the database, and why."""

    utterance: str
    source: str
    reason: str


@dataclass(frozen=True)
class BuildReport:
    path: Path
    utterances: int
    frames: int
    skipped: tuple[Skip, ...]
    warnings: tuple[str, ...]
    seconds: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    reused: int = 0  # utterances whose per-utterance analysis came from the cache

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else 0.0


def digest(*parts: Any) -> str:
    """A short stable hash of ``parts`` (JSON): the cache keys of the build's stages."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]
