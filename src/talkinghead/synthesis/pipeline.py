"""Text (or recorded speech) in, talking-head frames out (thesis sec. 2.2.2, Fig. 2.3).

text + tags ─► markup ─► TTS (its own phone durations) ─► phone track at the video rate
                                         └► expression per frame from the <prosody expression> spans
phone track ─► unit selection (Eq. 2.1–2.7, Viterbi) ─► rendering onto the background ─► frames

Driven by recorded speech instead, the timing comes from forced alignment of its transcript (or
phone recognition without one), so synthesis never knows which it got. :func:`frames` is a
generator: a caller (the CLI's video writer, the server's stream) takes frames as they are ready.
Tags without an effect yet (head motion, smile patterns) are accepted and logged.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL, Script, parse
from talkinghead.speech.audio import Audio
from talkinghead.speech.text import normalize_words
from talkinghead.speech.timing import Timing
from talkinghead.synthesis.costs import Weights
from talkinghead.synthesis.mouth import Selection, SelectionIndex, select_mouths

log = logging.getLogger(__name__)

MAX_FRAMES = 25 * 60 * 30
"""Longest animation one call renders (30 minutes at 25 fps); longer texts should be streamed."""


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything decided before the first frame is rendered."""

    audio: Audio
    timing: Timing
    fps: float
    phones: tuple[str, ...]  # one SAPI phone per output frame
    expression: tuple[str, ...]  # one label per output frame
    selection: Selection

    @property
    def frame_count(self) -> int:
        return len(self.phones)


class Synthesizer:
    """One speaker, ready to speak: its selection index and renderer are built once."""

    def __init__(self, speaker: Speaker, weights: Weights | None = None, *, morph: bool = True):
        from talkinghead.synthesis.render import Renderer

        self.speaker = speaker
        self.morph = morph
        self.index = SelectionIndex.from_speaker(speaker, weights)
        self.weights = weights or self.index.weights
        self.renderer = Renderer(speaker)

    # -- planning -------------------------------------------------------------------------------

    def plan_text(self, source: str, voice: str = "joe", fps: float | None = None) -> Plan:
        """Speak ``source`` (text with tags) with the TTS and select its mouths."""
        from talkinghead.speech.tts import speak_script

        script = parse(source)
        _log_inert_tags(script)
        speech = speak_script(script, voice)
        expression_words = word_expressions(script, speech.timing)
        return self._plan(speech.audio, speech.timing, fps, expression_words)

    def plan_audio(self, audio: Audio, transcript: str | None, fps: float | None = None) -> Plan:
        """Drive the head with recorded speech: align ``transcript`` (or recognise phones)."""
        from talkinghead.speech.align import align_audio, recognize_phones

        if transcript is not None:
            script = parse(transcript)
            timing = align_audio(audio, script.text, "audio")
            expression_words = word_expressions(script, timing)
        else:
            timing = recognize_phones(audio, "audio")
            expression_words = None
        return self._plan(audio, timing, fps, expression_words)

    def _plan(self, audio: Audio, timing: Timing, fps: float | None, word_expr: list[str] | None) -> Plan:
        rate = float(fps or self.speaker.fps)
        n = timing.frame_count(rate)
        if n > MAX_FRAMES:
            raise InputError(
                f"the speech is {timing.duration:.0f} s long, more than {MAX_FRAMES / 25 / 60:.0f} minutes; "
                "split the text and synthesize it in parts"
            )
        phones = timing.phones_at_frames(rate)
        expression = frame_expressions(timing, word_expr, n, rate)
        selection = select_mouths(self.index, phones, self.weights, expression)
        return Plan(audio, timing, rate, tuple(phones), tuple(expression), selection)

    # -- rendering ------------------------------------------------------------------------------

    def frames(self, plan: Plan) -> Iterator[np.ndarray]:
        """The output frames of ``plan``, one by one, as they are rendered.

        With ``morph`` the junctions with a large visual difference are morphed over a few frames
        (:mod:`talkinghead.synthesis.morph`, sec. 2.3.1); otherwise segments are cut directly."""
        if not self.morph:
            yield from self.renderer.render(plan.selection.rows)
            return
        from talkinghead.synthesis.morph import morphed_mouths

        for i, (rgb, alpha) in enumerate(morphed_mouths(self.speaker, plan.selection)):
            yield self.renderer.render_frame(i, rgb, alpha)


def _log_inert_tags(script: Script) -> None:
    motions = [s for s in script.spans if s.kind == "motion"]
    events = [e for e in script.events if e.kind in ("smilepattern", "head_motion_break")]
    if motions or events:
        log.info(
            "head motion and smile-pattern tags are accepted; they take effect once head-motion "
            "synthesis exists (%d motion spans, %d events)",
            len(motions),
            len(events),
        )


def word_expressions(script: Script, timing: Timing) -> list[str] | None:
    """The expression of every word of ``timing`` from the script's ``<prosody expression>`` spans.

    Each script word is normalised on its own ("21" → "twenty one") so the spoken words can be
    traced back to the written ones; when the counts disagree the expressions are dropped (logged).
    """
    labels: list[str] = []
    for i, w in enumerate(script.words):
        labels += [script.expression_at(i)] * len(normalize_words(w.text))
    if len(labels) != len(timing.words):
        if any(s.kind == "expression" for s in script.spans):
            log.warning(
                "cannot place the expression tags: %d written words became %d spoken ones; speaking neutral",
                len(labels),
                len(timing.words),
            )
        return None
    return labels


def frame_expressions(timing: Timing, word_expr: list[str] | None, n: int, fps: float) -> list[str]:
    """Expression per output frame: a frame takes the expression of the word it falls in, and a
    pause the expression of the word before it (a smile lasts through the breath)."""
    if not word_expr:
        return [NEUTRAL] * n
    out = []
    k = 0
    current = NEUTRAL
    for i in range(n):
        t = (i + 0.5) / fps
        while k < len(timing.words) and timing.words[k].start <= t:
            current = word_expr[k]
            k += 1
        out.append(current)
    return out
