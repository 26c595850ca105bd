"""The built-in default speaker from an empty cache: first-run and later-run wall time of ``say``,
and the lip-sync checks on its output.

Runs ``talkinghead say "Hello, I am the default speaker." -o hello.mp4`` twice as a child process
(as a user would) with ``TALKINGHEAD_CACHE`` pointing at an empty temporary folder: the first run
renders the synthetic session and builds its database, the second finds it cached. A third run
adds ``--timeline`` (the phone of every output frame), and its output is measured with the
project's analysis (:func:`talkinghead.studio.recovery.measure_lipsync`): the correlation of
MediaPipe's inner-lip gap with the audio level per frame, and the gap at the middle frame of every
p/b/m of the timeline (and, for comparison, at the p/b/m middles of a forced alignment of the
output's audio). Prints one JSON object
(progress on stderr):

* ``first_run_s`` / ``later_run_s``: wall time of the two runs (process start included);
* ``database``: frames and utterances of the default database; ``session_video_s``: seconds of
  rendered video;
* ``gap_energy_correlation``; ``bilabials_closed`` / ``bilabials``; ``bilabial_gaps`` (gap / eye
  distance, closed below 0.01); ``face_found``: share of output frames with a face.

    .venv/bin/python benchmarks/default_speaker.py [--sentences N] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TEXT = "Hello, I am the default speaker."


def _say(cache: Path, out: Path, env_extra: dict[str, str], *extra: str) -> float:
    env = {**os.environ, "TALKINGHEAD_CACHE": str(cache), **env_extra}
    exe = Path(sys.executable).with_name("talkinghead")
    cmd = [str(exe), "say", TEXT, "-o", str(out), *extra]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=None, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"say failed with exit code {proc.returncode}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sentences", type=int, help="session size (TALKINGHEAD_DEFAULT_SENTENCES)")
    ap.add_argument("--keep", help="use this (new) folder as the cache and keep it")
    args = ap.parse_args()
    env_extra = {"TALKINGHEAD_DEFAULT_SENTENCES": str(args.sentences)} if args.sentences else {}
    tmp = Path(tempfile.mkdtemp(prefix="talkinghead-default-"))
    cache = Path(args.keep) if args.keep else tmp / "cache"
    if cache.exists() and any(cache.iterdir()):
        sys.exit(f"{cache}: not empty; the first run must start from an empty cache")
    try:
        first = _say(cache, tmp / "hello.mp4", env_extra)
        later = _say(cache, tmp / "hello2.mp4", env_extra)
        timeline = tmp / "hello3.json"
        _say(cache, tmp / "hello3.mp4", env_extra, "--timeline", str(timeline))
        phones = [f["phone"] for f in json.loads(timeline.read_text())["frames"]]
        from talkinghead.database.store import open_speaker
        from talkinghead.studio.recovery import measure_lipsync
        from talkinghead.vision.video import probe

        speakers = list((cache / "default-speaker").glob("*/speaker"))
        speaker = open_speaker(speakers[0])
        session = speakers[0].parent / "session"
        video_s = sum(probe(v).frames / probe(v).fps for v in session.glob("*.mp4"))
        m = measure_lipsync(str(tmp / "hello3.mp4"), TEXT, phones)
        aligned = measure_lipsync(str(tmp / "hello3.mp4"), TEXT)
        print(
            json.dumps(
                {
                    "first_run_s": round(first, 1),
                    "later_run_s": round(later, 2),
                    "database": {"frames": len(speaker), "utterances": len(speaker.utterances)},
                    "session_video_s": round(video_s, 1),
                    "gap_energy_correlation": round(m.correlation, 3),
                    "bilabials": len(m.closed),
                    "bilabials_closed": int(m.closed.sum()),
                    "bilabial_gaps": [round(float(g), 4) for g in m.bilabial_gaps],
                    "face_found": round(m.valid, 3),
                    "bilabial_gaps_at_aligned_middles": [round(float(g), 4) for g in aligned.bilabial_gaps],
                    "cpu_count": os.cpu_count(),
                }
            )
        )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
