"""The routes of ``talkinghead serve`` (FastAPI): ``GET /healthz``, ``GET /v1/speakers``,
``POST /v1/say`` (a video file), ``POST /v1/timeline`` (JSON), the live sessions (``/v1/sessions``,
:mod:`talkinghead.server.live`), the demo page at ``/`` (:mod:`talkinghead.server.demo`); OpenAPI docs
at ``/docs``.

Errors are JSON ``{"detail": message}`` and never a traceback: an unknown speaker 404 (naming those
there are), a text over the limit 413, a body that is not the JSON asked for 422, bad tags 422 with
their line and column, another bad input 422 with its message, a full render queue 503 with
``Retry-After``. Every render and every plan runs in the bounded queue (:mod:`talkinghead.server.queue`).
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.background import BackgroundTask

from talkinghead import __version__
from talkinghead.app.service import (
    MAX_TEXT,
    MEDIA_TYPES,
    Speakers,
    TextTooLong,
    UnknownSpeaker,
    check_text,
    say_timeline,
    say_video,
)
from talkinghead.errors import InputError
from talkinghead.server.demo import add_demo_route
from talkinghead.server.guard import INTERNAL, Guard
from talkinghead.server.live import add_live_routes
from talkinghead.server.queue import Busy, RenderQueue

MAX_BODY = 64 * 1024
"""Bytes of a request body by default: a text of :data:`MAX_TEXT` characters, each escaped, fits."""


@dataclass(frozen=True)
class Limits:
    """``workers`` renders at once, ``queue`` requests admitted at once (rendering or waiting), texts
    of ``max_text`` characters, bodies of ``max_body`` bytes, and the bearer ``token`` (None: none)."""

    workers: int = 1
    queue: int = 4
    max_text: int = MAX_TEXT
    max_body: int = MAX_BODY
    token: str | None = None
    sessions: int = 2


class TextBody(BaseModel):
    model_config = ConfigDict(extra="forbid")
    text: str = Field(description="what to say, with tags (see the README's tag language)")
    speaker: str | None = Field(None, description="a name from GET /v1/speakers (default: the first)")


class SayBody(TextBody):
    format: Literal["mp4", "webm"] = Field("mp4", description="the video's container and codecs")


def create_app(speakers: Speakers, limits: Limits = Limits()) -> Any:
    """The ASGI application: the routes inside the :class:`~talkinghead.server.guard.Guard`."""
    api = FastAPI(title="talkinghead", version=__version__,
                  description="A photo-realistic talking head: text (with tags) in, video or timeline out.")  # fmt: skip
    queue = RenderQueue(limits.workers, limits.queue)
    api.state.queue = queue
    _handlers(api)
    add_demo_route(api)
    sessions = add_live_routes(api, speakers, limit=limits.sessions, max_text=limits.max_text, token=limits.token)

    def voice(body: TextBody, request: Request) -> Any:
        name = body.speaker if body.speaker is not None else speakers.names[0]
        request.state.speaker = name[:64]
        request.state.text_chars = len(body.text)
        found = speakers.get(name)
        check_text(body.text, limits.max_text)
        return found

    @api.get("/healthz", summary="the server is up")
    def healthz() -> dict[str, Any]:
        return {
            "status": "ok",
            "version": __version__,
            "speakers": len(speakers.names),
            "queue": queue.status(),
            "sessions": sessions.status(),
        }

    @api.get("/v1/speakers", summary="the speakers a request may name")
    def list_speakers() -> dict[str, Any]:
        return {"speakers": speakers.describe()}

    @api.post("/v1/say", summary="a video of the speaker saying the text", response_class=FileResponse,
              responses={200: {"content": {t: {} for t in MEDIA_TYPES.values()}, "description": "the video"}})  # fmt: skip
    async def say(body: SayBody, request: Request) -> FileResponse:
        found = voice(body, request)
        request.state.format = body.format
        folder = Path(tempfile.mkdtemp(prefix="talkinghead-serve-"))

        def remove() -> None:
            shutil.rmtree(folder, ignore_errors=True)

        try:
            path, result = await queue.run(say_video, found, body.text, folder, body.format, cancelled=remove)
        except BaseException:
            remove()
            raise
        request.state.frames = result.frames
        headers = {"X-Frames": str(result.frames), "X-Duration": f"{result.duration:.3f}",
                   "X-Fps": f"{result.fps:g}"}  # fmt: skip
        return FileResponse(path, media_type=MEDIA_TYPES[body.format], filename=f"talkinghead.{body.format}",
                            headers=headers, background=BackgroundTask(remove))  # fmt: skip

    @api.post("/v1/timeline", summary="the text's words, phones, visemes, mouth cues and selection")
    async def timeline(body: TextBody, request: Request) -> dict[str, Any]:
        found = voice(body, request)
        return await queue.run(say_timeline, found, body.text)

    return Guard(api, token=limits.token, max_body=limits.max_body)


def _handlers(api: FastAPI) -> None:
    """Every refusal as ``{"detail": message}`` with its status."""

    @api.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> JSONResponse:
        status = 404 if isinstance(exc, UnknownSpeaker) else 413 if isinstance(exc, TextTooLong) else 422
        extra = {"line": exc.line, "column": exc.column} if hasattr(exc, "line") else {}
        return JSONResponse({"detail": str(exc), **extra}, status_code=status)

    @api.exception_handler(RequestValidationError)
    async def invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        problems = []
        for e in exc.errors():
            if e.get("type") == "json_invalid":
                problems.append(f"the body is not valid JSON (at character {e['loc'][-1]}): {e.get('msg')}")
                continue
            where = ".".join(str(p) for p in e.get("loc", ()) if p != "body") or "body"
            problems.append(f"{where}: {e.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(problems[:10])}, status_code=422)

    @api.exception_handler(Exception)
    async def bug(request: Request, exc: Exception) -> JSONResponse:  # the Guard logs it with its traceback
        return JSONResponse({"detail": INTERNAL}, status_code=500)

    @api.exception_handler(Busy)
    async def busy(request: Request, exc: Busy) -> JSONResponse:
        return JSONResponse({"detail": f"every render slot is taken; try again in {exc.retry_after} s"},
                            status_code=503, headers={"Retry-After": str(exc.retry_after)})  # fmt: skip
