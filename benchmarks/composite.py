"""How the pasted mouth looks on each speaker: seam, flicker and sharpness of `say` against the recordings.

For every speaker database given (``NAME=DIR``; ``default`` is the built-in default speaker), the CLI
speaks a fixed ~10 s text into an MP4 (as a user would), and :mod:`talkinghead.evaluate.composite`
measures it from the video alone: the CIELAB step between the skin just inside and just outside the
renderer's pasting region (ΔE per sector of its edge), how far it departs from the step the face
itself shows there (the seam excess), how far the pasted skin's colour departs from the face's own
there (the skin excess, which sees a smear or a patch away from the edge), the step's frame-to-frame
flicker, and the Laplacian variance of the mouth. The same measurement of the background recording the video was rendered on (up to
``--real-frames`` frames of it, where nothing is pasted) is the reference. Acceptance: seam excess
and flicker within 1.2× of the recording's, sharpness ≥ 0.8 of its. ``--sheets DIR`` writes
a contact sheet of 12 frames of every rendered video (``NAME.png``) and keeps the videos;
``--videos DIR`` measures videos rendered before (``DIR/NAME.mp4``, e.g. by an earlier version)
instead of saying the text, and ``--region lower-face`` measures at the edge of the whole lower face,
where the renderer pasted before the pasting region kept to skin.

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
from talkinghead.evaluate.composite import (
    look_reference,
    measure_video,
    seam_bands,
    shown_sharpness,
    summarise,
)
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
    return next(s.source for s in speaker.meta.sources if s.utterance == utt)


def measure(
    speaker: Speaker, video: Path, rows: np.ndarray, real_frames: int, region: str = "renderer"
) -> dict:
    """The composite figures of ``video`` (showing the database ``rows``) against those of its
    background recording (seams, flicker) and of the recorded frames it shows (sharpness), at the edge
    of the renderer's pasting region (or of the lower-face region, ``region="lower-face"``)."""
    renderer = Renderer(speaker)
    norm = renderer.normalizer
    alpha = renderer.paste_alpha if region == "renderer" else norm.base_alpha
    bands = seam_bands(alpha, norm.face, speaker.frames.landmarks[speaker.frames.valid])
    mask = speaker.mask()
    t0 = time.perf_counter()
    reference = measure_video(background_video(speaker, renderer), norm, mask, bands, max_frames=real_frames)
    real = summarise([reference])
    synth = summarise([measure_video(video, norm, mask, bands)], look_reference([reference]))
    ratio = {
        k: round(getattr(synth, k) / max(getattr(real, k), 1e-9), 3)
        for k in ("seam_delta_e", "seam_excess", "skin_excess", "seam_flicker")
    }
    shown = shown_sharpness(speaker, rows, norm, mask, bands)
    ratio["sharpness"] = round(synth.sharpness / max(shown, 1e-9), 3)
    return {
        "background": renderer.background.utterance,
        "real": {**real.as_dict(), "sharpness_of_the_mouths_shown": round(shown, 2)},
        "say": synth.as_dict(),
        "ratio": ratio,
        "accept": {
            "seam_within_1.2": ratio["seam_excess"] <= 1.2,
            "patches_within_1.2": ratio["skin_excess"] <= 1.2,
            "flicker_within_1.2": ratio["seam_flicker"] <= 1.2,
            "sharpness_at_least_0.8": ratio["sharpness"] >= 0.8,
        },
        "measure_s": round(time.perf_counter() - t0, 1),
    }


def say(speaker_dir: str | None, out: Path) -> float:
    """Run ``talkinghead say`` of :data:`TEXT` into ``out`` (its timeline beside it, ``.json``); its
    wall time / audio duration."""
    cmd = [sys.executable, "-m", "talkinghead.cli", "say", TEXT, "-o", str(out), "--timeline", str(out.with_suffix(".json"))]  # fmt: skip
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
    ap.add_argument(
        "--videos", help="measure the videos NAME.mp4 of this folder (rendered before) instead of saying"
    )
    ap.add_argument("--region", choices=["renderer", "lower-face"], default="renderer",
                    help="where the seam is measured: the renderer's pasting region (default), or the whole "
                    "lower face, where the renderer before this benchmark pasted (its sides lie on the face "
                    "outline: only the upper sectors have skin outside)")  # fmt: skip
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
            if args.videos:
                video, rtf = Path(args.videos) / f"{name}.mp4", float("nan")
            else:
                video = (sheets or Path(tmp)) / f"{name}.mp4"
                print(f"{name}: say", file=sys.stderr)
                rtf = say(path, video)
            if path is None:
                from talkinghead.studio.default import open_default_speaker

                speaker = open_default_speaker()
            else:
                speaker = open_speaker(path)
            print(f"{name}: measuring", file=sys.stderr)
            timeline = json.loads(video.with_suffix(".json").read_text())
            rows = np.array([fr["row"] for fr in timeline["frames"]])
            row = measure(speaker, video, rows, args.real_frames, args.region)
            row["say_wall_over_audio"] = round(rtf, 3)
            if sheets is not None:
                row["sheet"] = str(sheets / f"{name}.png")
                row["sheet_frames"] = contact_sheet(video, sheets / f"{name}.png")
            report[name] = row
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
