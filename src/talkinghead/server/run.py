"""``talkinghead serve`` running: its options (:mod:`talkinghead.app.serve_arguments`) made limits, the
port checked, the speakers opened once (and kept out of the garbage collector's full collections),
then uvicorn until interrupted."""

from __future__ import annotations

import argparse
import errno
import gc
import os
import socket
import sys
from collections.abc import Callable

from talkinghead.app.serve_arguments import ENV_TOKEN
from talkinghead.app.service import Speakers, speaker_option
from talkinghead.errors import InputError
from talkinghead.server.api import MAX_BODY, Limits, create_app
from talkinghead.server.guard import log_json

LOCAL = ("127.0.0.1", "::1", "localhost")
"""Addresses only this machine reaches."""


def limits_of(args: argparse.Namespace) -> Limits:
    token = args.token or os.environ.get(ENV_TOKEN) or None
    if args.queue < args.workers:
        raise InputError(
            f"--queue {args.queue} is less than --workers {args.workers}; admit at least as many"
        )
    return Limits(workers=args.workers, queue=args.queue, max_text=args.max_text,
                  max_body=max(MAX_BODY, 8 * args.max_text + 1024), token=token,
                  sessions=args.sessions)  # fmt: skip


def check_port(host: str, port: int) -> None:
    """Refuse a port another program holds, or an address not of this machine, before any work."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise InputError(f"--host {host!r}: {exc.strerror}") from None
    family, kind, proto, _, address = infos[0]
    with socket.socket(family, kind, proto) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(address)
        except OSError as exc:
            hint = "choose another --port" if exc.errno == errno.EADDRINUSE else "check --host"
            raise InputError(f"cannot serve on {host}:{port} ({exc.strerror}); {hint}") from None


def serve(args: argparse.Namespace, notify: Callable[[str], None] = print) -> None:
    """Open the speakers, then serve until interrupted (``notify`` hears what happens at the start)."""
    # heavy: the web server loads only to serve
    import uvicorn

    limits = limits_of(args)
    configured = dict(speaker_option(v) for v in args.speaker)
    if len(configured) < len(args.speaker):
        raise InputError("--speaker: each NAME may be given once")
    check_port(args.host, args.port)
    speakers = Speakers(configured, default=not args.no_default, notify=notify)
    log_json(sys.stderr)
    if limits.token is None and args.host not in LOCAL:
        notify(f"warning: serving on {args.host} without --token: anyone who reaches the port may use it")
    shown = f"[{args.host}]" if ":" in args.host else args.host
    notify(f"serving {', '.join(speakers.names)} on http://{shown}:{args.port}/ (the demo page; API docs at /docs)"
           f"{'; a bearer token is required' if limits.token else ''}; stop with Ctrl+C")  # fmt: skip
    app = create_app(speakers, limits)
    settle_heap()
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning",
                access_log=False, server_header=False, ws_max_size=limits.max_body)  # fmt: skip


def settle_heap() -> None:
    """Put everything loaded so far (the libraries, the speakers) out of the garbage collector's
    sight: it lives as long as the server, and a full collection over it holds every thread for a
    tenth of a second, which a live stream shows as a frozen picture."""
    gc.collect()
    gc.freeze()
