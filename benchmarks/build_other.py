"""Speaker database builds beyond GRID: VidTIMIT fadg0 (512×384, a woman, head rotation, mostly
untranscribed) and HDTF (256×256, 30 fps, no transcripts: phone recognition).

Prints one JSON object: per corpus utterances, frames, share of frames with a face and a pose, the
range of head yaw/pitch seen, phones recognised, skips and throughput.

    .venv/bin/python benchmarks/build_other.py [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from talkinghead.analysis.build import build_speaker
from talkinghead.database.info import info
from talkinghead.database.store import open_speaker

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="/tmp/talkinghead-bench")
    args = ap.parse_args()
    out: dict = {"benchmark": "build_other"}
    for name in ("vidtimit_fadg0", "hdtf"):
        dst = Path(args.out) / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        report = build_speaker([DATA / name], dst, workers=args.workers, progress=True)
        wall = time.perf_counter() - t0
        spk = open_speaker(dst)
        f = spk.frames
        bg = spk.backgrounds()
        bg_valid = np.asarray(bg.column("valid").to_pylist(), bool)
        yaw = np.degrees(f.pose[f.valid, 1])
        pitch = np.degrees(f.pose[f.valid, 0])
        summary = info(spk)
        out[name] = {
            "utterances": report.utterances,
            "frames": report.frames,
            "valid_frames_rate": round(float(f.valid.mean()), 4),
            "background_frames": len(bg_valid),
            "background_pose_rate": round(float(bg_valid.mean()), 4),
            "yaw_deg_range": [round(float(yaw.min()), 1), round(float(yaw.max()), 1)],
            "pitch_deg_range": [round(float(pitch.min()), 1), round(float(pitch.max()), 1)],
            "speech_phone_frames": int(sum(v for p, v in summary["phones"].items() if p != "sil")),
            "kinds": {k: int((f.kind == k).sum()) for k in np.unique(f.kind)},
            "skipped": [f"{s.utterance}: {s.reason}" for s in report.skipped],
            "warnings": list(report.warnings)[:10],
            "wall_s": round(wall, 1),
            "frames_per_s": round(report.frames / wall, 2),
        }
        print(f"{name}: {report.frames} frames in {wall:.0f} s", file=sys.stderr)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
