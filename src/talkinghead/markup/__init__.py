"""The tag language of ``talkinghead say``: plain text plus SSML-like tags.

After the thesis' Tables 3.2 and 4.1: ``<prosody expression="smile">…</prosody>`` makes the head
smile while it speaks the enclosed words, ``<prosody motion="nod">…</prosody>`` moves the head
over them, ``<smilepattern size="large"/>`` smiles without speaking, ``<head_motion_break/>``
holds the head still for a moment and ``<break time="500ms"/>`` pauses the speech.

:func:`parse` turns a source string into a :class:`Script`: the plain text a TTS engine reads,
its words with offsets into both the plain text and the source, its sentences, the spans the
``<prosody>`` tags cover and the point events of the other tags. Every mistake in the source is a
:class:`MarkupError` that names its line and column and says what to write instead; any other
exception escaping :func:`parse` is a bug.

Import rule: markup imports only :mod:`talkinghead.errors` and its own modules, so every stage can
read a script without pulling in speech, vision or synthesis. This module is the package's public
API; the parts are :mod:`~talkinghead.markup.script` (the values, constants and error),
:mod:`~talkinghead.markup.scanner` (tags and entities), :mod:`~talkinghead.markup.words` (words and
sentences) and :mod:`~talkinghead.markup.parser` (:func:`parse`).
"""

from __future__ import annotations

from talkinghead.markup.parser import parse, strip_tags
from talkinghead.markup.script import (
    DEFAULT_BREAK,
    DEFAULT_SMILE_SIZE,
    EVENT_KINDS,
    EXPRESSIONS,
    HEAD_MOTION_PAUSE,
    KNOWN_TAGS,
    MAX_BREAK,
    MAX_SOURCE_CHARS,
    MOTIONS,
    NEUTRAL,
    PAUSE_KINDS,
    SMILE_PATTERN_PAUSE,
    SMILE_SIZES,
    Event,
    MarkupError,
    Script,
    Sentence,
    Span,
    Word,
)

__all__ = [
    "DEFAULT_BREAK",
    "DEFAULT_SMILE_SIZE",
    "EVENT_KINDS",
    "EXPRESSIONS",
    "HEAD_MOTION_PAUSE",
    "KNOWN_TAGS",
    "MAX_BREAK",
    "MAX_SOURCE_CHARS",
    "MOTIONS",
    "NEUTRAL",
    "PAUSE_KINDS",
    "SMILE_PATTERN_PAUSE",
    "SMILE_SIZES",
    "Event",
    "MarkupError",
    "Script",
    "Sentence",
    "Span",
    "Word",
    "parse",
    "strip_tags",
]
