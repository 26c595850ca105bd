"""`say` of a ~10 s text end to end on a speaker database: real-time factor and peak memory.

Runs the CLI in a child process (as a user would) and reports wall time / audio duration, the
child's peak resident memory, and the frames written. Prints one JSON object.

    .venv/bin/python benchmarks/say.py --speaker /tmp/talkinghead-bench/grid_train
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

TEXT = (
    "Good morning. Place the blue box by the window, and set the green one again at nine. "
    "Bin red at b four now, then lay white with m two soon. <break time='400ms'/> "
    "Thank you for listening; I will see you later."
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--no-shape-correction", action="store_true", help="say's option of that name")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "say.mp4"
        cmd = [
            sys.executable,
            "-m",
            "talkinghead.cli",
            "say",
            TEXT,
            "--speaker",
            args.speaker,
            "-o",
            str(out),
            *(["--no-shape-correction"] if args.no_shape_correction else []),
        ]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        if proc.returncode != 0:
            sys.exit(proc.stderr)
        peak_kb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        with av.open(str(out)) as c:
            audio = next(s for s in c.streams if s.type == "audio")
            video = next(s for s in c.streams if s.type == "video")
            a_dur = float(audio.duration * audio.time_base)
            v_dur = float(video.duration * video.time_base)
            frames = sum(1 for _ in c.decode(video=0))
    print(
        json.dumps(
            {
                "benchmark": "say",
                "speaker": args.speaker,
                "audio_s": round(a_dur, 2),
                "video_s": round(v_dur, 2),
                "frames": frames,
                "wall_s": round(wall, 2),
                "wall_per_audio_s": round(wall / a_dur, 3),
                "peak_memory_mb": round(peak_kb / 1024, 1),
                "av_offset_s": round(v_dur - a_dur, 3),
            }
        )
    )


if __name__ == "__main__":
    main()
