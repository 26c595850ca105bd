"""Live sessions over WebRTC (aiortc): ``POST /v1/sessions`` takes a client's offer (audio and video
to receive) and answers it with a stream of one speaker (:class:`~talkinghead.app.live.LiveSession`);
``WS /v1/sessions/{id}/control`` takes ``{"say": text}`` and ``{"interrupt": true}`` and sends the
session's events; ``DELETE /v1/sessions/{id}`` ends it.

Both tracks read one :class:`MediaClock`: frame ``n`` of the session is due ``n / fps`` seconds after
the first frame was ready (later by as long as the session fell far behind, :data:`LATE`), video with
``pts`` on a 90 kHz clock, audio in 20 ms frames (48 kHz, s16, mono) with ``pts`` in samples, each cut
from the frames' own sound, so picture and sound cannot drift apart. At most ``sessions`` are open at once (one more: 503 with ``Retry-After``); a session
ends when its peer connection fails or closes, when it is not connected within
:data:`CONNECT_SECONDS`, or on ``DELETE``. The bearer token is checked on the offer (by the guard)
and on the WebSocket (an ``Authorization`` header, or ``?token=`` as browsers cannot set headers
there): a WebSocket without it is closed with code 4401.
"""

from __future__ import annotations

import asyncio
import contextlib
import fractions
import json
import logging
import secrets
import time
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import av
import numpy as np
from aiortc import MediaStreamTrack, RTCPeerConnection, RTCSessionDescription
from aiortc.mediastreams import MediaStreamError
from fastapi import FastAPI, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel, ConfigDict, Field

from talkinghead.app.live import (
    AUDIO_RATE,
    VIDEO_CLOCK,
    Chunk,
    Event,
    LiveSession,
    open_live,
    sample_at,
)
from talkinghead.app.service import Speakers, Voice
from talkinghead.errors import InputError
from talkinghead.server.guard import bearer_ok

log = logging.getLogger("talkinghead.server")

AUDIO_SAMPLES = AUDIO_RATE // 50
"""Samples of one audio frame (20 ms)."""
CONNECT_SECONDS = 30.0
"""A session whose peer has not connected by then is ended."""
RETRY_AFTER = 30
"""Seconds a client refused for want of a free session is told to wait."""
UNAUTHORIZED = 4401
"""The WebSocket close code for a missing or wrong token."""
LATE = 0.5
"""Seconds the media clock may fall behind (frames rendered late: the machine busy) and catch up by
sending what is due at once, so the stream keeps its rate; later than that it goes on from now. A
browser shows a burst of pictures at once but queues its sound, so the sound may lag the picture by
as much as this until the browser's audio buffer has caught up."""
KEPT_CHUNKS = 50
"""Frames the clock keeps after taking them, for the track that reads them later."""


class Offer(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sdp: str = Field(description="the client's SDP offer (receiving audio and video)", max_length=60_000)
    type: str = Field("offer", description="'offer'")
    speaker: str | None = Field(None, description="a name from GET /v1/speakers (default: the first)")


class MediaClock:
    """The session's one clock: frames taken from the session in order, kept a little for the track
    that reads them second, and the time each is due."""

    def __init__(self, session: LiveSession) -> None:
        self.session = session
        self.fps = session.fps
        self.start: float | None = None
        self.chunks: dict[int, Chunk] = {}
        self.next = 0
        self.heard = -1  # the frame whose sound the audio track read last
        self._lock = asyncio.Lock()
        # its own thread for the blocking take: the loop's default executor encodes every session's
        # frames, and a take waiting there for a late frame would hold up the others' encoding
        self._taker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="talkinghead-clock")

    def close(self) -> None:
        self._taker.shutdown(wait=False, cancel_futures=True)

    def silence_ahead(self) -> None:
        """Mute the frames taken but not yet heard (an interrupt: the audio track may be behind the
        video one, which took them)."""
        for n, c in self.chunks.items():
            if n > self.heard and c.speaking:
                c.audio = np.zeros_like(c.audio)

    async def until(self, seconds: float) -> None:
        """Wait until ``seconds`` on the session clock, which starts when the session's first frame
        is ready (not when it was first asked for: frames due meanwhile would all be sent at once)."""
        if self.start is None:
            await self.chunk(0)
            self.start = self.start or time.monotonic()
        now = time.monotonic()
        delay = self.start + seconds - now
        if delay < -LATE:  # the session fell behind: go on from now, for both tracks
            self.start -= delay
        elif delay > 0:
            await asyncio.sleep(delay)

    async def chunk(self, n: int) -> Chunk:
        """Frame ``n`` (the last one again when the session can give no more: it ended). A frame taken
        already is answered at once (the audio track never waits behind the video one's next)."""
        if n in self.chunks:
            return self.chunks[n]
        async with self._lock:
            loop = asyncio.get_running_loop()
            while self.next <= n:
                got = await loop.run_in_executor(self._taker, self.session.take, 1.0)
                if got is None:
                    if self.session.closed:
                        raise MediaStreamError("the session ended")
                    continue
                self.chunks[got.index] = got
                self.next = got.index + 1
                self.chunks.pop(got.index - KEPT_CHUNKS, None)
            found = self.chunks.get(n)
            if found is None:  # read later than it was kept: the oldest there is stands in
                found = self.chunks[min(self.chunks)]
            return found

    async def samples(self, first: int, count: int) -> np.ndarray:
        """``count`` samples of the session's sound from sample ``first``."""
        out = np.zeros(count, np.float32)
        s = first
        while s < first + count:
            n = int(s * self.fps // AUDIO_RATE)
            while sample_at(n + 1, self.fps) <= s:
                n += 1
            while n > 0 and sample_at(n, self.fps) > s:
                n -= 1
            c = await self.chunk(n)
            self.heard = max(self.heard, n)
            a = s - sample_at(n, self.fps)
            take = min(first + count - s, len(c.audio) - a)
            if take <= 0:
                s = sample_at(n + 1, self.fps)
                continue
            out[s - first : s - first + take] = c.audio[a : a + take]
            s += take
        return out


class ClockTrack(MediaStreamTrack):
    """A track of the session's :class:`MediaClock`: its frames are numbered, each due at its time."""

    def __init__(self, clock: MediaClock) -> None:
        super().__init__()
        self.clock = clock
        self.count = 0

    async def _next_due(self, seconds_each: float) -> int:
        """The number of this track's next frame, once it is due."""
        k, self.count = self.count, self.count + 1
        await self.clock.until(k * seconds_each)
        return k


class VideoTrack(ClockTrack):
    kind = "video"

    async def recv(self) -> av.VideoFrame:
        n = await self._next_due(1.0 / self.clock.fps)
        c = await self.clock.chunk(n)
        frame = av.VideoFrame.from_ndarray(c.frame, format="rgb24")
        frame.pts = round(n * VIDEO_CLOCK / self.clock.fps)
        frame.time_base = fractions.Fraction(1, VIDEO_CLOCK)
        return frame


class AudioTrack(ClockTrack):
    kind = "audio"

    async def recv(self) -> av.AudioFrame:
        m = await self._next_due(AUDIO_SAMPLES / AUDIO_RATE)
        x = await self.clock.samples(m * AUDIO_SAMPLES, AUDIO_SAMPLES)
        pcm = (np.clip(x, -1.0, 1.0) * 32767).astype(np.int16)
        frame = av.AudioFrame.from_ndarray(pcm[None, :], format="s16", layout="mono")
        frame.sample_rate = AUDIO_RATE
        frame.pts = m * AUDIO_SAMPLES
        frame.time_base = fractions.Fraction(1, AUDIO_RATE)
        return frame


@dataclass
class Live:
    """One open session: its id, speaker, peer connection, session and the control sockets' queues."""

    id: str
    speaker: str
    pc: RTCPeerConnection
    session: LiveSession
    clock: MediaClock
    listeners: set[asyncio.Queue[Event]] = field(default_factory=set)
    opened: float = field(default_factory=time.monotonic)


class Sessions:
    """The open sessions, at most ``limit``."""

    def __init__(self, speakers: Speakers, limit: int, max_text: int) -> None:
        self.speakers, self.limit, self.max_text = speakers, limit, max_text
        self.open: dict[str, Live] = {}
        self._pending = 0  # admitted, still being set up
        self._closing: set[asyncio.Future[bool]] = set()

    def status(self) -> dict[str, int]:
        return {"open": len(self.open), "limit": self.limit}

    async def create(self, offer: Offer) -> tuple[Live, RTCSessionDescription]:
        if len(self.open) + self._pending >= self.limit:
            raise SessionsFull()
        name = offer.speaker if offer.speaker is not None else self.speakers.names[0]
        voice = self.speakers.get(name)
        if offer.type != "offer":
            raise InputError(f"type {offer.type!r}: send the client's 'offer'")
        self._pending += 1
        try:
            return await self._open(name, voice, offer)
        finally:
            self._pending -= 1

    async def _open(self, name: str, voice: Voice, offer: Offer) -> tuple[Live, RTCSessionDescription]:
        loop = asyncio.get_running_loop()
        live: Live | None = None

        def notify(event: Event) -> None:
            if live is not None:
                loop.call_soon_threadsafe(_broadcast, live, event)
                if event.get("fatal"):
                    loop.call_soon_threadsafe(self._close_soon, live.id)

        session = await loop.run_in_executor(None, open_live, voice, notify, self.max_text)
        pc = RTCPeerConnection()
        clock = MediaClock(session)
        live = Live(secrets.token_urlsafe(12), name, pc, session, clock)
        try:
            await pc.setRemoteDescription(RTCSessionDescription(sdp=offer.sdp, type="offer"))
            kinds = {t.kind for t in pc.getTransceivers()}
            if "video" in kinds:
                pc.addTrack(VideoTrack(clock))
            if "audio" in kinds:
                pc.addTrack(AudioTrack(clock))
            if not kinds & {"audio", "video"}:
                raise InputError("the offer asks for neither audio nor video; add recvonly transceivers")
            await pc.setLocalDescription(await pc.createAnswer())
        except Exception as exc:
            await pc.close()
            session.close()
            clock.close()
            if isinstance(exc, InputError):
                raise
            raise InputError(f"the offer could not be answered: {exc}") from None
        self.open[live.id] = live

        @pc.on("connectionstatechange")
        async def changed() -> None:
            if pc.connectionState in ("failed", "closed"):
                await self.close(live.id)

        loop.call_later(CONNECT_SECONDS, self._unconnected, live.id)
        session.start()
        return live, pc.localDescription

    def _unconnected(self, sid: str) -> None:
        live = self.open.get(sid)
        if live is not None and live.pc.connectionState != "connected":
            self._close_soon(sid)

    def _close_soon(self, sid: str) -> None:
        task = asyncio.ensure_future(self.close(sid))
        self._closing.add(task)
        task.add_done_callback(self._closing.discard)

    async def close(self, sid: str) -> bool:
        live = self.open.pop(sid, None)
        if live is None:
            return False
        _broadcast(live, {"event": "closed"})
        await live.pc.close()
        await asyncio.get_running_loop().run_in_executor(None, live.session.close)
        live.clock.close()
        log.info("live session closed", extra={"fields": {"session": sid, "seconds": round(time.monotonic() - live.opened, 1)}})  # fmt: skip
        return True

    async def close_all(self) -> None:
        for sid in list(self.open):
            await self.close(sid)


class SessionsFull(Exception):
    pass


def _broadcast(live: Live, event: Event) -> None:
    for q in live.listeners:
        q.put_nowait(event)


def token_ok(ws: WebSocket, token: str | None) -> bool:
    """The bearer token of a WebSocket: its ``Authorization`` header, or ``?token=`` (browsers cannot
    set headers there)."""
    if token is None:
        return True
    given = ws.headers.get("authorization", "").encode("latin-1")
    if given.partition(b" ")[0].lower() != b"bearer":
        given = b"Bearer " + ws.query_params.get("token", "").encode()
    return bearer_ok(given, token.encode())


def add_live_routes(
    api: FastAPI, speakers: Speakers, *, limit: int, max_text: int, token: str | None
) -> Sessions:
    """The session routes on ``api``; the open sessions."""
    sessions = Sessions(speakers, limit, max_text)

    @api.post("/v1/sessions", summary="open a live stream (WebRTC offer in, answer out)")
    async def open_session(offer: Offer, request: Request) -> JSONResponse:
        request.state.speaker = (offer.speaker or speakers.names[0])[:64]
        try:
            live, answer = await sessions.create(offer)
        except SessionsFull:
            return JSONResponse({"detail": f"all {limit} live sessions are taken; try again in {RETRY_AFTER} s"},
                                status_code=503, headers={"Retry-After": str(RETRY_AFTER)})  # fmt: skip
        return JSONResponse({"id": live.id, "sdp": answer.sdp, "type": answer.type, "speaker": live.speaker,
                             "fps": live.session.fps, "control": f"/v1/sessions/{live.id}/control"})  # fmt: skip

    @api.delete("/v1/sessions/{sid}", summary="end a live session", status_code=204)
    async def end_session(sid: str) -> Response:
        if not await sessions.close(sid):
            return JSONResponse({"detail": "no such session"}, status_code=404)
        return Response(status_code=204)

    @api.websocket("/v1/sessions/{sid}/control")
    async def control(ws: WebSocket, sid: str) -> None:
        await ws.accept()
        if not token_ok(ws, token):
            await ws.close(code=UNAUTHORIZED, reason="a valid bearer token is needed")
            return
        live = sessions.open.get(sid)
        if live is None:
            await ws.close(code=4404, reason="no such session")
            return
        await _control(ws, live)

    inner = api.router.lifespan_context

    @contextlib.asynccontextmanager
    async def lifespan(app: Any) -> AsyncIterator[Any]:
        async with inner(app) as state:
            yield state
        await sessions.close_all()

    api.router.lifespan_context = lifespan

    return sessions


async def _control(ws: WebSocket, live: Live) -> None:
    """Commands in, events out, until the client or the session goes."""
    events: asyncio.Queue[Event] = asyncio.Queue()
    live.listeners.add(events)

    async def send() -> None:
        while True:
            e = await events.get()
            await ws.send_text(json.dumps(e))
            if e["event"] == "closed":
                await ws.close()
                return

    sender = asyncio.ensure_future(send())
    await ws.send_text(json.dumps({"event": "ready", "session": live.id, **live.session.status()}))
    try:
        while True:
            raw = await ws.receive_text()
            reply = _command(live, raw)
            if reply is not None:
                events.put_nowait(reply)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        live.listeners.discard(events)
        sender.cancel()


def _command(live: Live, raw: str) -> Event | None:
    """One command; the event answering it at once (queued, or an error), if any."""
    session = live.session
    try:
        msg = json.loads(raw)
    except ValueError:
        return {"event": "error", "detail": 'send a JSON object: {"say": text} or {"interrupt": true}'}
    if isinstance(msg, dict) and isinstance(msg.get("say"), str) and len(msg) == 1:
        try:
            return {"event": "queued", "utterance": session.say(msg["say"])}
        except InputError as exc:
            extra = {"line": exc.line, "column": exc.column} if hasattr(exc, "line") else {}
            return {"event": "error", "detail": str(exc), **extra}
    if msg == {"interrupt": True}:
        session.interrupt()
        live.clock.silence_ahead()
        return None
    return {"event": "error", "detail": 'unknown command: send {"say": text} or {"interrupt": true}'}
