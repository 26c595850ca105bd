"""`say` of a long text (default 10,000 words): memory stays bounded, audio and video stay in sync.

Runs the CLI in child processes (as a user would) on a short and a long text made of the same
sentences, and reports for each the words, audio seconds, wall time / audio duration, peak resident
memory and the audio−video length difference. Bounded memory: the long run's peak is about the short
run's. Prints one JSON object.

    .venv/bin/python benchmarks/say_long.py --speaker /tmp/talkinghead-bench/grid_train [--words 10000]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import av

SENTENCES = (
    "The quick brown fox jumps over the lazy dog.",
    "Please bring the blue map to the meeting on Monday.",
    "We will be back before nine, or maybe a little later.",
    "My friend made a big pot of bean soup for everybody.",
    "Nobody knew where the old fishing boat had gone.",
    "Turn left at the bridge and walk past the market.",
    "She thought the weather would be warmer by June.",
    "How much do you want to pay for the yellow chair?",
)


def text_of(words: int) -> str:
    """Sentences in a fixed order until ``words`` words are reached."""
    out: list[str] = []
    count = 0
    k = 0
    while count < words:
        s = SENTENCES[k % len(SENTENCES)]
        out.append(s)
        count += len(s.split())
        k += 1
    return " ".join(out)


def run(speaker: str, words: int, folder: Path) -> dict:
    text_file = folder / f"text{words}.txt"
    text_file.write_text(text_of(words), encoding="utf-8")
    out = folder / f"say{words}.mp4"
    cmd = [sys.executable, "-m", "talkinghead.cli", "say", "--text-file", str(text_file),
           "--speaker", speaker, "-o", str(out)]  # fmt: skip
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(proc.stderr)
    peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss  # max over the children so far
    with av.open(str(out)) as c:
        a = next(s for s in c.streams if s.type == "audio")
        v = next(s for s in c.streams if s.type == "video")
        a_dur, v_dur = float(a.duration * a.time_base), float(v.duration * v.time_base)
    out.unlink()
    return {
        "words": len(text_file.read_text().split()),
        "audio_s": round(a_dur, 1),
        "wall_s": round(wall, 1),
        "wall_per_audio_s": round(wall / a_dur, 3),
        "peak_memory_mb": round(peak_kb / 1024, 1),
        "av_offset_s": round(v_dur - a_dur, 3),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--words", type=int, default=10_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        short = run(args.speaker, max(20, args.words // 20), Path(d))  # the smaller first: peaks only grow
        long = run(args.speaker, args.words, Path(d))
    growth = long["peak_memory_mb"] / short["peak_memory_mb"]
    print(json.dumps({"benchmark": "say_long", "speaker": args.speaker, "short": short, "long": long,
                      "peak_memory_growth": round(growth, 3)}))  # fmt: skip


if __name__ == "__main__":
    main()
