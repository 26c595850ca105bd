"""``speaker.json``: what a speaker database is, typed (:class:`SpeakerMeta`), and its one reader and writer.

Every part of the project that needs a database's frame rate, sources, models or weights reads them
from :class:`SpeakerMeta`; :func:`read_meta` is the only place that parses the file (checking its
format version and the keys a reader needs) and :func:`write_meta` the only place that writes it
(atomically, so a crash never leaves half a file).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from talkinghead import __version__
from talkinghead.database.layout import FORMAT_VERSION, SPEAKER_JSON, damaged, rebuild_hint
from talkinghead.errors import InputError
from talkinghead.files import atomic_path
from talkinghead.models.weights import Weights

REQUIRED = ("fps", "mouth_size", "frames", "sources", "models", "mouths")
"""Keys without which a ``speaker.json`` cannot be read."""
DEFAULT_MOUTH_WIDTH = 60.0
"""View mouth width of databases that did not record theirs."""


@dataclass(frozen=True)
class Source:
    """One recorded utterance of the database: its id, video, expression, kind (``speech`` or
    ``conversation``), database rows ``[start, stop)``, duration (s), the audio–video offset the
    build corrected (s, the sound after the mouth: positive) and ``start``, where in its video it
    begins (s on the video's clock: 0 unless it is a part of a long recording; its frame ``j`` is
    the video's at ``j / fps``). ``extra``: keys this version does not know."""

    utterance: str
    source: str
    expression: str
    kind: str
    rows: tuple[int, int]
    duration: float
    av_offset_s: float = 0.0
    start: float = 0.0
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def end(self) -> float:
        """Where in its video the utterance ends (s)."""
        return self.start + self.duration

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> Source:
        known = ({f.name for f in dataclasses.fields(Source)} - {"extra"}) | {"end"}  # end: derived
        a, b = d["rows"]
        return Source(
            utterance=str(d["utterance"]),
            source=str(d["source"]),
            expression=str(d.get("expression", "neutral")),
            kind=str(d.get("kind", "speech")),
            rows=(int(a), int(b)),
            duration=float(d.get("duration", 0.0)),
            av_offset_s=float(d.get("av_offset_s", 0.0)),
            start=float(d.get("start", 0.0)),
            extra={k: v for k, v in d.items() if k not in known},
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "utterance": self.utterance,
            "source": self.source,
            "expression": self.expression,
            "kind": self.kind,
            "rows": list(self.rows),
            "duration": self.duration,
            "av_offset_s": self.av_offset_s,
            "start": self.start,
            "end": round(self.end, 6),
            **self.extra,
        }


@dataclass(frozen=True)
class SpeakerMeta:
    """The contents of ``speaker.json``. ``weights`` is what the database stores (see
    :meth:`selection_weights`); ``extra`` holds keys this version does not know, kept on rewriting."""

    fps: float
    mouth_size: tuple[int, int]
    frames: int
    sources: tuple[Source, ...]
    models: Mapping[str, str]
    mouths: Mapping[str, Any]
    format_version: int = FORMAT_VERSION
    talkinghead_version: str = __version__
    created: str = ""
    utterances: int = 0
    phone_set: Mapping[str, Any] = field(default_factory=dict)
    backgrounds: tuple[Mapping[str, Any], ...] = ()
    analysis: Mapping[str, Any] = field(default_factory=dict)
    weights: Mapping[str, Any] = field(default_factory=dict)
    tables: Mapping[str, str] = field(default_factory=dict)
    columns: tuple[str, ...] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)

    @property
    def analysis_settings(self) -> dict[str, Any]:
        """The build's analysis settings (``BuildSettings.as_dict()``; empty for old databases)."""
        return dict(self.analysis.get("settings", {}))

    @property
    def view_mouth_width(self) -> float:
        """View pixels between the corners of a closed neutral mouth (the normalized view's scale)."""
        return float(
            self.analysis_settings.get("mouth_width", self.extra.get("mouth_width", DEFAULT_MOUTH_WIDTH))
        )

    @property
    def utterance_ids(self) -> tuple[str, ...]:
        return tuple(s.utterance for s in self.sources)

    def source(self, utterance: str) -> Source | None:
        """The :class:`Source` of ``utterance``, ``None`` when the database has no such utterance."""
        return next((s for s in self.sources if s.utterance == utterance), None)

    def selection_weights(self) -> Weights:
        """The unit-selection weights the database stores, defaults for everything it does not."""
        return Weights.from_stored(self.weights)

    def with_selection_weights(self, weights: Weights) -> SpeakerMeta:
        """The same, storing ``weights`` (``weights.unit_selection``); the visual weights the build
        stored stay (they fix the selection index's features)."""
        stored = dict(self.weights)
        stored["unit_selection"] = {k: v for k, v in weights.to_dict().items() if k != "visual"}
        out = dataclasses.replace(self, weights=stored)
        out.selection_weights()  # what readers will get must be valid
        return out

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``speaker.json``."""
        return {
            "format_version": self.format_version,
            "talkinghead_version": self.talkinghead_version,
            "created": self.created,
            "fps": self.fps,
            "mouth_size": list(self.mouth_size),
            "frames": self.frames,
            "utterances": self.utterances,
            "phone_set": dict(self.phone_set),
            "sources": [s.to_dict() for s in self.sources],
            "backgrounds": [dict(b) for b in self.backgrounds],
            "analysis": dict(self.analysis),
            "weights": dict(self.weights),
            "mouths": dict(self.mouths),
            "models": dict(self.models),
            "tables": dict(self.tables),
            "columns": list(self.columns),
            **self.extra,
        }

    @staticmethod
    def from_dict(d: Mapping[str, Any]) -> SpeakerMeta:
        """The meta of a parsed ``speaker.json`` (checked by :func:`read_meta`)."""
        known = {f.name for f in dataclasses.fields(SpeakerMeta)} - {"extra"}
        w, h = (int(v) for v in d["mouth_size"])
        return SpeakerMeta(
            format_version=int(d["format_version"]),
            talkinghead_version=str(d.get("talkinghead_version", "")),
            created=str(d.get("created", "")),
            fps=float(d["fps"]),
            mouth_size=(w, h),
            frames=int(d["frames"]),
            utterances=int(d.get("utterances", len(d["sources"]))),
            phone_set=dict(d.get("phone_set", {})),
            sources=tuple(Source.from_dict(s) for s in d["sources"]),
            backgrounds=tuple(dict(b) for b in d.get("backgrounds", [])),
            analysis=dict(d.get("analysis", {})),
            weights=dict(d.get("weights") or {}),
            mouths=dict(d["mouths"]),
            models={str(k): str(v) for k, v in d["models"].items()},
            tables=dict(d.get("tables", {})),
            columns=tuple(d.get("columns", ())),
            extra={k: v for k, v in d.items() if k not in known},
        )


def read_meta(path: str | os.PathLike) -> SpeakerMeta:
    """The :class:`SpeakerMeta` of the database folder ``path``, after checking that it is one, of
    this format version, with the keys a reader needs; the error says what to do otherwise."""
    p = Path(path)
    f = p / SPEAKER_JSON
    if not p.exists():
        raise InputError(
            f"{p}: no speaker database here; build one with `talkinghead build RECORDINGS -o {p}`"
        )
    if not p.is_dir():
        raise InputError(f"{p}: is a file, not a speaker database folder; give the database's folder")
    if not f.is_file():
        raise InputError(f"{p}: not a speaker database ({SPEAKER_JSON} is missing); {rebuild_hint(p)}")
    try:
        d = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise damaged(p, f"{SPEAKER_JSON} is unreadable ({e})") from None
    if not isinstance(d, dict) or "format_version" not in d:
        raise damaged(p, f"{SPEAKER_JSON} has no format_version")
    _check_version(p, d["format_version"])
    for key in REQUIRED:
        if key not in d:
            raise damaged(p, f"{SPEAKER_JSON} lacks {key!r}")
    try:
        return SpeakerMeta.from_dict(d)
    except (KeyError, TypeError, ValueError) as e:
        raise damaged(p, f"{SPEAKER_JSON} holds a malformed entry ({type(e).__name__}: {e})") from None


def _check_version(p: Path, version: Any) -> None:
    if not isinstance(version, int):
        raise damaged(p, f"{SPEAKER_JSON} has format_version {version!r}, not a number")
    if version < FORMAT_VERSION:
        raise InputError(
            f"{p}: the speaker database has format {version}, older than this talkinghead "
            f"({__version__}) reads (format {FORMAT_VERSION}); {rebuild_hint(p)}"
        )
    if version > FORMAT_VERSION:
        raise InputError(
            f"{p}: the speaker database has format {version}, newer than this talkinghead "
            f"({__version__}, format {FORMAT_VERSION}) reads; upgrade talkinghead"
        )


def write_meta(folder: str | os.PathLike, meta: SpeakerMeta) -> Path:
    """Write ``meta`` as ``folder/speaker.json`` atomically (flushed to disk; an existing file keeps
    its permissions); returns its path."""
    path = Path(folder) / SPEAKER_JSON
    text = json.dumps(meta.to_dict(), indent=1, default=str) + "\n"
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    return path
