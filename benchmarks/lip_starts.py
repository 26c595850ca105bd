"""How much the lip model's random start moves the GRID dev figures: the mean of several starts.

The audio lip models of the ``grid_train`` database are fitted again from the database's own rows
(each utterance's sound decoded from its source and moved by the offset the build corrected, as the
build hears it; the shipped lip prior offered as the build offers it) with ``Training(seed=k)`` for
each ``--seeds`` k, written into a hard-linked copy of the database, and ``evaluate`` of the 32
``grid_s1/dev`` recordings is run with each (mouths shape-corrected, as ``say`` renders them). Prints
one JSON object: per seed the models' held-out r and the unit selection's figures, and their means.

    .venv/bin/python benchmarks/lip_starts.py [--speaker /tmp/talkinghead-bench/grid_train] [--seeds 0 1 2 3]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from talkinghead.analysis.lipmodels import fit_audio_lip_model
from talkinghead.database.layout import MODELS
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.evaluate.compare import evaluate
from talkinghead.speech.audio import delayed, excerpt, load_audio
from talkinghead.speech.lipmodel import Training, lip_heights
from talkinghead.speech.lipprior import load_lip_prior
from talkinghead.speech.spectrum import frame_spectra

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"
FIGURES = ("closure_match_rate", "r_tp", "f_tp", "r_h", "r_pca")


def heard_rows(speaker: Speaker) -> tuple[list[str], list[np.ndarray], dict[str, np.ndarray]]:
    """The utterances in row order, each one's phones and the spectra its sound gives at the
    database's rate (as the build's track stage computes them)."""
    order, phones, spectra = [], [], {}
    f = speaker.frames
    for s in sorted(speaker.meta.sources, key=lambda s: s.rows[0]):
        lo, hi = s.rows
        order.append(s.utterance)
        phones.append(f.phone[lo:hi])
        wav = Path(s.source).with_suffix(".wav")
        audio = excerpt(load_audio(wav if wav.exists() else s.source), s.start, s.start + s.duration)
        spectra[s.utterance] = frame_spectra(delayed(audio, -s.av_offset_s), speaker.fps, hi - lo)
    return order, phones, spectra


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    args = ap.parse_args()
    speaker = open_speaker(args.speaker)
    order, phones, spectra = heard_rows(speaker)
    prior = load_lip_prior()
    runs = {}
    with tempfile.TemporaryDirectory(prefix="lip-starts-") as tmp:
        copy = Path(tmp) / "db"
        subprocess.run(["cp", "-al", args.speaker, str(copy)], check=True)
        for seed in args.seeds:
            models = fit_audio_lip_model(order, phones, spectra, lip_heights(speaker.frames), speaker.frames.valid,
                                         speaker.fps, prior, training=Training(seed=seed))  # fmt: skip
            if isinstance(models, list):
                sys.exit("; ".join(models))
            for name, arrays in models.items():
                path = copy / MODELS / f"{name}.npz"
                path.unlink()  # a hard link: the original database keeps its file
                np.savez(path, **arrays)
            report = evaluate(open_speaker(copy), [args.dev], composite=False)
            s = report["summary"]["unit_selection"]
            runs[seed] = {"held_out_r": {n: round(float(a["held_out_r"]), 4) for n, a in models.items()},
                          **{k: round(s[k], 4) for k in FIGURES}}  # fmt: skip
            print(f"seed {seed}: {runs[seed]}", file=sys.stderr)
        shutil.rmtree(copy)
    mean = {k: round(float(np.mean([r[k] for r in runs.values()])), 4) for k in FIGURES}
    print(
        json.dumps({"benchmark": "lip_starts", "speaker": args.speaker, "runs": runs, "mean": mean}, indent=1)
    )


if __name__ == "__main__":
    main()
