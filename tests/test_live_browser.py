"""The embedding example (``tests/live_embed.html``: offer/answer and the control WebSocket, as the
README shows it) in Debian's Chromium against a real ``talkinghead serve``: the page is served on the
server's origin (Playwright answers its one URL), the picture plays and the events come."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest

from test_server import TOKEN, Server, start_server

CHROMIUM = Path("/usr/bin/chromium")
PAGE = Path(__file__).with_name("live_embed.html")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--autoplay-policy=no-user-gesture-required",
        "--disable-features=LocalNetworkAccessChecks"]  # fmt: skip
"""``LocalNetworkAccessChecks``: a page Playwright answers counts as public, so its WebSocket to
127.0.0.1 would be blocked; a page the server itself serves is not."""


@pytest.fixture(scope="module")
def live(tmp_path_factory) -> Iterator[Server]:
    if not CHROMIUM.exists():
        pytest.skip(f"needs Debian's chromium at {CHROMIUM} (apt install chromium)")
    yield from start_server(tmp_path_factory.mktemp("live-browser"), "--token", TOKEN, "--sessions", "1")


def test_the_embedding_example_plays_and_speaks_in_chromium(live: Server):
    sync_api = pytest.importorskip("playwright.sync_api")
    html = PAGE.read_text().replace('"TOKEN"', json.dumps(TOKEN))
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page()
            logs: list[str] = []
            page.on("console", lambda m: logs.append(m.text))
            page.route(
                f"{live.url}/embed.html", lambda route: route.fulfill(body=html, content_type="text/html")
            )
            page.goto(f"{live.url}/embed.html")
            events = lambda: [json.loads(t) for t in logs if t.startswith("{")]  # noqa: E731
            page.wait_for_function("() => document.getElementById('head').videoWidth > 0", timeout=30_000)
            size = page.evaluate("() => [head.videoWidth, head.videoHeight]")
            assert size == [320, 352]
            before = page.evaluate("() => head.getVideoPlaybackQuality().totalVideoFrames")
            page.wait_for_timeout(2000)
            after = page.evaluate("() => head.getVideoPlaybackQuality().totalVideoFrames")
            assert 35 <= after - before <= 60, (before, after)  # about 25 a second
            assert any(e["event"] == "ready" for e in events())
            page.click("#say")
            for _ in range(100):
                if any(e["event"] == "finished" for e in events()):
                    break
                page.wait_for_timeout(100)
            kinds = [e["event"] for e in events()]
            assert kinds[kinds.index("queued") :] == ["queued", "started", "word", "word", "finished"], kinds
        finally:
            browser.close()


def test_the_readme_shows_this_very_page():
    """The README's embedding snippet is the page the test above runs, so it stays true."""
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    block = readme.split("```html\n", 1)[1].split("```", 1)[0]
    assert block == PAGE.read_text()
