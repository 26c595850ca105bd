"""Weights for a speaker recorded once: ``optimize`` on held-out database sentences alone (no ``--train``).

For each speaker database given (one person each, e.g. HDTF's Obama clips and VidTIMIT fadg0 built by
``talkinghead build``), ``talkinghead optimize --speaker DIR -o W`` with its defaults: every database
sentence, selected for with its own utterance held out, is a training sentence. The chosen weights are
then scored on *every* database (each sentence held out likewise): on its own (what the optimiser saw,
in sample) and on the others (weights it never chose for: do they carry over?), against the default
weights. Printed per weights × database: r_h, r_pca, closure match (Eq. 2.16, 5.1). Prints one JSON
object (progress on stderr).

    .venv/bin/python benchmarks/optimize_other.py DIR [DIR ...] [--out /tmp/talkinghead-bench/optimize-other]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from talkinghead.database.store import open_speaker
from talkinghead.models.weights import Weights
from talkinghead.optimize.objectives import evaluate_weights
from talkinghead.optimize.run import training_data
from talkinghead.optimize.training import database_sentences
from talkinghead.optimize.weightsfile import read_weights


def scores(data, weights: Weights) -> dict[str, float]:
    e = evaluate_weights(data, weights)
    return {
        "r_h": round(e.r_h, 4),
        "r_pca": round(e.r_pca, 4),
        "closure_match_rate": round(e.closure_match_rate, 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speakers", nargs="+")
    ap.add_argument("--out", default="/tmp/talkinghead-bench/optimize-other")
    args = ap.parse_args()
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    exe = Path(sys.executable).with_name("talkinghead")
    names = [Path(p).name for p in args.speakers]
    chosen: dict[str, Weights] = {"default": Weights()}
    runs = {}
    for name, path in zip(names, args.speakers, strict=True):
        w = out_dir / f"{name}.json"
        t0 = time.perf_counter()
        subprocess.run([str(exe), "optimize", "--speaker", path, "-o", str(w), "--workers", "2"], check=True,
                       stdout=subprocess.DEVNULL)  # fmt: skip
        chosen[name] = read_weights(w)
        doc = json.loads(w.read_text())
        runs[name] = {"wall_s": round(time.perf_counter() - t0, 1), "sentences": len(doc["training"]["database_sentences"]),
                      "frames": doc["training"]["frames"], "kept_current_weights": doc["kept_current_weights"],
                      "weights": doc["chosen"]["weights"]}  # fmt: skip
    data = {}
    for name, path in zip(names, args.speakers, strict=True):
        speaker = open_speaker(path)
        data[name] = training_data(speaker, database_sentences(speaker), speaker.meta.selection_weights())
    table = {w: {d: scores(data[d], weights) for d in names} for w, weights in chosen.items()}
    print(json.dumps({"benchmark": "optimize_other", "runs": runs, "scores_by_weights_then_database": table}))


if __name__ == "__main__":
    main()
