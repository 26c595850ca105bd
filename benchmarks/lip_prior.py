"""The speaker-independent audio lip model: its held-out r on every speaker it was not trained on.

Reads the shared recordings of several people (GRID s1 train, HDTF Obama and andrew, VidTIMIT fadg0,
and the clips of ``multi/``) and the synthetic actor's takes (``--synthetic`` sentences, rendered once), measures every frame's lip heights by mouth width from MediaPipe's
landmarks (:func:`talkinghead.vision.landmarks.lip_heights_by_width`), corrects each clip's
audio–video offset as the build does, and pairs them with the sound's log-mel spectra
(:func:`talkinghead.speech.lipprior.prior_inputs`). Then, leaving one speaker group out at a time,
fits the model on the others and correlates its predictions on the group left out with the measured
heights (pooled over the group's frames with a face). Prints one JSON object.

``--write PATH`` also fits the model on every group (but those named by ``--exclude``) and writes
it; the file the package ships is made so: ``--write src/talkinghead/speech/lip_prior.npz``.

    .venv/bin/python benchmarks/lip_prior.py [--grid-clips 60] [--work /tmp/talkinghead-bench/lip_prior]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from talkinghead.analysis.lipdata import ClipRows, clip_rows, load_rows, save_rows
from talkinghead.speech.lipmodel import LipModel, fit_lip_model, held_out_correlations, model_inputs
from talkinghead.speech.lipprior import fit_lip_prior, save_lip_prior
from talkinghead.studio.default import DefaultSession, session_sentences
from talkinghead.studio.synthetic import plan_session, render_session

DATA = Path(os.environ.get("TALKINGHEAD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))


def synthetic_takes(folder: Path, sentences: int) -> list[Path]:
    """The synthetic actor's neutral takes of the first ``sentences`` of the default speaker's session,
    rendered into ``folder`` once (the actor and the voice ship with the package)."""
    manifest = folder / "manifest.jsonl"
    if not manifest.is_file():
        if folder.exists():
            shutil.rmtree(folder)
        takes = plan_session(session_sentences(DefaultSession())[:sentences], smile=0, smile_after=0,
                             conversation=False)  # fmt: skip
        render_session(takes, folder, progress=True)
    return sorted(folder.glob("*.mp4"))


def corpus(data: Path, grid_clips: int) -> list[tuple[str, Path, Path | None]]:
    """``(group, video, audio)`` of every clip with sound; a group is one speaker, or one folder of
    ``multi/`` (other people, held out together)."""
    out: list[tuple[str, Path, Path | None]] = []
    for v in sorted((data / "grid_s1" / "train").glob("*.mpg"))[:grid_clips]:
        out.append(("grid_s1", v, None))
    hdtf = data / "hdtf"
    for v in sorted(hdtf.glob("*.mp4")):
        group = "obama" if "obama" in v.name.lower() else "andrew"
        wav = v.with_suffix(".wav")
        out.append((group, v, wav if wav.exists() else None))
    for v in sorted((data / "vidtimit_fadg0").glob("*.mp4")):
        if not v.stem.startswith("head"):  # the head-rotation takes have no sound
            out.append(("fadg0", v, None))
    for folder in sorted(p for p in (data / "multi").iterdir() if p.is_dir()):
        for v in sorted([*folder.glob("*.mp4"), *folder.glob("*.mpg")]):
            out.append((f"multi/{folder.name}", v, None))
    return out


SPEAKERS = ("grid_s1", "obama", "andrew", "fadg0", "synthetic")
"""Groups of one person with enough clips for a speaker's own model (five folds of whole clips)."""


def held_out(prior: LipModel, clips: list[ClipRows]) -> dict:
    """The prior's r with the measured heights on ``clips``: pooled over their frames with a face,
    and the mean of each clip's own r."""
    predicted = [prior.predict_inputs(prior.inputs(c.spectra)) for c in clips]
    pooled = held_out_correlations(predicted, [c.heights for c in clips], [c.valid for c in clips])
    per_clip = [
        held_out_correlations([p], [c.heights], [c.valid]) for p, c in zip(predicted, clips, strict=True)
    ]
    return {
        "clips": len(clips),
        "frames": int(sum(int(c.valid.sum()) for c in clips)),
        "r_outer": round(float(pooled[0]), 4),
        "r_inner": round(float(pooled[1]), 4),
        "r_outer_per_clip": round(float(np.mean([r[0] for r in per_clip])), 4),
    }


def adaptation(prior: LipModel, clips: list[ClipRows]) -> dict:
    """A speaker's own sound-only model fitted on ``clips`` (five folds of whole clips, as the build
    does), without and with the prior's predictions as inputs: held-out r of the outer height."""
    out = {}
    for name, p in (("own", None), ("own_with_prior", prior)):
        _, held = fit_lip_model([model_inputs(c.spectra, prior=p) for c in clips], [c.heights for c in clips],
                                [c.valid for c in clips], clips[0].fps, uses_phones=False)  # fmt: skip
        r = held_out_correlations(held, [c.heights for c in clips], [c.valid for c in clips])
        out[name] = round(float(r[0]), 4)
    return out


def _rows(args: tuple[Path, Path | None, Path]) -> ClipRows | str:
    video, audio, cache = args
    if cache.exists():
        return load_rows(cache)
    try:
        rows = clip_rows(video, audio)
    except Exception as exc:  # a clip without a face or sound is reported, not fatal
        return f"{video.name}: {exc}"
    save_rows(cache, rows)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid-clips", type=int, default=60, help="GRID s1 train clips used (of 300)")
    ap.add_argument("--work", default="/tmp/talkinghead-bench/lip_prior", help="cache of the measured clips")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--synthetic", type=int, default=10, help="sentences the synthetic actor speaks (0: none)"
    )
    ap.add_argument("--write", help="fit on every group and write the model here")
    ap.add_argument("--exclude", default=[], action="append", metavar="GROUP",
                    help="with --write: leave this group out (a prior for measuring a database of it)")  # fmt: skip
    args = ap.parse_args()
    if not (DATA / "grid_s1").is_dir():
        sys.exit(f"{DATA}: shared data not found; set TALKINGHEAD_DATA")
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    clips = corpus(DATA, args.grid_clips)
    if args.synthetic > 0:
        clips += [("synthetic", v, None) for v in synthetic_takes(work / "synthetic", args.synthetic)]
    jobs = [(v, a, work / f"{v.parent.name}__{v.stem}.npz") for _, v, a in clips]
    # spawned, not forked: the synthetic takes were rendered in this process (MediaPipe and ONNX threads)
    with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        results = list(pool.map(_rows, jobs))
    skipped = [r for r in results if isinstance(r, str)]
    data = [(g, r) for (g, _, _), r in zip(clips, results, strict=True) if not isinstance(r, str)]
    groups = sorted({g for g, _ in data})
    table, adapted = {}, {}
    for held in groups:
        prior = fit_lip_prior([r for g, r in data if g != held])
        test = [r for g, r in data if g == held]
        table[held] = held_out(prior, test)
        if held in SPEAKERS:
            adapted[held] = adaptation(prior, test)
        print(f"{held}: {table[held]} {adapted.get(held, '')}", file=sys.stderr)
    out = {"benchmark": "lip_prior", "grid_clips": args.grid_clips, "held_out": table,
           "adaptation": adapted, "skipped": skipped}  # fmt: skip
    if args.write:
        model = fit_lip_prior([r for g, r in data if g not in args.exclude])
        save_lip_prior(args.write, model)
        out["written"] = {"path": args.write, "bytes": Path(args.write).stat().st_size,
                          "excluded": args.exclude, "clips": sum(g not in args.exclude for g, _ in data)}  # fmt: skip
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
