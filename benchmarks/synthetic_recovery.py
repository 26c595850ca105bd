"""Analysis of the synthetic actor's session against its ground truth.

Renders a synthetic session (``talkinghead.studio.synthetic``; by default the built-in default
speaker's size: 10 corpus sentences neutral, 4 smiling, 4 smiling after, one conversation take),
runs the real analysis on it (``talkinghead.analysis.build.build_speaker``, 2 workers) and compares
(``talkinghead.studio.recovery``). Prints one JSON object (progress on stderr):

* ``pose_error_deg_rms`` (target <= 1.5), ``pose_error_deg_p95``, ``pose_error_axes_rms`` (rx, ry,
  rz): the rotation between the estimated head pose and the true one, after the one constant
  rotation between the photo's own orientation and the mask's canonical frontal frame
  (``pose_offset_deg``) is taken out;
* ``phone_boundary_error_ms_mean`` (target <= 20), ``_median``, ``_p95``, ``phone_pairs``: phone
  starts of the aligner's timing in the database vs the TTS's exact phones (same-label pairs of an
  edit alignment);
* ``smiling_labelled_smile`` (share of truly smiling frames labelled ``smile``) and
  ``neutral_labelled_neutral``;
* ``closed_at_bilabials`` (share of p/b/m middles with inner height < 1.5 px), ``open_at_vowels``
  (share of aa/ae/ay/aw/ao middles > 3 px), the counts, and the timings of rendering and build.

    .venv/bin/python benchmarks/synthetic_recovery.py [--sentences 10] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sentences", type=int, default=10)
    ap.add_argument("--smile", type=int, default=4)
    ap.add_argument("--smile-after", type=int, default=4)
    ap.add_argument("--keep", help="render and build in this (new) folder and keep it")
    args = ap.parse_args()
    from talkinghead.analysis.build import build_speaker
    from talkinghead.database.store import open_speaker
    from talkinghead.studio import recovery
    from talkinghead.studio.default import DefaultSession, session_sentences
    from talkinghead.studio.synthetic import load_truth, plan_session, render_session

    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="talkinghead-recovery-"))
    try:
        sentences = session_sentences(DefaultSession(sentences=args.sentences))
        takes = plan_session(sentences, smile=args.smile, smile_after=args.smile_after)
        t0 = time.perf_counter()
        manifest = render_session(takes, work / "session", progress=True)
        t_render = time.perf_counter() - t0
        t0 = time.perf_counter()
        report = build_speaker([manifest], work / "db", workers=2, progress=True)
        t_build = time.perf_counter() - t0
        speaker = open_speaker(work / "db")
        truths = {p.stem: load_truth(p) for p in sorted((work / "session").glob("*.mp4"))}
        pose = recovery.pose_errors(speaker, truths)
        bounds = recovery.session_boundary_errors(speaker, truths) * 1000.0
        smiling, neutral = recovery.smile_recall(speaker, truths)
        closed, opened = recovery.closures(speaker, truths)
        print(
            json.dumps(
                {
                    "takes": len(takes),
                    "frames": report.frames,
                    "skipped": [s.reason for s in report.skipped],
                    "pose_error_deg_rms": round(pose.rms, 3),
                    "pose_error_deg_p95": round(float(np.percentile(pose.errors, 95)), 3),
                    "pose_error_axes_rms": np.sqrt(np.mean(pose.axes**2, axis=0)).round(3).tolist(),
                    "pose_offset_deg": round(pose.offset_deg, 2),
                    "phone_boundary_error_ms_mean": round(float(bounds.mean()), 1),
                    "phone_boundary_error_ms_median": round(float(np.median(bounds)), 1),
                    "phone_boundary_error_ms_p95": round(float(np.percentile(bounds, 95)), 1),
                    "phone_pairs": len(bounds),
                    "smiling_labelled_smile": round(smiling, 4),
                    "neutral_labelled_neutral": round(neutral, 4),
                    "closed_at_bilabials": round(float((closed < 1.5).mean()), 4),
                    "bilabials": len(closed),
                    "bilabial_inner_height_max_px": round(float(closed.max()), 2),
                    "open_at_vowels": round(float((opened > 3.0).mean()), 4),
                    "open_vowels": len(opened),
                    "render_s": round(t_render, 1),
                    "build_s": round(t_build, 1),
                    "build_frames_per_s": round(report.frames / t_build, 1),
                }
            )
        )
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
