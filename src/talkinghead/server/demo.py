"""The demo page at ``GET /`` (``server/demo.html``, one self-contained file: inline style and script,
nothing fetched from elsewhere): a text box with buttons for the tags, a speaker picker, the live stream
with sound, speak and interrupt, the measured latency (text sent → first speaking frame shown), and the
text as a downloaded ``/v1/say`` video.

It is served without the token (:data:`talkinghead.server.guard.PUBLIC` says why); the page asks for it
and sends it on every call. Its Content-Security-Policy lets only its own script and style run (by their
hashes) and lets it talk only to this server, so nothing injected into it could send the token elsewhere.
"""

from __future__ import annotations

import base64
import hashlib
import re
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse

PAGE = Path(__file__).with_name("demo.html")


def _hashes(html: str, tag: str) -> str:
    """The CSP sources allowing exactly the page's inline ``tag`` blocks (their SHA-256)."""
    blocks = re.findall(rf"<{tag}>(.*?)</{tag}>", html, flags=re.DOTALL)
    return " ".join(
        f"'sha256-{base64.b64encode(hashlib.sha256(b.encode()).digest()).decode()}'" for b in blocks
    )


def page_headers(html: str) -> dict[str, str]:
    """What the page is served with: no caching, no referrer, and a policy allowing its own inline
    script and style, calls (HTTP and WebSocket) to this origin, videos and its one worker (the latency's,
    made from a string of the script) from blob URLs only."""
    policy = "; ".join([
        "default-src 'none'",
        f"script-src {_hashes(html, 'script')}",
        f"style-src {_hashes(html, 'style')}",
        "connect-src 'self'",
        "media-src 'self' blob:",
        "worker-src blob:",
        "img-src data:",
        "base-uri 'none'",
        "form-action 'none'",
        "frame-ancestors 'none'",
    ])  # fmt: skip
    return {"Cache-Control": "no-store", "Content-Security-Policy": policy, "Referrer-Policy": "no-referrer",
            "X-Content-Type-Options": "nosniff"}  # fmt: skip


def add_demo_route(api: FastAPI) -> None:
    """``GET /`` on ``api``: the page, read once (a missing file fails here, at start)."""
    html = PAGE.read_text(encoding="utf-8")
    headers = page_headers(html)

    @api.get("/", include_in_schema=False)
    def demo() -> HTMLResponse:
        return HTMLResponse(html, headers=headers)
