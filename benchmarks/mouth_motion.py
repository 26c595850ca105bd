"""How much the rendered mouth changes from frame to frame, beside the recording it was driven by.

Shorter segments (a weaker concatenation cost ``wcc``) follow the lips closer but join more often,
and every join is a jump the morph has to hide. This measures the result on video: GRID s1 dev clips
(left out of the ``grid_train`` database) are spoken by the database with their own sound and
transcript (``say --audio --transcript``, the speaker's weights or ``--weights`` overrides), and the
rendered video and the recording are read back alike: the face tracked
(:class:`~talkinghead.vision.landmarks.LandmarkDetector`), its pose estimated, each frame normalized
to the speaker's mouth view (:meth:`~talkinghead.vision.normalize.Normalizer.view`), and inside the
renderer's pasting region the mean absolute change of grey level per frame (``speed``, first
difference) and its change (``acceleration``, second difference: a jump in and out again). A
rendered mouth that jitters shows a larger acceleration than the recording.

Prints one JSON object: per clip and the mean over clips of each figure, rendered and recorded, and
their ratio.

    .venv/bin/python benchmarks/mouth_motion.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--clips 8] [--weights '{"wcc": 1.0}'] [--work /tmp/mouth_motion]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from talkinghead.analysis.recordings import discover
from talkinghead.app.say import SayFiles, SayRequest, say_to_files
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.synthesis.render import Renderer
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.pose import estimate_poses
from talkinghead.vision.video import read_frames

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"


def mouth_changes(speaker: Speaker, renderer: Renderer, detector: LandmarkDetector, video: Path) -> dict:
    """Mean and p95 over frames of the grey-level speed and acceleration inside the pasting region."""
    frames = list(read_frames(video))
    track = detector.track(iter(frames))
    poses = estimate_poses(track, speaker.mask(), (frames[0].shape[1], frames[0].shape[0]))
    inside = np.asarray(renderer.paste_alpha) > 0.5
    seen = poses.valid & track.valid
    grey = np.full((len(frames), int(inside.sum())), np.nan)
    for i in np.flatnonzero(seen):
        grey[i] = cv2.cvtColor(renderer.normalizer.view(frames[i], poses[i])[0], cv2.COLOR_RGB2GRAY)[inside]
    speed = np.abs(grey[2:] - grey[1:-1]).mean(axis=1)
    accel = np.abs(grey[2:] - 2 * grey[1:-1] + grey[:-2]).mean(axis=1)
    s, a = speed[np.isfinite(accel)], accel[np.isfinite(accel)]  # three seen frames in a row
    return {"speed_mean": round(float(s.mean()), 3), "speed_p95": round(float(np.percentile(s, 95)), 3),
            "acceleration_mean": round(float(a.mean()), 3), "acceleration_p95": round(float(np.percentile(a, 95)), 3)}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--clips", type=int, default=8, help="the first N dev clips")
    ap.add_argument("--weights", default=None, help="JSON object of Weights fields overriding the speaker's")
    ap.add_argument("--work", default="/tmp/mouth_motion", help="folder for the rendered videos")
    args = ap.parse_args()
    speaker = open_speaker(args.speaker)
    weights = speaker.meta.selection_weights()
    if args.weights:
        weights = replace(weights, **json.loads(args.weights))
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    renderer = Renderer(speaker)
    rows = []
    with LandmarkDetector() as detector:
        for rec in discover([args.dev])[: args.clips]:
            out = work / f"{rec.id}.mp4"
            request = SayRequest(audio=Path(rec.video), transcript=rec.text, speaker=Path(args.speaker), weights=weights)
            result = say_to_files(request, SayFiles(video=out))
            rendered = mouth_changes(speaker, renderer, detector, out)
            recorded = mouth_changes(speaker, renderer, detector, Path(rec.video))
            rows.append({"clip": rec.id, "mean_segment": round(result.mean_segment, 2),
                         "rendered": rendered, "recorded": recorded})  # fmt: skip
    keys = rows[0]["rendered"].keys()
    mean = {side: {k: round(float(np.mean([r[side][k] for r in rows])), 3) for k in keys}
            for side in ("rendered", "recorded")}  # fmt: skip
    mean["ratio"] = {k: round(mean["rendered"][k] / mean["recorded"][k], 3) for k in keys}
    mean["mean_segment"] = round(float(np.mean([r["mean_segment"] for r in rows])), 2)
    print(json.dumps({"benchmark": "mouth_motion", "speaker": args.speaker, "weights": weights.to_dict(),
                      "clips": len(rows), "mean": mean, "per_clip": rows}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
