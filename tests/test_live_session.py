"""A live session without the web stack (:class:`talkinghead.app.live.LiveSession` on the default
speaker): the chunks a media clock takes (taken as fast as they are rendered), their sound, their
events, the joins between resting and speech, and an interrupt."""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import numpy as np
import pytest

from talkinghead.app.live import AUDIBLE, AUDIO_RATE, BUFFER, KEEP, LIVE_FLOW, Chunk, LiveSession, sample_at
from talkinghead.studio.default import open_default_speaker
from talkinghead.synthesis.pipeline import Synthesizer

JUMP = 5.0
"""Mean absolute change (0-255) of a picture at most where speech and rest meet. Resting on from the
end of the interrupted plan instead of the frame shown (no ``Synthesizer.stop_at``) changed it by 7.8-17.6
in three tries; with it, 1.3-2.3; consecutive frames of speech change by 1-8."""


@pytest.fixture(scope="module")
def speaker():
    return open_default_speaker()


@pytest.fixture
def session(speaker) -> Iterator[tuple[LiveSession, list[dict]]]:
    events: list[dict] = []
    s = LiveSession(Synthesizer(speaker, flow=LIVE_FLOW), events.append).start()
    yield s, events
    s.close()


def take(s: LiveSession, n: int) -> list[Chunk]:
    out = []
    for _ in range(n):
        c = s.take(30)
        assert c is not None, "no frame in 30 s"
        out.append(c)
    return out


def until(s: LiveSession, events: list[dict], kind: str, most: int = 500, **match) -> list[Chunk]:
    """Chunks taken until an event of ``kind`` (matching) has been sent."""
    out = []
    while not any(e["event"] == kind and all(e.get(k) == v for k, v in match.items()) for e in events):
        out += take(s, 1)
        assert len(out) < most, f"no {kind} event in {most} frames: {events}"
    return out


def diffs(chunks: list[Chunk]) -> np.ndarray:
    return np.array([np.abs(a.frame.astype(int) - b.frame).mean() for a, b in itertools.pairwise(chunks)])


def test_resting_speech_and_resting_again_on_one_clock(session):
    s, events = session
    rest = take(s, 30)
    assert [c.index for c in rest] == list(range(30))
    assert all(not c.speaking and len(c.audio) == AUDIO_RATE // 25 and not c.audio.any() for c in rest)
    assert (diffs(rest) > 0).all(), "a frozen frame while resting"

    uid = s.say("Hello there.")
    shown = until(s, events, "finished", utterance=uid)
    shown += take(s, 30)
    kinds = [e["event"] for e in events]
    assert kinds[0] == "started" and kinds[-1] == "finished"
    assert [e["word"] for e in events if e["event"] == "word"] == ["hello", "there"]
    started = events[0]
    assert started["pts"] == round(started["time"] * 90_000)
    speech = [c for c in shown if c.speaking]
    assert speech and speech[0].index == round(started["time"] * 25)
    # `sound`: where on the clock the utterance's first loud sample is
    sound = np.concatenate([c.audio for c in speech])
    loud = np.flatnonzero(np.abs(sound) > AUDIBLE)[0]
    assert started["sound"] == pytest.approx(started["time"] + loud / AUDIO_RATE, abs=1e-4)
    assert started["time"] <= started["sound"] < started["time"] + 0.5
    assert max(float(np.sqrt((c.audio**2).mean())) for c in speech) > 0.01
    assert not any(c.audio.any() for c in shown if not c.speaking)
    every = rest + shown
    assert [c.index for c in every] == list(range(len(every)))
    assert sum(len(c.audio) for c in every) == sample_at(len(every), 25)
    # no jump where speech starts and ends (a jump of the head: 8-18 here; see JUMP)
    d = diffs(every)
    joins = [i for i in range(len(every) - 1) if every[i].speaking != every[i + 1].speaking]
    assert len(joins) == 2 and (d > 0).all()
    assert all(d[i] < JUMP for i in joins), d[joins]


def test_an_interrupt_keeps_a_few_silent_frames_then_rests_from_them(session):
    s, events = session
    take(s, 10)
    uid = s.say("This sentence is long enough to be interrupted well before it has come to its end.")
    queued = s.say("And this one is never said.")
    shown = until(s, events, "word", word="long")
    assert s.interrupt() == [uid, queued]
    stopped = [e for e in events if e["event"] == "finished"]
    assert [e["utterance"] for e in stopped] == [uid, queued] and all(e["interrupted"] for e in stopped)
    words = sum(e["event"] == "word" for e in events)
    after = take(s, 40)
    speaking = [c for c in after if c.speaking]
    assert len(speaking) <= KEEP and all(c is after[i] for i, c in enumerate(speaking))
    assert not any(c.audio[100:].any() for c in after), "sound after the interrupt"
    assert sum(e["event"] == "word" for e in events) == words
    assert not any(e["event"] == "started" and e["utterance"] == queued for e in events)
    every = shown + after
    assert [c.index for c in every] == list(range(every[0].index, every[0].index + len(every)))
    d = diffs(every)
    assert (d > 0).all()
    j = len(shown) + len(speaking) - 1  # the last frame kept → the first resting one
    assert d[j] < JUMP, d[j]
    # and it speaks again
    uid = s.say("Hello.")
    until(s, events, "finished", utterance=uid)


def test_an_interrupt_of_an_utterance_rendered_but_not_yet_shown_still_finishes_it(speaker):
    events: list[dict] = []
    s = LiveSession(Synthesizer(speaker), events.append, buffer=60).start()  # room for all of it
    try:
        take(s, 5)
        uid = s.say("Hi.")
        until(s, events, "started", utterance=uid)
        deadline = time.monotonic() + 30
        while s.status()["speaking"] or s.status()["buffered"] < 40:  # rendered, resting rendered after it
            assert time.monotonic() < deadline
            time.sleep(0.05)
        assert s.interrupt() == [uid]
        take(s, 30)
        finished = [e for e in events if e["event"] == "finished"]
        assert len(finished) == 1 and finished[0]["utterance"] == uid and finished[0]["interrupted"]
        assert s.interrupt() == [], "nothing to stop while resting"
    finally:
        s.close()


def test_planned_speech_waits_behind_only_the_frames_its_start_needs(speaker):
    """Once an utterance's speech is planned, a full buffer of resting frames is cut to those covering
    its lead (the longest of the last few, and a frame); buffered speech not yet shown is kept; the
    head rests on from the last frame kept. The session is not started: its buffer is filled by hand."""
    s = LiveSession(Synthesizer(speaker))
    picture, silence = np.zeros((4, 4, 3), np.uint8), np.zeros(sample_at(1, 25), np.float32)
    s._buffer.extend(Chunk(i, picture, silence, at=(None, i)) for i in range(8))
    s._made = 8
    s._leads.extend([0.05, 0.09])  # 0.09 s: 3 frames, and one more
    assert s._cut_rest()
    assert [c.index for c in s._buffer] == [0, 1, 2, 3] and s._made == 4 and s._resume == (None, 3)
    s._buffer.extend(Chunk(i, picture, silence, speaking=i < 6, at=(None, i)) for i in range(4, 8))
    s._made = 8
    assert s._cut_rest()
    assert [c.index for c in s._buffer] == [0, 1, 2, 3, 4, 5]  # the speech is kept, the rest after it cut
    assert not s._cut_rest(), "nothing beyond what the start needs"


def test_the_head_rests_on_while_the_speech_is_planned(speaker, monkeypatch):
    """A voice that takes a second and a half to speak does not hold up the stream: resting frames go
    on being rendered meanwhile (far more than a buffer's worth), and the speech follows them."""
    events: list[dict] = []
    synth = Synthesizer(speaker, flow=LIVE_FLOW)
    spoken = synth.stream_text

    def slow(*args, **kwargs):
        time.sleep(1.5)
        yield from spoken(*args, **kwargs)

    monkeypatch.setattr(synth, "stream_text", slow)
    s = LiveSession(synth, events.append).start()
    try:
        take(s, 5)
        uid = s.say("Hello.")
        before = until(s, events, "started", most=2000, utterance=uid)
        assert len(before) > 3 * BUFFER and not any(c.speaking for c in before[:-1]), len(before)
        assert before[-1].speaking
        until(s, events, "finished", utterance=uid)
    finally:
        s.close()
