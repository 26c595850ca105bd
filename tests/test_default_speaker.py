"""The built-in default speaker (studio.default): where it is cached, when it is (re)built, how an
interruption is survived, and (slow) ``say`` on it end to end, measured on the output video."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from talkinghead.errors import InputError
from talkinghead.studio import default

TEXT = "Hello, I am the default speaker."


def test_cache_root_precedence(tmp_path, monkeypatch):
    monkeypatch.setenv(default.ENV_CACHE, str(tmp_path / "env"))
    assert default.cache_root(tmp_path / "arg") == tmp_path / "arg"
    assert default.cache_root() == tmp_path / "env"
    monkeypatch.delenv(default.ENV_CACHE)
    import platformdirs

    assert default.cache_root() == Path(platformdirs.user_cache_dir("talkinghead"))


def test_session_size_from_the_environment(monkeypatch):
    monkeypatch.delenv(default.ENV_SENTENCES, raising=False)
    assert default.DefaultSession.from_env() == default.DefaultSession()
    monkeypatch.setenv(default.ENV_SENTENCES, "3")
    s = default.DefaultSession.from_env()
    assert (s.sentences, s.smile, s.smile_after, s.switch) == (3, 2, 2, 2)
    for bad in ("0", "many"):
        monkeypatch.setenv(default.ENV_SENTENCES, bad)
        with pytest.raises(InputError, match=default.ENV_SENTENCES):
            default.DefaultSession.from_env()


def test_cache_key_follows_settings_and_sentences():
    s = default.DefaultSession(sentences=2, smile=1, smile_after=1)
    k = default.cache_key(s, ["A.", "B."])
    assert k == default.cache_key(s, ["A.", "B."])
    assert k != default.cache_key(s, ["A.", "C."])
    assert k != default.cache_key(default.DefaultSession(sentences=2, smile=0, smile_after=1), ["A.", "B."])


def test_session_sentences_come_from_the_corpus():
    from talkinghead.studio.corpus import SENTENCES

    chosen = default.session_sentences(default.DefaultSession(sentences=5))
    assert len(chosen) == 5 and len(set(chosen)) == 5 and set(chosen) <= set(SENTENCES)


class _Fakes:
    """Stand-ins for the two expensive steps, counting calls; ``fail_render`` interrupts one."""

    def __init__(self) -> None:
        self.renders = 0
        self.builds = 0
        self.fail_render = False

    def render_session(self, takes, folder, *, fps, seed, progress):
        self.renders += 1
        folder = Path(folder)
        folder.mkdir()
        (folder / "a.mp4").write_bytes(b"video")
        if self.fail_render:
            raise KeyboardInterrupt
        (folder / "session.timed.jsonl").write_text(
            json.dumps({"video": "a.mp4", "timing": "a.timing.json"}) + "\n"
        )
        (folder / "session.jsonl").write_text(json.dumps({"video": "a.mp4"}) + "\n")
        return folder / "session.jsonl"

    def build_speaker(self, inputs, out, *, workers, resume, progress):
        self.builds += 1
        assert Path(inputs[0]).is_file() and Path(inputs[0]).parent.name == "session"
        assert Path(inputs[0]).name == "session.timed.jsonl"  # the actor's exact timing, not the aligner's
        Path(out).mkdir(exist_ok=True)  # a rebuild replaces the old database, as the writer does
        (Path(out) / "speaker.json").write_text("{}")


@pytest.fixture
def fakes(monkeypatch):
    f = _Fakes()
    monkeypatch.setattr(default, "render_session", f.render_session)
    monkeypatch.setattr(default, "build_speaker", f.build_speaker)
    monkeypatch.setattr(default, "_usable", lambda p: (p / "speaker.json").is_file())
    return f


def test_built_once_then_cached_rebuild_forces(tmp_path, fakes):
    session = default.DefaultSession(sentences=2, smile=1, smile_after=1)
    lines: list[str] = []
    first = default.default_speaker(tmp_path, session=session, progress=False, notify=lines.append)
    assert (fakes.renders, fakes.builds) == (1, 1) and len(lines) == 1 and str(tmp_path) in lines[0]
    assert first.name == "speaker" and (first.parent / "session" / "session.jsonl").is_file()
    again = default.default_speaker(tmp_path, session=session, progress=False, notify=lines.append)
    assert again == first and (fakes.renders, fakes.builds) == (1, 1) and len(lines) == 1
    default.default_speaker(tmp_path, session=session, progress=False, rebuild=True)
    assert (fakes.renders, fakes.builds) == (2, 2)


def test_interrupted_render_leaves_no_session_and_is_redone(tmp_path, fakes):
    session = default.DefaultSession(sentences=2, smile=1, smile_after=1)
    fakes.fail_render = True
    with pytest.raises(KeyboardInterrupt):
        default.default_speaker(tmp_path, session=session, progress=False)
    keys = [p for p in (tmp_path / default.FOLDER).iterdir() if p.is_dir()]
    assert len(keys) == 1 and not (keys[0] / "session").exists() and not (keys[0] / "speaker").exists()
    fakes.fail_render = False
    speaker = default.default_speaker(tmp_path, session=session, progress=False)
    assert (speaker / "speaker.json").is_file() and fakes.renders == 2 and fakes.builds == 1


def test_another_version_replaces_the_old_cache(tmp_path, fakes):
    a = default.default_speaker(tmp_path, session=default.DefaultSession(sentences=2), progress=False)
    b = default.default_speaker(tmp_path, session=default.DefaultSession(sentences=3), progress=False)
    assert a != b and b.is_dir() and not a.parent.exists()


def test_unusable_cache_folder_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(InputError, match="TALKINGHEAD_CACHE"):
        default.default_speaker(blocker, session=default.DefaultSession(sentences=1), progress=False)


def test_cli_refuses_rebuild_default_with_a_speaker(tmp_path, capsys):
    from talkinghead.cli import main

    code = main(["say", TEXT, "--speaker", str(tmp_path), "--rebuild-default", "-o", str(tmp_path / "x.mp4")])
    assert code == 2 and "--rebuild-default" in capsys.readouterr().err
    assert not (tmp_path / "x.mp4").exists()


@pytest.mark.slow
def test_say_on_the_default_speaker_moves_the_mouth_with_the_speech(tmp_path, monkeypatch):
    """The acceptance check: ``say`` without ``--speaker`` builds the default speaker (a smaller
    session, same code path), and the output's inner-lip gap follows the speech energy and closes
    at every p/b/m; the second ``say`` reuses the cache."""
    from talkinghead.cli import main
    from talkinghead.studio.recovery import measure_lipsync

    monkeypatch.setenv(default.ENV_CACHE, str(tmp_path / "cache"))
    monkeypatch.setenv(default.ENV_SENTENCES, "6")
    out = tmp_path / "hello.mp4"
    assert main(["say", TEXT, "-o", str(out)]) == 0
    speakers = list((tmp_path / "cache" / default.FOLDER).glob("*/speaker/speaker.json"))
    assert len(speakers) == 1
    stamp = speakers[0].stat().st_mtime_ns
    out2, timeline = tmp_path / "again.mp4", tmp_path / "again.json"
    assert main(["say", TEXT, "-o", str(out2), "--timeline", str(timeline)]) == 0
    assert speakers[0].stat().st_mtime_ns == stamp  # cached, not rebuilt
    phones = [f["phone"] for f in json.loads(timeline.read_text())["frames"]]
    m = measure_lipsync(str(out2), TEXT, phones)
    assert m.valid > 0.95
    assert m.correlation > 0.4, m.correlation
    assert len(m.closed) >= 2 and m.closed.all(), m.bilabial_gaps
