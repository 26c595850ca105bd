"""Optical-flow transitions on VidTIMIT's head-turn takes: local consistency error and PSNR on the face.

The thesis (sec. 4.2.2) reports a mean LCE of 6.7 px and a PSNR of 29 dB at its transitions; issue 20
asks for ≤ 1 px and ≥ 30 dB. A transition joins the last frame of one selected window to the first of
the next, two frames of near poses: here pairs of frames of the takes ``head*.mp4`` ``--gap`` frames
apart (one pair every ``--every`` frames) stand in for them, the head turning between the two (no
other such pairs exist until transitions are rendered). Per
pair, :mod:`talkinghead.synthesis.transition` computes both flows (DIS), the LCE (Eq. 4.22) over the
face (the convex hull of MediaPipe's landmarks of the first frame) and the PSNR (Eq. 4.25) there of the
second frame warped onto the first; and, beside it, the PSNR of the two frames as they are. Prints one
JSON object.

    .venv/bin/python benchmarks/transitions.py [--data ../shared/data/vidtimit_fadg0] [--gap 4]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from talkinghead.synthesis.transition import local_consistency_error, optical_flow, psnr, warped_onto
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.video import read_frames

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "vidtimit_fadg0"


def face_mask(points: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    hull = cv2.convexHull(np.round(points[:, :2]).astype(np.int32))
    mask = np.zeros(shape, np.uint8)
    cv2.fillConvexPoly(mask, hull, 1)
    return mask > 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DATA))
    ap.add_argument("--gap", type=int, default=4, help="frames between the two frames of a pair")
    ap.add_argument("--every", type=int, default=10, help="take a pair every this many frames")
    args = ap.parse_args()
    out: dict = {"benchmark": "transitions", "gap": args.gap, "thesis": {"lce_px": 6.7, "psnr_db": 29.0}}
    lce, warped, plain = [], [], []
    t0 = time.perf_counter()
    for video in sorted(Path(args.data).glob("head*.mp4")):
        frames = list(read_frames(video))
        with LandmarkDetector() as detector:
            track = detector.track(iter(frames))
        for i in range(0, len(frames) - args.gap, args.every):
            j = i + args.gap
            if not (track.valid[i] and track.valid[j]):
                continue
            a, b = frames[i], frames[j]
            forward, backward = optical_flow(a, b), optical_flow(b, a)
            face = face_mask(track.points[i], a.shape[:2])
            lce.append(float(local_consistency_error(forward, backward)[face].mean()))
            warped.append(psnr(warped_onto(a, b, forward), a, face))
            plain.append(psnr(b, a, face))
    out |= {
        "pairs": len(lce),
        "lce_px": {"mean": round(float(np.mean(lce)), 3), "p95": round(float(np.percentile(lce, 95)), 3)},
        "psnr_db_warped": {"mean": round(float(np.mean(warped)), 2), "p5": round(float(np.percentile(warped, 5)), 2)},
        "psnr_db_unwarped": {"mean": round(float(np.mean(plain)), 2)},
        "seconds": round(time.perf_counter() - t0, 1),
    }
    out["accept"] = {"lce_at_most_1px": out["lce_px"]["mean"] <= 1.0, "psnr_at_least_30db": out["psnr_db_warped"]["mean"] >= 30.0}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
