"""The demo page at ``/`` (``server/demo.html``) in Debian's Chromium against a real ``talkinghead serve``
with a token and one live session: the token from the URL's fragment, the speaker picker, a tag button,
Speak (the stream plays, its frames change, its sound carries speech and rests silent, the page shows
the latency), a bad tag's line and column, Interrupt (silence soon after), and the ``/v1/say`` file
playing in the same page, Reconnect, and a second page told that the one session is taken. Loopback
only; the page is the one the server serves."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from test_live_browser import ARGS, CHROMIUM
from test_server import TOKEN, Server, start_server

MOUTH = (100, 185, 120, 70)
"""x, y, width, height of the default speaker's mouth and chin in the 320 × 352 picture ..."""
FACE = (80, 100, 160, 180)
"""... and of the face."""
OPEN = 10
"""Mean difference (of 255) of the mouth region from the resting one that is an open, speaking mouth."""
GRAB = """([x, y, w, h]) => {
  const c = document.createElement("canvas");
  c.width = live.videoWidth; c.height = live.videoHeight;
  const g = c.getContext("2d");
  g.drawImage(live, 0, 0);
  return Array.from(g.getImageData(x, y, w, h).data);
}"""
LISTEN = """async () => {
  // The stream's sound level every 25 ms (RMS of the last 2048 samples), with the page's clock.
  const ctx = new AudioContext();
  await ctx.resume();
  const analyser = ctx.createAnalyser();
  analyser.fftSize = 2048;
  ctx.createMediaStreamSource(live.srcObject).connect(analyser);
  const buf = new Float32Array(analyser.fftSize);
  window.levels = [];
  setInterval(() => {
    analyser.getFloatTimeDomainData(buf);
    let sum = 0;
    for (const x of buf) sum += x * x;
    window.levels.push([performance.now(), Math.sqrt(sum / buf.length)]);
  }, 25);
  return ctx.state;
}"""
AUDIO_HELD = """async () => {
  // Milliseconds of sound the browser has received and not played yet, and when: 20 ms a packet (aiortc sends 20 ms
  // of Opus in each), less the samples (48 kHz) played of them: all played but those made up to hide a
  // gap, with those dropped or added to catch up or slow down counted as played or not.
  const r = demo.session.pc.getReceivers().find((x) => x.track.kind === "audio");
  let held = null;
  (await r.getStats()).forEach((x) => {
    if (x.type !== "inbound-rtp") return;
    const played = x.totalSamplesReceived - x.concealedSamples - x.insertedSamplesForDeceleration
      + x.removedSamplesForAcceleration;
    held = 20 * x.packetsReceived - played / 48;
  });
  return [held, performance.now()];
}"""
SPEECH = 0.02
"""RMS (of full scale 1) above which the stream carries speech ..."""
SILENCE = 0.003
"""... below which it is silent (at rest, before any speech) ..."""
QUIET = 0.01
"""... and below which it is quiet (the codec's tail after an interrupted word: -40 dB)."""


@pytest.fixture(scope="module")
def served(tmp_path_factory) -> Iterator[Server]:
    if not CHROMIUM.exists():
        pytest.skip(f"needs Debian's chromium at {CHROMIUM} (apt install chromium)")
    yield from start_server(tmp_path_factory.mktemp("demo-page"), "--token", TOKEN, "--sessions", "1")


def events(page, kind: str) -> list[dict]:
    return page.evaluate(f"() => demo.events.filter((e) => e.event === {kind!r})")


def wait_events(page, kind: str, count: int, timeout: float = 20_000) -> dict:
    page.wait_for_function(
        f"() => demo.events.filter((e) => e.event === {kind!r}).length >= {count}", timeout=timeout
    )
    return events(page, kind)[count - 1]


def levels(page, start: float, end: float) -> np.ndarray:
    got = page.evaluate("() => window.levels")
    return np.array([rms for t, rms in got if start <= t <= end])


def mouth(page) -> np.ndarray:
    *_, w, h = MOUTH
    return np.array(page.evaluate(GRAB, list(MOUTH)), np.float64).reshape(h, w, 4)[..., :3]


def screenshot(page) -> tuple[bytes, np.ndarray]:
    """A screenshot of the page (PNG), and the video element in it (float BGR)."""
    png = page.screenshot()
    box = page.locator("#live").bounding_box()
    image = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR).astype(np.float64)
    x, y, w, h = (round(box[k]) for k in ("x", "y", "width", "height"))
    return png, image[y : y + h, x : x + w]


def region(video: np.ndarray, area: tuple[int, int, int, int]) -> np.ndarray:
    """``area`` (x, y, width, height in the 320 × 352 picture) of the video element's screenshot."""
    h, w = video.shape[:2]
    x, y, aw, ah = area
    return video[
        round(y * h / 352) : round((y + ah) * h / 352), round(x * w / 320) : round((x + aw) * w / 320)
    ]


def test_the_demo_page_speaks_measures_interrupts_and_plays_the_file(served: Server, tmp_path: Path):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1200, "height": 900})
            problems: list[str] = []
            page.on("pageerror", lambda e: problems.append(str(e)))
            page.on("console", lambda m: problems.append(m.text) if m.type == "error" else None)

            page.goto(f"{served.url}/#token=wrong")
            page.wait_for_function("() => /wrong token/.test(document.getElementById('status').textContent)")
            page.goto("about:blank")
            problems.clear()  # the console's note of the 401
            page.goto(f"{served.url}/#token={TOKEN}")
            page.wait_for_function("() => document.querySelectorAll('#speaker option').length > 0")
            assert page.locator("#speaker option").all_text_contents() == ["default"]
            assert page.title() == "talkinghead — live demo"

            tag_the_text(page)
            page.click("#connect")
            page.wait_for_function("() => live.videoWidth > 0", timeout=30_000)
            assert page.evaluate("() => [live.videoWidth, live.videoHeight]") == [320, 352]
            assert page.evaluate(LISTEN) == "running"
            rested = rest(page, tmp_path)
            speak(page, tmp_path, rested)
            a_bad_tag_is_shown_with_its_line_and_column(page)
            interrupt(page)
            download(page)
            reconnect(page)
            assert not problems, problems
            a_second_page_hears_that_the_one_session_is_taken(browser, served)
        finally:
            browser.close()


def tag_the_text(page) -> None:
    """The smile button puts the tag around the selected words."""
    page.fill("#text", "Hello there. It is so nice to meet you.")
    page.evaluate("() => { const t = document.getElementById('text'); t.setSelectionRange(19, 38); }")
    page.click("button[data-tag=smile]")
    text = page.input_value("#text")
    assert text == 'Hello there. It is <prosody expression="smile">so nice to meet you</prosody>.'


def rest(page, tmp_path: Path) -> dict:
    """Two seconds of the resting head: about 25 frames a second, silence; its mouth and a screenshot."""
    page.wait_for_timeout(500)
    before = page.evaluate("() => [live.getVideoPlaybackQuality().totalVideoFrames, performance.now()]")
    page.wait_for_timeout(2000)
    after = page.evaluate("() => [live.getVideoPlaybackQuality().totalVideoFrames, performance.now()]")
    rate = (after[0] - before[0]) / ((after[1] - before[1]) / 1000)
    assert 18 <= rate <= 30, (before, after)  # about 25 a second
    quiet = levels(page, before[1], after[1])
    assert len(quiet) > 40 and quiet.max() < SILENCE, quiet.max()
    png, video = screenshot(page)
    (tmp_path / "resting.png").write_bytes(png)
    return {"mouth": mouth(page), "video": video}


def speak(page, tmp_path: Path, rested: dict) -> None:
    """Speak: the mouth moves, the sound is speech, a screenshot shows it, the latency is on the page."""
    page.click("#speak")
    started = wait_events(page, "started", 1)
    page.wait_for_timeout(300)
    first = mouth(page)
    page.wait_for_timeout(160)
    second = mouth(page)
    opened, shot = 0.0, None
    for _ in range(40):  # the screenshot when the mouth opens (a cheap look at it first)
        opened = max(opened, np.abs(mouth(page) - rested["mouth"]).mean())
        if opened > OPEN:
            shot = screenshot(page)
            break
        page.wait_for_timeout(30)
    assert shot is not None, f"the mouth never opened: {opened:.1f}"
    finished = wait_events(page, "finished", 1)
    assert not finished["interrupted"]
    assert np.abs(first - second).mean() > 1.0  # the picture moves while speaking
    assert np.abs(first - rested["mouth"]).mean() > 1.0
    loud = levels(page, started["received"] + 200, finished["received"])
    assert loud.max() > SPEECH, loud.max()

    png, video = shot
    (tmp_path / "speaking.png").write_bytes(png)
    assert region(video, FACE).std() > 20  # a face, not a blank
    moved = np.abs(region(video, MOUTH) - region(rested["video"], MOUTH)).mean()
    assert moved > 6, moved  # its mouth unlike the resting one: speaking

    page.wait_for_function("() => /^\\d+$/.test(document.getElementById('latency-last').textContent)")
    latency = int(page.inner_text("#latency-last"))
    assert 100 < latency < 5000, latency
    assert page.inner_text("#latency-count") == "1"
    log = page.inner_text("#log")
    assert "first video frame received (key)" in log and "roughly" not in log, log
    print(f"latency on the page: {latency} ms;", re.findall(r"latency .*", log))


def a_bad_tag_is_shown_with_its_line_and_column(page) -> None:
    page.fill("#text", 'Hello <prosody expression="smile">there')
    page.click("#speak")
    page.wait_for_function("() => /line 1, column 7/.test(document.getElementById('status').textContent)")
    assert page.get_attribute("#status", "class") == "error"


def interrupt(page) -> None:
    """Interrupt a long sentence: ``finished`` with ``interrupted`` within half a second, and the sound
    quiet once the browser has played what it had received by then (its jitter buffer: tens of ms while
    the stream keeps time; a second or more after the server's CPU was too busy to keep it and the stream
    caught up in a burst)."""
    page.fill("#text", "This is a rather long sentence, which goes on and on for quite a while, so that "
                       "there is plenty of time to interrupt it before it ends.")  # fmt: skip
    page.click("#speak")
    wait_events(page, "started", 2)
    page.wait_for_timeout(1200)
    at = page.evaluate("() => performance.now()")
    page.click("#interrupt")
    finished = wait_events(page, "finished", 2, timeout=3000)
    held, then = page.evaluate(AUDIO_HELD)
    assert finished["interrupted"] is True and finished["received"] - at < 500
    page.wait_for_timeout(held + 1500)
    assert levels(page, at - 800, at).max() > SPEECH  # it was speaking
    got = page.evaluate("() => window.levels")
    last = max((t for t, rms in got if t > at and rms >= QUIET), default=at)
    assert last - then < held + 300, (last - then, held)
    after = levels(page, last + 50, last + 1000)
    assert len(after) > 20 and after.max() < QUIET, after
    print(
        f"Interrupt: finished after {finished['received'] - at:.0f} ms, sound until {last - at:.0f} ms "
        f"(the browser held {held:.0f} ms at {then - at:.0f} ms)"
    )


def download(page) -> None:
    """Download video: ``/v1/say`` renders the text, the second video element plays it."""
    page.fill("#text", "Hello there.")
    page.click("#download")
    page.wait_for_function(
        "() => { const v = document.getElementById('file'); return v.readyState >= 2 && v.duration > 0; }",
        timeout=60_000,
    )
    t1 = page.evaluate("() => document.getElementById('file').currentTime")
    page.wait_for_timeout(400)
    t2 = page.evaluate("() => document.getElementById('file').currentTime")
    assert t2 > t1, (t1, t2)
    assert page.get_attribute("#file-link", "download") in ("talkinghead.mp4", "talkinghead.webm")


def reconnect(page) -> None:
    """Reconnect (what another speaker does too): the old session is ended first, so the one place is free."""
    old = page.evaluate("() => demo.session.id")
    page.click("#connect")
    page.wait_for_function(
        f"() => demo.session && demo.session.ready && demo.session.id !== {old!r} && live.videoWidth > 0",
        timeout=30_000,
    )
    assert page.inner_text("#latency-count") == "0"  # the median is the session's


def a_second_page_hears_that_the_one_session_is_taken(browser, served: Server) -> None:
    other = browser.new_page()
    other.goto(f"{served.url}/#token={TOKEN}")
    other.wait_for_function("() => document.querySelectorAll('#speaker option').length > 0")
    other.click("#connect")
    other.wait_for_function(
        "() => /all live sessions are taken/.test(document.getElementById('status').textContent)"
    )
    assert re.search(r"try again in \d+ s", other.inner_text("#status"))
    other.close()
