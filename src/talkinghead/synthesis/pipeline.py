"""Text (or recorded speech) in, talking-head frames out (thesis sec. 2.2.2, Fig. 2.3).

text + tags ─► markup ─► TTS (its own phone durations) ─► phone track at the video rate
                                         └► expression per frame from the <prosody expression> spans
phone track ─► unit selection (Eq. 2.1–2.7, Viterbi) ─► rendering onto the background ─► frames

Driven by recorded speech instead, the timing comes from forced alignment of its transcript (or
phone recognition without one), and the lip heights its sound predicts (the database's audio lip
model, :mod:`talkinghead.speech.lipmodel`) join the target cost. :func:`frames` is a
generator: a caller (the CLI's video writer, the server's stream) takes frames as they are ready.
The head moves as the motion tags say (:mod:`talkinghead.synthesis.headtrack`, ch. 4) or replays one
recorded background; the mouths switch expression where the tags change it
(:mod:`talkinghead.synthesis.expressive`) and show recorded smiles at ``<smilepattern/>`` tags
(:mod:`talkinghead.synthesis.smiles`).
"""

from __future__ import annotations

import functools
import itertools
import logging
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.markup import NEUTRAL, Script, parse
from talkinghead.models.weights import Weights
from talkinghead.speech.align import align_audio, recognize_phones
from talkinghead.speech.audio import Audio
from talkinghead.speech.lipmodel import LipModel, lip_heights
from talkinghead.speech.phones import VISEME_PHONES
from talkinghead.speech.timing import SILENCE, Segment, Timing
from talkinghead.speech.tts import check_script, get_engine, speech_parts
from talkinghead.synthesis.backdrop import Backdrop, JoinQuality
from talkinghead.synthesis.expressive import ANY, expression_stages
from talkinghead.synthesis.headmotion import motion_spans
from talkinghead.synthesis.headtrack import HEAD_MOTIONS, HeadTrack
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.labels import (
    frame_expressions,
    frame_motions,
    script_motion_breaks,
    script_smile_patterns,
    script_word_expressions,
    script_word_motions,
    warn_unplaced,
    word_expressions,
    word_frames,
)
from talkinghead.synthesis.morph import morphed_mouths
from talkinghead.synthesis.mouth import Selection, select_mouths, stage_codes
from talkinghead.synthesis.render import Background, CompositeParts, Renderer
from talkinghead.synthesis.shape import (
    DEFAULT_BOUNDS,
    ShapeBounds,
    ShapePlan,
    reshaped_mouths,
    selection_shape_plan,
)
from talkinghead.synthesis.smiles import SmilePattern, choose_pattern, pinned_rows, smile_patterns
from talkinghead.synthesis.targets import heard_target
from talkinghead.synthesis.transition import SCHEDULES, check_flow

log = logging.getLogger(__name__)

EXPRESSION_WINDOW = 1
"""Words either side of a tagged change of expression within which the mouths may switch (sec. 3.3)."""

MAX_FRAMES = 25 * 60 * 30
"""Longest animation one call renders (30 minutes at 25 fps); longer texts should be streamed."""


@dataclass(frozen=True)
class HeadSpans:
    """What a plan asks of the head: its motion spans ``(tag, frames)``, the expression of the mouth
    each begins with (None: any), and the recording a span must show where it can (a smile pattern's
    own frames, so cheeks, eyes and head move as they did with that smile), planned into a backdrop by
    :meth:`Synthesizer.placed`."""

    spans: tuple[tuple[str | None, int], ...]
    expressions: tuple[str | None, ...]
    fixed: tuple[tuple[str, int] | None, ...] | None = None  # (utterance, recording frame) a span shows


@dataclass(frozen=True, eq=False)
class Plan:
    """Everything decided before the first frame is rendered."""

    audio: Audio
    timing: Timing
    fps: float
    phones: tuple[str, ...]  # one SAPI phone per output frame
    expression: tuple[str, ...]  # one label per output frame
    selection: Selection
    shape: ShapePlan | None = None  # the selected mouths' shape corrections (synthesis.shape); None: none
    backdrop: Backdrop | None = None  # the moving background (synthesis.backdrop); None: the repeated one
    motion: HeadSpans | None = None  # what the head track plans the backdrop from (Synthesizer.placed)

    @property
    def frame_count(self) -> int:
        return len(self.phones)


JUNCTIONS = ("morph", "blend", "cut")
"""How junctions between selected segments are shown: large ones morphed (default, sec. 2.3.1) or
cross-dissolved (for comparison, Fig. 2.13), or every junction cut directly."""

STREAM_WORDS = 60
"""Words per part when a text is synthesized in parts (:meth:`Synthesizer.stream_text`): about 20 s of
speech, so the first frames come quickly and memory does not grow with the length of the text."""
FIRST_WORDS = 12
"""Words of the first part at most (a longer first sentence is the part; each next part may have
twice as many as the one before, up to :data:`STREAM_WORDS`): a part's frames are rendered while the
next part is spoken, so a short first one starts the video early."""


class Synthesizer:
    """One speaker, ready to speak: its selection index and renderer are built once."""

    def __init__(
        self,
        speaker: Speaker,
        weights: Weights | None = None,
        *,
        junctions: str = "morph",
        shape: ShapeBounds | None = DEFAULT_BOUNDS,
        head_motion: str = "flexible",
        schedule: str = "hermite",
        expression_window: int = EXPRESSION_WINDOW,
        flow: str = "fine",
    ):
        """``junctions``: how large junctions are crossed (:data:`JUNCTIONS`); ``shape``: the bounds of
        the shape correction of the selected mouths (:mod:`talkinghead.synthesis.shape`), None for
        none; ``head_motion``: :data:`~talkinghead.synthesis.headtrack.HEAD_MOTIONS` (flexible falls back
        to repeated, with a warning, where the database has no speaking patterns), its joins' ``α``
        by ``schedule`` (:data:`~talkinghead.synthesis.transition.SCHEDULES`) with optical flow of the
        detail ``flow`` names (:data:`~talkinghead.synthesis.transition.FLOWS`); ``expression_window``:
        how many words either side of a tagged change of expression the mouths may switch in
        (:mod:`talkinghead.synthesis.expressive`; 0: exactly at the tag)."""
        if junctions not in JUNCTIONS:
            raise InputError(f"junctions must be one of {', '.join(JUNCTIONS)}, got {junctions!r}")
        if head_motion not in HEAD_MOTIONS:
            raise InputError(f"head motion must be one of {', '.join(HEAD_MOTIONS)}, got {head_motion!r}")
        if schedule not in SCHEDULES:
            raise InputError(f"transition schedule must be one of {', '.join(SCHEDULES)}, got {schedule!r}")
        check_flow(flow)
        if isinstance(expression_window, bool) or not isinstance(expression_window, int) or expression_window < 0:
            raise InputError(f"expression window {expression_window!r}: give a whole number of words >= 0")
        self.expression_window = expression_window
        self.speaker = speaker
        self.junctions = junctions
        self.shape = shape
        self.renderer = Renderer(speaker)
        self.index = SelectionIndex.from_speaker(
            speaker, weights, background=self.renderer.background_utterance
        )
        if not speaker.has_model("shading"):
            log.warning(
                "%s was built by an earlier version: its mouths are pasted without their own frames' skin "
                "regions and chosen without regard to lighting; rebuild it with `talkinghead build` for both",
                speaker.path,
            )
        self.weights = weights or self.index.weights
        self.track = self._track(head_motion, schedule, flow)
        self._warned: set[tuple[int, int]] = set()  # viseme fallbacks already reported

    def _track(self, head_motion: str, schedule: str, flow: str) -> HeadTrack | None:
        """The head's track for ``flexible`` head motion, None for the repeated background (also
        where the database has no speaking patterns; :attr:`_fell_back` then holds its tags)."""
        self._fell_back: frozenset[str] | None = None
        if head_motion != "flexible":
            return None
        track = HeadTrack(self.speaker, schedule, flow)
        if not track.usable:
            self._fell_back = track.tags
            log.warning("%s holds no speaking head-motion patterns (it has: %s); the head replays one "
                        "recorded background", self.speaker.path, ", ".join(sorted(track.tags)) or "none")  # fmt: skip
            return None
        return track

    def start_afresh(self) -> None:
        """Forget where the head was: the head track continues from the last frame planned (one video
        in parts, a live stream) and keeps the scene its first text chose, so a new, separate video
        (a server's next request) starts it anew, from a start pattern, answered the same whatever
        came before (the patterns and their scenes are kept: nothing is read again)."""
        if self.track is not None:
            self.track.reset()

    @functools.cached_property
    def smile_patterns(self) -> list[SmilePattern]:
        """The database's smiles recorded after speaking (:mod:`talkinghead.synthesis.smiles`)."""
        return smile_patterns(self.speaker)

    @functools.cached_property
    def lip_model(self) -> LipModel | None:
        """The database's audio lip model, read when recorded speech first needs it (text never does)."""
        return self.speaker.lip_model()

    @functools.cached_property
    def sound_lip_model(self) -> LipModel | None:
        """The sound-only lip model, for recorded speech without a transcript."""
        return self.speaker.lip_model(recognised=True)

    # -- planning -------------------------------------------------------------------------------

    def _check_script(self, script: Script) -> None:
        """Refuse, before any speech is made, tags this database cannot show (:func:`_check_tags`, and a
        smile-pattern size it has no smile of), and log those without effect."""
        _check_tags(script, self._fell_back, self.index)
        for size in sorted({e.size or "medium" for e in script.events if e.kind == "smilepattern"}):
            choose_pattern(self.smile_patterns, size)
        _log_inert_tags(script, self.track is not None)

    def stream_text(
        self,
        source: str,
        voice: str = "joe",
        fps: float | None = None,
        *,
        words: int = STREAM_WORDS,
        first_words: int = FIRST_WORDS,
        progress: Callable[[int, int], None] | None = None,
        place: bool = True,
    ) -> Iterator[Plan]:
        """Speak ``source`` in parts of whole sentences of about ``words`` words (the first of about
        ``first_words``, doubling from there), yielding each part's plan as soon as it is spoken and
        selected (for long texts: bounded memory, early frames).

        Every word is checked before the first part is spoken. While the caller renders a part, the
        next one is spoken in a worker thread (the voice's ONNX session leaves the interpreter
        free). Each part's audio is padded with silence to a whole number of frames, so parts played
        one after another keep audio and video in sync. ``progress(done, total)`` is called with
        the spoken words before each part. ``place=False``: the plans come without their head, for
        the caller to place each in turn (:meth:`placed`) once it knows where the head will be (a
        live stream plans the speech of its next utterance while the head rests on)."""

        script = parse(source)
        self._check_script(script)
        engine = get_engine(voice)
        spoken = check_script(script)
        labels: list[str] | None = script_word_expressions(script)
        motions: list[str | None] | None = script_word_motions(script)
        breaks = script_motion_breaks(script)
        smiles = script_smile_patterns(script)
        if len(labels) != len(spoken):
            warn_unplaced(len(labels), len(spoken), script)
            labels = motions = None
        if self.track is not None and motions is not None:
            self.track.expect(set(motions))
        rate = float(fps or self.speaker.fps)
        done = 0
        parts = speech_parts(script, engine, words, first_words)
        with ThreadPoolExecutor(max_workers=1, thread_name_prefix="talkinghead-tts") as pool:
            ahead = pool.submit(next, parts, None)
            while (speech := ahead.result()) is not None:
                ahead = pool.submit(next, parts, None)
                if progress is not None:
                    progress(done, len(spoken))
                n = len(speech.timing.words)
                part_labels = None if labels is None else labels[done : done + n]
                part_motion = None if motions is None else motions[done : done + n]
                part_breaks = [k - done for k in breaks if done <= k < done + n]
                part_smiles = [(k - done, size) for k, size in smiles if done < k <= done + n or k == done == 0]
                done += n
                audio, timing = _pad_to_frames(speech.audio, speech.timing, rate)
                yield self._plan(
                    audio, timing, rate, part_labels, (part_motion, part_breaks), smiles=part_smiles, place=place
                )
        if progress is not None:
            progress(done, len(spoken))

    def plan_audio(self, audio: Audio, transcript: str | None, fps: float | None = None) -> Plan:
        """Drive the head with recorded speech: align ``transcript`` (or recognise phones)."""

        motion: tuple[list[str | None] | None, list[int]] = (None, [])
        smiles: list[tuple[int, str]] = []
        if transcript is not None:
            script = parse(transcript)
            smiles = script_smile_patterns(script)
            self._check_script(script)
            timing = align_audio(audio, script.text, "audio")
            expression_words = word_expressions(script, timing.words)
            if expression_words is not None:
                motion = script_word_motions(script), script_motion_breaks(script)
                if self.track is not None:
                    self.track.expect(set(motion[0]))
        else:
            timing = recognize_phones(audio, "audio")
            expression_words = None
        return self._plan(
            audio, timing, fps, expression_words, motion, heard=True, recognised=transcript is None, smiles=smiles
        )

    def _plan(
        self,
        audio: Audio,
        timing: Timing,
        fps: float | None,
        word_expr: list[str] | None,
        motion: tuple[list[str | None] | None, list[int]] = (None, []),
        *,
        heard: bool = False,
        recognised: bool = False,
        smiles: Sequence[tuple[int, str]] = (),
        place: bool = True,
    ) -> Plan:
        """``heard``: the audio is recorded speech, so the lip heights its sound predicts (the audio
        lip model, when the database has one; the sound-only one when its phones were
        ``recognised``) join the target cost; synthetic speech is another voice than the one the
        model learnt, and its phones are exact. ``motion``: the head-motion tag of every word (None:
        untagged) and the words a ``<head_motion_break/>`` stands before; ``smiles``: the word each
        ``<smilepattern/>`` stands before, and its size (:mod:`talkinghead.synthesis.smiles`);
        ``place``: plan the head too (else the caller does, :meth:`placed`)."""
        rate = float(fps or self.speaker.fps)
        n = timing.frame_count(rate)
        if n > MAX_FRAMES:
            raise InputError(
                f"the speech is {timing.duration:.0f} s long, more than {MAX_FRAMES / 25 / 60:.0f} minutes; "
                "split the text and synthesize it in parts"
            )
        phones = timing.phones_at_frames(rate)
        expression = frame_expressions(timing, word_expr, n, rate)
        pinned, shown = pinned_rows(timing, smiles, self.smile_patterns, rate, n)
        for t, e in shown.items():
            expression[t] = e
        stages = expression_stages(expression, n, word_frames(timing, rate, n), self.expression_window)
        target = predicted = None
        model = self.sound_lip_model if recognised else self.lip_model
        if heard and model is not None and self.weights.audio_weight(recognised) > 0:
            predicted = model.predict(audio, timing, rate, n)
            heights = lip_heights(self.speaker.frames)
            target = heard_target(heights, predicted, self.speaker.view_mouth_width, self.weights, recognised)
        selection = select_mouths(self.index, phones, self.weights, stages, target, pinned)
        warn_fallbacks(selection, self._warned)
        shape = None
        if self.shape is not None:
            shape = selection_shape_plan(
                self.speaker, selection, phones, predicted, self.shape, morphed=self.junctions != "cut"
            )
        head = None
        if self.track is not None:
            pause = "idle" if "idle" in self.track.tags else None
            motions, cuts = frame_motions(timing, motion[0], motion[1], n, rate, pause)
            held = pinned >= 0  # a smile pattern's frames: its own head where a pattern holds it
            ends = np.flatnonzero(np.diff(held.astype(np.int8))) + 1
            spans = motion_spans(motions, [*cuts, *selection.switches.tolist(), *ends.tolist()])
            firsts = np.cumsum([0] + [f for _, f in spans[:-1]]).astype(np.int64)
            mouths = selection.expressions
            f = self.speaker.frames
            fixed = tuple((str(f.utterance[pinned[a]]), int(f.frame[pinned[a]])) if held[a] else None for a in firsts)
            head = HeadSpans(tuple(spans), tuple(None if mouths[a] == ANY else mouths[a] for a in firsts), fixed)
        plan = Plan(audio, timing, rate, tuple(phones), tuple(expression), selection, shape, motion=head)
        return self.placed(plan) if place else plan

    def placed(self, plan: Plan) -> Plan:
        """``plan`` with its head planned (its backdrop), continuing from where the head track was
        left; plans are placed in the order they are shown. A plan placed already, or of a head that
        replays its background, is returned as it is."""
        if self.track is None or plan.motion is None or plan.backdrop is not None:
            return plan
        return replace(plan, backdrop=self.track.plan(plan.motion.spans, plan.motion.expressions, plan.motion.fixed))

    # -- rendering ------------------------------------------------------------------------------

    def frames(
        self,
        plan: Plan,
        start: int = 0,
        debug: Callable[[int, int, CompositeParts], None] | None = None,
        joins: list[JoinQuality] | None = None,
    ) -> Iterator[np.ndarray]:
        """The output frames of ``plan``, one by one, as they are rendered; the first is output
        frame ``start`` (the background continues from the parts rendered before).

        Large junctions are morphed over a few frames (:mod:`talkinghead.synthesis.morph`,
        sec. 2.3.1) or cross-dissolved, as :attr:`junctions` says; ``cut`` cuts every junction.
        ``debug(frame, row, parts)`` is called with what went into every frame
        (:class:`~talkinghead.synthesis.render.CompositeParts`; ``row`` the selected database row).
        On a moving background (:attr:`Plan.backdrop`) each head-motion join's quality is appended to
        ``joins`` (its frame counted from the plan's first)."""
        reshaped = plan.shape is not None and bool(plan.shape.corrected.any())
        if plan.backdrop is None and self.junctions == "cut" and debug is None and not reshaped:
            yield from self.renderer.render(plan.selection.rows, start=start)
            return

        cut = self.junctions == "cut"  # with debug: every junction cut, the mouths read one by one
        mouths = morphed_mouths(
            self.speaker,
            plan.selection,
            float("inf") if cut else None,
            transition="morph" if cut else self.junctions,
        )
        shown = reshaped_mouths(mouths, plan.shape)
        if plan.backdrop is None:
            for i, (rgb, alpha) in enumerate(shown):
                self._debug(debug, start + i, plan, i, rgb, alpha, None)
                yield self.renderer.render_frame(start + i, rgb, alpha)
            return
        assert self.track is not None
        pieces = self._prepared_pieces(plan.backdrop)  # the first piece is decoded from here on
        first = next(shown, None)  # read while it is: the first frame waits for neither in turn
        shown = itertools.chain(() if first is None else [first], shown)
        i = 0
        for piece, quality in pieces:
            if quality is not None and joins is not None:
                joins.append(quality)
            for j, (rgb, alpha) in zip(range(len(piece)), shown, strict=False):
                self._debug(debug, start + i, plan, i, rgb, alpha, (piece, j))
                yield self.renderer.render_frame(j, rgb, alpha, background=piece)
                i += 1
            self.renderer.forget(piece)

    def _prepared_pieces(self, backdrop: Backdrop, pasted: bool = True) -> Iterator[Piece]:
        """The track's pieces of ``backdrop``, each decoded (or morphed) and, where mouths are
        ``pasted`` on it, its frames' pasting data computed, in a worker thread while the piece before
        it is rendered (OpenCV, NumPy and the decoder leave the interpreter free). The first piece
        is decoded from the call on and given out as soon as it is, its pasting data computed frame
        by frame as it is rendered, so the first frame waits for its own data only. Left part-way (a
        live stream's next utterance), it does not wait for the piece being prepared: that one is
        finished aside and dropped."""
        assert self.track is not None
        pieces = self.track.pieces(backdrop, self._face)

        def ready(prepared: bool) -> Piece | None:
            item = next(pieces, None)
            if item is not None and pasted and prepared:
                self.renderer.prepare(item[0])
            return item

        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="talkinghead-backdrop")
        return _pieces_of(pool, pool.submit(ready, False), ready)

    def _debug(
        self,
        debug: Callable[[int, int, CompositeParts], None] | None,
        frame: int,
        plan: Plan,
        i: int,
        rgb: np.ndarray,
        alpha: np.ndarray,
        on: tuple[Background, int] | None,
    ) -> None:
        """Hand ``debug`` the parts of output ``frame`` (plan frame ``i``), pasted as rendered: on
        background frame ``on`` (piece, index) of a moving background, else on the repeated one."""
        if debug is None:
            return
        parts = (
            self.renderer.composite_parts(frame, rgb, alpha)
            if on is None
            else self.renderer.composite_parts(on[1], rgb, alpha, background=on[0])
        )
        if parts is not None:
            debug(frame, int(plan.selection.rows[i]), parts)

    def _face(self, background: Background) -> tuple[slice, slice] | None:
        """The face in ``background`` (the one frame a join morphs into): the box pasting may change
        there (the lower face), raised by its own height to take in the eyes. The frame is read on
        its own, so its pasting data is not kept."""
        box = self.renderer.region(0, background)
        self.renderer.forget(background)
        if box is None:
            return None
        rows, cols = box
        return slice(max(0, rows.start - (rows.stop - rows.start)), rows.stop), cols

    def resting_frames(self, frames: int) -> Iterator[np.ndarray]:
        """``frames`` frames of the speaker not speaking, joined seamlessly to what was shown before
        and to the next plan: listening or idle patterns as recorded (their resting mouth, their
        blinks); where the database has only speaking patterns, those with the mouths unit selection
        picks for silence pasted on (a recorded speaking mouth would talk). Needs flexible head motion
        (:class:`InputError` on a repeated background)."""
        return self.resting(frames)[1]

    def resting(self, frames: int) -> tuple[Backdrop, Iterator[np.ndarray]]:
        """:meth:`resting_frames` with their backdrop, planned at once (the frames are rendered as they
        are taken): a live stream that leaves them part-way continues from the frame it showed last
        (:meth:`stop_at`)."""
        if self.track is None:
            raise InputError(f"{self.speaker.path}: resting frames need head-motion patterns, and this "
                             "synthesizer replays one background; build the database from recordings "
                             "with head motion")  # fmt: skip
        if frames < 1:
            raise InputError(f"resting frames: {frames} asked for; give at least one")
        backdrop = self.track.resting(frames)
        return backdrop, self._resting_shown(backdrop)

    def _resting_shown(self, backdrop: Backdrop) -> Iterator[np.ndarray]:
        if "speaking" in backdrop.tags:
            yield from self.frames(self._silent_plan(backdrop))
            return
        for piece, _ in self._prepared_pieces(backdrop, pasted=False):  # shown as recorded
            yield from piece.frames

    def stop_at(self, backdrop: Backdrop, frame: int, carry: int = 0) -> None:
        """The head continues from output ``frame`` of ``backdrop`` (the last one shown of a plan, or of
        resting frames, left there: an interrupt) instead of from its end, so what comes next joins
        what was seen; the renderer drops the data of the pieces left unfinished. ``carry``: the
        next plan's first frames carry on the motion shown there
        (:meth:`~talkinghead.synthesis.headtrack.HeadTrack.continue_from`)."""
        if self.track is not None:
            self.track.continue_from(backdrop, frame, carry)
        self.renderer.forget_pieces()

    def _silent_plan(self, backdrop: Backdrop) -> Plan:
        """A plan of silence over ``backdrop``: resting mouths selected for ``sil`` frames."""
        n = backdrop.frame_count
        rate = float(self.speaker.fps)
        phones = [SILENCE] * n
        expression = [NEUTRAL] * n
        selection = select_mouths(self.index, phones, self.weights, expression, None)
        audio = Audio(np.zeros(round(n / rate * 16000), np.float32), 16000)
        timing = Timing(n / rate, (), (Segment(SILENCE, 0.0, n / rate),))
        return Plan(audio, timing, rate, tuple(phones), tuple(expression), selection, None, backdrop)


Piece = tuple[Background, JoinQuality | None]
"""A piece of a moving background, and the quality of the join it is (None: recorded frames)."""


def _pieces_of(
    pool: ThreadPoolExecutor, pending: Future[Piece | None], ready: Callable[[bool], Piece | None]
) -> Iterator[Piece]:
    """The piece ``pending`` gives, then those ``ready(True)`` gives, each asked for in ``pool`` while
    the one before is rendered (see :meth:`Synthesizer._prepared_pieces`)."""
    try:
        while (item := pending.result()) is not None:
            pending = pool.submit(ready, True)
            yield item
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


def warn_fallbacks(selection: Selection, warned: set[tuple[int, int]]) -> None:
    """Log each viseme the database has no frames of, and what stands in for it, once: ``warned``
    holds the ``(wanted, used)`` pairs already reported (and gets the new ones)."""
    for wanted, used in selection.fallbacks:
        if (wanted, used) not in warned:
            warned.add((wanted, used))
            log.warning(
                "the speaker database has no frames of viseme %d (%s); showing the one that looks most "
                "alike, %d (%s)",
                wanted,
                " ".join(VISEME_PHONES[wanted]),
                used,
                " ".join(VISEME_PHONES[used]),
            )


def _pad_to_frames(audio: Audio, timing: Timing, fps: float) -> tuple[Audio, Timing]:
    """``audio`` and ``timing`` lengthened with silence to exactly ``timing.frame_count(fps)`` frames."""
    n = timing.frame_count(fps)
    samples = round(n / fps * audio.rate)
    if samples <= len(audio.samples):
        return audio, timing
    padded = np.zeros(samples, np.float32)
    padded[: len(audio.samples)] = audio.samples
    return Audio(padded, audio.rate), timing.extended(samples / audio.rate)


def _check_tags(script: Script, fell_back: frozenset[str] | None, index: SelectionIndex) -> None:
    """Refuse, before any speech is made, expression tags the database has no frames of (naming those
    it has) and motion tags where flexible head motion was asked for and the database cannot move as
    they say (it has no speaking patterns), naming the patterns it has."""
    stage_codes(index, sorted({s.value for s in script.spans if s.kind == "expression"}))
    motions = sorted({s.value for s in script.spans if s.kind == "motion"})
    if fell_back is not None and motions:
        raise InputError(f"head motion {', '.join(motions)}: the speaker database cannot move its head as tagged "
                         f"(it holds no speaking patterns; it has: {', '.join(sorted(fell_back)) or 'none'}); "
                         "remove the motion tags or say it with --head-motion repeated")  # fmt: skip


def _log_inert_tags(script: Script, moving: bool) -> None:
    motions = [s for s in script.spans if s.kind == "motion"]
    breaks = [e for e in script.events if e.kind == "head_motion_break"]
    if (motions or breaks) and not moving:
        log.info("head motion tags are accepted; this background is repeated, so they have no effect "
                 "(%d motion spans, %d breaks)", len(motions), len(breaks))  # fmt: skip
