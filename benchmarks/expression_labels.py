"""Automatic expression labels (models.smiles, ``build --expressions auto``) against labels and eyes.

1. The built-in default speaker, whose takes are labelled (neutral, smiling while speaking, smiling
   after): per take kind the share of valid frames the detector calls as the labels do, for the
   detector trained on every take's labels, trained on half the sentences and tried on the other
   half (both ways), and unsupervised (every label hidden); and how the intensity follows the
   actor's own smile level (the session's ground truth).
2. HDTF andrew_clip_1 and _2 (real, unlabelled speeches): built with ``--expressions auto``; the
   smiling frame ranges per clip, and with ``--sheet PNG`` a contact sheet of frames it calls smiling
   (top rows, green) and not (bottom rows, grey) to look at.
3. ``--neutral DB …``: the share of frames other (unlabelled) databases get as smiling.

Prints one JSON object.

    .venv/bin/python benchmarks/expression_labels.py [--out /tmp/auto] [--sheet sheet.png] [--neutral DB]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from talkinghead.analysis.build import build_speaker
from talkinghead.analysis.expressions import UNLABELLED, segments_of
from talkinghead.database.info import info
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.models.smiles import LipFeatures, corner_raise, detect_smiles, frame_ranges
from talkinghead.studio.default import open_default_speaker
from talkinghead.vision.video import read_frames

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
CLIPS = ("andrew_clip_1", "andrew_clip_2")
KINDS = ("neutral", "smile", "smile_after", "conversation")


def features(db: Speaker) -> tuple[LipFeatures, np.ndarray]:
    f = db.frames
    source = {s.utterance: s.source for s in db.meta.sources}
    feats = LipFeatures(
        f.mouth_width, f.outer_height, f.inner_height, corner_raise(f.landmarks), f.viseme, f.pca
    )
    return feats, segments_of([source[u] for u in f.utterance], f.frame)


def take_kind(utterance: str) -> str:
    """``s003_smile_after`` → ``smile_after``; ``conversation`` stays."""
    return utterance.split("_", 1)[1] if "_" in utterance else utterance


def accuracy(db: Speaker, smile: np.ndarray, rows: np.ndarray) -> dict[str, float]:
    f = db.frames
    kind = np.array([take_kind(u) for u in f.utterance])
    truth = f.expression == "smile"
    out = {}
    for k in KINDS:
        m = rows & f.valid & (kind == k)
        if m.any():
            out[k] = round(float((smile[m] == truth[m]).mean()), 3)
    m = rows & f.valid
    out["all"] = round(float((smile[m] == truth[m]).mean()), 3)
    return out


def default_speaker_report() -> dict:
    db = open_default_speaker(progress=False)
    f = db.frames
    feats, seg = features(db)
    every = np.ones(len(f), bool)
    trained = detect_smiles(feats, f.valid, seg, db.fps, f.expression, f.pose)
    hidden = detect_smiles(feats, f.valid, seg, db.fps, None, f.pose)
    sentence = np.array([u.split("_", 1)[0] for u in f.utterance])
    names = sorted(set(sentence))
    held = np.zeros(len(f), bool)
    for fold in (0, 1):
        test = np.isin(sentence, names[fold::2])
        r = detect_smiles(feats, f.valid, seg, db.fps, np.where(test, UNLABELLED, f.expression), f.pose)
        held[test] = r.smile[test]
    truth_level = _truth_levels(db)
    ok = f.valid & np.isfinite(truth_level)
    return {
        "frames": len(f),
        "stored": info(db)["expression_detector"]["detector"],
        "supervised_all_labels": accuracy(db, trained.smile, every),
        "supervised_held_out_half": accuracy(db, held, every),
        "unsupervised_labels_hidden": accuracy(db, hidden.smile, every),
        "intensity_r_with_actor_smile": {
            "supervised": round(float(np.corrcoef(trained.intensity[ok], truth_level[ok])[0, 1]), 3),
            "unsupervised": round(float(np.corrcoef(hidden.intensity[ok], truth_level[ok])[0, 1]), 3),
        },
    }


def _truth_levels(db: Speaker) -> np.ndarray:
    """The actor's smile level per database row, from the session's ``NAME.truth.npz`` (NaN where none)."""
    f = db.frames
    out = np.full(len(f), np.nan)
    for s in db.meta.sources:
        path = Path(s.source).with_suffix(".truth.npz")
        if not path.is_file():
            continue
        level = np.load(path)["smile"]
        a, b = s.rows
        fr = f.frame[a:b]
        out[a:b] = np.where(fr < len(level), level[np.minimum(fr, len(level) - 1)], np.nan)
    return out


def andrew_report(out: Path, workers: int) -> tuple[dict, Speaker]:
    db_path = out / "db_andrew"
    if not (db_path / "speaker.json").is_file():
        rec = out / "src_andrew"
        rec.mkdir(parents=True, exist_ok=True)
        for clip in CLIPS:
            for suffix in (".mp4", ".wav"):
                link = rec / f"{clip}{suffix}"
                if not link.exists():
                    link.symlink_to(DATA / "hdtf" / f"{clip}{suffix}")
        build_speaker([rec], db_path, workers=workers, progress=False, expressions="auto")
    db = open_speaker(db_path)
    f = db.frames
    summary = info(db)
    rows: dict[str, list[int]] = {}
    for s in db.meta.sources:  # the parts of a clip, in order: one stretch may run on across them
        rows.setdefault(Path(s.source).stem, []).extend(range(*s.rows))
    clips = {c: frame_ranges(f.expression[r] == "smile", f.frame[r]) for c, r in rows.items()}
    return {
        "database": str(db_path),
        "detector": summary["expression_detector"]["detector"],
        "frames_per_expression": summary["expressions"],
        "smiling_ranges": {
            c: [
                {"frames": [a, b], "seconds": [round(a / db.fps, 2), round((b + 1) / db.fps, 2)]}
                for a, b in r
            ]
            for c, r in clips.items()
        },
        "smile_intensity": summary["smile_intensity"],
    }, db


def contact_sheet(db: Speaker, path: Path, per_side: int = 16, cols: int = 8, side: int = 192) -> None:
    """Frames the database calls smiling (evenly through its smiles) above frames it does not (evenly
    through the rest), each tile named by clip, frame and intensity."""
    f = db.frames
    clip = np.array([Path(db.meta.sources[0].source).stem] * len(f), dtype=object)
    for s in db.meta.sources:
        clip[s.rows[0] : s.rows[1]] = Path(s.source).stem
    smile = f.valid & (f.expression == "smile")
    other = f.valid & ~smile
    picks = [np.flatnonzero(m)[np.linspace(0, m.sum() - 1, min(per_side, m.sum())).round().astype(int)]
             for m in (smile, other)]  # fmt: skip
    wanted = {(clip[i], int(f.frame[i])): (i, k) for k, rows in enumerate(picks) for i in rows}
    tiles: dict[tuple[str, int], np.ndarray] = {}
    for name in sorted(set(c for c, _ in wanted)):
        video = next(Path(s.source) for s in db.meta.sources if Path(s.source).stem == name)
        for j, frame in enumerate(read_frames(video)):
            if (name, j) in wanted:
                i, k = wanted[(name, j)]
                t = cv2.resize(np.asarray(frame), (side, side))[..., ::-1].copy()
                colour = (0, 200, 0) if k == 0 else (160, 160, 160)
                cv2.rectangle(t, (0, 0), (side - 1, side - 1), colour, 4)
                label = f"{name[-6:]} f{j} i{f.smile_intensity[i]:.2f}"
                cv2.putText(t, label, (6, side - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 255, 255), 1)
                tiles[(name, j)] = t
    blank = np.zeros((side, side, 3), np.uint8)
    rows = []
    for k in (0, 1):
        line = [tiles[(clip[i], int(f.frame[i]))] for i in picks[k]]
        line += [blank] * (-len(line) % cols)
        rows += [np.hstack(line[c : c + cols]) for c in range(0, len(line), cols)]
    cv2.imwrite(str(path), np.vstack(rows))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="/tmp/talkinghead-bench/expressions", help="where andrew is built")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--sheet", help="write andrew's contact sheet (PNG) here")
    ap.add_argument(
        "--neutral", nargs="*", default=[], help="other unlabelled databases: their smiling share"
    )
    args = ap.parse_args()
    out = Path(args.out)
    result: dict = {"benchmark": "expression_labels", "default_speaker": default_speaker_report()}
    result["andrew"], db = andrew_report(out, args.workers)
    if args.sheet:
        contact_sheet(db, Path(args.sheet))
        result["andrew"]["contact_sheet"] = args.sheet
    others = {}
    for p in args.neutral:
        other = open_speaker(p)
        feats, seg = features(other)
        r = detect_smiles(feats, other.frames.valid, seg, other.fps, None, other.frames.pose)
        others[p] = {**r.summary(), "smiling_share": round(float(r.smile[other.frames.valid].mean()), 4)}
    if others:
        result["unlabelled_databases"] = others
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
