"""Whether a join's morph moves the head as its ``α`` says, seen through the analysis pipeline.

For every transition of a ``say --timeline`` render, the two recorded frames it morphs between are
morphed again at ``α`` = 0, 0.05, … 1 (:func:`~talkinghead.synthesis.transition.morph_frames`, the
flow ``say`` uses; no mouth pasted), and the 21 frames (after 3 copies of the first, so the tracker has
settled) are tracked as the build tracks (:class:`~talkinghead.vision.landmarks.LandmarkDetector`)
and their poses estimated without smoothing (:func:`~talkinghead.vision.pose.estimate_poses`,
``smoothness=0``). Per transition, how far the morph's advance strays from ``α`` (largest
``|seen − α|``, ``seen`` the projection on the first-to-last step):

* ``landmarks``: of the face landmarks (pixels; the image geometry the flow moves);
* ``pose``: of the estimated pose in motion units (:func:`~talkinghead.vision.motion.pose_units`),
  and ``pose_bump``: the largest distance (Eq. 4.1) of the estimated pose from the straight line
  between the ends, the bump the re-estimated speed of a rendered join turns into an impulse;
* ``warped_to_b``: the distance (Eq. 4.1) between the pose of the first frame carried all the way
  along the flow (``α = 1`` of that frame alone) and the pose of the second frame.

``--control``: the same of a rigid motion, each transition's first frame morphed into itself turned by
2° and moved by (4, 2) px (nothing but geometry changes: the pipeline's floor), and ``summary_control``.

Prints one JSON object; with ``--joins`` only the transitions whose first frames are listed.

    TALKINGHEAD_CACHE=/tmp/hm-cache PYTHONPATH=src .venv/bin/python benchmarks/morph_linearity.py \\
        --speaker /tmp/i20/db_fadg0 --timeline /tmp/hm/vidtimit_hermite.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from talkinghead.database.store import open_speaker
from talkinghead.synthesis.headmotion import camera_distance
from talkinghead.synthesis.render import load_background
from talkinghead.synthesis.transition import morph_frames, optical_flow, warped_onto
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.motion import pose_distance, pose_units
from talkinghead.vision.pose import estimate_poses

ALPHAS = np.linspace(0.0, 1.0, 21)
SETTLE = 3


def _advance(x: np.ndarray) -> np.ndarray:
    """``(n,)`` the projection of each row's change from the first row on the first-to-last step."""
    x = x.reshape(len(x), -1)
    step = x[-1] - x[0]
    return (x - x[0]) @ step / float(step @ step)


def _off_line(u: np.ndarray) -> float:
    """The largest Eq. 4.1 distance of the poses ``u`` from the straight line between the first and last."""
    seen = _advance(u)
    return float(pose_distance(u, u[0] + seen[:, None] * (u[-1] - u[0])).max())


def measure(detector: LandmarkDetector, speaker, fa: np.ndarray, fb: np.ndarray, distance: float) -> dict:
    forward, backward = optical_flow(fa, fb), optical_flow(fb, fa)
    frames = [morph_frames(fa, fb, float(t), forward, backward) for t in ALPHAS]
    size = (fa.shape[1], fa.shape[0])
    track = detector.track([frames[0]] * SETTLE + frames)
    poses = estimate_poses(track, speaker.mask(), size, smoothness=0.0)
    if not poses.valid[SETTLE:].all():
        return {"faces": False}
    u = pose_units(poses.vector[SETTLE:], distance)
    points = track.points[SETTLE:, :, :2].astype(np.float64)
    carried = warped_onto(fb, fa, backward)  # fa moved all the way along the flow: drawn at fb's pixels
    pair = detector.track([carried] * SETTLE + [carried, fb])
    ends = estimate_poses(pair, speaker.mask(), size, smoothness=0.0)
    e = pose_units(ends.vector[SETTLE:], distance)
    return {
        "faces": True,
        "pose_step": round(float(pose_distance(u[0], u[-1])), 3),
        "landmarks": round(float(np.abs(_advance(points) - ALPHAS).max()), 3),
        "pose": round(float(np.abs(_advance(u) - ALPHAS).max()), 3),
        "pose_bump": round(_off_line(u), 3),
        "warped_to_b": round(float(pose_distance(e[0], e[1])), 3) if ends.valid[SETTLE:].all() else None,
    }


def rigid(frame: np.ndarray) -> np.ndarray:
    """``frame`` turned by 2° about its centre and moved by (4, 2) px."""
    h, w = frame.shape[:2]
    m = cv2.getRotationMatrix2D((w / 2, h / 2), 2.0, 1.0)
    m[:, 2] += (4.0, 2.0)
    return cv2.warpAffine(frame, m, (w, h), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)


def summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if r["faces"]]
    return {k: {"median": round(float(np.median([r[k] for r in ok if r[k] is not None])), 3),
                "max": round(float(np.max([r[k] for r in ok if r[k] is not None])), 3)}
            for k in ("landmarks", "pose", "pose_bump", "warped_to_b", "pose_step")} if ok else {}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", required=True, help="the database the timeline was rendered from")
    ap.add_argument("--timeline", required=True, help="say --timeline JSON")
    ap.add_argument("--joins", help="comma-separated first frames of the transitions to measure")
    ap.add_argument("--control", action="store_true", help="also a rigid motion of each first frame")
    args = ap.parse_args()
    speaker = open_speaker(args.speaker)
    timeline = json.loads(Path(args.timeline).read_text(encoding="utf-8"))
    distance = camera_distance(speaker.background_rows())
    wanted = None if not args.joins else {int(x) for x in args.joins.split(",")}
    rows, control = [], []
    with LandmarkDetector() as detector:
        for t in timeline["head_motion"]["transitions"]:
            if wanted is not None and t["first_frame"] not in wanted:
                continue
            bu, brow, au, arow = timeline["frames"][t["first_frame"]]["background"]["transition"]
            fa = load_background(speaker, bu, brow, 1).frames[0]
            fb = load_background(speaker, au, arow, 1).frames[0]
            rows.append({"first_frame": t["first_frame"], **measure(detector, speaker, fa, fb, distance)})
            if args.control:
                control.append(measure(detector, speaker, fa, rigid(fa), distance))
    out = {"benchmark": "morph_linearity", "timeline": args.timeline, "transitions": len(rows)}
    out["summary"] = summary(rows)
    if args.control:
        out["summary_control"] = summary(control)
    print(json.dumps({**out, "per_transition": rows}, indent=1))


if __name__ == "__main__":
    main()
