"""Unit selection on GRID s1: speed and similarity to the real mouth (sec. 2.2.2, Eq. 2.13, 2.16).

The database is ``grid_train`` (300 utterances). For each of the 32 GRID dev utterances (left out of
it) the phone track of its own alignment (the ``grid_dev`` database's timing) is selected for; the
selected frames' ``outer_height``, ``inner_height`` and PCA coefficient 1 are correlated (Eq. 2.16)
with the dev utterance's own measured values at the same frames (PCA 1: the dev mouths projected
into the train database's PCA space). Reported: index build time (once),
ms per output frame of selection (from the phones alone, and with the audio target of recorded
speech as ``say --audio`` selects: the dev utterance's sound through the train database's audio lip
model, the prediction timed on its own), mean segment length (Eq. 2.13), mean per-utterance r (and the
r of all frames pooled) for each measure, and the same for a "mismatched" baseline (selection of
another dev utterance's track, truncated) as a floor.

Prints one JSON object.

    .venv/bin/python benchmarks/unit_selection.py [--speaker /tmp/talkinghead-bench/grid_train]
        [--dev /tmp/talkinghead-bench/grid_dev] [--weights '{"wccg": 0.05}']
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from talkinghead.database.store import open_speaker
from talkinghead.models.weights import Weights
from talkinghead.speech.audio import delayed, load_audio
from talkinghead.speech.lipmodel import lip_heights
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.mouth import select_mouths
from talkinghead.synthesis.targets import heard_target


def corr(a: np.ndarray, b: np.ndarray) -> float:
    """Eq. 2.16 (Pearson's r); NaN when either is constant."""
    a = a - a.mean()
    b = b - b.mean()
    den = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / den) if den > 0 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", default="/tmp/talkinghead-bench/grid_train")
    ap.add_argument("--dev", default="/tmp/talkinghead-bench/grid_dev")
    ap.add_argument("--weights", default=None, help="JSON object of Weights fields overriding the speaker's")
    args = ap.parse_args()

    train = open_speaker(args.speaker)
    dev = open_speaker(args.dev)
    weights = train.meta.selection_weights()
    if args.weights:
        weights = Weights.from_dict({**weights.to_dict(), **json.loads(args.weights)})
    t0 = time.perf_counter()
    index = SelectionIndex.from_speaker(train, weights)
    build_s = time.perf_counter() - t0

    f = dev.frames
    tr = train.frames
    measures = {
        "outer_height": (tr.outer_height, f.outer_height),
        "inner_height": (tr.inner_height, f.inner_height),
        # the dev database has its own PCA basis: project its mouths into the train database's
        "pca1": (tr.pca[:, 0], train.pca().transform(dev.images, dev.alpha, n_components=1)[f.image, 0]),
    }
    per: dict[str, list[float]] = {k: [] for k in measures}
    base: dict[str, list[float]] = {k: [] for k in measures}
    pooled: dict[str, tuple[list, list]] = {k: ([], []) for k in measures}
    seg_lengths: list[float] = []
    n_frames = 0
    select_s = 0.0
    tracks = []
    for utt in dev.utterances:
        rows = np.flatnonzero(f.utterance == utt)
        rows = rows[np.argsort(f.frame[rows])]
        track = dev.timing(utt).phones_at_frames(dev.fps)
        k = min(len(track), len(rows))
        tracks.append((rows[:k], track[:k]))
    selections = []
    for _rows, track in tracks:
        t0 = time.perf_counter()
        sel = select_mouths(index, track, weights)
        select_s += time.perf_counter() - t0
        n_frames += len(track)
        seg_lengths.append(sel.mean_segment_length)
        selections.append(sel)
    heard_s = predict_s = 0.0
    lip_model = train.lip_model()
    heights = lip_heights(tr)
    heard_r: list[float] = []
    sources = {s.utterance: s for s in dev.meta.sources}
    for utt, (rows, track) in zip(dev.utterances, tracks, strict=True) if lip_model else ():
        audio = load_audio(sources[utt].source)
        t0 = time.perf_counter()
        heard = delayed(audio, -sources[utt].av_offset_s)
        predicted = lip_model.predict(heard, dev.timing(utt), dev.fps, len(track))
        t1 = time.perf_counter()
        target = heard_target(heights, predicted, train.view_mouth_width, weights)
        sel = select_mouths(index, track, weights, feature_target=target)
        t2 = time.perf_counter()
        predict_s += t1 - t0
        heard_s += t2 - t1
        ok = f.valid[rows]
        heard_r.append(corr(tr.outer_height[sel.rows][ok], f.outer_height[rows][ok]))
    for i, ((rows, _track), sel) in enumerate(zip(tracks, selections, strict=True)):
        ok = f.valid[rows]
        other = selections[(i + 1) % len(selections)]  # baseline: another utterance's selection
        m = min(len(other), len(rows))
        for name, (src, real) in measures.items():
            a, b = src[sel.rows][ok], real[rows][ok]
            per[name].append(corr(a, b))
            pooled[name][0].append(a)
            pooled[name][1].append(b)
            okm = ok[:m]
            base[name].append(corr(src[other.rows[:m]][okm], real[rows[:m]][okm]))

    out = {
        "speaker": args.speaker,
        "database_frames": len(index),
        "dev_utterances": len(tracks),
        "output_frames": n_frames,
        "weights": weights.to_dict(),
        "index_build_s": round(build_s, 3),
        "ms_per_frame": round(1000 * select_s / n_frames, 4),
        "ms_per_frame_audio_target": round(1000 * heard_s / n_frames, 4) if lip_model else None,
        "audio_prediction_ms_per_frame": round(1000 * predict_s / n_frames, 4) if lip_model else None,
        "r_h_outer_audio_target": round(float(np.nanmean(heard_r)), 4) if lip_model else None,
        "mean_segment_length": round(float(np.mean(seg_lengths)), 3),
        "r_h_outer": round(float(np.nanmean(per["outer_height"])), 4),
        "r_h_inner": round(float(np.nanmean(per["inner_height"])), 4),
        "r_pca1": round(float(np.nanmean(per["pca1"])), 4),
        "pooled_r": {k: round(corr(np.concatenate(a), np.concatenate(b)), 4) for k, (a, b) in pooled.items()},
        "mismatched_baseline_r": {k: round(float(np.nanmean(v)), 4) for k, v in base.items()},
        "r_outer_min_max": [
            round(float(np.nanmin(per["outer_height"])), 3),
            round(float(np.nanmax(per["outer_height"])), 3),
        ],
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
