"""``tts`` and ``align``: text to speech with its timing, and the timing of recorded speech."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from talkinghead.app.numbers import FPS
from talkinghead.files import check_output_path, write_text_atomic
from talkinghead.markup import strip_tags
from talkinghead.speech.align import align_file
from talkinghead.speech.audio import check_audio_output, write_audio
from talkinghead.speech.timing import Timing
from talkinghead.speech.tts import Speech, speak

TIMING_FORMATS = ("json", "textgrid", "tsv")


def format_timing(timing: Timing, fmt: str, fps: float | None = None) -> str:
    """``timing`` as JSON (with the phone of every frame at ``fps``), Praat TextGrid or TSV."""
    if fmt == "json":
        return json.dumps(timing.to_dict(fps), indent=1) + "\n"
    if fmt == "textgrid":
        return timing.to_textgrid()
    return timing.to_tsv()


def tts_to_files(
    source: str, wav: Path, *, voice: str = "joe", timing: Path | None = None, fps: float | None = None
) -> Speech:
    """Speak ``source`` (text with tags) into ``wav`` and, when given, its timing as JSON into ``timing``.

    The audio file's kind follows its name (:data:`~talkinghead.speech.audio.AUDIO_CODECS`: .wav, .mp3,
    .flac, .m4a, .ogg, .opus); another extension is refused before anything is spoken."""
    if fps is not None:
        FPS.check(fps, "fps")
    check_output_path(check_audio_output(wav))
    if timing is not None:
        check_output_path(timing)
    speech = speak(source, voice=voice)
    write_audio(speech.audio, wav)
    if timing is not None:
        write_text_atomic(timing, format_timing(speech.timing, "json", fps))
    return speech


@dataclass(frozen=True)
class Alignment:
    timing: Timing
    text: str


def align_media(
    media: Path,
    transcript: str | None,
    *,
    fmt: str = "json",
    fps: float | None = None,
    output: Path | None = None,
) -> Alignment:
    """The words and phones of the speech in ``media`` (forced alignment of ``transcript``, its tags
    dropped; phone recognition without one), formatted as ``fmt`` and, when given, written to ``output``."""
    if fps is not None:
        FPS.check(fps, "fps")
    if output is not None:
        check_output_path(output)
    timing = align_file(media, None if transcript is None else strip_tags(transcript))
    text = format_timing(timing, fmt, fps)
    if output is not None:
        write_text_atomic(output, text)
    return Alignment(timing, text)
