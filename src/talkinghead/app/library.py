"""``build`` and ``info``: recordings analysed into a speaker database, and what a database holds."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

from talkinghead.analysis.build import build_speaker
from talkinghead.analysis.settings import BuildReport, BuildSettings, check_expression_mode
from talkinghead.app.numbers import MOUTH_SIDE, WORKERS
from talkinghead.database.check import CheckReport, check_speaker
from talkinghead.database.info import info, read_report
from talkinghead.database.store import open_speaker
from talkinghead.speech.lipprior import PACKAGE_PRIOR


def build(
    recordings: Sequence[str | os.PathLike],
    output: str | os.PathLike,
    *,
    mouth_size: tuple[int, int] = BuildSettings.mouth_size,
    av_sync: bool = True,
    workers: int = 2,
    resume: bool = False,
    progress: bool = True,
    lip_prior: str | os.PathLike | None = PACKAGE_PRIOR,
    expressions: str = "auto",
) -> BuildReport:
    """Analyse ``recordings`` (folders, manifests, videos) into the speaker database ``output`` with
    mouth images of ``mouth_size`` (w, h), correcting audio–video offsets unless ``av_sync`` is off;
    ``lip_prior`` and ``expressions`` (:data:`~talkinghead.analysis.settings.EXPRESSION_MODES`) as
    :func:`~talkinghead.analysis.build.build_speaker` takes them."""
    WORKERS.check(workers, "workers")
    check_expression_mode(expressions)
    for side in mouth_size:
        MOUTH_SIDE.check(side, "mouth size")
    settings = BuildSettings(mouth_size=mouth_size, av_sync=av_sync)
    return build_speaker(
        recordings,
        output,
        settings=settings,
        workers=workers,
        resume=resume,
        progress=progress,
        lip_prior=lip_prior,
        expressions=expressions,
    )


def speaker_info(path: str | os.PathLike) -> dict[str, Any]:
    """The summary of the speaker database at ``path`` (``talkinghead info``), with what it can do
    (:mod:`talkinghead.app.capability`) when its build reported it."""
    return {**info(open_speaker(path)), "capability": read_report(path)}


def check(path: str | os.PathLike) -> CheckReport:
    """Every file of the speaker database at ``path`` read whole (``talkinghead info --check``)."""
    return check_speaker(path)
