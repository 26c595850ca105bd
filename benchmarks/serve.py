"""`talkinghead serve` latency: ``POST /v1/say`` (a short sentence, MP4 and WebM) and ``POST /v1/timeline``
on the default speaker, one request at a time, through real HTTP to a server started as a user would.

Starts ``talkinghead serve`` on a free port of 127.0.0.1 (a first run in a fresh cache builds the
default speaker first), waits for ``/healthz``, sends one warm-up request of each kind, then
``--requests`` of each, and prints one JSON object: the server's start time, and per route the median,
p95 and max latency in milliseconds, with the video's seconds and bytes.

    TALKINGHEAD_CACHE=/tmp/serve-cache .venv/bin/python benchmarks/serve.py [--requests 10]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import httpx

TEXT = "Hello, I am the default speaker. Nice to meet you."
SRC = Path(__file__).resolve().parents[1] / "src"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_healthy(url: str, process: subprocess.Popen, log: Path) -> None:
    while True:
        if process.poll() is not None:
            sys.exit(f"the server ended with {process.returncode}:\n{log.read_text()}")
        try:
            if httpx.get(f"{url}/healthz", timeout=5).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.2)


def latencies(client: httpx.Client, route: str, body: dict, n: int) -> dict:
    client.post(route, json=body).raise_for_status()  # warm-up
    ms, r = [], None
    for _ in range(n):
        t0 = time.perf_counter()
        r = client.post(route, json=body)
        ms.append(1000 * (time.perf_counter() - t0))
        r.raise_for_status()
    ms.sort()
    out = {"requests": n, "median_ms": round(statistics.median(ms)), "max_ms": round(ms[-1]),
           "p95_ms": round(ms[min(n - 1, round(0.95 * (n - 1)))])}  # fmt: skip
    if r is not None and "x-duration" in r.headers:
        out |= {"video_s": float(r.headers["x-duration"]), "bytes": len(r.content)}
    return out


@contextlib.contextmanager
def served(*options: str) -> Iterator[tuple[str, float]]:
    """``talkinghead serve`` with ``options`` on a free port of 127.0.0.1, its log in a temporary
    folder: the URL and the seconds until it answered ``/healthz``; stopped on leaving."""
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    with tempfile.TemporaryDirectory() as d:
        log = Path(d) / "server.log"
        with log.open("w") as err:
            t0 = time.perf_counter()
            process = subprocess.Popen([sys.executable, "-m", "talkinghead.cli", "serve", "--port", str(port), *options],
                                       stdout=err, stderr=subprocess.STDOUT, env=env)  # fmt: skip
        try:
            wait_healthy(url, process, log)
            yield url, time.perf_counter() - t0
        finally:
            process.terminate()
            process.wait(30)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--requests", type=int, default=10)
    args = ap.parse_args()
    with served() as (url, started), httpx.Client(base_url=url, timeout=300) as c:
        result = {
            "text": TEXT,
            "speaker": "default",
            "server_start_s": round(started, 1),
            "say_mp4": latencies(c, "/v1/say", {"text": TEXT}, args.requests),
            "say_webm": latencies(c, "/v1/say", {"text": TEXT, "format": "webm"}, args.requests),
            "timeline": latencies(c, "/v1/timeline", {"text": TEXT}, args.requests),
        }
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
