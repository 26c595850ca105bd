"""Pareto optimisation of the unit-selection weights on GRID s1 (thesis sec. 2.3.2, 2.4.2; issue 6).

The database is ``grid_train`` (built from ``grid_s1/train`` by ``benchmarks/build_grid.py``). The 32
``grid_s1/dev`` recordings, left out of it, are split once and for all by their sorted file names:
even positions (0, 2, …) are the training half the optimiser sees, odd positions (1, 3, …) the test
half it never sees.

1. ``talkinghead optimize`` with its default settings (population, generations, held-out database
   sentences; ``--workers 2``) on the training half, timed end to end as a subprocess (analysis of
   the recordings included).
2. ``talkinghead evaluate --json`` on the test half, once with the optimised ``weights.json`` and
   once with a weights file of the thesis' default weights (:class:`Weights` defaults), side by side:
   r_h, r_pca, R_TP, F_TP, closure match (mean per utterance and pooled) and closure offset.
   Per utterance, the paired differences of r_h and closure match (mean, standard error, how many
   utterances better / equal / worse): with 16 test clips, is a difference more than noise?
3. A second test on many more sentences: the database utterances the optimiser did not hold out for
   training, each selected for with its own utterance left out, optimised vs default weights.

Also printed: the training-set figures of the chosen and the current weights, the selection
criterion, whether the run kept the current weights (no Pareto point beat them on the training
sentences beyond two standard errors of the paired per-sentence gain), that gain and the front's best
weights. Prints one JSON object (progress on stderr).

    .venv/bin/python benchmarks/optimize_grid.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--out /tmp/talkinghead-bench/optimize] [--population P --generations G] [--workers 2]
        [--search wtc,wcc,wccf,wccg,wat]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from talkinghead.models.weights import Weights
from talkinghead.optimize.weightsfile import read_weights, write_weights

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"
FIGURES = ("r_h", "r_pca", "r_tp", "f_tp", "closure_match_rate", "pooled_closure_match_rate",
           "closure_offset_mean", "pooled_r_tp")  # fmt: skip


TRAIN_FIGURES = ("r_h", "r_pca", "closure_match_rate", "tc_avg", "sl_avg", "vc_avg")


def split(dev: Path) -> tuple[list[Path], list[Path]]:
    """The fixed split: sorted video names, even positions train, odd positions test."""
    videos = sorted(p for p in dev.iterdir() if p.suffix == ".mpg")
    return videos[0::2], videos[1::2]


def paired(a: dict[str, dict], b: dict[str, dict]) -> dict[str, dict]:
    """Per-utterance differences a − b of r_h and closure match on the same recordings: mean, its
    standard error, and how many utterances are better / equal / worse (is a difference noise?)."""
    out = {}
    for key in ("r_h", "closure_match_rate"):
        d = np.array(
            [a[u][key] - b[u][key] for u in a if a[u].get(key) is not None and b[u].get(key) is not None]
        )
        out[key] = {
            "mean_difference": round(float(d.mean()), 4),
            "standard_error": round(float(d.std(ddof=1) / np.sqrt(len(d))), 4) if len(d) > 1 else None,
            "better_equal_worse": [
                int((d > 1e-9).sum()),
                int((np.abs(d) <= 1e-9).sum()),
                int((d < -1e-9).sum()),
            ],
        }
    return out


def unseen_database_sentences(speaker_dir: str, used: list[str], optimised: Weights) -> dict:
    """The second test: every speech utterance of the database that was *not* among the optimiser's
    held-out training sentences, each selected for with its own utterance left out (as the optimiser
    scores them), optimised vs default weights: r_h, r_pca, closure match, R_TP (means per sentence).
    Far more sentences than the 16 test clips, but from the database's own session and measurements."""
    from talkinghead.database.store import open_speaker
    from talkinghead.optimize.objectives import evaluate_weights
    from talkinghead.optimize.run import training_data
    from talkinghead.optimize.training import database_sentences

    speaker = open_speaker(speaker_dir)
    seen = set(used)
    rest = [s for s in database_sentences(speaker) if s.exclude not in seen]
    out: dict = {"sentences": len(rest)}
    for name, w in (("optimised", optimised), ("default", Weights())):
        e = evaluate_weights(training_data(speaker, rest, w), w)
        out[name] = {k: round(getattr(e, k), 4) for k in ("r_h", "r_pca", "closure_match_rate", "r_tp")}
    return out


def cli(*args: str) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "talkinghead.cli", *args], capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        sys.exit(f"talkinghead {args[0]} failed ({proc.returncode}):\n{proc.stderr}")
    return proc, wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--out", default="/tmp/talkinghead-bench/optimize")
    ap.add_argument("--population", type=int, help="default: talkinghead optimize's")
    ap.add_argument("--generations", type=int, help="default: talkinghead optimize's")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, help="default: talkinghead optimize's")
    ap.add_argument("--database-sentences", type=int, help="default: talkinghead optimize's")
    ap.add_argument("--search", help="parameters to search (talkinghead optimize --search); default: its own")
    args = ap.parse_args()
    if not (Path(args.speaker) / "speaker.json").is_file():
        sys.exit(f"{args.speaker}: no database; build it with .venv/bin/python benchmarks/build_grid.py")
    train, test = split(Path(args.dev))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    weights = out / "weights.json"
    extra = []
    if args.population:
        extra += ["--population", str(args.population)]
    if args.generations:
        extra += ["--generations", str(args.generations)]
    if args.seed is not None:
        extra += ["--seed", str(args.seed)]
    if args.database_sentences is not None:
        extra += ["--database-sentences", str(args.database_sentences)]
    if args.search:
        extra += ["--search", args.search]
    print(f"optimize on {len(train)} recordings …", file=sys.stderr)
    _, wall = cli("optimize", "--speaker", args.speaker, "--train", *map(str, train), "-o", str(weights),
                  "--plots", str(out / "plots"), "--workers", str(args.workers), *extra)  # fmt: skip
    report = json.loads(weights.read_text())
    default = out / "default_weights.json"
    write_weights(default, Weights(), {"note": "the thesis' default weights (talkinghead's Weights())"})
    side: dict[str, dict] = {}
    per_utt: dict[str, dict[str, dict]] = {}
    for name, file in (("optimised", weights), ("default", default)):
        print(f"evaluate the test half with the {name} weights …", file=sys.stderr)
        proc, _ = cli(
            "evaluate", "--speaker", args.speaker, *map(str, test), "--weights", str(file), "--json"
        )
        result = json.loads(proc.stdout)
        summary = result["summary"]["unit_selection"]
        side[name] = {k: summary.get(k) for k in FIGURES}
        per_utt[name] = {u["utterance"]: u["unit_selection"] for u in result["utterances"]}
    o, d = side["optimised"], side["default"]
    print("evaluate the database sentences the optimiser never saw …", file=sys.stderr)
    unseen = unseen_database_sentences(
        args.speaker, report["training"]["database_sentences"], read_weights(weights)
    )
    print(
        json.dumps(
            {
                "benchmark": "optimize_grid",
                "speaker": args.speaker,
                "split": "grid_s1/dev sorted by name: even positions train, odd positions test",
                "train_recordings": [p.stem for p in train],
                "test_recordings": [p.stem for p in test],
                "settings": {
                    **{k: report["run"][k] for k in ("population", "generations", "workers", "seed")},
                    "database_sentences": len(report["training"]["database_sentences"]),
                },
                "searched": report["searched"],
                "optimize_wall_seconds": round(wall, 1),
                "analysis_seconds": report["run"]["analysis_seconds"],
                "evaluations": report["run"]["evaluations"],
                "evaluations_per_second": report["run"]["evaluations_per_second"],
                "front_points": len(report["front"]),
                "selection_criterion": report["selection_criterion"],
                "kept_current_weights": report["kept_current_weights"],
                "similarity_gain": report["similarity_gain"],
                "front_best_weights": report["front_best"]["weights"],
                "chosen_weights": report["chosen"]["weights"],
                "training": {
                    name: {k: report[key][k] for k in TRAIN_FIGURES}
                    for name, key in (("optimised", "chosen"), ("before", "before"))
                },
                "test_half": side,
                "test_half_paired": paired(per_utt["optimised"], per_utt["default"]),
                "unseen_database_sentences": unseen,
                "acceptance": {
                    "r_h_better": o["r_h"] > d["r_h"],
                    "closure_match_not_worse": o["closure_match_rate"] >= d["closure_match_rate"],
                    "wall_within_20_min": wall <= 1200,
                },
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
