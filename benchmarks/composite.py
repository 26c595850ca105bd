"""How the pasted mouth looks on each speaker: seam, flicker and sharpness of `say` against the recordings.

For every speaker database given (``NAME=DIR``; ``default`` is the built-in default speaker), the CLI
speaks a fixed ~10 s text into an MP4 (as a user would), and :mod:`talkinghead.evaluate.composite`
measures it from the video alone: the CIELAB step between the skin just inside and just outside the
renderer's pasting region (ΔE per sector of its edge), how far it departs from the step the face
itself shows there (the seam excess), that step's frame-to-frame flicker, and the Laplacian variance
of the mouth. The same measurement of the background recording the video was rendered on (up to
``--real-frames`` frames of it, where nothing is pasted) is the reference. Acceptance: seam excess
and flicker within 1.2× of the recording's, sharpness ≥ 0.8 of its. ``--sheets DIR`` writes
a contact sheet of 12 frames of every rendered video (``NAME.png``) and keeps the videos.

Prints one JSON object (progress on stderr).

    .venv/bin/python benchmarks/composite.py grid=/tmp/talkinghead-bench/grid_train \\
        obama=/tmp/talkinghead-bench/obama andrew=/tmp/talkinghead-bench/andrew \\
        vidtimit=/tmp/talkinghead-bench/vidtimit default [--sheets /tmp/sheets]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.evaluate.composite import measure_video, seam_bands, seam_reference, summarise
from talkinghead.synthesis.render import Renderer

TEXT = (
    "Good evening. Tonight I want to talk about the economy, and about the people who make it work "
    "every day. We have a lot of work to do, and I believe we can do it together."
)


def contact_sheet(video: Path, out: Path, count: int = 12, columns: int = 4) -> list[int]:
    """``count`` evenly spaced frames of ``video`` in a grid, each labelled with its index."""
    from talkinghead.vision.video import read_frames

    frames = list(read_frames(video))
    idx = np.linspace(0, len(frames) - 1, count).round().astype(int)
    tiles = []
    for i in idx:
        tile = np.ascontiguousarray(frames[i])
        cv2.putText(tile, str(i), (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 0), 1)
        tiles.append(tile)
    rows = [np.hstack(tiles[r : r + columns]) for r in range(0, count, columns)]
    cv2.imwrite(str(out), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    return idx.tolist()


def background_video(speaker: Speaker, renderer: Renderer) -> str:
    """The source video of the renderer's default background recording: the reference."""
    utt = renderer.background.utterance
    return next(e["source"] for e in speaker.meta["sources"] if e["utterance"] == utt)


def measure(speaker: Speaker, video: Path, real_frames: int) -> dict:
    """The composite figures of ``video`` against those of its background recording."""
    renderer = Renderer(speaker)
    norm = renderer.normalizer
    bands = seam_bands(renderer.paste_alpha, norm.face, speaker.frames.landmarks[speaker.frames.valid])
    mask = speaker.mask()
    t0 = time.perf_counter()
    reference = measure_video(background_video(speaker, renderer), norm, mask, bands, max_frames=real_frames)
    real = summarise([reference])
    synth = summarise([measure_video(video, norm, mask, bands)], seam_reference([reference]))
    ratio = {
        k: round(getattr(synth, k) / max(getattr(real, k), 1e-9), 3)
        for k in ("seam_delta_e", "seam_excess", "seam_flicker", "sharpness")
    }
    return {
        "background": renderer.background.utterance,
        "real": real.as_dict(),
        "say": synth.as_dict(),
        "ratio": ratio,
        "accept": {
            "seam_within_1.2": ratio["seam_excess"] <= 1.2,
            "flicker_within_1.2": ratio["seam_flicker"] <= 1.2,
            "sharpness_at_least_0.8": ratio["sharpness"] >= 0.8,
        },
        "measure_s": round(time.perf_counter() - t0, 1),
    }


def say(speaker_dir: str | None, out: Path) -> float:
    """Run ``talkinghead say`` of :data:`TEXT` into ``out``; its wall time / audio duration."""
    cmd = [sys.executable, "-m", "talkinghead.cli", "say", TEXT, "-o", str(out)]
    if speaker_dir is not None:
        cmd += ["--speaker", speaker_dir]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(proc.stderr)
    import av

    with av.open(str(out)) as c:
        audio = next(s for s in c.streams if s.type == "audio")
        duration = float(audio.duration * audio.time_base)
    return (time.perf_counter() - t0) / duration


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speakers", nargs="+", help="NAME=DIR speaker databases, or 'default'")
    ap.add_argument("--real-frames", type=int, default=600)
    ap.add_argument("--sheets", help="folder for contact sheets and the rendered videos")
    args = ap.parse_args()
    sheets = Path(args.sheets) if args.sheets else None
    if sheets is not None:
        sheets.mkdir(parents=True, exist_ok=True)
    report: dict = {"benchmark": "composite", "text": TEXT}
    with tempfile.TemporaryDirectory() as tmp:
        for item in args.speakers:
            name, _, path = item.partition("=")
            path = path or None
            if path is None and name != "default":
                sys.exit(f"{item}: give NAME=DIR, or 'default' for the built-in speaker")
            video = (sheets or Path(tmp)) / f"{name}.mp4"
            print(f"{name}: say", file=sys.stderr)
            rtf = say(path, video)
            if path is None:
                from talkinghead.studio.default import open_default_speaker

                speaker = open_default_speaker()
            else:
                speaker = open_speaker(path)
            print(f"{name}: measuring", file=sys.stderr)
            row = measure(speaker, video, args.real_frames)
            row["say_wall_over_audio"] = round(rtf, 3)
            if sheets is not None:
                row["sheet"] = str(sheets / f"{name}.png")
                row["sheet_frames"] = contact_sheet(video, sheets / f"{name}.png")
            report[name] = row
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
