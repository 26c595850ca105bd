"""Issue 21's acceptance figures of expressive unit selection (thesis sec. 3.3, Fig. 5.4 c).

Twenty sentences of the studio corpus that the speaker did not record are said with a smile tag over
part of each: the even ones smile over their second half (neutral → smile), the odd ones over their
first half (smile → neutral). Per sentence, from the plan ``say`` makes (:class:`Synthesizer`, one
part per sentence):

* the switch: the output frame where the selected mouths change expression, whether it lies inside
  the window the tags allow (:attr:`ExpressionStages.windows`), the concatenation cost ``CC`` of that
  junction (Eq. 2.3) against the median ``CC`` of the sentence's junctions between segments (the
  acceptance: ≤), its switching cost and the mouths' inner lip height there;
* with ``--render`` (the default), the video of that very plan as ``say`` renders it (the synthesizer
  ``say`` makes, :func:`~talkinghead.app.say.say_synthesizer`; the same plan, so the switch measured is the one shown), its faces
  tracked again by the analysis pipeline's landmark detector (MediaPipe), and the mouth width (corners 61–291) divided by
  the distance of the outer eye corners (33–263) in every frame: its mean over the 12 frames before
  the switch and the 12 after (leaving out the two frames at it); the acceptance is a rise after
  neutral → smile and a fall after smile → neutral. ``--plot FILE`` draws the width around the
  switches, each direction's mean (like Fig. 5.4 c).

With ``--smile-patterns DIR``, ``Thank you all for listening. <smilepattern size="…"/>`` is rendered for
each size into ``DIR`` and the mouth width over the last 0.6 s is divided by its median over the spoken
frames (the acceptance: small < medium < large).

Prints one JSON object (progress on stderr). ``--wex``/``--wsw`` override the expression and switching
weights (without rendering, to compare them quickly: ``--no-render``).

    TALKINGHEAD_CACHE=/tmp/main-cache .venv/bin/python benchmarks/expressive.py --plot /tmp/expr_switch.png
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.app.say import SayFiles, SayRequest, say_synthesizer, say_to_files
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.export.video import VideoWriter
from talkinghead.studio import corpus
from talkinghead.studio.default import DefaultSession, open_default_speaker, session_sentences
from talkinghead.vision.landmarks import LandmarkDetector
from talkinghead.vision.video import read_frames

CORNERS = (61, 291)
EYES = (33, 263)
SIDE = 12
"""Frames either side of a switch whose mouth width is averaged."""


def tagged_sentences(count: int, recorded: set[str], skip: int = 0) -> list[tuple[str, str]]:
    """``count`` (direction, tagged text) of corpus sentences of 7+ words not in ``recorded``, after the
    first ``skip`` of them (the acceptance's are the first 20; tune on others)."""
    pool = [s for s in corpus.SENTENCES if s not in recorded and len(s.split()) >= 7][skip : skip + count]
    out = []
    for i, s in enumerate(pool):
        w = s.split()
        half = len(w) // 2
        if i % 2 == 0:
            out.append(("neutral>smile", " ".join(w[:half]) + ' <prosody expression="smile">' + " ".join(w[half:]) + "</prosody>"))
        else:
            out.append(("smile>neutral", '<prosody expression="smile">' + " ".join(w[:half]) + "</prosody> " + " ".join(w[half:])))
    return out


def switch_figures(plan: Any, inner: np.ndarray) -> dict[str, Any]:
    """The switch of one sentence's plan and its costs (``inner``: every database row's inner lip height)."""
    sel = plan.selection
    junction = (sel.skip > 0) | (sel.visual > 0)
    across = sel.skip >= sel.weights.skip_table()[-1]  # into another recording
    junctions = sel.concatenation[junction]
    st = sel.stages
    k = next(i for i, b in enumerate(st.boundaries) if st.names[st.tagged[b]] != st.names[st.tagged[b - 1]])
    a, c = st.windows[k]
    switches = sel.switches.tolist()
    s = next((t for t in switches if st.tagged[st.boundaries[k] - 1] <= sel.stage[t - 1] < st.tagged[st.boundaries[k]]), None)
    return {
        "visual_at_switch": None if s is None else round(float(sel.visual[s - 1]), 4),
        "median_visual_across": round(float(np.median(sel.visual[across])), 4) if across.any() else None,
        "median_cc_across": round(float(np.median(sel.concatenation[across])), 4) if across.any() else None,
        "tag_frame": st.boundaries[k],
        "window": [a, c],
        "switch": s,
        "switches": len(switches),
        "inside": s is not None and a <= s <= c,
        "cc": None if s is None else round(float(sel.concatenation[s - 1]), 4),
        "median_junction_cc": round(float(np.median(junctions)), 4),
        "switching_cost": None if s is None else round(float(sel.switching[s - 1]), 4),
        "inner_height_at_switch": None if s is None else [round(float(inner[r]), 2) for r in sel.rows[s - 1 : s + 1]],
    }


def widths(video: Path) -> np.ndarray:
    """Mouth width / outer-eye distance in every frame of ``video`` (NaN without a face)."""
    with LandmarkDetector() as detector:
        track = detector.track(read_frames(video))
    p = track.points[..., :2]
    mouth = np.linalg.norm(p[:, CORNERS[0]] - p[:, CORNERS[1]], axis=1)
    eyes = np.linalg.norm(p[:, EYES[0]] - p[:, EYES[1]], axis=1)
    return np.where(track.valid, mouth / eyes, np.nan)


def width_change(w: np.ndarray, s: int) -> dict[str, Any]:
    before = w[max(0, s - 1 - SIDE) : s - 1]
    after = w[s + 1 : s + 1 + SIDE]
    b, a = float(np.nanmean(before)), float(np.nanmean(after))
    return {"width_before": round(b, 4), "width_after": round(a, 4), "width_change": round(a - b, 4)}


def smile_pattern_widths(speaker: str | None, weights: Any, work: Path) -> dict[str, Any]:
    """Each smile-pattern size rendered after a short sentence: the mouth width over the pattern's second
    half against the median over the spoken frames (both on the rendered video)."""
    out = {}
    for size in ("small", "medium", "large"):
        video = work / f"smile_{size}.mp4"
        text = f'Thank you all for listening. <smilepattern size="{size}"/>'
        say_to_files(SayRequest(text=text, speaker=speaker and Path(speaker), weights=weights), SayFiles(video))
        w = widths(video)
        n = len(w)
        spoken = w[: n - round(1.2 * 25)]
        held = w[n - round(0.6 * 25) :]
        out[size] = {"frames": n, "width_gain": round(float(np.nanmean(held) / np.nanmedian(spoken)), 4)}
    gains = [out[s]["width_gain"] for s in ("small", "medium", "large")]
    out["ordered"] = bool(gains[0] < gains[1] < gains[2])
    return out


def plot(path: Path, curves: dict[str, list[np.ndarray]]) -> None:
    # heavy: matplotlib only where a plot is asked for
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    t = np.arange(-2 * SIDE, 2 * SIDE + 1)
    for (name, cs), colour in zip(curves.items(), ("tab:orange", "tab:blue"), strict=False):
        if not cs:
            continue
        m = np.nanmean(np.stack(cs), axis=0)
        for c in cs:
            ax.plot(t, c, color=colour, alpha=0.15, lw=0.8)
        ax.plot(t, m, color=colour, lw=2.2, label=f"{name} (mean of {len(cs)})")
    ax.axvline(0, color="k", lw=0.8, ls="--")
    ax.set_xlabel("frames from the switch")
    ax.set_ylabel("mouth width / outer-eye distance (rendered video)")
    ax.set_title("Mouth width around the expression switches")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speaker", help="speaker database (default: the built-in speaker)")
    ap.add_argument("--sentences", type=int, default=20)
    ap.add_argument("--wex", type=float)
    ap.add_argument("--wsw", type=float)
    ap.add_argument("--window", type=int, default=1)
    ap.add_argument("--skip", type=int, default=0, help="leave out the first SKIP sentences (tune with --skip 20)")
    ap.add_argument("--wsc", type=float)
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--plot", type=Path)
    ap.add_argument("--smile-patterns", type=Path, metavar="DIR", help="also render each smile-pattern size into DIR")
    args = ap.parse_args()

    db: Speaker = open_speaker(args.speaker) if args.speaker else open_default_speaker()
    weights = db.meta.selection_weights()
    change = {k: v for k, v in (("wex", args.wex), ("wsw", args.wsw), ("wsc", args.wsc)) if v is not None}
    weights = dataclasses.replace(weights, **change)
    synth = say_synthesizer(db, SayRequest(text="", weights=weights, expression_window=args.window))
    recorded = set(session_sentences(DefaultSession.from_env()))
    rows = []
    curves: dict[str, list[np.ndarray]] = {"neutral>smile": [], "smile>neutral": []}
    with tempfile.TemporaryDirectory() as tmp:
        for k, (direction, text) in enumerate(tagged_sentences(args.sentences, recorded, args.skip)):
            plan = next(synth.stream_text(text, words=500, first_words=500))
            row = {"direction": direction, "text": text, **switch_figures(plan, db.frames.inner_height)}
            if not args.no_render and row["switch"] is not None:
                video = Path(tmp) / f"s{k}.mp4"
                with VideoWriter(video, plan.fps) as out:
                    out.add_audio(plan.audio)
                    for frame in synth.frames(plan):
                        out.add_frame(frame)
                w = widths(video)
                s = row["switch"]
                row.update(width_change(w, s))
                seg = np.full(4 * SIDE + 1, np.nan)
                lo, hi = max(0, s - 2 * SIDE), min(len(w), s + 2 * SIDE + 1)
                seg[lo - (s - 2 * SIDE) : hi - (s - 2 * SIDE)] = w[lo:hi]
                curves[direction].append(seg)
            rows.append(row)
            print(f"{k}: {direction} switch {row['switch']} in {row['window']} cc {row['cc']} median {row['median_junction_cc']} "
                  f"f {row['visual_at_switch']} median f across {row['median_visual_across']} width {row.get('width_change')}", file=sys.stderr)  # fmt: skip
    if args.plot and not args.no_render:
        plot(args.plot, curves)
    ok_cc = [r["cc"] is not None and r["cc"] <= r["median_junction_cc"] for r in rows]
    rises = [r["width_change"] > 0 for r in rows if r["direction"] == "neutral>smile" and "width_change" in r]
    falls = [r["width_change"] < 0 for r in rows if r["direction"] == "smile>neutral" and "width_change" in r]
    summary = {
        "sentences": len(rows),
        "weights": {"wex": weights.wex, "wsw": weights.wsw, "wsc": weights.wsc, "window_words": args.window},
        "skipped": args.skip,
        "switch_inside_window": sum(r["inside"] for r in rows),
        "one_switch": sum(r["switches"] == 1 for r in rows),
        "cc_at_switch_le_median": sum(ok_cc),
        "visual_at_switch_le_median_across": sum(r["visual_at_switch"] is not None and r["median_visual_across"] is not None and r["visual_at_switch"] <= r["median_visual_across"] for r in rows),
        "cc_ratio_median": round(float(np.median([r["cc"] / r["median_junction_cc"] for r in rows if r["cc"] is not None])), 3),
        "frames_from_tag_median": float(np.median([abs(r["switch"] - r["tag_frame"]) for r in rows if r["switch"] is not None])),
        "width_rises_after_neutral_to_smile": f"{sum(rises)}/{len(rises)}",
        "width_falls_after_smile_to_neutral": f"{sum(falls)}/{len(falls)}",
        "mean_width_change": {d: round(float(np.mean([r["width_change"] for r in rows if r["direction"] == d and "width_change" in r] or [np.nan])), 4)
                              for d in curves},
    }  # fmt: skip
    if args.smile_patterns:
        args.smile_patterns.mkdir(parents=True, exist_ok=True)
        summary["smile_patterns"] = smile_pattern_widths(args.speaker, weights, args.smile_patterns)
    print(json.dumps({"summary": summary, "sentences": rows}, indent=1))


if __name__ == "__main__":
    main()
