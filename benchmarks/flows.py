"""Which dense optical flow to morph head-motion joins with (issue 20: "DIS or Farnebäck, chosen by measurement").

The frame pairs are the joins a real ``say`` made: every transition of a ``say --timeline`` JSON names
the recorded frame before it and the one it morphs into (``background.transition``). For each pair and
each flow (OpenCV's DIS with its fast and medium presets, DIS medium refined down to full resolution,
DIS medium with smaller patches and more variational refinement, Farnebäck), both flows are computed and measured as the renderer measures a
join: the mean local consistency error (Eq. 4.22) and the PSNR of the first frame warped onto the
second (Eq. 4.25), on the face box (the pasting region's box at the second frame's pose, raised by its
height), and the time per flow. Prints one JSON object.

    .venv/bin/python benchmarks/flows.py --speaker /tmp/i20/db_fadg0 --timeline /tmp/s20/hm/vidtimit_hermite.json
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from talkinghead.database.store import open_speaker
from talkinghead.synthesis.render import Renderer, load_background
from talkinghead.synthesis.transition import local_consistency_error, psnr, warped_onto

Flow = Callable[[np.ndarray, np.ndarray], np.ndarray]


def _grey(x: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(x, cv2.COLOR_RGB2GRAY)


def dis(preset: int, **settings: int) -> Flow:
    def flow(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = cv2.DISOpticalFlow_create(preset)
        for name, value in settings.items():
            getattr(d, f"set{name}")(value)
        return d.calc(_grey(a), _grey(b), None)

    return flow


def farneback(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cv2.calcOpticalFlowFarneback(_grey(a), _grey(b), None, 0.5, 5, 15, 5, 7, 1.5, 0)


FLOWS: dict[str, Flow] = {
    "dis_fast": dis(cv2.DISOPTICAL_FLOW_PRESET_FAST),
    "dis_medium": dis(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM),
    "dis_medium_full_resolution (used)": dis(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM, FinestScale=0),
    "dis_medium_fine": dis(
        cv2.DISOPTICAL_FLOW_PRESET_MEDIUM, PatchSize=12, PatchStride=3, VariationalRefinementIterations=10
    ),
    "farneback": farneback,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", required=True, help="the database the timeline was rendered from")
    ap.add_argument("--timeline", required=True, help="a `say --timeline` JSON with head-motion joins")
    args = ap.parse_args()
    speaker = open_speaker(args.speaker)
    renderer = Renderer(speaker)
    timeline = json.loads(Path(args.timeline).read_text(encoding="utf-8"))
    pairs = sorted({tuple(f["background"]["transition"]) for f in timeline["frames"]
                    if "transition" in f.get("background", {})})  # fmt: skip
    figures: dict[str, dict[str, list[float]]] = {m: {"lce": [], "psnr": [], "ms": []} for m in FLOWS}
    for ua, ra, ub, rb in pairs:
        a = load_background(speaker, ua, ra, 1).frames[0]
        b_bg = load_background(speaker, ub, rb, 1)
        b = b_bg.frames[0]
        box = renderer.region(0, b_bg)
        renderer.forget(b_bg)
        if box is None:
            continue
        ys, xs = box
        face = (slice(max(0, ys.start - (ys.stop - ys.start)), ys.stop), xs)
        for name, flow in FLOWS.items():
            t0 = time.perf_counter()
            forward, backward = flow(a, b), flow(b, a)
            figures[name]["ms"].append((time.perf_counter() - t0) * 500)
            figures[name]["lce"].append(float(np.mean(local_consistency_error(forward, backward)[face])))
            figures[name]["psnr"].append(psnr(warped_onto(b, a, backward)[face], b[face]))
    out = {"benchmark": "flows", "timeline": args.timeline, "pairs": len(pairs), "thesis": {"lce_px": 6.7, "psnr_db": 29.0}}
    out["flows"] = {name: {"lce_px_mean": round(float(np.mean(f["lce"])), 3),
                           "psnr_db_mean": round(float(np.mean(f["psnr"])), 2),
                           "ms_per_flow": round(float(np.mean(f["ms"])), 1)} for name, f in figures.items()}  # fmt: skip
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
