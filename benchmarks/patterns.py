"""Head-motion patterns of speaker databases (thesis sec. 4.1): how many per tag, and how long.

For every database given (``NAME=DIR``; ``default`` is the built-in default speaker), the patterns the
build stored (``patterns.parquet``) or, with ``--from-poses``, the patterns :mod:`talkinghead.analysis.patterns`
cuts from its stored head poses now (for a database built before the build cut them). Prints one JSON
object: per database and tag the count, total and mean seconds, per recording its tags, and the time
:mod:`talkinghead.synthesis.headmotion` takes to select the stored patterns for a 30 s plan.

    .venv/bin/python benchmarks/patterns.py fadg0=/tmp/i18/db_fadg0_prior obama=/tmp/i18/db_obama_prior \\
        default --from-poses
"""

from __future__ import annotations

import argparse
import json
import time
from collections import defaultdict
from typing import Any

import numpy as np

from talkinghead.analysis.patterns import Recording, extract_patterns
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.speech.timing import SILENCE
from talkinghead.synthesis.headmotion import KINDS, load_patterns, select_patterns

SPANS = [(None, 75), ("medium", 50), (None, 300), ("strong", 100), (None, 225)]
"""A 30 s plan at 25 fps (speech, a listening pause, speech, strong, speech) for the selection timing."""


def recordings_of(speaker: Speaker) -> list[Recording]:
    """The database's stored poses, faces and voice per utterance, as the build gives them."""
    f = speaker.frames
    return [Recording(u, poses, ok, f.phone[f.utterance == u][: len(poses)] != SILENCE)
            for u, (poses, ok, _) in speaker.background_rows().items()]  # fmt: skip


def summary(columns: dict[str, list]) -> dict[str, Any]:
    by_tag: dict[str, list[float]] = defaultdict(list)
    per_recording: dict[str, list[str]] = defaultdict(list)
    for tag, utt, a, b in zip(columns["tag"], columns["utterance"], columns["start_time"], columns["end_time"], strict=True):
        by_tag[tag].append(b - a)
        per_recording[utt].append(tag)
    return {
        "patterns": len(columns["tag"]),
        "tags": {t: {"count": len(d), "seconds": round(sum(d), 1), "mean_seconds": round(float(np.mean(d)), 2)}
                 for t, d in sorted(by_tag.items())},
        "per_recording": dict(per_recording),
    }


def selection(speaker: Speaker) -> dict[str, Any]:
    """The stored patterns' selection for :data:`SPANS` (those tags the database has), and its time."""
    t0 = time.perf_counter()
    patterns = load_patterns(speaker)
    have = {p.tag for p in patterns}
    spans = [(tag, n) for tag, n in SPANS if set(KINDS[tag]) & set(have)]
    if not spans:
        return {"selection": None}
    t1 = time.perf_counter()
    windows = select_patterns(patterns, spans)
    t2 = time.perf_counter()
    return {"selection": {"spans": [[t, n] for t, n in spans], "windows": len(windows),
                          "load_ms": round(1000 * (t1 - t0), 1), "select_ms": round(1000 * (t2 - t1), 1)}}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speakers", nargs="+", help="NAME=DIR speaker databases, or 'default'")
    ap.add_argument("--from-poses", action="store_true", help="cut the patterns from the stored poses now")
    args = ap.parse_args()
    out: dict[str, Any] = {"benchmark": "patterns"}
    for spec in args.speakers:
        if spec == "default":
            from talkinghead.studio.default import open_default_speaker

            name, speaker = "default", open_default_speaker()
        else:
            name, _, db = spec.partition("=")
            speaker = open_speaker(db)
        cols = (extract_patterns(recordings_of(speaker), speaker.fps) if args.from_poses
                else speaker.patterns().to_pydict())  # fmt: skip
        out[name] = {"path": str(speaker.path), "fps": speaker.fps, **summary(cols), **selection(speaker)}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
