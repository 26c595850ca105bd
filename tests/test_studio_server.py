"""The recording server without a browser: session folders, take conversion, and bad uploads (4xx)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest
from fastapi.testclient import TestClient

from talkinghead.errors import InputError
from talkinghead.export.video import write_video
from talkinghead.speech.audio import Audio, load_audio
from talkinghead.studio.convert import constant_rate, exactly, fit_length
from talkinghead.studio.plan import Take, write_plan
from talkinghead.studio.record import check_port, create_app, upload_suffix
from talkinghead.studio.session import MANIFEST_NAME, PLAN_NAME, Session, prepare_folder
from talkinghead.vision.video import probe, read_frames

TAKES = [
    Take("one", "one.mp4", "Hello there.", "neutral", "speech", "Read it.", 2.0),
    Take("two", "two.mp4", "Hello there.", "smile", "speech", "Smile.", 2.0),
    Take("talk", "talk.mp4", None, "neutral", "conversation", "Talk freely.", 5.0),
]


def _clip(path, seconds=1.2, fps=30.0, audio="tone"):
    """A real MP4 (H.264 + AAC, as a browser may record) with moving pictures and a sound track."""
    n = round(seconds * fps)
    frames = [np.full((48, 64, 3), 10 + 7 * i, np.uint8) for i in range(n)]
    sound = None
    if audio is not None:
        t = np.arange(round(seconds * 48_000)) / 48_000
        samples = 0.3 * np.sin(2 * np.pi * 440 * t) if audio == "tone" else np.zeros_like(t)
        sound = Audio(samples.astype(np.float32), 48_000)
    write_video(path, frames, fps, sound)
    return path.read_bytes()


@pytest.fixture
def plan(tmp_path):
    return write_plan(TAKES, tmp_path / "plan.jsonl")


@pytest.fixture
def client(tmp_path, plan):
    session = Session(plan, tmp_path / "session")
    return TestClient(create_app(session)), session


def test_page_and_session_are_served(client):
    c, session = client
    page = c.get("/")
    assert page.status_code == 200 and "studio.js" in page.text
    js = c.get("/static/studio.js")
    assert js.status_code == 200 and "MediaRecorder.isTypeSupported" in js.text
    assert c.get("/static/studio.css").status_code == 200
    data = c.get("/api/session").json()
    assert [t["id"] for t in data["takes"]] == ["one", "two", "talk"]
    assert data["recorded"] == 0 and data["takes"][0]["instruction"] == "Read it."
    assert sorted(p.name for p in session.folder.iterdir()) == [PLAN_NAME]


def test_a_take_is_saved_at_a_constant_rate_with_transcript_and_manifest(tmp_path, client):
    c, session = client
    body = _clip(tmp_path / "take.mp4", seconds=1.2, fps=30.0)
    r = c.post("/api/takes/one", content=body, headers={"Content-Type": "video/mp4"})
    assert r.status_code == 200, r.text
    out = session.folder / "one.mp4"
    info = probe(out)
    assert info.fps == 25.0 and info.has_audio and r.json()["frames"] == 30
    assert len(list(read_frames(out))) == 30  # 1.2 s at 25 fps
    assert abs(load_audio(out).duration - 1.2) < 0.05
    assert (session.folder / "one.txt").read_text() == "Hello there.\n"
    rows = [json.loads(line) for line in (session.folder / MANIFEST_NAME).read_text().splitlines()]
    assert rows == [
        {"id": "one", "video": "one.mp4", "audio": None, "text": "Hello there.", "expression": "neutral",
         "kind": "speech"}
    ]  # fmt: skip
    # redo: the new take replaces the old one, the manifest still lists it once
    r = c.post(
        "/api/takes/one",
        content=_clip(tmp_path / "t2.mp4", seconds=2.0),
        headers={"Content-Type": "video/mp4"},
    )
    assert r.status_code == 200 and probe(out).frames == 50
    assert len((session.folder / MANIFEST_NAME).read_text().splitlines()) == 1
    # a conversation take has no transcript sidecar; the manifest keeps the plan's order
    assert c.post("/api/takes/talk", content=body, headers={"Content-Type": "video/mp4"}).status_code == 200
    assert not (session.folder / "talk.txt").exists()
    rows = [json.loads(line) for line in (session.folder / MANIFEST_NAME).read_text().splitlines()]
    assert [(r["id"], r["kind"], r["text"]) for r in rows] == [
        ("one", "speech", "Hello there."), ("talk", "conversation", None)
    ]  # fmt: skip
    assert [t["recorded"] for t in c.get("/api/session").json()["takes"]] == [True, False, True]


@pytest.mark.parametrize(
    ("make", "status", "message"),
    [
        (lambda p: _clip(p, audio=None), 422, "no sound track"),
        (lambda p: _clip(p, audio="silent"), 422, "silent"),
        (lambda p: b"this is not a video at all" * 10, 422, "not a readable video"),
        (lambda p: b"", 422, "empty"),
        (lambda p: _clip(p, seconds=0.2), 422, "only 0."),
    ],
)
def test_bad_takes_are_refused_and_nothing_is_written(tmp_path, client, make, status, message):
    c, session = client
    before = sorted(p.name for p in session.folder.iterdir())
    r = c.post("/api/takes/one", content=make(tmp_path / "bad.mp4"), headers={"Content-Type": "video/webm"})
    assert r.status_code == status and message in r.json()["detail"], r.text
    assert "take one" in r.json()["detail"]
    assert sorted(p.name for p in session.folder.iterdir()) == before  # no video, no temp file left
    assert c.get("/api/session").json()["recorded"] == 0


def test_unknown_take_is_404(tmp_path, client):
    c, _ = client
    r = c.post("/api/takes/nope", content=_clip(tmp_path / "a.mp4"), headers={"Content-Type": "video/mp4"})
    assert r.status_code == 404 and "no take 'nope'" in r.json()["detail"]


def test_session_folder_is_new_empty_or_this_plans(tmp_path, plan):
    assert prepare_folder(tmp_path / "new", TAKES) == tmp_path / "new"
    assert (tmp_path / "new" / PLAN_NAME).is_file()
    empty = tmp_path / "empty"
    empty.mkdir()
    prepare_folder(empty, TAKES)
    # resume: the same plan again is fine, and what was recorded is known
    session = Session(plan, tmp_path / "new")
    (session.folder / "one.mp4").write_bytes(b"recorded before")
    assert Session(plan, tmp_path / "new").status()["recorded"] == 1
    assert (session.folder / "one.mp4").read_bytes() == b"recorded before"


def test_session_folder_refusals_touch_nothing(tmp_path, plan):
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match=r"holds other files \(notes.txt\)"):
        Session(plan, other)
    assert sorted(p.name for p in other.iterdir()) == ["notes.txt"]
    prepare_folder(tmp_path / "s", TAKES[:1])
    with pytest.raises(InputError, match="another plan"):
        Session(plan, tmp_path / "s")
    assert (tmp_path / "s" / PLAN_NAME).read_text().count("\n") == 1
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match="is a file"):
        Session(plan, f)
    with pytest.raises(InputError, match="does not exist"):
        Session(plan, tmp_path / "missing" / "s")


def test_cli_record_refuses_a_folder_with_other_files(tmp_path, plan, capsys):
    from talkinghead.cli import main

    other = tmp_path / "other"
    other.mkdir()
    (other / "a.mp4").write_bytes(b"someone's video")
    assert main(["studio", "record", str(plan), "-o", str(other), "--no-browser"]) == 2
    assert "holds other files (a.mp4)" in capsys.readouterr().err
    assert (other / "a.mp4").read_bytes() == b"someone's video" and len(list(other.iterdir())) == 1


def test_port_in_use_is_refused():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        with pytest.raises(InputError, match="choose another --port"):
            check_port("127.0.0.1", s.getsockname()[1])


def test_constant_rate_holds_the_last_frame_and_fits_the_sound():
    frames = [(0.0, "a"), (0.05, "b"), (0.2, "c"), (0.45, "d")]
    assert list(constant_rate(iter(frames), 10.0, 0.0)) == ["a", "b", "c", "c", "c", "d"]
    assert list(constant_rate(iter(frames[1:]), 10.0, 0.0)) == ["b", "b", "c", "c", "c", "d"]
    assert list(exactly(iter("abc"), 5)) == list("abccc") and list(exactly(iter("abc"), 2)) == list("ab")
    sound = Audio(np.ones(100, np.float32), 100)
    fitted = fit_length(sound, 0.1, 0.5)
    assert len(fitted.samples) == 50 and fitted.samples[:10].sum() == 0 and fitted.samples[10:].all()
    assert len(fit_length(sound, 0.0, 2.0).samples) == 200
    assert upload_suffix("video/webm;codecs=vp9,opus") == ".webm" and upload_suffix("video/mp4") == ".mp4"


def test_cli_record_serves_the_page(tmp_path, plan):
    import subprocess
    import sys
    import time
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cmd = [sys.executable, "-m", "talkinghead.cli", "studio", "record", str(plan), "-o", str(tmp_path / "s"),
           "--port", str(port), "--no-browser"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/session", timeout=2) as r:
                    data = json.loads(r.read())
                break
            except OSError:
                assert proc.poll() is None and time.monotonic() < deadline, "the server did not start"
                time.sleep(0.2)
        assert [t["id"] for t in data["takes"]] == ["one", "two", "talk"]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as r:
            assert b"talkinghead studio" in r.read()
    finally:
        proc.terminate()
        _, err = proc.communicate(timeout=10)
    assert f"http://localhost:{port}/" in err and "talkinghead build" in err
    assert (tmp_path / "s" / PLAN_NAME).is_file()
