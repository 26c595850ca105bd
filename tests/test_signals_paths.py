"""The bad-input corpus of signals, output paths and disk errors (issue 19, items 3–6 and 10).

Every case runs the real ``talkinghead`` command in its own process and asserts its exit code, a
message naming the input, no traceback, no process left running and no file left behind (but the
documented resumable cache of an interrupted ``build``, ``.NAME.work``).

The full disk is real: a small tmpfs mounted for the test when it runs as root (ENOSPC); otherwise
each command runs under ``RLIMIT_FSIZE`` (its writes past the limit fail with EFBIG).
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from conftest import GRID4, grid_clip_folder

SAY_TEXT = (
    "Bin blue at f two now. Place red by b one soon. Lay green with a three again. "
    "Set white in u four please. Bin blue at f two now. Place red by b one soon."
)


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "talkinghead.cli", *args]


def run(*args: str, timeout: float = 120, **kw) -> subprocess.CompletedProcess:
    """The CLI in a fresh process, as a user runs it (stdout and stderr captured as text)."""
    return subprocess.run(cli(*args), capture_output=True, text=True, timeout=timeout, **kw)


def refused(proc: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit 2, every needle in the message, no traceback."""
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    for n in needles:
        assert n in proc.stderr, (n, proc.stderr)


def names(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


# -- processes -----------------------------------------------------------------------------------


def group_members(pgid: int) -> list[int]:
    """Live processes (not zombies) of the process group ``pgid``, read from /proc."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()  # after "pid (comm) "
        if fields[0] != "Z" and int(fields[2]) == pgid:
            out.append(int(d.name))
    return out


def pool_workers(pgid: int) -> list[int]:
    """The members of the process group ``pgid`` that are multiprocessing workers."""
    out = []
    for pid in group_members(pgid):
        with contextlib.suppress(OSError):
            if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes():
                out.append(pid)
    return out


def wait_for(condition: Callable[[], bool], seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.1)
    return condition()


@contextlib.contextmanager
def own_group(args: list[str], log: Path) -> Iterator[subprocess.Popen]:
    """The command started in a process group of its own, its stderr into ``log`` (a file: a pipe
    would stay open as long as any child holds it); whatever of the group is left when the block
    ends is killed, so a failing test leaves nothing running on the machine."""
    with open(log, "w") as err:
        proc = subprocess.Popen(args, start_new_session=True, stdout=subprocess.DEVNULL, stderr=err)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_sigterm_stops_build_with_its_workers(tmp_path):
    """Item 3: ``kill -TERM`` of a build ends it and every worker, and leaves only the work folder."""
    work = tmp_path / "w"
    work.mkdir()
    rec = grid_clip_folder(work, GRID4[:2])
    log = tmp_path / "stderr.txt"
    with own_group(cli("build", str(rec), "-o", str(work / "spk"), "--workers", "2"), log) as proc:
        assert wait_for(lambda: len(pool_workers(proc.pid)) >= 2, 90), "the workers never started"
        time.sleep(2)  # the workers are busy
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        left = wait_for(lambda: not group_members(proc.pid), 10)
    err = log.read_text()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert left, "processes of the build are still running"
    assert "Traceback" not in err and "interrupted" in err, err
    assert names(work) <= {"rec", ".spk.work"}
    assert not [p for p in (work / ".spk.work").rglob(".*")], "half-written cache files are left"


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_signal_during_say_leaves_no_temporary_file(tmp_path, grid4_speaker, signum):
    """Item 4: SIGTERM and SIGHUP end ``say`` mid-render like SIGINT: no ``.out.mp4.*.part.mp4``."""
    out = tmp_path / "out"
    out.mkdir()
    args = cli("say", SAY_TEXT, "--speaker", str(grid4_speaker), "-o", str(out / "out.mp4"))
    log = tmp_path / "stderr.txt"
    with own_group(args, log) as proc:
        assert wait_for(lambda: any(out.iterdir()) or proc.poll() is not None, 90)
        assert proc.poll() is None, "say ended before its video was begun"
        proc.send_signal(signum)
        proc.wait(timeout=60)
    err = log.read_text()
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "interrupted" in err, err
    assert names(out) == set()


# -- output paths ----------------------------------------------------------------------------------


def snapshot(folder: Path) -> dict[str, bytes | str]:
    """Every entry under ``folder``: a file's bytes, a link's target, a folder's mark."""
    out: dict[str, bytes | str] = {}
    for p in sorted(folder.rglob("*")):
        key = str(p.relative_to(folder))
        out[key] = f"-> {os.readlink(p)}" if p.is_symlink() else "dir" if p.is_dir() else p.read_bytes()
    return out


@pytest.fixture
def paths(tmp_path) -> Path:
    """A text, a fake speaker database, an empty recordings folder, a hard link, a folder link."""
    t = tmp_path / "t"
    t.mkdir()
    (t / "t.txt").write_text("Hello there.\n")
    (t / "spk").mkdir()
    (t / "spk" / "speaker.json").write_text('{"format_version": 1}\n')
    (t / "rec").mkdir()
    (t / "sub").mkdir()
    (t / "old.wav").write_bytes(b"RIFF old")
    os.link(t / "old.wav", t / "hard.json")
    (t / "here").symlink_to(t, target_is_directory=True)
    return t


SAME_FILE = [
    (["tts", "Hi", "-o", "T/a.wav", "--timing", "T/a.wav"], ["--timing T/a.wav", "-o T/a.wav"]),
    (["tts", "Hi", "-o", "T/a.wav", "--timing", "T/sub/../a.wav"], ["--timing", "same file"]),
    (["tts", "Hi", "-o", "T/a.wav", "--timing", "T/here/a.wav"], ["--timing", "same file"]),
    (["tts", "Hi", "-o", "T/old.wav", "--timing", "T/hard.json"], ["--timing", "same file"]),
    (["tts", "--text-file", "T/t.txt", "-o", "T/here/t.txt"], ["-o", "--text-file", "the input"]),
    (["align", "T/t.txt", "--text", "hi", "-o", "T/t.txt"], ["-o T/t.txt", "the input"]),
    (["say", "Hi", "--speaker", "T/spk", "-o", "T/out.mp4", "--timeline", "T/out.mp4"], ["--timeline", "same file"]),
    (["tts", "Hi", "-o", "T/o.wav", "--timing", "T/spk/speaker.json"], ["--timing", "of the speaker database"]),
    (["say", "Hi", "--speaker", "T/spk", "-o", "T/o.mp4", "--timeline", "T/spk/speaker.json"], ["--timeline", "of the speaker database"]),
    (["build", "T/rec", "-o", "T/spk/models"], ["-o", "of the speaker database"]),
    (["build", "T/spk/rec", "-o", "T/spk"], ["T/spk/rec", "replaces"]),
    (["evaluate", "--speaker", "T/spk", "T/rec", "--plots", "T/spk/models"], ["--plots", "of the speaker database"]),
]  # fmt: skip


@pytest.mark.parametrize(("args", "needles"), SAME_FILE, ids=[" ".join(a) for a, _ in SAME_FILE])
def test_outputs_that_coincide_or_overwrite_a_database_are_refused(paths, args, needles):
    """Item 5: an output that is another output, an input or a file of a speaker database is
    refused before any work (exit 2), and nothing is changed."""
    if args[:2] == ["build", "T/spk/rec"]:
        (paths / "spk" / "rec").mkdir()
    before = snapshot(paths)
    proc = run(*(a.replace("T/", f"{paths}/") for a in args), timeout=60)
    refused(proc, *(n.replace("T/", f"{paths}/") for n in needles))
    assert snapshot(paths) == before


# -- disk errors and long names --------------------------------------------------------------------

FREE = 32 * 1024
"""Bytes left on the full disk: less than any of the outputs below needs."""


class FullDisk:
    """A folder whose disk has only :data:`FREE` bytes left once :meth:`fill` ran: a 1 MB tmpfs
    filled up when the tests run as root (real ENOSPC), else a file-size limit of :data:`FREE` on
    the writing process (EFBIG), for a command (:attr:`preexec`) or in this one (:meth:`limited`)."""

    def __init__(self, path: Path, tmpfs: bool) -> None:
        self.path = path
        self.tmpfs = tmpfs

    def fill(self) -> None:
        if not self.tmpfs:
            return
        filler = self.path / "filler"
        with open(filler, "wb", buffering=0) as f, contextlib.suppress(OSError):
            while True:
                f.write(b"\0" * 4096)
        os.truncate(filler, max(0, filler.stat().st_size - FREE))

    @property
    def preexec(self) -> Callable[[], None] | None:
        return None if self.tmpfs else lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (FREE, FREE))

    @contextlib.contextmanager
    def limited(self) -> Iterator[None]:
        if self.tmpfs:
            yield
            return
        before = resource.getrlimit(resource.RLIMIT_FSIZE)
        resource.setrlimit(resource.RLIMIT_FSIZE, (FREE, before[1]))
        try:
            yield
        finally:
            resource.setrlimit(resource.RLIMIT_FSIZE, before)

    def left(self) -> set[str]:
        return names(self.path) - {"filler"}


@pytest.fixture
def disk(tmp_path) -> Iterator[FullDisk]:
    """A :class:`FullDisk` in ``tmp_path`` (not filled yet)."""
    path = tmp_path / "disk"
    path.mkdir()
    mount = ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(path)]
    if os.geteuid() == 0 and subprocess.run(mount, capture_output=True).returncode == 0:
        try:
            yield FullDisk(path, tmpfs=True)
        finally:
            subprocess.run(["umount", "-l", str(path)], check=True)
    else:
        yield FullDisk(path, tmpfs=False)


def test_full_disk_during_tts_and_say_is_a_clear_error(disk, grid4_speaker):
    """Item 6: a full disk while ``tts`` or ``say`` writes: exit 2, the path named, nothing left."""
    disk.fill()
    out = disk.path
    proc = run(
        "tts", SAY_TEXT, "-o", str(out / "a.wav"), "--timing", str(out / "a.json"), preexec_fn=disk.preexec
    )
    refused(proc, str(out / "a.wav"))
    assert disk.left() == set()
    proc = run("say", SAY_TEXT, "--speaker", str(grid4_speaker), "-o", str(out / "out.mp4"),
               preexec_fn=disk.preexec)  # fmt: skip
    refused(proc, str(out / "out.mp4"))
    assert disk.left() == set()


def test_full_disk_during_build_keeps_the_old_database(tmp_path, disk):
    """Item 6: a build that runs out of disk says so (exit 2); the old database is untouched and only
    the resumable work folder is left beside it."""
    rec = grid_clip_folder(tmp_path, GRID4[:1])
    old = disk.path / "spk"
    old.mkdir()
    (old / "speaker.json").write_text('{"format_version": 1}\n')
    disk.fill()
    proc = run("build", str(rec), "-o", str(old), "--workers", "1", preexec_fn=disk.preexec, timeout=180)
    refused(proc, str(disk.path), "disk")
    assert disk.left() <= {"spk", ".spk.work"}
    assert names(old) == {"speaker.json"} and (old / "speaker.json").read_text() == '{"format_version": 1}\n'
    assert not [p for p in (disk.path / ".spk.work").rglob(".*")], "half-written cache files are left"


def test_full_disk_while_the_database_is_written(disk):
    """Item 6, the store stage: the writer that runs out of disk raises an InputError naming the
    database; the old database stays as it was and no ``.NAME.building-*`` folder is left."""
    from talkinghead.errors import InputError
    from test_features_store import build, make_result

    old = build(disk.path / "anna", [make_result("u1", 8, seed=1)])
    before = snapshot(old)
    disk.fill()
    with disk.limited(), pytest.raises(InputError, match="anna") as refusal:
        build(old, [make_result("u1", 30, seed=2), make_result("u2", 30, seed=3)])
    assert "disk" in str(refusal.value) or "limit" in str(refusal.value)
    assert snapshot(old) == before
    assert disk.left() == {"anna"}


def test_long_output_names(tmp_path):
    """Item 6: a legal 250-byte output name works (its temporary file's name stays short); a name past
    the file system's limit is refused before any work."""
    legal = tmp_path / ("n" * 246 + ".wav")
    proc = run("tts", "Hi", "-o", str(legal), "--timing", str(tmp_path / ("t" * 245 + ".json")))
    assert proc.returncode == 0, proc.stderr
    assert names(tmp_path) == {legal.name, "t" * 245 + ".json"}
    too_long = tmp_path / ("x" * 252 + ".wav")
    refused(run("tts", "Hi", "-o", str(too_long)), str(too_long), "longer than 255 bytes")
    assert names(tmp_path) == {legal.name, "t" * 245 + ".json"}


# -- a closed standard output ----------------------------------------------------------------------


@pytest.mark.parametrize("args", [["studio", "coverage", "--json"]])
def test_closed_stdout_ends_quietly(args):
    """Item 10: ``talkinghead … | head -1`` whose reader is gone before the command prints: no
    BrokenPipeError, the exit status of a process ended by SIGPIPE."""
    read, write = os.pipe()
    os.close(read)  # the reader went away (head -1 has its line)
    try:
        proc = subprocess.run(cli(*args), stdout=write, stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert proc.stderr == "" and proc.returncode == 128 + signal.SIGPIPE, proc.stderr


def test_info_into_a_closed_pipe(grid4_speaker):
    read, write = os.pipe()
    os.close(read)
    try:
        proc = subprocess.run(cli("info", str(grid4_speaker)), stdout=write, stderr=subprocess.PIPE, text=True,
                              timeout=60)  # fmt: skip
    finally:
        os.close(write)
    assert proc.stderr == "" and proc.returncode == 128 + signal.SIGPIPE, proc.stderr


SHUTDOWN_FINALISER = """
import sys
from talkinghead.app import interrupts

class HalfMade:  # like an archive numpy was opening when the signal came, over a file closed since
    def __del__(self):
        raise ValueError("I/O operation on closed file.")

left = [HalfMade()]
left.append(left)  # in a cycle: finalised by the collector as the interpreter exits
if sys.argv[1] == "stopped":
    interrupts.quiet_finalisers()
"""


@pytest.mark.parametrize("how", ["stopped", "finished"])
def test_a_stopped_command_exits_without_finaliser_tracebacks(how):
    """After a signal, the finalisers of what it cut off half made may fail as the interpreter exits;
    a stopped command prints nothing of that (an unstopped one still shows such a bug)."""
    err = subprocess.run([sys.executable, "-c", SHUTDOWN_FINALISER, how], capture_output=True, text=True).stderr
    assert ("Traceback" in err) == (how == "finished"), err
