"""The objective evaluation of sec. 5.1 on GRID s1 dev, against the acceptance figures of issue 4.

1. ``talkinghead evaluate --json`` (a subprocess, timed) with the ``grid_train`` database (built from
   ``grid_s1/train`` by ``benchmarks/build_grid.py``) on all 32 ``grid_s1/dev`` recordings, which are
   left out of it: unit selection, the two baselines (the target cost of Eq. 2.1 only; one image per
   viseme) and the ablation ``heard_target_only`` (target cost and audio target, no concatenation).
   Printed per method: closure match (Eq. 5.1, one-to-one, and the literal count ratio), at p/b/m,
   closure offset, R_TP, F_TP (Eq. 5.2–5.3), r_h, r_pca (Eq. 2.16), silence-open rates; and every
   acceptance figure with its target and whether it is met; ``composite``: the rendered selections'
   look beside the recordings' (seam and skin excess, flicker, sharpness; evaluate's report).
   With ``--no-transcripts`` the same videos without their ``.align`` files: the phones are recognised,
   the audio target comes from the sound-only lip model (audio-only driving); the figures are then
   against the recognised phones where they need phones (p/b/m closures, silence).
2. With ``--others DIR...`` (speaker databases of other corpora, e.g. ``benchmarks/build_other.py``'s
   VidTIMIT and HDTF builds): each database's utterances selected for with their own utterance left out
   (their alignment drives the selection, their measured trajectories are the reference), unit
   selection and target cost only: is the selection as close to real footage of other speakers?

Prints one JSON object (the subprocess' progress on stderr).

    .venv/bin/python benchmarks/evaluate_grid.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--dev ../shared/data/grid_s1/dev] [--no-transcripts] [--others /tmp/talkinghead-bench/other_v4/vidtimit_fadg0 ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

from talkinghead.database.store import open_speaker
from talkinghead.optimize.objectives import evaluate_weights
from talkinghead.optimize.run import training_data
from talkinghead.optimize.training import database_sentences

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"
FIGURES = ("closure_match_rate", "closure_count_ratio", "closure_match_rate_bilabial", "closure_offset_mean",
           "r_tp", "f_tp", "r_h", "r_pca", "pooled_closure_match_rate", "pooled_r_tp", "pooled_f_tp",
           "closures_real", "closures_matched", "closures_real_bilabial", "closures_matched_bilabial",
           "tp_real", "tp_synth", "tp_matched",
           "silence_open_rate_synth", "silence_open_rate_real")  # fmt: skip
BASELINES = ("target_only", "viseme_images")


def acceptance(summary: dict[str, dict]) -> dict[str, dict]:
    """Issue 4's figures: value, target and whether it is met (unit selection; 'beats' vs both baselines)."""
    us = summary["unit_selection"]
    out: dict[str, dict] = {}
    for key, op, target in (("closure_match_rate", ">=", 0.95), ("r_tp", ">=", 0.80), ("f_tp", "<=", 0.25),
                            ("r_h", ">=", 0.75), ("r_pca", ">=", 0.85)):  # fmt: skip
        v = us[key]
        out[key] = {"value": round(v, 4), "standard_error": _se(us, key), "target": f"{op} {target}",
                    "met": bool(v >= target if op == ">=" else v <= target)}  # fmt: skip
    off = us["closure_offset_mean"]
    out["closure_offset_mean"] = {
        "value": round(off, 4),
        "standard_error": _se(us, "closure_offset_mean"),
        "target": "|x| <= 1 frame",
        "met": bool(abs(off) <= 1),
    }
    for key in ("r_tp", "r_h"):
        others = {b: round(summary[b][key], 4) for b in BASELINES}
        out[f"{key}_beats_baselines"] = {"value": round(us[key], 4), "baselines": others,
                                         "met": bool(all(us[key] > v for v in others.values()))}  # fmt: skip
    return out


def _se(row: dict, key: str) -> float | None:
    """The standard error over the utterances of a mean figure (None where undefined)."""
    se = row.get(f"{key}_se")
    return None if se is None else round(se, 4)


def held_out(path: str) -> dict:
    """Every speech utterance of the database at ``path`` selected for without its own utterance."""
    speaker = open_speaker(path)
    sentences = database_sentences(speaker)
    weights = speaker.meta.selection_weights()
    data = training_data(speaker, sentences, weights)
    out: dict = {"speaker": path, "utterances": len(sentences), "frames": data.frames}
    methods = (
        ("unit_selection", weights),
        ("target_only", replace(weights, wcc=0.0, wat=0.0)),
        ("heard_target_only", replace(weights, wcc=0.0)),
    )
    for name, w in methods:
        e = evaluate_weights(data, w)
        out[name] = {
            k: round(getattr(e, k), 4)
            for k in ("closure_match_rate", "r_tp", "f_tp", "r_h", "r_pca", "sl_avg")
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--others", nargs="*", default=[])
    ap.add_argument("--no-transcripts", action="store_true",
                    help="drive the selection as untranscribed speech: the dev videos without their .align files "
                         "(phones recognised, the sound-only lip model)")  # fmt: skip
    args = ap.parse_args()
    exe = Path(sys.executable).with_name("talkinghead")
    with tempfile.TemporaryDirectory() as tmp:
        dev = Path(args.dev)
        if args.no_transcripts:  # the same videos, no transcripts beside them
            dev = Path(tmp)
            for video in sorted(Path(args.dev).glob("*.mpg")):
                (dev / video.name).symlink_to(video.resolve())
        t0 = time.perf_counter()
        run = subprocess.run([str(exe), "evaluate", "--speaker", args.speaker, str(dev), "--json"],
                             stdout=subprocess.PIPE, text=True, check=True)  # fmt: skip
        wall = time.perf_counter() - t0
    report = json.loads(run.stdout)
    summary = {m: {k: report["summary"][m].get(k) for k in FIGURES} for m in report["summary"]}
    out = {
        "benchmark": "evaluate_grid",
        "speaker": args.speaker,
        "transcripts": not args.no_transcripts,
        "weights": open_speaker(args.speaker).meta.selection_weights().to_dict(),
        "recordings": report["recordings"],
        "skipped": report["skipped"],
        "evaluate_wall_seconds": round(wall, 1),
        "summary": summary,
        "acceptance": acceptance(report["summary"]),
        "composite": report["composite"],
        "other_speakers_held_out": [held_out(p) for p in args.others],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
