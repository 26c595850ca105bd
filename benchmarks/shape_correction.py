"""Shape-corrected mouths (``talkinghead.synthesis.shape``) on GRID s1 dev: lip sync with and without,
the warp's stretch, the seams, and a contact sheet of the most-corrected frames.

1. ``evaluate`` of the 32 ``grid_s1/dev`` recordings against the ``grid_train`` database, the unit
   selection's mouths as selected and as corrected (each corrected mouth measured again on its image:
   ``talkinghead.evaluate.reanalysis``): closure match, at p/b/m, R_TP, F_TP, r_h, r_pca with their
   standard errors; with ``--composite`` also the rendered look (seam and skin excess, flicker,
   sharpness) both ways.
2. Every dev recording driven as ``say --audio`` drives it (its sound and transcript): the share of
   frames corrected, the change of inner lip height, and each corrected frame's largest local stretch
   of its warp over the pasted pixels (``largest_stretch``: 1 = undistorted).
3. With ``--sheet PNG``: the 20 frames whose inner height changed most, selected mouth beside corrected.

Prints one JSON object.

    .venv/bin/python benchmarks/shape_correction.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--dev ../shared/data/grid_s1/dev] [--composite] [--sheet /tmp/shape_sheet.png]
"""

from __future__ import annotations

import argparse
import json
import sys
from itertools import islice
from pathlib import Path

import cv2
import numpy as np

from talkinghead.analysis.recordings import discover
from talkinghead.database.store import open_speaker
from talkinghead.evaluate.compare import evaluate
from talkinghead.speech.audio import load_audio
from talkinghead.synthesis.morph import morphed_mouths
from talkinghead.synthesis.pipeline import Synthesizer
from talkinghead.synthesis.shape import DEFAULT_BOUNDS, corrected_mouth, largest_stretch

DEV = Path(__file__).resolve().parents[2] / "shared" / "data" / "grid_s1" / "dev"
FIGURES = ("closure_match_rate", "closure_match_rate_bilabial", "r_tp", "f_tp", "r_h", "r_inner", "r_pca")


def lip_sync(speaker_dir: str, dev: str, composite: bool) -> dict:
    """The unit selection's figures (and look) as selected and as corrected."""
    speaker = open_speaker(speaker_dir)
    out = {}
    for name, bounds in (("as_selected", None), ("corrected", DEFAULT_BOUNDS)):
        report = evaluate(speaker, [dev], shape=bounds, composite=composite)
        s = report["summary"]["unit_selection"]
        out[name] = {k: round(s[k], 4) for k in FIGURES} | {
            f"{k}_se": round(s[f"{k}_se"], 4) for k in FIGURES
        }
        if composite:
            out[name]["composite_ratio"] = report["composite"]["ratio"]
        print(f"{name}: {out[name]}", file=sys.stderr)
    return out


def corrections(speaker_dir: str, dev: str, sheet: str | None) -> dict:
    """What the correction does to the dev recordings driven by their sound (and the contact sheet)."""
    speaker = open_speaker(speaker_dir)
    synth = Synthesizer(speaker)
    frames = corrected = 0
    change, stretch, worst = [], [], []
    for rec in discover([dev]):
        plan = synth.plan_audio(load_audio(rec.video), rec.text)
        shape = plan.shape
        assert shape is not None
        frames += len(shape)
        corrected += int(shape.corrected.sum())
        delta = shape.inner[:, 1] - shape.inner[:, 0]
        change.extend(delta[shape.corrected].tolist())
        s = largest_stretch(shape, speaker.mouth_size)
        stretch.extend(s[shape.corrected].tolist())
        for k in np.flatnonzero(shape.corrected):
            worst.append((abs(float(delta[k])), rec.id, int(k), plan))
    worst.sort(key=lambda w: -w[0])
    if sheet:
        write_sheet(speaker, worst[:20], Path(sheet))
    c, st = np.array(change), np.array(stretch)
    return {
        "frames": frames,
        "corrected": corrected,
        "corrected_share": round(corrected / max(frames, 1), 4),
        "inner_change_px": _spread(c, np.abs(c).mean()),
        "largest_stretch": _spread(st, np.median(st)),
        "most_corrected": [
            {"utterance": u, "frame": k, "inner_change_px": round(d, 2)} for d, u, k, _ in worst[:20]
        ],
    }


def _spread(x: np.ndarray, centre: float) -> dict:
    """A distribution in four numbers (``centre`` as its first)."""
    return {"centre": round(float(centre), 3), "min": round(float(x.min()), 3),
            "p95": round(float(np.percentile(x, 95)), 3), "max": round(float(x.max()), 3)}  # fmt: skip


def write_sheet(speaker, worst: list, path: Path) -> None:
    """The selected mouth beside the corrected one, one row per frame, magnified three times."""
    rows = []
    rendered: dict[int, list] = {}  # each plan's mouths, rendered once for all its frames shown
    for _, _, k, plan in worst:
        if id(plan) not in rendered:
            last = max(j for _, _, j, p in worst if p is plan)
            rendered[id(plan)] = list(islice(morphed_mouths(speaker, plan.selection), last + 1))
        rgb, alpha = rendered[id(plan)][k]
        after = corrected_mouth(np.dstack([rgb, alpha]), plan.shape, k)[..., :3]
        rows.append(np.concatenate([rgb, after], axis=1))
    img = np.concatenate(rows, axis=0)[:, :, ::-1]
    cv2.imwrite(str(path), cv2.resize(img, None, fx=3, fy=3, interpolation=cv2.INTER_CUBIC))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default=str(DEV))
    ap.add_argument("--composite", action="store_true", help="also measure the rendered look both ways")
    ap.add_argument("--sheet", help="write the contact sheet of the 20 most-corrected frames here (PNG)")
    args = ap.parse_args()
    out = {
        "benchmark": "shape_correction",
        "bounds": DEFAULT_BOUNDS.__dict__,
        "corrections": corrections(args.speaker, args.dev, args.sheet),
        "lip_sync": lip_sync(args.speaker, args.dev, args.composite),
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
