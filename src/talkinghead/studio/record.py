"""The browser recording page: a local web server that walks a speaker through a session plan.

The page (``studio/static``) shows each prompt with its instruction (neutral, smile while speaking,
smile after speaking, or a conversation task), counts down, records camera and microphone with the
browser's MediaRecorder for the take's duration, and uploads the take; the speaker can redo any
take. The server only checks and stores (:class:`~talkinghead.studio.session.Session`): a rejected
take (no sound, not a video) gets a 4xx answer whose message the page shows, and nothing is written.

It binds to 127.0.0.1 by default: browsers allow the camera only on a secure origin, which
``localhost`` is.
"""

from __future__ import annotations

import socket
import threading
import webbrowser
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from talkinghead.errors import InputError
from talkinghead.studio.session import MAX_UPLOAD, Session, UnknownTake

STATIC = Path(__file__).parent / "static"
SUFFIXES = {"video/webm": ".webm", "video/mp4": ".mp4", "video/x-matroska": ".mkv"}


def upload_suffix(content_type: str | None) -> str:
    """File suffix for an upload's MIME type (``video/webm;codecs=vp9,opus`` → ``.webm``)."""
    base = (content_type or "").split(";")[0].strip().lower()
    return SUFFIXES.get(base, ".webm")


def create_app(session: Session) -> FastAPI:
    """The FastAPI application serving the page and the session's API."""
    app = FastAPI(title="talkinghead studio", docs_url=None, redoc_url=None, openapi_url=None)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/session")
    def status() -> dict:
        return session.status()

    @app.post("/api/takes/{take_id}")
    async def upload(take_id: str, request: Request) -> JSONResponse:
        try:
            session.take(take_id)
        except UnknownTake as exc:
            return JSONResponse({"detail": str(exc)}, status_code=404)
        declared = request.headers.get("content-length")
        if declared is not None and declared.isdigit() and int(declared) > MAX_UPLOAD:
            return JSONResponse({"detail": f"the take is larger than {MAX_UPLOAD >> 20} MB"}, status_code=413)
        data = bytearray()
        async for chunk in request.stream():
            data += chunk
            if len(data) > MAX_UPLOAD:
                return JSONResponse(
                    {"detail": f"the take is larger than {MAX_UPLOAD >> 20} MB"}, status_code=413
                )
        suffix = upload_suffix(request.headers.get("content-type"))
        try:
            saved = await run_in_threadpool(session.save, take_id, bytes(data), suffix)
        except InputError as exc:
            return JSONResponse({"detail": str(exc)}, status_code=422)
        return JSONResponse(
            {
                "id": take_id,
                "video": saved.path.name,
                "frames": saved.frames,
                "seconds": round(saved.seconds, 3),
                "size": [saved.width, saved.height],
                "peak_dbfs": round(saved.peak_dbfs, 1),
                "recorded": session.status()["recorded"],
            }
        )

    return app


def check_port(host: str, port: int) -> None:
    """Refuse a port that is taken (or a host that is not this machine's) before serving."""
    if not 0 <= port <= 65535:
        raise InputError(f"--port {port}: give a port within 0..65535")
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            raise InputError(
                f"cannot serve on {host}:{port} ({exc.strerror}); choose another --port"
            ) from None


def serve(
    plan: str | Path,
    folder: str | Path,
    host: str = "127.0.0.1",
    port: int = 8765,
    open_browser: bool = True,
    log=print,
) -> None:
    """Serve the recording page for ``plan`` into ``folder`` until interrupted."""
    # heavy: the web server loads only to serve
    import uvicorn

    session = Session(plan, folder)
    check_port(host, port)
    shown = "localhost" if host in ("127.0.0.1", "::1", "localhost") else host
    url = f"http://{shown}:{port}/"
    log(f"recording {len(session.takes)} takes into {session.folder} ({session.status()['recorded']} done)")
    log(f"open {url} in Chromium or Firefox; stop with Ctrl+C")
    log(f"build afterwards: talkinghead build {session.manifest} -o speakers/NAME")
    if open_browser:
        threading.Timer(1.0, webbrowser.open, args=(url,)).start()
    uvicorn.run(create_app(session), host=host, port=port, log_level="warning")
