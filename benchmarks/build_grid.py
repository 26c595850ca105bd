"""Speaker database build on GRID s1: throughput on train, closures on dev (issue: speaker database).

1. Builds ``grid_s1/train`` (300 utterances, 22,500 frames) and reports end-to-end throughput
   (video frames per second of wall time, all stages) and the database summary.
2. Builds ``grid_s1/dev`` with the same pipeline and measures in both databases (each with its own
   AAM), at the middle frame of every p/b/m the inner lip height (closed when below ``--closed`` × the view's closed-mouth width, 60 px), and
   the same at the middle of every aa/ae/ay/aw (open when not closed).

Prints one JSON object.

    .venv/bin/python benchmarks/build_grid.py [--workers 2] [--out /tmp/grid_train] [--skip-train]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from talkinghead.analysis.build import build_speaker
from talkinghead.analysis.settings import BuildSettings
from talkinghead.database.info import info
from talkinghead.database.store import open_speaker

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1"
CLOSURES = ("p", "b", "m")
OPEN_VOWELS = ("aa", "ae", "ay", "aw")


def mid_frames(speaker, labels: tuple[str, ...]) -> list[int]:
    """Row of the frame at the temporal middle of every phone segment with one of ``labels``."""
    f = speaker.frames
    rows = []
    for utt in speaker.utterances:
        idx = np.flatnonzero(f.utterance == utt)
        rows += [int(idx[k]) for k in speaker.timing(utt).middle_frames(labels, speaker.fps, len(idx))]
    return [r for r in rows if f.valid[r]]


def closure_figures(path: Path, closed_fraction: float, mouth_width: float) -> dict:
    spk = open_speaker(path)
    thr = closed_fraction * mouth_width
    inner = spk.frames.inner_height
    close_rows = mid_frames(spk, CLOSURES)
    open_rows = mid_frames(spk, OPEN_VOWELS)
    return {
        "closure_threshold_px": round(thr, 2),
        "pbm_segments": len(close_rows),
        "pbm_closed_rate": round(float(np.mean(inner[close_rows] < thr)), 4),
        "pbm_inner_height_px_median": round(float(np.median(inner[close_rows])), 2),
        "open_vowel_segments": len(open_rows),
        "open_vowel_open_rate": round(float(np.mean(inner[open_rows] >= thr)), 4),
        "open_vowel_inner_height_px_median": round(float(np.median(inner[open_rows])), 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev-out", default="/tmp/talkinghead-bench/grid_dev")
    ap.add_argument("--skip-train", action="store_true", help="only the dev closures")
    ap.add_argument("--closed", type=float, default=0.025, help="closure threshold, fraction of 60 px")
    args = ap.parse_args()
    settings = BuildSettings()
    out: dict = {"benchmark": "build_grid", "workers": args.workers, "mouth_size": list(settings.mouth_size)}
    for name, src, dst in (("train", DATA / "train", args.out), ("dev", DATA / "dev", args.dev_out)):
        if name == "train" and args.skip_train:
            continue
        Path(dst).parent.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        report = build_speaker([src], dst, settings=settings, workers=args.workers, progress=True)
        wall = time.perf_counter() - t0
        summary = info(open_speaker(dst))
        out[name] = {
            "utterances": report.utterances,
            "frames": report.frames,
            "skipped": [f"{s.utterance}: {s.reason}" for s in report.skipped],
            "wall_s": round(wall, 1),
            "frames_per_s": round(report.frames / wall, 2),
            "stage_s": report.stage_seconds,
            "missing_phones": summary["missing_phones"],
            "pca_explained_12": round(float(sum(summary["pca_explained_variance"][:12])), 4),
        }
        print(f"{name}: {report.frames} frames in {wall:.0f} s", file=sys.stderr)
    for name, dst in (("train", args.out), ("dev", args.dev_out)):
        if name in out:  # closures of the train database too: its own AAM measures them
            out[name].update(closure_figures(Path(dst), args.closed, settings.mouth_width))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
