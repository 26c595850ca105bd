"""``talkinghead serve``: a real server (the command, in a process of its own, on a free port of
127.0.0.1) called over real HTTP: the routes, the video and the timeline, and every refusal (token,
speaker names, sizes, JSON, tags, a full queue) with its status, after which the server still serves."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import av
import httpx
import pytest

from talkinghead.cli import main

SRC = Path(__file__).resolve().parents[1] / "src"
TOKEN = "test-token-1234"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
MAX_TEXT = 300
SECRET_WORD = "Zanzibar"
"""A word the tests send in texts: the server's log must never show it."""
SHAPES = set("ABCDEFGHX")


class Server:
    def __init__(self, url: str, process: subprocess.Popen, log: Path) -> None:
        self.url, self.process, self.log = url, process, log

    def client(self, auth: bool = True, timeout: float = 120) -> httpx.Client:
        return httpx.Client(base_url=self.url, headers=AUTH if auth else {}, timeout=timeout)

    def log_lines(self) -> list[dict]:
        return [json.loads(line) for line in self.log.read_text().splitlines() if line.startswith("{")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(folder: Path, *args: str) -> Iterator[Server]:
    """``talkinghead serve ARGS`` on a free port, until it answers ``/healthz`` (the first start may build
    the default speaker: minutes); stopped with SIGTERM afterwards."""
    port = free_port()
    env = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    log = folder / f"server-{port}.log"
    with log.open("w") as err:
        process = subprocess.Popen(
            [sys.executable, "-m", "talkinghead.cli", "serve", "--port", str(port), *args],
            stdout=err, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    server = Server(f"http://127.0.0.1:{port}", process, log)
    deadline = time.monotonic() + 600
    try:
        while True:
            if process.poll() is not None:
                pytest.fail(f"the server ended with {process.returncode}:\n{log.read_text()}")
            try:
                if httpx.get(f"{server.url}/healthz", headers=AUTH, timeout=5).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the server did not start:\n{log.read_text()}")
            time.sleep(0.5)
        yield server
    finally:
        process.terminate()
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory) -> Iterator[Server]:
    """The default speaker served with a token, one render at a time and one request admitted."""
    folder = tmp_path_factory.mktemp("serve")
    yield from start_server(
        folder, "--token", TOKEN, "--workers", "1", "--queue", "1", "--max-text", str(MAX_TEXT)
    )


def assert_alive(server: Server) -> None:
    r = httpx.get(f"{server.url}/healthz", headers=AUTH, timeout=10)
    assert r.status_code == 200 and r.json()["status"] == "ok"


def test_health_and_speakers(server: Server):
    with server.client() as c:
        health = c.get("/healthz").json()
        assert health["status"] == "ok" and health["speakers"] == 1
        assert health["queue"] == {"running": 0, "waiting": 0, "capacity": 1, "workers": 1}
        (spk,) = c.get("/v1/speakers").json()["speakers"]
        assert spk["name"] == "default" and spk["fps"] == 25 and spk["frames"] > 1000
        assert "neutral" in spk["expressions"] and "speaking" in spk["head_motions"]
        assert "path" not in spk and not any("/" in str(v) for v in spk.values())
        assert c.get("/docs").status_code == 200
        assert "/v1/say" in c.get("/openapi.json").json()["paths"]


def test_say_returns_a_playable_mp4(server: Server, tmp_path: Path):
    with server.client() as c:
        r = c.post("/v1/say", json={"text": f"Hello from {SECRET_WORD}.", "speaker": "default"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/mp4"
    video = tmp_path / "hello.mp4"
    video.write_bytes(r.content)
    with av.open(str(video)) as f:
        assert f.streams.video and f.streams.audio
        frames = sum(1 for _ in f.decode(video=0))
    with av.open(str(video)) as f:
        samples = sum(a.samples for a in f.decode(audio=0))
        rate = f.streams.audio[0].rate
    assert frames == int(r.headers["x-frames"]) > 10
    assert abs(samples / rate - float(r.headers["x-duration"])) < 0.1
    line = [x for x in server.log_lines() if x.get("path") == "/v1/say" and x["status"] == 200][-1]
    assert line["method"] == "POST" and line["speaker"] == "default" and line["text_chars"] == 20
    assert line["ms"] > 0 and line["frames"] == frames


def test_timeline_fields(server: Server):
    with server.client() as c:
        r = c.post(
            "/v1/timeline", json={"text": 'Good <prosody expression="smile">morning</prosody> to you.'}
        )
    assert r.status_code == 200, r.text
    t = r.json()
    assert t["speaker"] == "default" and t["fps"] == 25 and t["duration"] > 0.5
    assert [w["label"] for w in t["words"]] == ["good", "morning", "to", "you"]
    assert all(set(p) == {"label", "start", "end", "viseme"} and 1 <= p["viseme"] <= 22 for p in t["phones"])
    assert t["phones"][-1]["end"] <= t["duration"] + 1e-6
    cues = t["mouth_cues"]["mouthCues"]
    assert cues and {c["value"] for c in cues} <= SHAPES and cues[0]["start"] == 0
    frames = t["timeline"]["frames"]
    assert len(frames) == round(t["duration"] * t["fps"])
    assert {"phone", "row", "utterance", "expression", "tagged_expression", "target_cost"} <= set(frames[0])
    assert "smile" in {f["tagged_expression"] for f in frames}
    assert {"segments", "junctions", "costs", "expression_switches"} <= set(t["timeline"])


@pytest.mark.parametrize("headers", [{}, {"Authorization": "Bearer wrong"}, {"Authorization": TOKEN},
                                     {"Authorization": f"Basic {TOKEN}"}, {"Authorization": f"Bearer {TOKEN}x"}])  # fmt: skip
def test_a_missing_or_wrong_token_is_refused_on_every_route(server: Server, headers: dict):
    body = {"text": "Hello."}
    with httpx.Client(base_url=server.url, headers=headers, timeout=30) as c:
        for r in (c.get("/healthz"), c.get("/v1/speakers"), c.get("/docs"), c.get("/openapi.json"),
                  c.post("/v1/say", json=body), c.post("/v1/timeline", json=body), c.get("/nothing")):  # fmt: skip
            assert r.status_code == 401, (r.request.url, r.text)
            assert r.headers["www-authenticate"].startswith("Bearer") and "token" in r.json()["detail"]
    assert_alive(server)


def test_the_demo_page_needs_no_token_and_everything_else_still_does(server: Server):
    """``GET /`` is the page (no secret, no data: it asks for the token); nothing else is open."""
    with server.client(auth=False) as c:
        r = c.get("/")
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert "<title>talkinghead — live demo</title>" in r.text and TOKEN not in r.text
        policy = r.headers["content-security-policy"]
        assert "default-src 'none'" in policy and "connect-src 'self'" in policy and "'sha256-" in policy
        assert r.headers["cache-control"] == "no-store" and r.headers["referrer-policy"] == "no-referrer"
        assert c.get("/", params={"token": "x"}).status_code == 200  # the same page
        for refused in (c.get("/v1/speakers"), c.head("/"), c.post("/", json={}), c.get("/index.html"),
                        c.get("/healthz")):  # fmt: skip
            assert refused.status_code == 401, (refused.request.method, refused.request.url)
    with server.client() as c:
        assert c.get("/").text == r.text and c.get("/v1/speakers").status_code == 200
    line = [x for x in server.log_lines() if x.get("path") == "/" and x["status"] == 200][-1]
    assert line["method"] == "GET"


@pytest.mark.parametrize(
    "name", ["../x", "/etc", "..", "default/../../etc/passwd", str(Path(__file__).parent), "", "x" * 500]
)  # a real folder among them: this test's own
def test_a_speaker_name_is_one_of_the_configured(server: Server, name: str):
    with server.client() as c:
        for route in ("/v1/say", "/v1/timeline"):
            r = c.post(route, json={"text": "Hello.", "speaker": name})
            assert r.status_code == 404, r.text
            assert "the speakers here are: default" in r.json()["detail"]
    assert_alive(server)


def test_oversize_text_and_body_are_refused(server: Server):
    with server.client() as c:
        for route in ("/v1/say", "/v1/timeline"):
            r = c.post(route, json={"text": "a " * MAX_TEXT})
            assert r.status_code == 413 and f"at most {MAX_TEXT}" in r.json()["detail"]
            assert_alive(server)
            r = c.post(
                route,
                content=b'{"text": "' + b"a" * 200_000 + b'"}',
                headers={"content-type": "application/json"},
            )
            assert r.status_code == 413 and "bytes" in r.json()["detail"]
            assert_alive(server)
            r = c.post(
                route, content=iter([b'{"text": "Hello."}']), headers={"content-type": "application/json"}
            )
            assert r.status_code == 411 and "Content-Length" in r.json()["detail"]  # a chunked body
            assert_alive(server)


@pytest.mark.parametrize(
    ("body", "words"),
    [
        (b'{"text": "Hello', "not valid JSON"),
        (b"not json at all", "not valid JSON"),
        (b'["Hello"]', "body"),
        (b"{}", "text: Field required"),
        (b'{"text": 5}', "text: "),
        (b'{"text": "Hello.", "format": "avi"}', "format: "),
        (b'{"text": "Hello.", "voice": "x"}', "voice: Extra inputs"),
        (b'{"text": "   "}', "empty"),
    ],
)
def test_malformed_json_is_a_422(server: Server, body: bytes, words: str):
    with server.client() as c:
        for route in ("/v1/say", "/v1/timeline"):
            r = c.post(route, content=body, headers={"content-type": "application/json"})
            assert r.status_code == 422, (route, r.text)
            detail = r.json()["detail"]
            assert isinstance(detail, str) and words in detail and "Traceback" not in detail
    assert_alive(server)


@pytest.mark.parametrize(
    ("text", "line", "column"),
    [
        ('Hello <prosody expression="smile">there', 1, 7),
        ('Hello.\nNice <prosody rate="fast">to</prosody> meet you.', 2, 6),
        ("Hello <break time=>there", 1, 7),
        ("Hello </prosody> there", 1, 7),
    ],
)
def test_malformed_tags_are_a_422_with_their_line_and_column(
    server: Server, text: str, line: int, column: int
):
    with server.client() as c:
        for route in ("/v1/say", "/v1/timeline"):
            r = c.post(route, json={"text": text})
            assert r.status_code == 422, r.text
            got = r.json()
            assert (got["line"], got["column"]) == (line, column), got
            assert got["detail"].startswith(f"line {line}, column {column}: ")
    assert_alive(server)


def test_what_the_speaker_cannot_show_is_a_422_naming_what_it_has(server: Server):
    with server.client() as c:
        for route in ("/v1/say", "/v1/timeline"):
            r = c.post(route, json={"text": 'Hello <prosody expression="grin">there</prosody>.'})
            assert r.status_code == 422 and "grin" in r.json()["detail"] and "smile" in r.json()["detail"], (
                r.text
            )
    assert_alive(server)


def test_a_full_queue_answers_503_with_retry_after(server: Server):
    text = (
        f"{SECRET_WORD} is an island. It lies off the coast of east Africa. Many boats sail there every day."
    )
    results: list[httpx.Response] = []
    ready = threading.Barrier(3)

    def call() -> None:
        with server.client() as c:
            ready.wait()
            results.append(c.post("/v1/say", json={"text": text}))

    threads = [threading.Thread(target=call) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    codes = sorted(r.status_code for r in results)
    assert codes == [200, 503, 503], [r.text for r in results]
    for r in results:
        if r.status_code == 503:
            assert int(r.headers["retry-after"]) >= 1 and "try again" in r.json()["detail"]
    assert_alive(server)
    with server.client() as c:  # the slot is free again
        assert c.post("/v1/timeline", json={"text": "Hello."}).status_code == 200


def test_the_log_is_one_json_line_per_request_without_texts(server: Server):
    with server.client() as c:
        c.post("/v1/timeline", json={"text": f"Say {SECRET_WORD}."})
        c.get("/nothing")
    for _ in range(100):  # a request's line is written once its answer has gone out: wait for it
        requests = [x for x in server.log_lines() if x.get("message") == "request"]
        if requests and requests[-1]["path"] == "/nothing":
            break
        time.sleep(0.05)
    log = server.log.read_text()
    assert SECRET_WORD not in log and TOKEN not in log
    assert requests[-1]["path"] == "/nothing" and requests[-1]["status"] == 404
    assert requests[-2]["path"] == "/v1/timeline" and requests[-2]["text_chars"] == len(f"Say {SECRET_WORD}.")
    assert all({"method", "path", "status", "ms", "time", "level"} <= set(x) for x in requests)


def test_webm_is_vp9_and_opus(server: Server, tmp_path: Path):
    with server.client() as c:
        r = c.post("/v1/say", json={"text": "Hello there.", "format": "webm"})
    assert r.status_code == 200, r.text
    assert r.headers["content-type"] == "video/webm"
    video = tmp_path / "hello.webm"
    video.write_bytes(r.content)
    with av.open(str(video)) as f:
        assert f.format.name.startswith("matroska")
        assert (
            f.streams.video[0].codec_context.name == "vp9" and f.streams.audio[0].codec_context.name == "opus"
        )
        frames = sum(1 for _ in f.decode(video=0))
    assert frames == int(r.headers["x-frames"])


def test_bad_serve_options_exit_2(capsys, tmp_path):
    assert main(["serve", "--workers", "2", "--queue", "1"]) == 2
    assert "--queue 1 is less than --workers 2" in capsys.readouterr().err
    assert main(["serve", "--speaker", "anna"]) == 2
    assert "NAME=DIR" in capsys.readouterr().err
    assert main(["serve", "--speaker", f"../x={tmp_path}"]) == 2
    assert "a name is" in capsys.readouterr().err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        assert main(["serve", "--port", str(taken.getsockname()[1])]) == 2
        assert "choose another --port" in capsys.readouterr().err


@pytest.fixture(scope="module")
def grid4_server(tmp_path_factory, grid4_speaker: Path) -> Iterator[Server]:
    folder = tmp_path_factory.mktemp("serve-grid4")
    yield from start_server(folder, "--speaker", f"grid4={grid4_speaker}", "--no-default")


def test_a_configured_database_is_served_by_its_name(
    grid4_server: Server, grid4_speaker: Path, tmp_path: Path
):
    with grid4_server.client(auth=False) as c:
        (spk,) = c.get("/v1/speakers").json()["speakers"]
        assert spk["name"] == "grid4" and spk["utterances"] == 4
        r = c.post("/v1/say", json={"text": "Place blue at a one soon."})
        assert r.status_code == 200, r.text
        (tmp_path / "grid4.mp4").write_bytes(r.content)
        with av.open(str(tmp_path / "grid4.mp4")) as f:
            assert sum(1 for _ in f.decode(video=0)) == int(r.headers["x-frames"])
        r = c.post("/v1/timeline", json={"text": "Bin blue.", "speaker": "default"})
        assert r.status_code == 404 and "the speakers here are: grid4" in r.json()["detail"]
        r = c.post("/v1/timeline", json={"text": "Bin blue.", "speaker": str(grid4_speaker)})
        assert r.status_code == 404
        assert {
            f["utterance"]
            for f in c.post("/v1/timeline", json={"text": "Bin blue."}).json()["timeline"]["frames"]
        }
    assert_alive(grid4_server)


class BrokenSpeakers:
    """Stands in for :class:`~talkinghead.app.service.Speakers`: a bug in every use of a speaker."""

    names = ("default",)

    def get(self, name: str):
        raise RuntimeError("/secret/path/speaker.json is broken")

    def describe(self):
        raise KeyError("/secret/path")


def test_a_bug_is_a_500_without_internals_and_its_traceback_goes_to_the_log(caplog):
    from talkinghead.server.api import Limits, create_app

    async def calls() -> list[httpx.Response]:
        transport = httpx.ASGITransport(
            app=create_app(BrokenSpeakers(), Limits()), raise_app_exceptions=False
        )
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as c:
            return [await c.get("/v1/speakers"), await c.post("/v1/say", json={"text": "Hello."}),
                    await c.get("/healthz")]  # fmt: skip

    *bad, health = asyncio.run(calls())
    for r in bad:
        assert r.status_code == 500
        assert r.json() == {"detail": "internal error; the server's log has the details"}
    assert health.status_code == 200
    failed = [r for r in caplog.records if r.getMessage() == "request failed"]
    assert len(failed) == 2 and failed[1].fields["error"] == "RuntimeError" and failed[1].exc_info


def test_the_queue_admits_its_capacity_and_frees_slots():
    from talkinghead.server.queue import Busy, RenderQueue

    q = RenderQueue(workers=1, capacity=2)
    gate = threading.Event()
    first, second = q.submit(gate.wait, 10), q.submit(lambda: 7)
    time.sleep(0.05)  # the first is running
    with pytest.raises(Busy) as busy:
        q.submit(lambda: 0)
    assert busy.value.retry_after >= 1 and q.status()["waiting"] == 1
    gate.set()
    assert first.result(5) is True and second.result(5) == 7
    time.sleep(0.05)
    assert q.status() == {"running": 0, "waiting": 0, "capacity": 2, "workers": 1}
    assert q.submit(lambda: 1).result(5) == 1
    q.close()


def test_sigterm_stops_the_server_cleanly_with_exit_0(tmp_path):
    """A service manager stops it with SIGTERM: it ends (open connections closed) with 0, no traceback."""
    servers = start_server(tmp_path, "--token", TOKEN)
    running = next(servers)
    running.process.send_signal(signal.SIGTERM)
    assert running.process.wait(30) == 0
    assert "Traceback" not in running.log.read_text()
    servers.close()


def test_what_the_server_loaded_is_kept_out_of_full_collections():
    import gc

    from talkinghead.server.run import settle_heap

    try:
        settle_heap()
        frozen = gc.get_freeze_count()
        assert frozen > 10_000  # the libraries at least
        gc.collect()
        assert gc.get_freeze_count() == frozen  # a collection leaves them be
    finally:
        gc.unfreeze()
