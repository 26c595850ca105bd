"""Audio–video offsets (``database.avsync``): how often are they found right, how often wrongly?

1. GRID s1 (studio-synchronised): the 32 dev clips and every 4th train clip, their lip landmarks
   tracked as ``build`` tracks them, the audio as recorded and moved by ±160 ms and ±240 ms (silence
   in front and the end cut, or the start cut and silence at the end). Per shift: clips corrected
   to within one frame of the true offset (``right``), corrected to another (``wrong``: as recorded
   every correction is wrong), left alone (``left``).
2. The shared footage with sound (HDTF, VidTIMIT fadg0 sentences): the offset found in each clip, with
   the lip–loudness correlation as recorded and at the offset.

Prints one JSON object.

    .venv/bin/python benchmarks/avsync.py [--data ../shared/data] [--every 4]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from talkinghead.analysis.avsync import estimate_offset
from talkinghead.analysis.recordings import discover
from talkinghead.speech.audio import delayed, load_audio
from talkinghead.vision.landmarks import LandmarkDetector, lip_opening
from talkinghead.vision.video import probe, read_frames

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SHIFTS = (0.0, 0.16, -0.16, 0.24, -0.24)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--every", type=int, default=4, help="use every N-th GRID train clip")
    args = ap.parse_args()
    data = Path(args.data)
    grid = (
        sorted((data / "grid_s1" / "dev").glob("*.mpg"))
        + sorted((data / "grid_s1" / "train").glob("*.mpg"))[:: args.every]
    )
    t0 = time.perf_counter()
    counts = {s: {"right": 0, "wrong": 0, "left": 0} for s in SHIFTS}
    with LandmarkDetector() as detector:
        for path in grid:
            track = detector.track(read_frames(path))
            opening, audio, fps = lip_opening(track.points), load_audio(path), float(probe(path).fps)
            for s in SHIFTS:
                off = estimate_offset(opening, track.valid, delayed(audio, s), fps)
                key = (
                    "left"
                    if not off.found
                    else "right"
                    if s and abs(off.seconds - s) <= 1.01 / fps
                    else "wrong"
                )
                counts[s][key] += 1
        footage = []
        for corpus in ("hdtf", "vidtimit_fadg0"):
            for rec in discover([data / corpus]):
                info = probe(rec.video)
                if rec.audio is None and not info.has_audio:
                    continue
                track = detector.track(read_frames(rec.video))
                off = estimate_offset(
                    lip_opening(track.points),
                    track.valid,
                    load_audio(rec.audio or rec.video),
                    float(info.fps),
                )
                footage.append({"clip": f"{corpus}/{rec.id}", "offset_s": round(off.seconds, 3), "found": off.found,
                                "best_lag_frames": off.lag_frames, "r_as_recorded": round(off.r_zero, 3),
                                "r_at_best_lag": round(off.r_best, 3)})  # fmt: skip
    out = {
        "benchmark": "avsync",
        "grid_clips": len(grid),
        "grid_by_shift_s": {f"{s:+.2f}": c for s, c in counts.items()},
        "footage": footage,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
