"""Forced-alignment accuracy and speed on GRID s1 dev against the corpus' own word alignments.

Prints one JSON object: clips aligned, word boundary error (mean, median, p95, ms) over the starts
and ends of every spoken word, and the alignment real-time factor (align time / audio duration).

    .venv/bin/python benchmarks/align_grid.py [--data ../shared/data/grid_s1/dev]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from talkinghead.speech.align import default_aligner
from talkinghead.speech.audio import load_audio

GRID_UNIT = 1 / 25000  # seconds per .align time unit


def read_grid_align(path: Path) -> list[tuple[str, float, float]]:
    """Spoken words of a GRID ``.align`` file as (word, start s, end s)."""
    out = []
    for line in path.read_text().splitlines():
        start, end, word = line.split()
        if word not in ("sil", "sp"):
            out.append((word, int(start) * GRID_UNIT, int(end) * GRID_UNIT))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", default=str(Path(__file__).resolve().parents[2] / "shared/data/grid_s1/dev"))
    args = ap.parse_args()
    clips = sorted(Path(args.data).glob("*.align"))
    if not clips:
        sys.exit(f"no .align files in {args.data}")
    aligner = default_aligner()
    aligner.align(load_audio(next(Path(args.data).glob("*.mpg"))), "bin blue at f two now")  # warm-up
    errors: list[float] = []
    failures: list[str] = []
    align_time = 0.0
    audio_time = 0.0
    for i, ref_path in enumerate(clips, 1):
        video = ref_path.with_suffix(".mpg")
        ref = read_grid_align(ref_path)
        audio = load_audio(video)
        t0 = time.perf_counter()
        try:
            timing = aligner.align(audio, " ".join(w for w, _, _ in ref), video.name)
        except Exception as exc:
            failures.append(f"{video.name}: {exc}")
            continue
        align_time += time.perf_counter() - t0
        audio_time += audio.duration
        if len(timing.words) != len(ref):
            failures.append(f"{video.name}: {len(timing.words)} words aligned, {len(ref)} expected")
            continue
        for (_word, start, end), seg in zip(ref, timing.words, strict=True):
            errors += [abs(seg.start - start), abs(seg.end - end)]
        print(f"[{i}/{len(clips)}] {video.name}", file=sys.stderr)
    err_ms = np.array(errors) * 1000
    print(
        json.dumps(
            {
                "benchmark": "align_grid",
                "clips": len(clips),
                "aligned": len(clips) - len(failures),
                "failures": failures,
                "boundaries": len(errors),
                "word_boundary_error_ms_mean": round(float(err_ms.mean()), 1),
                "word_boundary_error_ms_median": round(float(np.median(err_ms)), 1),
                "word_boundary_error_ms_p95": round(float(np.percentile(err_ms, 95)), 1),
                "align_rtf": round(align_time / audio_time, 4),
            }
        )
    )


if __name__ == "__main__":
    main()
