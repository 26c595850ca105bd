"""What ``talkinghead serve`` does, as the application layer: the configured speakers, each opened and
made ready to speak once (one :class:`~talkinghead.synthesis.pipeline.Synthesizer` per speaker,
reused by every request: building it takes seconds), and what a request asks of them: a video of a
text, or its timeline (phones, visemes, Rhubarb mouth cues, the selection) without rendering.

A client names a speaker only by one of the names the operator configured (never a path). One
request at a time uses a speaker's synthesizer (a lock each); the server bounds how many wait.
"""

from __future__ import annotations

import re
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from talkinghead.app.say import SayFiles, SayRequest, SayResult, check_say, say_with
from talkinghead.app.serve_arguments import MAX_TEXT
from talkinghead.database.store import open_speaker
from talkinghead.errors import InputError
from talkinghead.export.cues import Cue, cues_data, mouth_cues
from talkinghead.export.timeline import TimelineBuilder
from talkinghead.markup import parse
from talkinghead.speech.phones import PHONE_VISEME
from talkinghead.speech.tts import check_script, preload
from talkinghead.studio.default import open_default_speaker
from talkinghead.synthesis.pipeline import Synthesizer

DEFAULT = "default"
"""The name of the built-in speaker, served unless the operator gives this name to a database."""
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
"""A configured speaker's name: letters, digits, ``_ . -``, at most 64, not starting with a dot."""
FORMATS = ("mp4", "webm")
"""Video formats a request may ask for (:data:`MEDIA_TYPES`)."""
MEDIA_TYPES = {"mp4": "video/mp4", "webm": "video/webm"}


class UnknownSpeaker(InputError):
    """A request named a speaker that is not configured (the message lists those that are)."""


def speaker_option(value: str) -> tuple[str, Path]:
    """``NAME=DIR`` (the ``--speaker`` option of ``serve``) → the name and the database folder."""
    name, sep, folder = value.partition("=")
    if not sep or not folder:
        raise InputError(f"--speaker {value!r}: give NAME=DIR, e.g. anna=speakers/anna")
    if not NAME.fullmatch(name):
        raise InputError(
            f"--speaker {value!r}: a name is 1–64 letters, digits, '_', '.' or '-', not starting with '.' or '-'"
        )
    return name, Path(folder)


@dataclass
class Voice:
    """One configured speaker, ready: its name, its synthesizer and the lock its requests take."""

    name: str
    synth: Synthesizer
    lock: threading.Lock = field(default_factory=threading.Lock)

    def describe(self) -> dict[str, Any]:
        """What a client may know of it (never its folder)."""
        s = self.synth.speaker
        track = self.synth.track
        return {
            "name": self.name,
            "fps": s.fps,
            "utterances": len(s.utterances),
            "frames": len(s),
            "expressions": sorted({str(e) for e in s.frames.expression}),
            "head_motions": sorted(track.tags) if track is not None else [],
        }


class Speakers:
    """The configured speakers, every one opened when made (a bad database is refused at start)."""

    def __init__(
        self,
        configured: Mapping[str, Path | None],
        *,
        default: bool = True,
        notify: Callable[[str], None] | None = None,
    ) -> None:
        """``configured``: name → database folder; the built-in speaker is added as :data:`DEFAULT`
        when ``default`` and no database has that name (``notify`` hears about its first build)."""
        folders: dict[str, Path | None] = dict(configured)
        if default and DEFAULT not in folders:
            folders = {DEFAULT: None, **folders}
        if not folders:
            raise InputError("no speaker to serve: give --speaker NAME=DIR or serve the default speaker")
        voice = preload()  # the TTS loads while the speakers open
        self.voices: dict[str, Voice] = {}
        for name, folder in folders.items():
            speaker = open_default_speaker(notify=notify) if folder is None else open_speaker(folder)
            self.voices[name] = Voice(name, Synthesizer(speaker))
        voice.result()

    @property
    def names(self) -> list[str]:
        return list(self.voices)

    def get(self, name: str) -> Voice:
        """The speaker called ``name``; any other string (a path, ``..``) is an :class:`UnknownSpeaker`."""
        voice = self.voices.get(name) if isinstance(name, str) else None
        if voice is None:
            shown = name if len(name) <= 64 else name[:64] + "…"
            raise UnknownSpeaker(f"unknown speaker {shown!r}; the speakers here are: {', '.join(self.names)}")
        return voice

    def describe(self) -> list[dict[str, Any]]:
        return [v.describe() for v in self.voices.values()]


class TextTooLong(InputError):
    """A text over the server's limit (the message gives both lengths)."""


def check_text(text: str, limit: int = MAX_TEXT) -> None:
    """Refuse an empty text, one over ``limit`` characters, bad tags (a
    :class:`~talkinghead.markup.MarkupError` with line:column) or words nobody could say."""
    if len(text) > limit:
        raise TextTooLong(f"the text has {len(text)} characters; at most {limit} are taken per request")
    if not text.strip():
        raise InputError("the text is empty; give something to say")
    check_script(parse(text))


def say_video(voice: Voice, text: str, folder: Path, fmt: str = "mp4") -> tuple[Path, SayResult]:
    """Speak ``text`` into a video of format ``fmt`` in ``folder`` (the caller's, to remove after)."""
    if fmt not in FORMATS:
        raise InputError(f"format {fmt!r}: give one of {', '.join(FORMATS)}")
    request = SayRequest(text=text)
    files = SayFiles(folder / f"talkinghead.{fmt}")
    check_say(request, files)
    with voice.lock:
        voice.synth.start_afresh()
        return files.video, say_with(voice.synth, request, files)


def say_timeline(voice: Voice, text: str) -> dict[str, Any]:
    """``text`` planned as ``say`` plans it, nothing rendered: its words, phones with their visemes, the
    Rhubarb mouth cues and the selection timeline (:class:`~talkinghead.export.timeline.TimelineBuilder`;
    the head-motion joins' quality is measured only when rendered, so it is null here)."""
    check_text(text, limit=len(text))
    synth = voice.synth
    fps = float(synth.speaker.fps)
    timeline = TimelineBuilder(synth.speaker, fps)
    words: list[dict[str, Any]] = []
    phones: list[dict[str, Any]] = []
    cues: list[Cue] = []
    duration = 0.0
    with voice.lock:
        synth.start_afresh()
        for plan in synth.stream_text(text):
            timeline.add(plan)
            t = plan.timing
            words += [_segment(w, duration) for w in t.words]
            phones += [{**_segment(p, duration), "viseme": PHONE_VISEME[p.label]} for p in t.phones]
            cues += [replace(c, start=c.start + duration, end=c.end + duration) for c in mouth_cues(t)]
            duration += plan.frame_count / fps
    return {"speaker": voice.name, "fps": fps, "duration": round(duration, 4), "words": words,
            "phones": phones, "mouth_cues": cues_data(cues, duration), "timeline": timeline.report()}  # fmt: skip


def _segment(s: Any, offset: float) -> dict[str, Any]:
    return {"label": s.label, "start": round(s.start + offset, 4), "end": round(s.end + offset, 4)}
