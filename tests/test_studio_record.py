"""The recording page end to end in real Chromium, with a fake camera and microphone fed from files.

The fake devices play a real GRID clip (``.y4m`` + ``.wav``) in a loop from the moment the page
opens the camera. The clip is padded with a still lead-in longer than the page's countdown, so every
take (the page is reloaded for each, which restarts the devices) holds the whole sentence.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from conftest import data_path
from talkinghead.analysis.recordings import read_grid_align
from talkinghead.speech.audio import Audio, load_audio, write_wav
from talkinghead.studio.plan import Take, write_plan
from talkinghead.studio.record import create_app
from talkinghead.studio.session import MANIFEST_NAME, Session
from talkinghead.vision.video import probe, read_frames

CHROMIUM = Path("/usr/bin/chromium")
BASE_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
CLIP = "bbaf2n"
LEAD, TAIL = 2.0, 1.0  # seconds of still picture and silence around the clip in the fake devices
COUNTDOWN = 1


@pytest.fixture(scope="module")
def playwright():
    if not CHROMIUM.exists():
        pytest.skip(f"needs Debian's chromium at {CHROMIUM} (apt install chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        yield pw


def write_y4m(path: Path, frames: list[np.ndarray], fps: int) -> None:
    """Frames as a YUV4MPEG2 file (text header, then ``FRAME`` + I420 planes), Chromium's fake camera format."""
    h, w = frames[0].shape[:2]
    with open(path, "wb") as fh:
        fh.write(f"YUV4MPEG2 W{w} H{h} F{fps}:1 Ip A1:1 C420jpeg\n".encode())
        for img in frames:
            fh.write(b"FRAME\n" + cv2.cvtColor(img, cv2.COLOR_RGB2YUV_I420).tobytes())


def fake_devices(root: Path, clip: Path, silent: bool = False) -> tuple[Path, Path]:
    """A fake camera (.y4m) and microphone (.wav): the clip between a still lead-in and tail."""
    frames = list(read_frames(clip))
    fps = round(probe(clip).fps)
    video = [frames[0]] * round(LEAD * fps) + frames + [frames[-1]] * round(TAIL * fps)
    write_y4m(root / "cam.y4m", video, fps)
    sound = load_audio(clip, rate=48_000)
    total = round(len(video) / fps * sound.rate)
    lead = np.zeros(round(LEAD * sound.rate), np.float32)
    samples = np.concatenate([lead, sound.samples])[:total]
    samples = np.pad(samples, (0, total - len(samples)))
    write_wav(Audio(np.zeros_like(samples) if silent else samples, sound.rate), root / "mic.wav")
    return root / "cam.y4m", root / "mic.wav"


def chromium_args(cam: Path, mic: Path, allow: bool = True) -> list[str]:
    fake = [
        "--use-fake-device-for-media-stream",
        f"--use-file-for-fake-video-capture={cam}",
        f"--use-file-for-fake-audio-capture={mic}",
    ]
    return BASE_ARGS + fake + (["--use-fake-ui-for-media-stream"] if allow else [])


@contextlib.contextmanager
def running_server(session: Session) -> Iterator[str]:
    """A real uvicorn server on a free port in a thread; yields its URL."""
    import uvicorn

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(create_app(session), host="127.0.0.1", port=port, log_level="warning")
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the studio server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}/"
    finally:
        server.should_exit = True
        thread.join(timeout=10)


def open_page(page, url: str) -> str:
    """Load the page and wait until it has the camera (or says why not); returns its state."""
    page.goto(f"{url}?countdown={COUNTDOWN}")
    page.wait_for_function(
        "['ready', 'done', 'nocamera', 'error'].includes(document.body.dataset.state)", timeout=20_000
    )
    return page.evaluate("document.body.dataset.state")


def record_current_take(page) -> str:
    """Press Record and wait until the take is saved or refused; returns the page's state."""
    page.click("#record")
    page.wait_for_function("document.body.dataset.state === 'recording'", timeout=15_000)
    page.wait_for_function("['saved', 'done', 'error'].includes(document.body.dataset.state)", timeout=60_000)
    return page.evaluate("document.body.dataset.state")


def grid_takes(clip: Path) -> list[Take]:
    text = read_grid_align(clip.with_suffix(".align"))
    seconds = round(probe(clip).duration + 1.5, 1)
    return [
        Take(f"t-{e}", f"t-{e}.mp4", text, e, "speech", f"Read it ({e}).", seconds)
        for e in ("neutral", "smile", "smile_after")
    ]


def test_three_takes_recorded_in_chromium_then_built(tmp_path, playwright):
    import pyarrow.parquet as pq

    from talkinghead.analysis.build import build_speaker
    from talkinghead.analysis.settings import BuildSettings

    clip = data_path("grid_s1", "train", f"{CLIP}.mpg")
    cam, mic = fake_devices(tmp_path, clip)
    takes = grid_takes(clip)
    session = Session(write_plan(takes, tmp_path / "plan.jsonl"), tmp_path / "session")
    browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=chromium_args(cam, mic))
    try:
        page = browser.new_page()
        with running_server(session) as url:
            for i, take in enumerate(takes):
                assert open_page(page, url) == "ready"  # a reload restarts the fake devices
                assert take.id in page.text_content("#take-title")  # the first take not yet recorded
                assert page.text_content("#prompt") == take.text
                expected = {"neutral": "Neutral", "smile": "Smile while", "smile_after": "smile after"}
                assert expected[take.expression] in page.text_content("#instruction")
                state = record_current_take(page)
                assert state == ("done" if i == 2 else "saved"), page.text_content("#status")
                assert f"Saved take {take.id}" in page.text_content("#status")
            assert "3 of 3 takes recorded" in page.text_content("#progress")
    finally:
        browser.close()

    folder = session.folder
    for take in takes:
        info = probe(folder / take.video)
        assert info.fps == 25.0 and info.has_audio and (info.width, info.height) == (360, 288)
        assert abs(info.duration - take.seconds) < 0.3
        assert (folder / take.video).with_suffix(".txt").read_text().strip() == take.text

    settings = BuildSettings(aam_training=20, aam_max_iter=4, pca_components=16)
    report = build_speaker(
        [folder / MANIFEST_NAME], tmp_path / "spk", settings=settings, workers=1, progress=False
    )
    assert report.utterances == 3 and not report.skipped, report.skipped
    frames = pq.read_table(
        tmp_path / "spk" / "frames.parquet", columns=["utterance", "expression", "phone", "valid"]
    )
    rows = frames.to_pydict()
    labels = {u: set() for u in rows["utterance"]}
    for u, e in zip(rows["utterance"], rows["expression"], strict=True):
        labels[u].add(e)
    # a smile_after take is neutral while speaking and smiling after (the build labels frames)
    assert labels == {"t-neutral": {"neutral"}, "t-smile": {"smile"}, "t-smile_after": {"neutral", "smile"}}
    assert np.mean(rows["valid"]) > 0.9  # the face is found in the recorded takes
    spoken = {p for p in rows["phone"] if p != "sil"}
    assert {"b", "l", "uw", "n"} <= spoken  # "bin blue …" was aligned in the recorded sound


def test_denied_camera_permission_is_explained(tmp_path, playwright):
    clip = data_path("grid_s1", "train", f"{CLIP}.mpg")
    cam, mic = fake_devices(tmp_path, clip)
    session = Session(write_plan(grid_takes(clip), tmp_path / "plan.jsonl"), tmp_path / "session")
    browser = playwright.chromium.launch(
        executable_path=str(CHROMIUM), args=chromium_args(cam, mic, allow=False)
    )
    try:
        context = browser.new_context(permissions=[])
        page = context.new_page()
        with running_server(session) as url:
            assert open_page(page, url) == "nocamera"
            status = page.text_content("#status")
            assert "permission was denied" in status and "reload" in status
            assert page.is_disabled("#record")
    finally:
        browser.close()
    assert sorted(p.name for p in session.folder.iterdir()) == ["plan.jsonl"]


@pytest.mark.slow
def test_a_silent_microphone_take_is_refused_and_can_be_redone(tmp_path, playwright):
    clip = data_path("grid_s1", "train", f"{CLIP}.mpg")
    cam, mic = fake_devices(tmp_path, clip, silent=True)
    session = Session(write_plan(grid_takes(clip), tmp_path / "plan.jsonl"), tmp_path / "session")
    browser = playwright.chromium.launch(executable_path=str(CHROMIUM), args=chromium_args(cam, mic))
    try:
        page = browser.new_page()
        with running_server(session) as url:
            assert open_page(page, url) == "ready"
            assert record_current_take(page) == "error"
            status = page.text_content("#status")
            assert "t-neutral was not saved" in status and "silent" in status and "record it again" in status
            assert page.is_enabled("#record") and page.text_content("#record") == "Record"
            assert "t-neutral" in page.text_content("#take-title")  # still the current take, to redo
    finally:
        browser.close()
    assert sorted(p.name for p in session.folder.iterdir()) == ["plan.jsonl"]
