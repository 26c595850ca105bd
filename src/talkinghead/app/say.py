"""``say``: a text (or recorded speech) spoken by a speaker database into a video and its side files."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

from talkinghead.app.numbers import FPS
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.export.composite_debug import CompositeDebugWriter
from talkinghead.export.cues import Cue, cues_json, cues_tsv, mouth_cues
from talkinghead.export.timeline import TimelineBuilder
from talkinghead.export.video import VideoWriter
from talkinghead.files import check_output_path, write_text_atomic
from talkinghead.markup import parse
from talkinghead.models.weights import Weights
from talkinghead.speech.audio import check_audio_input, load_audio
from talkinghead.speech.tts import check_script, preload
from talkinghead.studio.default import open_default_speaker
from talkinghead.synthesis.backdrop import JoinQuality
from talkinghead.synthesis.pipeline import Plan, Synthesizer
from talkinghead.synthesis.shape import DEFAULT_BOUNDS


@dataclass(frozen=True)
class SayRequest:
    """What to say and how: ``text`` (with tags; spoken by the TTS ``voice``) or recorded ``audio``
    (with its ``transcript``, else its phones are recognised); by the database at ``speaker`` (None:
    the built-in default speaker, rendered anew with ``rebuild_default``); at ``fps`` (None: the
    speaker's), with ``weights`` (None: the speaker's), ``junctions`` morphed, blended or cut, the
    selected mouths ``shape_corrected`` (:mod:`talkinghead.synthesis.shape`), and the head moving in
    selected patterns (``head_motion`` flexible, its joins' ``α`` by ``schedule``) or replaying one
    background (repeated); the mouths switch expression within ``expression_window`` words of a
    tagged change."""

    text: str | None = None
    audio: Path | None = None
    transcript: str | None = None
    speaker: Path | None = None
    rebuild_default: bool = False
    voice: str = "joe"
    fps: float | None = None
    weights: Weights | None = None
    junctions: str = "morph"
    shape_corrected: bool = True
    head_motion: str = "flexible"
    schedule: str = "hermite"
    expression_window: int = 1


@dataclass(frozen=True)
class SayFiles:
    """Where the results go: the ``video`` (MP4) and, when given, the ``timeline`` (JSON), Rhubarb
    mouth ``cues`` (``.json`` or ``.tsv``) and the ``debug_composite`` folder."""

    video: Path
    timeline: Path | None = None
    cues: Path | None = None
    debug_composite: Path | None = None


@dataclass(frozen=True)
class SayResult:
    video: Path
    frames: int
    fps: float
    duration: float
    segments: int

    @property
    def mean_segment(self) -> float:
        return self.frames / max(self.segments, 1)


def check_say(request: SayRequest, files: SayFiles) -> None:
    """Refuse what cannot be done before any work: conflicting inputs, bad numbers, a recording
    without sound, a text with bad tags or words nobody could say, unwritable outputs."""
    if request.speaker is not None and request.rebuild_default:
        raise InputError("--rebuild-default rebuilds the built-in default speaker; leave out --speaker")
    if request.audio is not None and request.text is not None:
        raise InputError("give either TEXT (spoken by the TTS) or --audio with --transcript, not both")
    if request.audio is None and request.transcript is not None:
        raise InputError("--transcript goes with --audio")
    if request.audio is None and request.text is None:
        raise InputError("no text given; pass it as an argument or with --text-file")
    if request.fps is not None:
        FPS.check(request.fps, "fps")
    if request.audio is not None:
        check_audio_input(request.audio)
    if request.text is not None:  # tags, words and their lengths (the default speaker may take minutes)
        check_script(parse(request.text))
    for path in (files.video, files.timeline, files.cues):
        if path is not None:
            check_output_path(path)
    if files.cues is not None and files.cues.suffix not in (".json", ".tsv"):
        raise InputError(f"{files.cues}: --cues takes a .json or .tsv file name")


def say_to_files(
    request: SayRequest,
    files: SayFiles,
    *,
    progress: Callable[[int, int], None] | None = None,
    notify: Callable[[str], None] | None = None,
) -> SayResult:
    """Speak ``request`` into ``files`` (each written atomically; nothing is left of a failed run).
    ``progress(done, total)`` follows the words spoken; ``notify`` receives lines about the default
    speaker's first build."""
    check_say(request, files)
    voice_ready = preload(request.voice) if request.audio is None else None  # loads while the speaker opens
    synth = say_synthesizer(_speaker(request, notify), request)
    if voice_ready is not None:
        voice_ready.result()
    return say_with(synth, request, files, progress=progress)


def say_synthesizer(speaker: Speaker, request: SayRequest) -> Synthesizer:
    """The :class:`Synthesizer` of ``speaker`` with ``request``'s options (weights, junctions, shape
    correction, head motion and its schedule, expression window), as ``say`` makes it."""
    shape = DEFAULT_BOUNDS if request.shape_corrected else None
    return Synthesizer(speaker, request.weights, junctions=request.junctions, shape=shape,
                       head_motion=request.head_motion, schedule=request.schedule,
                       expression_window=request.expression_window)  # fmt: skip


def say_with(
    synth: Synthesizer,
    request: SayRequest,
    files: SayFiles,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> SayResult:
    """Speak ``request`` into ``files`` with a :class:`Synthesizer` made before (a server keeps one per
    speaker: building it takes seconds); ``request.speaker`` and the synthesizer's options are not read
    again. Check the request first (:func:`check_say`)."""
    speaker = synth.speaker
    plans: Iterable[Plan]
    if request.audio is not None:
        plans = [synth.plan_audio(load_audio(request.audio, rate=None), request.transcript, request.fps)]
    else:
        assert request.text is not None
        plans = synth.stream_text(request.text, voice=request.voice, fps=request.fps, progress=progress)
    fps = float(request.fps or speaker.fps)
    return _render(synth, speaker, plans, fps, files, request)


def _speaker(request: SayRequest, notify: Callable[[str], None] | None) -> Speaker:
    if request.speaker is None:  # the built-in synthetic speaker, built once and cached
        return open_default_speaker(rebuild=request.rebuild_default, notify=notify)
    return open_speaker(request.speaker)


def _render(
    synth: Synthesizer,
    speaker: Speaker,
    plans: Iterable[Plan],
    fps: float,
    files: SayFiles,
    request: SayRequest,
) -> SayResult:
    """Every plan's frames and sound into the video, part after part; then the side files."""
    timeline = TimelineBuilder(speaker, fps) if files.timeline else None
    cues: list[Cue] = []
    duration = 0.0
    segments = 0
    debug = CompositeDebugWriter(files.debug_composite, speaker) if files.debug_composite else None
    with debug or contextlib.nullcontext(), VideoWriter(files.video, fps) as video:
        for plan in plans:
            video.add_audio(plan.audio)
            joins: list[JoinQuality] = []
            for frame in synth.frames(plan, start=video.frames, debug=debug.add if debug else None, joins=joins):
                video.add_frame(frame)
            if timeline is not None:
                timeline.add(plan, joins)
            cues += [
                replace(c, start=c.start + duration, end=c.end + duration) for c in mouth_cues(plan.timing)
            ]
            duration += plan.frame_count / fps
            segments += len(plan.selection.segments)
    if timeline is not None and files.timeline is not None:
        write_text_atomic(files.timeline, json.dumps(timeline.report(), indent=1) + "\n")
    if files.cues is not None:
        text = (
            cues_json(cues, duration, str(request.audio or ""))
            if files.cues.suffix == ".json"
            else cues_tsv(cues)
        )
        write_text_atomic(files.cues, text)
    return SayResult(files.video, video.frames, fps, duration, segments)
