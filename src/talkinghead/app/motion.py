"""``plot-motion``: a text's head motion as planned, plotted (thesis Fig. 4.10, 4.13–4.14, 4.16).

The text is spoken and planned as ``say`` plans it (flexible head motion, Hermite ``α``), nothing is
rendered; its plans' windows are laid out again with every ``α`` schedule and cut
(:mod:`talkinghead.evaluate.motion_plots`). The folder gets ``motion_pose.png``, ``motion_speed.png``
and ``motion.json`` (the plotted numbers); it must be new or empty, and appears complete or not at
all (written as a hidden folder beside it and renamed at the end).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.evaluate.motion_plots import (
    MotionSeries,
    motion_series,
    plot_poses,
    plot_speeds,
    series_json,
)
from talkinghead.files import atomic_folder, check_new_folder, write_text_atomic
from talkinghead.markup import parse
from talkinghead.speech.tts import check_script
from talkinghead.studio.default import open_default_speaker
from talkinghead.synthesis.backdrop import Backdrop
from talkinghead.synthesis.headmotion import camera_distance
from talkinghead.synthesis.pipeline import Synthesizer

FILES = ("motion_pose.png", "motion_speed.png", "motion.json")
"""What the folder holds afterwards."""


@dataclass(frozen=True)
class MotionPlots:
    """The ``files`` written into ``folder``, the ``series`` plotted, and the plans' ``backdrops`` it
    was made of, as the synthesizer planned them."""

    folder: Path
    files: tuple[Path, ...]
    series: MotionSeries
    backdrops: tuple[Backdrop, ...]


def plot_motion(
    text: str,
    folder: Path,
    *,
    speaker: Path | None = None,
    voice: str = "joe",
    notify: Callable[[str], None] | None = None,
) -> MotionPlots:
    """Plan ``text`` (with tags) by ``speaker`` (None: the built-in default speaker) and plot its head
    motion into ``folder``. A database without speaking head-motion patterns is an :class:`InputError`."""
    if not text.strip():
        raise InputError("no text given; pass it as an argument or with --text-file")
    check_script(parse(text))
    check_new_folder(folder)
    db: Speaker = open_default_speaker(notify=notify) if speaker is None else open_speaker(speaker)
    synth = Synthesizer(db, head_motion="flexible", schedule="hermite")
    track = synth.track
    if track is None:
        raise InputError(f"{db.path}: the database holds no speaking head-motion patterns, so its head "
                         "does not move; build it from recordings with head motion")  # fmt: skip
    backdrops = [p.backdrop for p in synth.stream_text(text, voice=voice) if p.backdrop is not None]
    distance = camera_distance(track.rows)
    assert distance is not None  # the track has patterns, so valid rows
    series = motion_series(backdrops, track.patterns, track.rows, db.fps, distance, track.eyes)
    return MotionPlots(folder, _write(folder, series), series, tuple(backdrops))


def _write(folder: Path, series: MotionSeries) -> tuple[Path, ...]:
    """The plots and their numbers into ``folder``, whole or not at all."""
    with atomic_folder(folder) as tmp:
        plot_poses(tmp / FILES[0], series)
        plot_speeds(tmp / FILES[1], series)
        write_text_atomic(tmp / FILES[2], json.dumps(series_json(series), indent=1) + "\n")
    return tuple(folder / f for f in FILES)
