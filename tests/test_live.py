"""Live sessions (``POST /v1/sessions``, WebRTC): a real server (``talkinghead serve``, its own
process on 127.0.0.1) and a real aiortc client receiving audio and video, speaking through the control
WebSocket; no part mocked. One session at a time (``--sessions 1``): the machine renders one in real
time beside the tests."""

from __future__ import annotations

import asyncio
import itertools
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import numpy as np
import pytest
import websockets

from live_client import LiveClient
from test_server import TOKEN, Server, start_server

QUIET = 100.0
"""s16 RMS below which an audio frame is silence (resting is digital silence; speech is thousands)."""


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> Iterator[Server]:
    yield from start_server(tmp_path_factory.mktemp("live"), "--token", TOKEN, "--sessions", "1")


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 240))


def open_sessions(server: Server) -> int:
    return httpx.get(f"{server.url}/healthz", headers={"Authorization": f"Bearer {TOKEN}"}).json()[
        "sessions"
    ]["open"]


async def until_free(server: Server, seconds: float = 15) -> None:
    deadline = time.monotonic() + seconds
    while open_sessions(server) and time.monotonic() < deadline:
        await asyncio.sleep(0.2)


def changing(pictures: list[np.ndarray]) -> float:
    """The share of consecutive received pictures that differ (never a frozen frame: near 1)."""
    diffs = [np.abs(a.astype(int) - b).mean() for a, b in itertools.pairwise(pictures)]
    return float(np.mean([d > 0 for d in diffs]))


def test_a_session_streams_rests_speaks_and_is_interrupted(live: Server):
    async def go() -> None:
        c = LiveClient(live.url, TOKEN)
        r = await c.offer()
        assert r.status_code == 200, r.text
        assert r.json()["fps"] == 25 and r.json()["speaker"] == "default"
        await asyncio.sleep(3.5)
        # resting: about 25 pictures a second that change, 50 silent audio frames of 48 kHz a second
        t0, t1 = c.video[0][0], c.video[-1][0]
        fps = (len(c.video) - 1) / (t1 - t0)
        assert 20 <= fps <= 30, fps
        assert len(c.video) >= 50 and changing([v[2] for v in c.video]) > 0.9
        assert len(c.audio) >= 100 and max(rms for *_, rms in c.audio) < QUIET
        assert (c.audio[-1][0] - c.audio[0][0]) == pytest.approx(len(c.audio) / 50, abs=0.5)

        await c.control()
        await c.event("ready")
        sent = await c.send({"say": "Hello there."})
        _, queued = await c.event("queued", sent)
        uid = queued["utterance"]
        t_start, started = await c.event("started", sent, utterance=uid)
        _, hello = await c.event("word", sent, utterance=uid, word="hello")
        await c.event("word", sent, utterance=uid, word="there")
        t_end, finished = await c.event("finished", sent, utterance=uid)
        assert finished["interrupted"] is False and 0.4 < finished["duration"] < 3
        assert t_start - sent < 3, "the first speech frame came late"
        await asyncio.sleep(1.5)
        speech = [rms for t, _, rms in c.audio if t_start <= t <= t_end + 0.3]
        assert max(speech) > 20 * QUIET, "no sound while speaking"
        # one clock: the sound of 'hello' is at the time of its picture, as the receiver's pts say
        onset = next(pts for t, pts, rms in c.audio if t >= sent and rms > 10 * QUIET) / 48_000
        assert onset == pytest.approx(started["time"] + hello["start"], abs=0.15)
        # and its first loud sample where the server put it (Opus delays it a little: the benchmark's
        # av_onset_offset_ms, 15 ms median, 40 ms at most)
        assert 0 <= c.onset_after(started["sound"]) - started["sound"] < 0.06
        assert started["pts"] == round(started["time"] * 90_000)
        # after it: resting again, silent and moving
        after = [(t, v) for t, _, v in c.video if t > t_end + 0.5]
        assert len(after) > 5 and changing([v for _, v in after]) > 0.8

        # an interrupt stops the sound within 200 ms and the head rests
        long = "This is a long sentence that is going to be interrupted well before its end, I promise you."
        sent = await c.send({"say": long})
        _, queued = await c.event("queued", sent)
        uid = queued["utterance"]
        await c.event("word", sent, utterance=uid, word="long")
        asked = await c.send({"interrupt": True})
        t_stop, stopped = await c.event("finished", asked, utterance=uid)
        assert stopped["interrupted"] is True and t_stop - asked < 0.2
        await asyncio.sleep(1.5)
        # on the stream's clock: silent from 200 ms after the frame shown at the interrupt (in
        # arrival time the picture may wait a few tenths of a second for the first resting frames)
        late = [rms for _, pts, rms in c.audio if pts / 48_000 > stopped["time"] + 0.2]
        assert len(late) > 20 and max(late) < QUIET, "sound after the interrupt"
        assert not [e for t, e in c.events if t > asked and e.get("event") == "word"]
        rest = [v for t, _, v in c.video if t > asked + 0.3]
        assert len(rest) > 20 and changing(rest) > 0.8

        # bad commands are answered with an error event; the session goes on
        for bad in ({"say": ""}, {"say": "<prosody>unclosed"}, {"shout": "x"}):
            sent = await c.send(bad)
            _, err = await c.event("error", sent)
            assert err["detail"]
        n = len(c.video)
        await asyncio.sleep(0.5)
        assert len(c.video) > n + 5
        await c.close()
        await until_free(live)
        assert open_sessions(live) == 0

    run(go())


def test_the_token_is_needed_for_the_offer_and_the_socket(live: Server):
    async def go() -> None:
        c = LiveClient(live.url, None)
        assert (await c.offer()).status_code == 401
        await c.pc.close()
        c = LiveClient(live.url, TOKEN)
        assert (await c.offer()).status_code == 200
        await c.receiving()
        for token in (None, "wrong-token"):
            ws = await c.control(token=token, listen=False)
            with pytest.raises(websockets.ConnectionClosed) as closed:
                await asyncio.wait_for(ws.recv(), 10)
            assert closed.value.rcvd.code == 4401
        ws = await c.control(query=True)  # as a browser sends it
        await c.event("ready")
        await c.close()
        await until_free(live)

    run(go())


def test_sessions_are_bounded_and_a_client_that_goes_frees_its_own(live: Server):
    async def go() -> None:
        a = LiveClient(live.url, TOKEN)
        assert (await a.offer()).status_code == 200
        await a.receiving()
        b = LiveClient(live.url, TOKEN)
        r = await b.offer()
        assert r.status_code == 503 and int(r.headers["Retry-After"]) > 0
        await b.pc.close()
        await a.pc.close()  # the client goes without a word to the server
        await until_free(live)
        assert open_sessions(live) == 0
        c = LiveClient(live.url, TOKEN)
        assert (await c.offer()).status_code == 200
        await c.receiving()
        await c.close()
        await until_free(live)

    run(go())


def test_a_bad_offer_is_refused_and_holds_no_session(live: Server):
    with httpx.Client(base_url=live.url, headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30) as c:
        r = c.post("/v1/sessions", json={"sdp": "v=0\r\nnot an offer\r\n", "type": "offer"})
        assert r.status_code == 422 and r.json()["detail"]
        r = c.post("/v1/sessions", json={"sdp": "v=0", "type": "offer", "speaker": "../etc"})
        assert r.status_code == 404 and "default" in r.json()["detail"]
        assert c.post("/v1/sessions", json={"type": "offer"}).status_code == 422
        assert c.delete("/v1/sessions/nosuchsession").status_code == 404
    assert open_sessions(live) == 0


def test_the_server_still_serves_after_the_sessions(live: Server, tmp_path: Path):
    r = httpx.get(f"{live.url}/healthz", headers={"Authorization": f"Bearer {TOKEN}"})
    assert r.status_code == 200 and r.json()["sessions"] == {"open": 0, "limit": 1}
