"""A live session (``talkinghead serve``'s ``/v1/sessions``), free of the web stack: one speaker's
head as an endless sequence of :class:`Chunk` s, one per video frame, each with the audio of that
frame's time (48 kHz mono), so whoever shows them keeps sound and picture on one clock.

A worker thread renders ahead of the clock into a small bounded buffer (:data:`BUFFER` frames):
resting frames (the speaker listening or idle, silence) in pieces of :data:`REST` frames, and the
queued utterances (:meth:`LiveSession.say`) one after another, each starting from the frame shown
before it (:meth:`~talkinghead.synthesis.pipeline.Synthesizer.stop_at`). An utterance's speech is
planned (spoken, its mouths selected) in a thread of its own while the head rests on, so the stream
never waits for the voice; once it is planned, the buffered rest is cut to the frames that cover the
planning of its head and its first frame (as long as that took lately, :data:`LEADS`), so it is shown
as soon as it is rendered, and its head carries on the resting motion for :data:`CARRY` frames before
its own patterns (its first frame needs no optical flow). :meth:`LiveSession.interrupt` keeps
:data:`KEEP` buffered frames (their sound faded out), drops the rest and the queue, and the head rests
from the last kept frame, carrying on likewise.

Events (``started``, ``word``, ``finished``, ``error``) go to ``notify`` when the frame they belong to
is taken (:meth:`LiveSession.take`, the media clock), so they reach a client with the picture, with
the time on the session's clock (``time``: seconds from its first frame; ``pts``: the video frame's
presentation time on a 90 kHz clock). ``started`` also says where on that clock the utterance's
sound begins (``sound``: its first sample louder than :data:`AUDIBLE`; the speech opens with some
quiet milliseconds), so a client can check that the sound it plays lines up with the pictures.
"""

from __future__ import annotations

import collections
import itertools
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from talkinghead.app.serve_arguments import MAX_TEXT
from talkinghead.app.service import Voice, check_text
from talkinghead.errors import InputError
from talkinghead.speech.audio import resample
from talkinghead.synthesis.backdrop import Backdrop
from talkinghead.synthesis.pipeline import Plan, Synthesizer

log = logging.getLogger(__name__)

AUDIO_RATE = 48_000
"""The sound of a session: 48 kHz mono (what WebRTC's Opus carries)."""
VIDEO_CLOCK = 90_000
"""Video presentation times are on a 90 kHz clock (RTP's for video)."""
BUFFER = 25
"""Frames rendered ahead of the clock at most: a second at 25 fps, what a slow piece may take before
the stream waits for it. The slowest is the first resting piece after speech (the frame its join
morphs into, decoded from its keyframe, and two flows: a tenth of a second alone, up to a third
while another session renders too); the worker renders faster than the clock, so it is mostly a full
buffer that meets it. Speech planned for a resting head does not wait behind them all
(:meth:`LiveSession._cut_rest`)."""
FIRST_LEAD = 0.2
"""Seconds an utterance is expected to take from its speech planned to its first frame rendered (its
head planned, its first frames decoded and composited) before any has been measured (:data:`LEADS`)."""
REST = 50
"""Resting frames planned at once (two seconds at 25 fps): each plan joins into new patterns, and a
join is a morph (costly, and a soft frame) where the recorded motion would have gone on."""
LEADS = 8
"""Utterances whose lead (from their speech planned to their first frame buffered) a session
remembers: the longest of them, and a frame more, is how many resting frames a new utterance keeps
before it."""
CARRY = 12
"""Frames of the resting motion an utterance's head carries on before its own patterns: its first
frames need no join (whose flows are the slowest part of a first frame), and the join into its
patterns is made while they are shown (it does not begin inside them)."""
KEEP = 3
"""Buffered frames still shown after an interrupt (silent) while the first resting ones are rendered."""
QUEUED = 16
"""Utterances waiting at most (a ``say`` beyond them is an :class:`InputError`)."""
FADE = 96
"""Samples over which an interrupted utterance's sound fades out (2 ms)."""
AUDIBLE = 1 / 32
"""The level (of full scale, −30 dB) at which an utterance's sound has begun. A quieter start (the
breath before a word) a lossy codec such as Opus does not keep in time, so a receiver could not
find it where it was sent."""
LIVE_FLOW = "fast"
"""The detail of a live head's joins (:data:`~talkinghead.synthesis.transition.FLOWS`): half-resolution
flows and a plain cross-dissolve. The joins are most of a session's work: full-resolution flows and
the detail-keeping blend left two sessions on two cores short of time (frames late, the stream held
up at the joins into and out of speech) for 1–2 dB of PSNR and a little sharpness there."""

Event = dict[str, Any]


@dataclass
class Chunk:
    """Frame ``index`` of the session: its RGB picture, its sound (float32 at :data:`AUDIO_RATE`), the
    events to send when it is shown, whether it is speech, and where the head is (for cutting)."""

    index: int
    frame: np.ndarray
    audio: np.ndarray
    events: list[Event] = field(default_factory=list)
    speaking: bool = False
    at: tuple[Backdrop | None, int] = (None, 0)


@dataclass
class Utterance:
    """A queued text; ``ready``: when its speech was planned and the rest cut for it (its lead, to its
    first frame rendered, is measured from then)."""

    id: int
    text: str
    ready: float | None = None


@dataclass(eq=False)
class Prepared:
    """An utterance's speech being planned while the head rests (:meth:`LiveSession._prepare`): its
    plans (heads not placed), the first of them, or what refused it; ``done`` once it is known."""

    utterance: Utterance
    plans: Iterator[Plan] | None = None
    first: Plan | None = None
    error: BaseException | None = None
    done: bool = False


def sample_at(index: int, fps: float) -> int:
    """The first audio sample of frame ``index`` on the session clock."""
    return round(index * AUDIO_RATE / fps)


class LiveSession:
    """One live talking head: ``synth`` (its own: the head track is the session's), events to ``notify``
    (called from the worker or the clock's thread; it must not block)."""

    def __init__(
        self,
        synth: Synthesizer,
        notify: Callable[[Event], None] = lambda e: None,
        *,
        buffer: int = BUFFER,
        rest: int = REST,
        max_text: int = MAX_TEXT,
    ) -> None:
        if synth.track is None:
            raise InputError("this speaker cannot rest between utterances (it has no head-motion patterns and "
                             "replays one background); a live session needs a speaker built from recordings "
                             "with head motion")  # fmt: skip
        self.synth = synth
        self.fps = float(synth.speaker.fps)
        self.notify = notify
        self.max_text = max_text
        self.rest = rest
        self._buffer: collections.deque[Chunk] = collections.deque()
        self._size = buffer
        self._cond = threading.Condition()
        self._queue: collections.deque[Utterance] = collections.deque()
        self._ids = itertools.count(1)
        self._gen = 0  # raised by an interrupt: what the worker renders for an earlier one is dropped
        self._made = 0  # frames rendered (the index of the next)
        self._taken = 0  # frames taken by the clock
        self._resume: tuple[Backdrop | None, int] | None = (
            None  # where the head rests from after an interrupt
        )
        self._current: int | None = None  # the utterance being rendered
        self._showing: int | None = None  # the utterance of the frame taken last
        self._shown_at: tuple[Backdrop | None, int] | None = (
            None  # where the head was in the frame taken last
        )
        self._leads: collections.deque[float] = collections.deque(maxlen=LEADS)
        self.closed = False
        self.failed: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="talkinghead-live", daemon=True)

    def start(self) -> LiveSession:
        self._thread.start()
        return self

    # -- the client's side ----------------------------------------------------------------------

    def say(self, text: str) -> int:
        """Queue ``text`` (tags allowed); its utterance id. A bad text is an :class:`InputError`."""
        check_text(text, self.max_text)
        with self._cond:
            if len(self._queue) >= QUEUED:
                raise InputError(f"{QUEUED} utterances are waiting already; interrupt or wait")
            u = Utterance(next(self._ids), text)
            self._queue.append(u)
            self._cond.notify_all()
        return u.id

    def _cut_rest(self) -> bool:
        """Drop the buffered resting frames a planned utterance would wait behind beyond those that
        cover the planning of its head and its first frame (the longest lead of the last
        :data:`LEADS`, and a frame), so it is shown as soon as it is rendered; the head rests from the
        last frame kept, and speech not yet shown is kept. Called with the lock held."""
        need = math.ceil(max(self._leads, default=FIRST_LEAD) * self.fps) + 1
        speech = max((i + 1 for i, c in enumerate(self._buffer) if c.speaking), default=0)
        keep = max(need, speech)
        while keep < len(self._buffer) and _morphed(self._buffer[keep - 1]):
            keep += 1  # a join's morph is shown to its end: the utterance's head carries on from a recorded frame
        if keep >= len(self._buffer):
            return False
        kept = list(itertools.islice(self._buffer, keep))
        self._buffer.clear()
        self._buffer.extend(kept)
        self._gen += 1
        self._made = self._taken + len(kept)
        self._resume = kept[-1].at
        return True

    def interrupt(self) -> list[int]:
        """Stop the utterance being shown and drop the queued ones (their ids, each ``finished`` with
        ``interrupted``); the head rests from the last frame kept."""
        with self._cond:
            stopped = list(dict.fromkeys(i for i in (self._showing, self._current) if i is not None))
            stopped += [u.id for u in self._queue]
            self._queue.clear()
            if self._showing is None and self._current is None:
                self._notify_stopped(stopped)
                return stopped
            self._gen += 1
            kept = list(itertools.islice(self._buffer, KEEP))
            self._buffer.clear()
            self._buffer.extend(kept)
            for i, c in enumerate(kept):
                c.events = [e for e in c.events if e["event"] not in ("started", "word", "finished")]
                c.audio = _faded(c.audio) if i == 0 else np.zeros_like(c.audio)
            self._made = self._taken + len(kept)
            self._resume = kept[-1].at if kept else self._shown_at
            self._current = self._showing = None
            self._cond.notify_all()
        self._notify_stopped(stopped)
        return stopped

    def _notify_stopped(self, stopped: list[int]) -> None:
        for u in stopped:
            self.notify(
                stamped({"event": "finished", "utterance": u, "interrupted": True}, self._taken, self.fps)
            )

    def take(self, timeout: float | None = None) -> Chunk | None:
        """The next frame of the session (blocking until rendered; None after ``timeout`` seconds or
        when the session has ended); its events go to ``notify``."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._buffer or self.closed, timeout):
                return None
            if not self._buffer:
                return None
            chunk = self._buffer.popleft()
            self._taken = chunk.index + 1
            self._shown_at = chunk.at
            for e in chunk.events:
                if e["event"] == "started":
                    self._showing = e["utterance"]
                elif e["event"] == "finished" and e["utterance"] == self._showing:
                    self._showing = None
            self._cond.notify_all()
        for e in chunk.events:
            self.notify(stamped(e, chunk.index, self.fps))
        return chunk

    def status(self) -> dict[str, Any]:
        with self._cond:
            return {"frames": self._taken, "buffered": len(self._buffer), "queued": len(self._queue),
                    "speaking": self._current is not None}  # fmt: skip

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(10)

    def warm_up(self) -> None:
        """Rest a frame, then plan and render the first two frames of one short word from there with
        their sound, and forget them: what the first utterance would load on first use (the voice, the
        flows of a join, the resampler of its sound, the synthesizer's own buffers: half a second to a
        second, a stall of the stream) is loaded before the session streams."""
        synth = self.synth
        backdrop, rest = synth.resting(2)
        next(rest, None)
        rest.close()
        synth.stop_at(backdrop, 0, CARRY)
        for plan in synth.stream_text("Hello."):
            chunks = self._chunks(plan, Utterance(0, "Hello."), 0.0, True)
            next(chunks, None)
            next(chunks, None)
            chunks.close()
        synth.start_afresh()
        synth.renderer.forget_pieces()

    # -- the worker -----------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            prep: Prepared | None = None
            while not self.closed:
                prep = self._rest(prep)
                if prep is None or not prep.done:
                    continue
                with self._cond:
                    ours = bool(self._queue) and self._queue[0] is prep.utterance
                    if ours:
                        self._queue.popleft()
                        self._current = prep.utterance.id
                if ours:
                    self._speak(prep)
                elif prep.plans is not None:  # interrupted while it was planned
                    _close_aside(prep.plans)
                with self._cond:
                    self._current = None
                prep = None
        except BaseException as exc:  # a bug: the session ends, the client hears of it
            log.exception("live session failed")
            self.failed = exc
            self.notify({"event": "error", "detail": "the session failed; open a new one", "fatal": True})
            with self._cond:
                self.closed = True
                self._cond.notify_all()

    def _room(self, gen: int, ready: Callable[[], bool]) -> bool:
        """Wait until the buffer has room for a frame or ``ready()``; False when the session moved on
        (an interrupt, the end) meanwhile."""
        with self._cond:
            return self._waited(gen, ready)

    def _waited(self, gen: int, ready: Callable[[], bool]) -> bool:
        """:meth:`_room`, with the lock held."""
        self._cond.wait_for(lambda: len(self._buffer) < self._size or self.closed or self._gen != gen or ready())
        return not (self.closed or self._gen != gen)

    def _put(self, chunk: Chunk, gen: int) -> bool:
        """Add ``chunk`` when there is room; False (dropped) when the session moved on meanwhile."""
        with self._cond:
            if not self._waited(gen, lambda: False):
                return False
            chunk.index = self._made
            self._made += 1
            self._buffer.append(chunk)
            self._cond.notify_all()
            return True

    def _resumed(self, carry: int = 0) -> None:
        """After an interrupt or a cut rest: the head continues from the last frame kept (``carry``:
        its motion carried on into the next plan's first frames)."""
        with self._cond:
            at, self._resume = self._resume, None
        if at is not None and at[0] is not None:
            self.synth.stop_at(at[0], at[1], carry)

    def _rest(self, prep: Prepared | None) -> Prepared | None:
        """Resting frames (one piece of :data:`REST`) while the first queued utterance is planned
        (:meth:`_prepare`, begun here when it is queued): the piece ends when it is planned, cut at the
        last frame rendered or, where more are buffered than its start needs, at the last one kept
        (:meth:`_cut_rest`). The planning, done or still going (None: nothing was queued)."""
        self._resumed(CARRY)
        with self._cond:
            gen = self._gen
        backdrop, frames = self.synth.resting(self.rest)
        silence = np.zeros(sample_at(1, self.fps), np.float32)

        def ready() -> bool:
            return prep.done if prep is not None else bool(self._queue)

        k = -1
        while self._room(gen, ready):
            if prep is None:
                prep = self._prepare()
                if prep is not None:
                    continue  # on waiting for room, or for its planning
            if prep is not None and prep.done:
                break
            frame = next(frames, None)
            if frame is None:
                return prep
            if not self._put(Chunk(0, frame, silence, at=(backdrop, k + 1)), gen):
                break
            k += 1
        frames.close()
        planned = prep is not None and prep.done and prep.first is not None
        with self._cond:
            cut = planned and gen == self._gen and self._cut_rest()
            if planned:
                prep.utterance.ready = time.monotonic()
        if not cut:
            self.synth.stop_at(backdrop, k, CARRY if planned else 0)
        return prep

    def _prepare(self) -> Prepared | None:
        """Begin planning the first queued utterance's speech (its first part spoken, its mouths
        selected; its head is placed once it is known where the rest ends) in a thread of its own,
        so the head rests on meanwhile whatever the voice takes; None when nothing is queued. The
        worker is woken when it is done."""
        with self._cond:
            if not self._queue:
                return None
            prep = Prepared(self._queue[0])

        def plan() -> None:
            try:
                prep.plans = self.synth.stream_text(prep.utterance.text, place=False)
                prep.first = next(prep.plans, None)
            except BaseException as exc:  # the worker reports it (an InputError) or fails with it
                prep.error = exc
            with self._cond:
                prep.done = True
                self._cond.notify_all()

        threading.Thread(target=plan, name="talkinghead-live-plan", daemon=True).start()
        return prep

    def _speak(self, prep: Prepared) -> None:
        """The utterance's frames, part by part, each with its sound; ``started`` on its first frame,
        ``word`` on each word's first, ``finished`` on its last (a frame is held back until the next
        is made, so the last is known)."""
        u = prep.utterance
        if isinstance(prep.error, InputError):
            self.notify({"event": "error", "utterance": u.id, "detail": str(prep.error)})
            return
        if prep.error is not None:
            raise prep.error
        assert prep.plans is not None
        with self._cond:
            gen = self._gen
        self._resumed(CARRY)
        held: Chunk | None = None
        offset = 0.0  # seconds of the utterance before the part
        first = True
        plans = itertools.chain([] if prep.first is None else [prep.first], prep.plans)
        try:
            for plan in plans:
                chunks = self._chunks(self.synth.placed(plan), u, offset, first)
                try:
                    for chunk in chunks:
                        first = False
                        if held is not None and not self._put(held, gen):
                            return
                        if held is not None and u.ready is not None:
                            self._leads.append(time.monotonic() - u.ready)
                            u.ready = None
                        held = chunk
                finally:
                    chunks.close()  # its pieces' preparation ends here, before the head rests
                offset += plan.frame_count / self.fps
        except InputError as exc:
            self.notify({"event": "error", "utterance": u.id, "detail": str(exc)})
        finally:
            _close_aside(prep.plans)
        if held is not None:
            held.events.append({"event": "finished", "utterance": u.id, "interrupted": False,
                                "duration": round(offset, 3)})  # fmt: skip
            self._put(held, gen)

    def _chunks(self, plan: Plan, u: Utterance, offset: float, first: bool) -> Iterator[Chunk]:
        n = plan.frame_count
        sound = resample(plan.audio, AUDIO_RATE).samples
        sound = np.pad(sound, (0, max(0, sample_at(n, self.fps) - len(sound))))
        starts: dict[int, list[Event]] = collections.defaultdict(list)
        for w in plan.timing.words:
            starts[min(n - 1, int(w.start * self.fps))].append(
                {"event": "word", "utterance": u.id, "word": w.label,
                 "start": round(offset + w.start, 3), "end": round(offset + w.end, 3)})  # fmt: skip
        for k, frame in enumerate(self.synth.frames(plan)):
            events = list(starts.get(k, ()))
            if first and k == 0:
                events.insert(0, {"event": "started", "utterance": u.id, "text_chars": len(u.text),
                                  "sound_lead": round(_sound_lead(sound), 4)})  # fmt: skip
            audio = sound[sample_at(k, self.fps) : sample_at(k + 1, self.fps)]
            yield Chunk(0, frame, audio, events, speaking=True, at=(plan.backdrop, k))


def stamped(event: Event, index: int, fps: float) -> Event:
    """``event`` with its frame's time on the session clock (seconds and 90 kHz ``pts``); a
    ``started`` event's ``sound_lead`` becomes ``sound``, the time its sound begins."""
    out = {**event, "time": round(index / fps, 3), "pts": round(index * VIDEO_CLOCK / fps)}
    if "sound_lead" in out:
        out["sound"] = round(index / fps + out.pop("sound_lead"), 4)
    return out


def _close_aside(plans: Iterator[Plan]) -> None:
    """Close an abandoned utterance's plans in a thread of its own: closing waits for the speech of
    its next part (a few hundred milliseconds of TTS), which the resting frames must not wait for."""
    threading.Thread(target=plans.close, name="talkinghead-live-close", daemon=True).start()


def _sound_lead(sound: np.ndarray) -> float:
    """Seconds into ``sound`` (48 kHz) of its first sample louder than :data:`AUDIBLE` (0 if none is)."""
    heard = np.flatnonzero(np.abs(sound) > AUDIBLE)
    return (heard[0] if len(heard) else 0) / AUDIO_RATE


def _morphed(chunk: Chunk) -> bool:
    backdrop, k = chunk.at
    return backdrop is not None and backdrop.morphed(k)


def _faded(audio: np.ndarray) -> np.ndarray:
    out = np.zeros_like(audio)
    n = min(FADE, len(audio))
    out[:n] = audio[:n] * np.linspace(1.0, 0.0, n, dtype=np.float32)
    return out


def open_live(voice: Voice, notify: Callable[[Event], None], max_text: int = MAX_TEXT) -> LiveSession:
    """A session of ``voice``'s speaker (not started), with a synthesizer of its own (its own head
    track; the speaker's database is opened once for all sessions: a tenth of a second), warmed up
    (:meth:`LiveSession.warm_up`: half a second). Its head's joins use the fast optical flow
    (:data:`LIVE_FLOW`)."""
    base = voice.synth
    synth = Synthesizer(base.speaker, base.weights, flow=LIVE_FLOW)
    session = LiveSession(synth, notify, max_text=max_text)
    session.warm_up()
    return session
