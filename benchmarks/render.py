"""Speed of the compositing renderer (``synthesis.render``) against the physical floor of video I/O.

On a speaker database, ``--frames`` output frames (default 500) are rendered from a fixed sequence of
database rows (every ``--step``-th row, default 7: mouths from many utterances) onto the default
background sequence (ping-pong), without encoding. In the same run, the floor: PyAV decode of the same
number of source frames (the database's source videos in order) and libx264 ``ultrafast`` encode
(PyAV) of the rendered frames. Printed as one JSON object:

* ``render_fps``: frames / render time (reading mouths from the database, colour match, paste;
  the per-background-frame caches start empty, so their cost is included), ``render_fps_warm`` the
  same with the caches filled; ``setup_s``: opening the renderer and decoding the background.
* ``decode_ms``, ``encode_ms``, ``render_ms``: per frame.
* ``ratio_render_to_floor``: render time / (decode + encode time) (target ≤ 2).
* ``colour_match_off_fps``: render speed without the colour match.
* ``feature_warp_ms``: median time of one lip-shape warp of a mouth image
  (:func:`~talkinghead.synthesis.morph.feature_warp`, the shape correction's and the morphs' warp),
  the database's first mouth with its lower lip 3 px lower, 30 calls.
* ``seam_error_edge_band``: mean |rendered − background frame| (grey levels) in the feathered edge
  of the pasted region, without (``plain``) and with (``matched``) the colour match: mouths of other
  utterances, whose lighting differs, pasted onto the background (the background's own skin is the
  seam-free truth there).

    .venv/bin/python benchmarks/render.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--frames 500] [--step 7] [--profile]

``--profile`` prints the top functions of the render loop (cProfile) to stderr.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from talkinghead.database.store import Speaker, open_speaker
from talkinghead.synthesis.morph import feature_warp
from talkinghead.synthesis.render import Renderer, background_frame_index


def decode_seconds(videos: list[str], count: int) -> tuple[float, int]:
    """Time to decode ``count`` frames (RGB arrays) from ``videos`` in order with PyAV."""
    import av

    n = 0
    t0 = time.perf_counter()
    for path in videos:
        with av.open(path) as container:
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"
            for frame in container.decode(stream):
                frame.to_ndarray(format="rgb24")
                n += 1
                if n >= count:
                    return time.perf_counter() - t0, n
    return time.perf_counter() - t0, n


def encode_seconds(frames: list[np.ndarray], fps: float) -> float:
    """Time to encode ``frames`` with libx264 ``ultrafast`` (PyAV) into an MP4 file."""
    import av

    h, w = frames[0].shape[:2]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with av.open(str(Path(tmp) / "out.mp4"), "w") as container:
            stream = container.add_stream("libx264", rate=round(fps))
            stream.width, stream.height, stream.pix_fmt = w, h, "yuv420p"
            stream.options = {"preset": "ultrafast"}
            for f in frames:
                for packet in stream.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                    container.mux(packet)
            for packet in stream.encode():
                container.mux(packet)
        return time.perf_counter() - t0


def seam_errors(
    renderer: Renderer, matched: list[np.ndarray], plain: list[np.ndarray], rows: np.ndarray, every: int = 5
) -> dict[str, float]:
    """Mean |rendered − background| (grey levels) in the feathered edge of the pasted region
    (frame alpha in (0.05, 0.95): cheeks, chin, neck side, where the background frame itself is the
    seam-free truth), with and without the colour match, over every ``every``-th frame."""
    bg = renderer.background
    errs: dict[str, list[float]] = {"plain": [], "matched": []}
    for i in range(0, len(rows), every):
        _, alpha = renderer.speaker.mouths(int(rows[i]))
        a = renderer.frame_alpha(i, alpha[0])
        band = (a > 0.05) & (a < 0.95)
        if not band.any():
            continue
        orig = bg.frames[background_frame_index(i, len(bg))].astype(np.float32)
        errs["plain"].append(float(np.abs(plain[i][band] - orig[band]).mean()))
        errs["matched"].append(float(np.abs(matched[i][band] - orig[band]).mean()))
    return {k: round(float(np.mean(v)), 3) for k, v in errs.items()}


def feature_warp_seconds(speaker: Speaker, calls: int = 30) -> float:
    """Median seconds of :func:`feature_warp` of the first mouth image, its lower lip 3 px lower."""
    image = speaker.mouths(0)[0][0]
    src = np.asarray(speaker.frames.landmarks[0], np.float64)
    dst = src + np.where(src[:, 1:] > src[:, 1].mean(), [0.0, 3.0], 0.0)
    feature_warp(image, src, dst)
    times = []
    for _ in range(calls):
        t0 = time.perf_counter()
        feature_warp(image, src, dst)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--frames", type=int, default=500)
    ap.add_argument("--step", type=int, default=7)
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args(argv)

    speaker = open_speaker(args.speaker)
    rows = (np.arange(args.frames) * args.step) % len(speaker)

    t0 = time.perf_counter()
    renderer = Renderer(speaker)
    background = renderer.background
    setup = time.perf_counter() - t0

    profiler = cProfile.Profile() if args.profile else None
    if profiler:
        profiler.enable()
    t0 = time.perf_counter()
    frames = list(renderer.render(rows))
    render = time.perf_counter() - t0
    if profiler:
        profiler.disable()
        buf = io.StringIO()
        pstats.Stats(profiler, stream=buf).sort_stats("cumulative").print_stats(25)
        print(buf.getvalue(), file=sys.stderr)
    t0 = time.perf_counter()
    for _ in renderer.render(rows):
        pass
    warm = time.perf_counter() - t0
    plain = Renderer(speaker, background, match_colour=False)
    for _ in plain.render(rows[: len(background)]):  # fill its caches
        pass
    t0 = time.perf_counter()
    plain_frames = list(plain.render(rows))
    no_match = time.perf_counter() - t0
    seam = seam_errors(renderer, frames, plain_frames, rows)
    warp = feature_warp_seconds(speaker)

    videos = [s.source for s in speaker.meta.sources]
    decode, decoded = decode_seconds(videos, len(frames))
    encode = encode_seconds(frames, speaker.fps)
    n = len(frames)
    h, w = frames[0].shape[:2]
    result = {
        "speaker": str(args.speaker),
        "frames": n,
        "frame_size": [w, h],
        "background": {"utterance": background.utterance, "frames": len(background)},
        "rows": {"first": int(rows[0]), "step": args.step},
        "setup_s": round(setup, 3),
        "render_fps": round(n / render, 1),
        "render_fps_warm": round(n / warm, 1),
        "colour_match_off_fps": round(n / no_match, 1),
        "render_ms": round(1000 * render / n, 3),
        "decode_ms": round(1000 * decode / max(decoded, 1), 3),
        "encode_ms": round(1000 * encode / n, 3),
        "seam_error_edge_band": seam,
        "feature_warp_ms": round(1000 * warp, 3),
        "ratio_render_to_floor": round(render / (decode * n / max(decoded, 1) + encode), 3),
    }
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
