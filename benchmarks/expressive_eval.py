"""Issue 21's objective evaluation of expressive selection (thesis sec. 5.1 with sec. 3.3).

The built-in speaker's actor records held-out takes of corpus sentences it never read for the
database (``--sentences``, default 6): each sentence smiling while speaking and smiling after speaking
(and neutral, as a control). Each take is driven by its real audio and exact timing, with its
expression as a user's tags would place it (:mod:`talkinghead.evaluate.expressed`: a smiling take
all inside ``<prosody expression="smile">``, a smile-after take neutral with a ``<smilepattern/>``
after its last word), through ``evaluate`` (the unit selection shape-corrected and re-measured as
``say`` renders it). Acceptance: closure match ≥ 0.95, R_TP ≥ 0.8, and ≥ 95 % of the frames with the
right expression, on the smiling and smile-after takes. Settings are chosen on other sentences (``--skip
12 --sentences 12``: the twelve before the last twelve), never on these.

Prints one JSON object: per take kind and over the smile takes, the unit selection's closure match,
R_TP, F_TP, r_h, and the share of frames with the right expression.

    TALKINGHEAD_CACHE=/tmp/main-cache .venv/bin/python benchmarks/expressive_eval.py --work /tmp/expr_eval
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from talkinghead.app.evaluation import evaluate_speaker
from talkinghead.studio import corpus
from talkinghead.studio.default import DefaultSession, default_speaker, session_sentences
from talkinghead.studio.synthetic import TIMED_MANIFEST, plan_session, render_session

FIGURES = ("closure_match_rate", "r_tp", "f_tp", "r_h")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", type=Path, required=True, help="folder for the held-out takes")
    ap.add_argument("--sentences", type=int, default=6)
    ap.add_argument("--skip", type=int, default=0, help="take the sentences before the last SKIP ones (the dev "
                    "takes settings are chosen on: --sentences 12 --skip 12)")  # fmt: skip
    ap.add_argument("--smile", type=int, help="a default-like session with this many smiling takes (and as many "
                    "smiling after), built in WORK/cache, instead of the built-in speaker")  # fmt: skip
    args = ap.parse_args()
    session = DefaultSession.from_env()
    if args.smile is None:
        speaker = default_speaker()
    else:
        session = replace(session, smile=args.smile, smile_after=args.smile)
        speaker = default_speaker(args.work / "cache", session=session)
    recorded = set(session_sentences(session))
    unrecorded = [s for s in corpus.SENTENCES if s not in recorded]
    end = len(unrecorded) - args.skip
    sentences = unrecorded[max(0, end - args.sentences) : max(0, end)]
    folder = args.work / "takes"
    args.work.mkdir(parents=True, exist_ok=True)
    manifest = folder / TIMED_MANIFEST
    if not manifest.is_file():
        takes = plan_session(sentences, conversation=False)
        render_session(takes, folder, seed=7, progress=True)
    report = evaluate_speaker(speaker, [manifest], composite=False)
    kinds: dict[str, list[dict]] = {}
    for u in report["utterances"]:
        kinds.setdefault(u["expression"], []).append(u)
    out: dict = {"speaker": str(speaker), "session": {"sentences": session.sentences, "smile": session.smile,
                 "smile_after": session.smile_after}, "takes": {k: len(v) for k, v in kinds.items()}}

    def figures(rows: list[dict]) -> dict:
        f = {m: round(float(np.nanmean([r["unit_selection"].get(m, np.nan) for r in rows])), 4) for m in FIGURES}
        u = [r["unit_selection"] for r in rows]
        f["pooled_closure_match_rate"] = round(sum(x["closures_matched"] for x in u) / max(1, sum(x["closures_real"] for x in u)), 4)
        f["pooled_r_tp"] = round(sum(x["tp_matched"] for x in u) / max(1, sum(x["tp_real"] for x in u)), 4)
        f["closures_real"] = sum(x["closures_real"] for x in u)
        n = sum(r["frames"] for r in rows)
        f["expression_right"] = round(sum(r["expression_right"] * r["frames"] for r in rows) / n, 4)
        return f

    for k, rows in kinds.items():
        out[k] = figures(rows)
    smiles = [u for u in report["utterances"] if u["expression"] != "neutral"]
    out["smile_takes"] = figures(smiles)
    out["evaluate_summary_unit_selection"] = report["summary"]["unit_selection"]
    out["per_take"] = [{"utterance": u["utterance"], "expression": u["expression"], "expression_right": u["expression_right"],
                        **{m: u["unit_selection"].get(m) for m in FIGURES}} for u in report["utterances"]]  # fmt: skip
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
