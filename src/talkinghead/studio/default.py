"""The built-in default speaker: the synthetic actor's session, analysed once and cached.

``talkinghead say`` without ``--speaker`` speaks with this database, so a fresh install works
without any recordings. The first call renders the synthetic session
(:mod:`talkinghead.studio.synthetic`) and runs the real analysis on it
(:func:`talkinghead.analysis.build.build_speaker`, exactly as for recordings); later calls find it
in the cache and return at once.

Cache: ``$TALKINGHEAD_CACHE`` if set, else the user cache folder (``platformdirs``, e.g.
``~/.cache/talkinghead``), under ``default-speaker/KEY/`` with ``session/`` (the rendered takes,
which stay: the database refers to its videos for backgrounds) and ``speaker/`` (the database).
``KEY`` digests :data:`DEFAULT_VERSION`, the package version, the source code of the modules that
make the speaker (the actor and its sentences, speech, vision, database), the corpus and the
session's settings, so a code change rebuilds. Safe against interruption and concurrent callers: a lock file serialises builders,
the session is rendered into a temporary folder and renamed when complete, and the database build
is itself atomic (and resumed from its work folder after an interruption). Older keys are removed
after a successful build.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import shutil
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import talkinghead
from talkinghead import __version__
from talkinghead.analysis.build import build_speaker
from talkinghead.cache import ENV_CACHE, cache_root
from talkinghead.database.store import open_speaker
from talkinghead.database.writer import install
from talkinghead.errors import InputError, TalkingHeadError
from talkinghead.studio import corpus
from talkinghead.studio.corpus import SENTENCES
from talkinghead.studio.plan import choose_sentences
from talkinghead.studio.synthetic import MANIFEST, TIMED_MANIFEST, plan_session, render_session

if TYPE_CHECKING:
    from talkinghead.database.store import Speaker

DEFAULT_VERSION = "1"
"""Bump to force every cached default speaker to be rebuilt."""
ENV_SENTENCES = "TALKINGHEAD_DEFAULT_SENTENCES"
"""Overrides the number of sentences of the default session (for tests and quick trials)."""
FOLDER = "default-speaker"
SOURCES = ("markup", "speech", "vision", "models", "database", "analysis")
"""Subpackages whose source code is part of the cache key."""
STUDIO_SOURCES = ("rig", "warp", "inner_mouth", "trajectories", "synthetic", "default", "corpus", "plan")
"""The studio modules that make the default speaker (the actor and the sentences it reads)."""


@dataclass(frozen=True)
class DefaultSession:
    """Size of the default speaker's synthetic session.

    ``sentences`` read neutral (chosen from the corpus for phone and viseme coverage), the first
    ``smile`` of them also smiling while speaking and ``smile_after`` smiling after, ``switch`` more
    that change expression every few words (starting neutral and smiling in turn: a switch while
    speaking can then be a recorded one), and one conversation take. The default (10 + 4 + 4 + 8 + 1
    takes, ≈ 117 s of video) is enough for every
    viseme with context and smooth selection, and small enough to render and analyse within a few
    minutes on two cores (``benchmarks/default_speaker.py`` times the first run and checks the
    lip sync; figures in benchmarks/RESULTS.md)."""

    sentences: int = 10
    smile: int = 4
    smile_after: int = 4
    switch: int = 8
    conversation: bool = True
    fps: float = 25.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.sentences < 1 or min(self.smile, self.smile_after, self.switch) < 0:
            raise InputError("the default session needs at least one sentence and no negative counts")

    @staticmethod
    def from_env() -> DefaultSession:
        """The default size, or ``$TALKINGHEAD_DEFAULT_SENTENCES`` sentences (smiles scaled)."""
        raw = os.environ.get(ENV_SENTENCES)
        if not raw:
            return DefaultSession()
        try:
            n = int(raw)
        except ValueError:
            raise InputError(f"{ENV_SENTENCES}={raw!r}: give a whole number of sentences") from None
        if n < 1:
            raise InputError(f"{ENV_SENTENCES}={raw!r}: give at least 1")
        k = math.ceil(0.4 * n)
        return DefaultSession(sentences=n, smile=k, smile_after=k, switch=k)


def session_sentences(session: DefaultSession) -> list[str]:
    """The session's sentences: the corpus' best-covering ones (its planner's choice)."""
    sentences = list(corpus.SENTENCES)
    return [sentences[i] for i in choose_sentences(session.sentences, sentences)]


def _source_digest() -> str:
    """Digest of the source of :data:`SOURCES` and :data:`STUDIO_SOURCES` (a code change there
    gives a new cache key)."""

    root = Path(talkinghead.__file__).parent
    files = [p for sub in SOURCES for p in sorted((root / sub).rglob("*.py"))]
    files += [root / "studio" / f"{name}.py" for name in STUDIO_SOURCES]
    h = hashlib.sha256()
    for p in files:
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes() if p.is_file() else b"")
    return h.hexdigest()


def cache_key(session: DefaultSession, sentences: list[str]) -> str:
    """The key of a default speaker: version, code, settings and the corpus it chooses from."""

    payload = [DEFAULT_VERSION, __version__, _source_digest(), asdict(session), sentences]
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``path`` (created), held for the block."""

    with open(path, "a+") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def _usable(speaker: Path) -> Speaker | None:
    """The committed database at ``speaker``, opened, or None when there is none that opens."""
    if not (speaker / "speaker.json").is_file():
        return None

    try:
        return open_speaker(speaker)
    except TalkingHeadError:
        return None


def open_default_speaker(**kwargs: Any) -> Speaker:
    """The default speaker, opened (built first if it is not cached; see :func:`default_speaker` for
    the arguments). The database a cache check opened is the one returned: it is read once."""

    path, opened = _default_speaker(**kwargs)
    return opened if opened is not None else open_speaker(path)


def default_speaker(
    cache: str | os.PathLike | None = None,
    *,
    rebuild: bool = False,
    session: DefaultSession | None = None,
    progress: bool = True,
    workers: int = 2,
    notify: Callable[[str], None] | None = None,
) -> Path:
    """The default speaker database folder, rendered and built first if it is not cached.

    ``rebuild`` renders and analyses it anew; the cached one stays usable until the new one replaces
    it (a failed or interrupted rebuild leaves it). ``notify`` receives one line before a (long) build."""
    return _default_speaker(
        cache, rebuild=rebuild, session=session, progress=progress, workers=workers, notify=notify
    )[0]


def _default_speaker(
    cache: str | os.PathLike | None = None,
    *,
    rebuild: bool = False,
    session: DefaultSession | None = None,
    progress: bool = True,
    workers: int = 2,
    notify: Callable[[str], None] | None = None,
) -> tuple[Path, Speaker | None]:
    """:func:`default_speaker`'s folder, and the database if checking the cache opened it."""
    session = session or DefaultSession.from_env()
    root = cache_root(cache) / FOLDER
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(
            f"cannot create the speaker cache {root} ({exc.strerror}); set {ENV_CACHE} to a writable folder"
        ) from None
    if not os.access(root, os.W_OK):
        raise InputError(f"the speaker cache {root} is not writable; set {ENV_CACHE} to a writable folder")

    # the choice of sentences is a function of the corpus and the code, both in the key: choosing
    # them (seconds) is left to a build
    key = cache_key(session, list(SENTENCES))
    final = root / key
    speaker = final / "speaker"
    with _locked(root / ".lock"):
        opened = None if rebuild else _usable(speaker)
        if opened:
            return speaker, opened
        if notify is not None:
            notify(f"building the default speaker once (cached in {final}); this takes a few minutes")
        final.mkdir(parents=True, exist_ok=True)
        manifest = _session(final, session, progress, fresh=rebuild)
        if speaker.exists() and not (speaker / "speaker.json").is_file():  # not a database: nothing to keep
            shutil.rmtree(speaker)
        # a database that does not open, or the old one of a rebuild, stays until the new one replaces it
        build_speaker([manifest], speaker, workers=workers, resume=not rebuild, progress=progress)
        for old in root.iterdir():
            if old.is_dir() and old.name != key:
                shutil.rmtree(old, ignore_errors=True)
    return speaker, None


def _session(final: Path, session: DefaultSession, progress: bool, fresh: bool = False) -> Path:
    """The manifest with exact timing of the rendered session in ``final/session`` (rendered now
    unless complete, or ``fresh``): the default database takes every frame's phone from the actor's
    own timing. A session is rendered beside the old one and swapped in when complete, so the old
    database keeps its takes until then (and after: the rendering is a function of the cache key,
    so the new takes are the ones it was built from)."""

    folder = final / "session"
    manifest = folder / TIMED_MANIFEST
    if not fresh and manifest.is_file() and (folder / MANIFEST).is_file():
        return manifest
    tmp = final / ".session.tmp"
    if tmp.exists():
        shutil.rmtree(tmp)
    takes = plan_session(
        session_sentences(session),
        smile=session.smile,
        smile_after=session.smile_after,
        switch=session.switch,
        conversation=session.conversation,
    )
    render_session(takes, tmp, fps=session.fps, seed=session.seed, progress=progress)
    install(folder, tmp)
    return manifest
