"""How close can any unit selection come? The oracle bound of the sec. 5.1 evaluation on GRID s1 dev.

The thesis' selection draws the mouth of every output frame from the database frames of the frame's
viseme (Table 2.1). This benchmark keeps that restriction and everything else of the selection
(target cost, concatenation cost, Viterbi, the default weights) but adds to the target cost the
distance to the *real* recording's lip heights, in the form of the audio target
(``synthesis.targets.audio_target``: outer and inner height in units of a tenth of the mouth width,
times ``--weights``), as if the audio lip model heard them exactly. An oracle sees the answer, so
its scores bound what better costs could reach with this database and these phone labels: a target
the oracle misses cannot be met by any selection from the same candidates.

The oracle follows the real heights as the selection of transcribed recorded speech follows the
heard ones: with the concatenation cost weakened by the speaker's ``heard_concatenation``. Prints one
JSON object: the ``evaluate`` summary (closure match, closure offset, R_TP, F_TP, r_h, r_pca,
Eq. 5.1–5.3, 2.16) of the unit selection from the phones alone (``phones_only``: text), with the lip
heights the audio lip model heard (``heard``: the default for recorded speech, what ``evaluate``
reports as ``unit_selection``), and of the oracle at each weight.

    .venv/bin/python benchmarks/evaluate_bound.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--cache DIR] [--weights 0.3 1.0 3.0]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from talkinghead.database.store import open_speaker
from talkinghead.evaluate import objective
from talkinghead.evaluate.compare import shown_trajectory
from talkinghead.evaluate.trajectories import fill_invalid
from talkinghead.optimize.training import LeftOut, load_left_out
from talkinghead.speech.lipmodel import lip_heights
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.morph import linked_rows
from talkinghead.synthesis.mouth import select_mouths
from talkinghead.synthesis.targets import audio_target, heard_target

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"
FIGURES = ("closure_match_rate", "closure_offset_mean", "r_tp", "f_tp", "r_h", "r_pca",
           "closures_real", "closures_matched", "tp_real", "tp_matched")  # fmt: skip


def summary(scores: list[objective.ObjectiveScores]) -> dict[str, float]:
    agg = objective.aggregate(scores)
    return {k: round(agg[k], 4) for k in FIGURES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--cache", default="/tmp/talkinghead-bench/evaluate-cache")
    ap.add_argument("--weights", type=float, nargs="+", default=[0.3, 1.0, 3.0])
    args = ap.parse_args()
    speaker = open_speaker(args.speaker)
    items, skipped = load_left_out(speaker, [args.dev], cache=Path(args.cache), workers=2, what="dev")
    index = SelectionIndex.from_speaker(speaker)
    f = speaker.frames
    linked = linked_rows(speaker)
    heights = lip_heights(f)

    w = index.weights
    mouth_width = speaker.view_mouth_width

    def scores(item: LeftOut, weight: float | None, heard: bool = False) -> objective.ObjectiveScores:
        target = None
        if heard:
            target = heard_target(heights, item.heard_lips, mouth_width, w)
        elif weight is not None:
            r = item.real
            assert r.valid is not None
            real = lip_heights(r)
            wanted = np.column_stack([fill_invalid(real[:, k], r.valid) for k in range(real.shape[1])])
            target = audio_target(heights, wanted, mouth_width, weight, w.heard_concatenation)
        selection = select_mouths(index, list(item.phones), feature_target=target)
        traj = shown_trajectory(selection, f.inner_height, f.outer_height, f.pca, linked)
        return objective.score_utterance(traj, item.real, item.phones, speaker.view_mouth_width, item.fps)

    out: dict = {"benchmark": "evaluate_bound", "speaker": str(speaker.path), "recordings": len(items),
                 "skipped": skipped, "phones_only": summary([scores(it, None) for it in items]),
                 "heard": summary([scores(it, None, heard=True) for it in items])}  # fmt: skip
    for weight in args.weights:
        out[f"oracle_{weight:g}"] = summary([scores(it, weight) for it in items])
    print(json.dumps(out))


if __name__ == "__main__":
    main()
