"""Do a small database's own sentences choose better selection weights than the defaults? Two folds, held out.

For every speaker database given (``NAME=DIR``), its speech sentences (each selected for with its own
utterance left out, as ``optimize --database-sentences`` holds them out) are split into two folds,
alternating in name order. On one fold NSGA-II searches the weights and the choice is made as
``optimize`` makes it (the front's most similar point, kept only when it beats the current weights by
more than two standard errors per sentence); the other fold, which took no part in the choice, scores
the chosen weights, the front's best point and the defaults. Then the folds swap. This is the question
``build`` would answer by optimising a small database by itself: whether what the optimiser finds on a
few sentences holds on others of the same speaker.

Prints one JSON object (progress on stderr).

    .venv/bin/python benchmarks/small_defaults.py obama=/tmp/i18/db_obama_prior \\
        andrew=/tmp/i18/db_andrew_prior fadg0=/tmp/i18/db_fadg0_prior
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.database.store import open_speaker
from talkinghead.models.weights import Weights
from talkinghead.optimize.objectives import TrainingData, evaluate_sentences
from talkinghead.optimize.pareto import run_nsga2
from talkinghead.optimize.run import choose_weights, training_data
from talkinghead.optimize.space import DEFAULT_GENERATIONS, DEFAULT_POPULATION, WEIGHTS_ONLY, search_space
from talkinghead.optimize.training import database_sentences

FIGURES = ("r_pca", "r_h", "closure_match_rate", "r_tp")


def _figures(evaluation: Any) -> dict[str, float]:
    d = evaluation.to_dict()
    return {k: round(d[k], 4) if d[k] is not None else None for k in FIGURES}


def fold(data: TrainingData, base: Weights, train_idx: np.ndarray, test_idx: np.ndarray,
         args: argparse.Namespace) -> dict[str, Any]:  # fmt: skip
    """Optimise on the sentences ``train_idx`` of ``data`` (all the database's), score on ``test_idx``."""
    sentences = data.sentences
    train = dataclasses.replace(data, sentences=tuple(sentences[i] for i in train_idx))
    test = dataclasses.replace(data, sentences=tuple(sentences[i] for i in test_idx))
    reference, base_sim = evaluate_sentences(train, base)
    space = search_space(WEIGHTS_ONLY, base)
    with tempfile.TemporaryDirectory() as work:
        result = run_nsga2(train, space, population=args.population, generations=args.generations,
                           workers=args.workers, seed=args.seed, work=Path(work),
                           closure_floor=reference.closure_match_rate)  # fmt: skip
    choice = choose_weights(train, space, result, base, reference, base_sim, lambda m: print(m, file=sys.stderr))
    held = {name: evaluate_sentences(test, w) for name, w in
            (("defaults", base), ("chosen", choice.weights), ("front_best", choice.front_best))}  # fmt: skip
    sim = {name: s for name, (_, s) in held.items()}
    return {
        "train_sentences": len(train_idx),
        "test_sentences": len(test_idx),
        "kept_defaults": choice.kept,
        "gain_on_training": choice.gain.to_dict(),
        "held_out": {name: _figures(e) for name, (e, _) in held.items()},
        "held_out_similarity_gain_front_best": round(float(np.nanmean(sim["front_best"] - sim["defaults"])), 4),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("speakers", nargs="+", help="NAME=DIR speaker databases")
    ap.add_argument("--population", type=int, default=DEFAULT_POPULATION)
    ap.add_argument("--generations", type=int, default=DEFAULT_GENERATIONS)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    out: dict[str, Any] = {"benchmark": "small_defaults", "population": args.population,
                           "generations": args.generations}  # fmt: skip
    for spec in args.speakers:
        name, _, db = spec.partition("=")
        t0 = time.perf_counter()
        speaker = open_speaker(db)
        base = speaker.meta.selection_weights()
        data = training_data(speaker, database_sentences(speaker), base)
        n = len(data.sentences)
        idx = np.arange(n)
        folds = [fold(data, base, idx[k::2], idx[1 - k :: 2], args) for k in (0, 1)]
        for k in (0, 1):
            print(f"{name}: fold {k} done", file=sys.stderr)
        mean = {
            who: {f: round(float(np.mean([x["held_out"][who][f] for x in folds])), 4) for f in FIGURES}
            for who in ("defaults", "chosen", "front_best")
        }
        out[name] = {"sentences": n, "folds": folds, "mean_held_out": mean,
                     "seconds": round(time.perf_counter() - t0, 1)}  # fmt: skip
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
