"""A real WebRTC client of ``talkinghead serve``'s live sessions (aiortc, httpx, websockets), for the
tests and ``benchmarks/live.py``: it offers to receive audio and video, keeps what arrives (arrival
time, pts, a small copy of each picture, each audio frame's level) and the control socket's events."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from typing import Any

import httpx
import numpy as np
import websockets
from aiortc import RTCPeerConnection, RTCSessionDescription

from talkinghead.app.live import AUDIBLE

SILENT = round(AUDIBLE * 32768)
"""An s16 sample below this is not yet the sound of an utterance: the server's level (``AUDIBLE``,
1/32 of full scale) for the ``sound`` time of its ``started`` event."""


class LiveClient:
    def __init__(self, url: str, token: str | None) -> None:
        self.url, self.token = url, token
        self.pc = RTCPeerConnection()
        self.video: list[tuple[float, int, np.ndarray]] = []  # arrival, pts (90 kHz), picture / 8
        self.audio: list[tuple[float, int, float]] = []  # arrival, pts (48 kHz), RMS (of s16)
        self.sound: dict[int, int] = {}  # pts of an audio frame that is not silent → its first sample that is not
        self.events: list[tuple[float, dict[str, Any]]] = []  # arrival, event
        self.answer: dict[str, Any] = {}
        self.ws: Any = None
        self._tasks: list[asyncio.Task] = []

    @property
    def headers(self) -> dict[str, str]:
        return {"Authorization": f"Bearer {self.token}"} if self.token else {}

    async def offer(self, speaker: str | None = None) -> httpx.Response:
        """Offer to receive audio and video; on a 200 the answer is set and receiving starts."""
        self.pc.addTransceiver("video", direction="recvonly")
        self.pc.addTransceiver("audio", direction="recvonly")
        tracks: dict[str, Any] = {}
        self.pc.on("track", lambda t: tracks.__setitem__(t.kind, t))
        await self.pc.setLocalDescription(await self.pc.createOffer())
        body: dict[str, Any] = {"sdp": self.pc.localDescription.sdp, "type": "offer"}
        if speaker:
            body["speaker"] = speaker
        async with httpx.AsyncClient(base_url=self.url, headers=self.headers, timeout=60) as c:
            r = await c.post("/v1/sessions", json=body)
        if r.status_code != 200:
            return r
        self.answer = r.json()
        await self.pc.setRemoteDescription(RTCSessionDescription(self.answer["sdp"], self.answer["type"]))
        self._tasks += [
            asyncio.ensure_future(self._video(tracks)),
            asyncio.ensure_future(self._audio(tracks)),
        ]
        return r

    async def receiving(self, timeout: float = 30.0) -> None:
        """Wait for the first pictures and sound (the peers are connected)."""
        deadline = time.monotonic() + timeout
        while len(self.video) < 5 or len(self.audio) < 5:
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"{len(self.video)} pictures and {len(self.audio)} audio frames in {timeout} s"
                )
            await asyncio.sleep(0.05)

    async def _track(self, tracks: dict[str, Any], kind: str) -> Any:
        while kind not in tracks:
            await asyncio.sleep(0.02)
        return tracks[kind]

    async def _video(self, tracks: dict[str, Any]) -> None:
        track = await self._track(tracks, "video")
        with contextlib.suppress(Exception):
            while True:
                f = await track.recv()
                self.video.append((time.monotonic(), f.pts, f.to_ndarray(format="rgb24")[::8, ::8].copy()))

    async def _audio(self, tracks: dict[str, Any]) -> None:
        track = await self._track(tracks, "audio")
        with contextlib.suppress(Exception):
            while True:
                f = await track.recv()
                x = f.to_ndarray().astype(np.float64)
                self.audio.append((time.monotonic(), f.pts, float(np.sqrt((x**2).mean()))))
                heard = np.flatnonzero(np.abs(x[0]) >= SILENT)
                if len(heard):
                    self.sound[f.pts] = int(heard[0])

    async def control(self, token: str | None = "same", query: bool = False, listen: bool = True) -> Any:
        """Open the control socket (the token as a header, or ``?token=``); events are kept when
        ``listen``."""
        token = self.token if token == "same" else token
        url = self.url.replace("http", "ws", 1) + self.answer["control"]
        headers = {}
        if token and query:
            url += f"?token={token}"
        elif token:
            headers["Authorization"] = f"Bearer {token}"
        self.ws = await websockets.connect(url, additional_headers=headers)
        if listen:
            self._tasks.append(asyncio.ensure_future(self._events()))
        return self.ws

    async def _events(self) -> None:
        with contextlib.suppress(Exception):
            async for raw in self.ws:
                self.events.append((time.monotonic(), json.loads(raw)))

    async def send(self, message: dict[str, Any]) -> float:
        await self.ws.send(json.dumps(message))
        return time.monotonic()

    async def event(
        self, kind: str, since: float = 0.0, timeout: float = 30.0, **match: Any
    ) -> tuple[float, dict]:
        """The first event of ``kind`` (with ``match``ing fields) that arrived after ``since``."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, e in self.events:
                if t >= since and e.get("event") == kind and all(e.get(k) == v for k, v in match.items()):
                    return t, e
            await asyncio.sleep(0.01)
        raise TimeoutError(f"no {kind} event {match} in {timeout} s; got {[e for _, e in self.events]}")

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        if self.ws is not None:
            await self.ws.close()
        await self.pc.close()

    def onset_after(self, seconds: float, rate: int = 48_000) -> float | None:
        """The stream time (s, from the audio pts) of the first sample received that is not silent
        (:data:`SILENT`), at or after ``seconds`` less one audio frame."""
        first = round((seconds - 0.02) * rate)
        heard = min((p + i for p, i in self.sound.items() if p + i >= first), default=None)
        return None if heard is None else heard / rate

    def loud_after(self, since: float, level: float = 300.0) -> float | None:
        """Arrival of the first audio frame after ``since`` louder than ``level`` (s16 RMS)."""
        return next((t for t, _, rms in self.audio if t >= since and rms > level), None)
