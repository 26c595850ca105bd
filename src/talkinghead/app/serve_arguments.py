"""The options of ``talkinghead serve`` (argparse) and the limits they set. Kept beside
:mod:`talkinghead.app.service` (and free of the web stack), so the command module stays a list of
commands and ``talkinghead --help`` loads no server."""

from __future__ import annotations

import argparse

from talkinghead.app.numbers import PORT, Range

MAX_TEXT = 2000
"""Characters of a text (tags included) one request may ask for, by default (about two minutes of speech)."""
ENV_TOKEN = "TALKINGHEAD_TOKEN"
"""Where the bearer token may be given instead of ``--token`` (which other users see in ``ps``)."""
RENDERS = Range(int, 1, 64, "renders")
ADMITTED = Range(int, 1, 1024, "requests")
TEXT_CHARS = Range(int, 1, 100_000, "characters")
SESSIONS = Range(int, 1, 64, "sessions")


def add_serve_options(p: argparse.ArgumentParser) -> None:
    """Add ``serve``'s options to ``p``."""
    p.add_argument("--speaker", action="append", default=[], metavar="NAME=DIR",
                   help="serve the database DIR as NAME (repeatable); the built-in speaker is served as "
                   "'default' unless a database takes that name or --no-default is given")  # fmt: skip
    p.add_argument("--no-default", action="store_true", help="do not serve the built-in default speaker")
    p.add_argument(
        "--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)"
    )
    p.add_argument("--port", type=PORT, default=8000, help=PORT.help("port (default 8000)"))
    p.add_argument(
        "--token", help=f"require 'Authorization: Bearer TOKEN' on every route (or set ${ENV_TOKEN})"
    )
    p.add_argument("--workers", type=RENDERS, default=1, help=RENDERS.help("renders at once (default 1)"))
    p.add_argument("--queue", type=ADMITTED, default=4,
                   help=ADMITTED.help("requests admitted at once, rendering or waiting (default 4; at least "
                   "--workers); more are answered 503 with Retry-After"))  # fmt: skip
    p.add_argument("--max-text", type=TEXT_CHARS, default=MAX_TEXT,
                   help=TEXT_CHARS.help(f"characters of a request's text at most (default {MAX_TEXT})"))  # fmt: skip
    p.add_argument("--sessions", type=SESSIONS, default=2,
                   help=SESSIONS.help("live sessions (WebRTC streams, POST /v1/sessions) open at once (default 2; "
                   "each renders in real time on a core of its own); more are answered 503 with Retry-After"))  # fmt: skip
