"""What every request passes first (a plain ASGI middleware around the whole application): the bearer
token (on every request but the demo page's, :data:`PUBLIC`), the request size limit, the one JSON log
line per request, and a last catch that answers an unexpected error with a 500 naming no internals (its
traceback goes to the log only).

The log line holds the method, the path, the status, the milliseconds, the speaker and the text's
length (a handler puts them in the request's state); never a text or a token."""

from __future__ import annotations

import hmac
import json
import logging
import time
import traceback
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

log = logging.getLogger("talkinghead.server")
BODY_METHODS = frozenset({"POST", "PUT", "PATCH"})
INTERNAL = "internal error; the server's log has the details"
"""What a client hears of a bug."""
LOGGED_STATE = ("speaker", "text_chars", "format", "frames")
"""What a handler may put in the request's state for the log line."""
PUBLIC = ("GET", "/")
"""The one request served without the token: the demo page (:mod:`talkinghead.server.demo`). A browser
cannot add an ``Authorization`` header to a page it navigates to, so the page must load without one; it
holds no secret and no data (one static file, the same for everyone), and every call it makes (speakers,
sessions, videos) carries the token the user types in, or finds in the URL's fragment, which a browser
never sends. Exactly this method and path: ``HEAD /``, ``POST /`` or ``/index.html`` still need the token."""


class JsonFormatter(logging.Formatter):
    """A log record as one JSON line: its time, level, logger, message and the fields it carries."""

    def format(self, record: logging.LogRecord) -> str:
        line: dict[str, Any] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "message": record.getMessage(),
        }
        line.update(getattr(record, "fields", {}))
        if record.exc_info:
            line["traceback"] = "".join(traceback.format_exception(*record.exc_info))
        return json.dumps(line, default=str)


def log_json(stream: Any = None) -> None:
    """Send the library's log records (``talkinghead.*``) to ``stream`` (default stderr) as JSON lines."""
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger("talkinghead")
    root.handlers[:] = [handler]
    root.setLevel(logging.INFO)
    root.propagate = False


class Guard:
    """``token``: the bearer token every request but :data:`PUBLIC` must carry (None: none needed);
    ``max_body``: bytes a request body may have (a body needs a ``Content-Length``)."""

    def __init__(self, app: ASGIApp, *, token: str | None, max_body: int) -> None:
        self.app = app
        self.token = token.encode() if token else None
        self.max_body = max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        start = time.perf_counter()
        state: dict[str, Any] = scope.setdefault("state", {})
        sent = {"status": 0}

        async def send_seen(message: Message) -> None:
            if message["type"] == "http.response.start":
                sent["status"] = message["status"]
            await send(message)

        error: BaseException | None = None
        try:
            refusal = self._refusal(scope)
            if refusal is not None:
                await _answer(send_seen, *refusal)
            else:
                await self.app(scope, receive, send_seen)
        except Exception as exc:  # a bug: a 500 without details, the traceback to the log
            error = exc
            if not sent["status"]:
                await _answer(send_seen, 500, INTERNAL)
        fields = {"method": scope["method"], "path": scope["path"], "status": sent["status"] or 500,
                  "ms": round(1000 * (time.perf_counter() - start), 1),
                  **{k: state[k] for k in LOGGED_STATE if k in state}}  # fmt: skip
        if error is None:
            log.info("request", extra={"fields": fields})
        else:
            fields["error"] = type(error).__name__
            log.error("request failed", extra={"fields": fields}, exc_info=error)

    def _refusal(self, scope: Scope) -> tuple[int, str, dict[str, str]] | None:
        """Why the request is refused before the application sees it (status, message, headers)."""
        headers = {k.decode("latin-1").lower(): v for k, v in scope["headers"]}
        public = (scope["method"], scope["path"]) == PUBLIC
        if self.token is not None and not public and not bearer_ok(headers.get("authorization", b""), self.token):
            return (
                401,
                "a valid bearer token is needed: send 'Authorization: Bearer TOKEN'",
                {"www-authenticate": 'Bearer realm="talkinghead"'},
            )
        if scope["method"] in BODY_METHODS:
            length = headers.get("content-length")
            if length is None:
                return 411, "send the body with a Content-Length", {}
            if not length.isdigit() or int(length) > self.max_body:
                return 413, f"the request body is over {self.max_body} bytes", {}
        return None


def bearer_ok(authorization: bytes, token: bytes) -> bool:
    """Whether an ``Authorization`` header's value is ``Bearer TOKEN`` (compared in constant time)."""
    scheme, _, given = authorization.partition(b" ")
    return scheme.lower() == b"bearer" and hmac.compare_digest(given.strip(), token)


async def _answer(send: Send, status: int, message: str, headers: dict[str, str] | None = None) -> None:
    body = json.dumps({"detail": message}).encode()
    raw = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    raw += [(k.encode(), v.encode()) for k, v in (headers or {}).items()]
    await send({"type": "http.response.start", "status": status, "headers": raw})
    await send({"type": "http.response.body", "body": body})
