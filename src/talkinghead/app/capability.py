"""What a speaker database can do, reported at the end of ``build`` and by ``info``: the lip sync of
its own sentences each held out, the visemes and viseme pairs it lacks or barely has, and the
corpus sentences that would fill those gaps best if recorded next.

A user with a few minutes of footage cannot tell from a frame count whether the result will speak
well; the held-out figures say it in the evaluation's terms (closure match, r_h), and the gaps say
what to record. The report is kept beside the database as ``report.json`` (the database itself is
complete without it).
"""

from __future__ import annotations

import itertools
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.database.layout import REPORT
from talkinghead.database.store import Speaker, open_speaker
from talkinghead.errors import InputError
from talkinghead.evaluate import objective
from talkinghead.evaluate.compare import shown_trajectory
from talkinghead.evaluate.reanalysis import Remeasure
from talkinghead.files import write_text_atomic
from talkinghead.optimize.objectives import TrainingData, select_all, sentence_scores
from talkinghead.optimize.run import training_data
from talkinghead.optimize.training import database_sentences
from talkinghead.speech.phones import PHONE_VISEME, SAPI_PHONES
from talkinghead.speech.timing import SILENCE
from talkinghead.studio.corpus import SENTENCES
from talkinghead.studio.coverage import english, viseme_label, viseme_pairs
from talkinghead.studio.plan import choose_sentences
from talkinghead.synthesis.mouth import Selection
from talkinghead.synthesis.shape import selection_shape_plan

HELD_OUT_SENTENCES = 40
"""Database sentences held out for the report's lip-sync figures (evenly spaced; all when fewer):
enough for figures good to a few hundredths, few enough to take seconds."""
THIN_FRAMES = 25
"""A viseme with fewer valid frames than this (a second at 25 fps) is thin: the selection has
hardly a choice for it."""
SUGGESTIONS = 8
"""Corpus sentences suggested to record next."""


def phone_runs(speaker: Speaker) -> list[list[str]]:
    """Each utterance's phones as spoken (one entry per run of equal frame labels), in frame order."""
    f = speaker.frames
    out = []
    for s in speaker.meta.sources:  # an utterance's rows are one block
        lo, hi = s.rows
        rows = lo + np.argsort(f.frame[lo:hi], kind="stable")
        out.append([str(p) for p, _ in itertools.groupby(f.phone[rows].tolist())])
    return out


def capability(
    speaker: Speaker, *, sentences: int = HELD_OUT_SENTENCES, suggest: int = SUGGESTIONS
) -> dict[str, Any]:
    """The report of ``speaker``'s database (see the module docstring); JSON-ready."""
    f = speaker.frames
    visemes = np.bincount(f.viseme[f.valid].astype(np.int64), minlength=23)
    runs = phone_runs(speaker)
    pairs = Counter(p for seq in runs for p in viseme_pairs(seq))
    phones = {p for seq in runs for p in seq if p != SILENCE}
    eng = english()
    wanted = {v for v in range(1, 23) if any(PHONE_VISEME[p] == v for p in eng.phones)}
    missing_pairs = sorted(eng.pairs - set(pairs))
    picks = choose_sentences(suggest, SENTENCES, have_phones=phones, have_pairs=pairs)
    return {
        "held_out": _held_out(speaker, sentences),
        "visemes_missing": [viseme_label(v) for v in sorted(wanted) if visemes[v] == 0],
        "visemes_thin": {
            viseme_label(v): int(visemes[v]) for v in sorted(wanted) if 0 < visemes[v] < THIN_FRAMES
        },
        "phones_missing": [p for p in SAPI_PHONES if p in eng.phones and p not in phones and p != SILENCE],
        "viseme_pairs_in_english": len(eng.pairs),
        "viseme_pairs_covered": len(eng.pairs & set(pairs)),
        "viseme_pairs_missing": [f"{a}-{b}" for a, b in missing_pairs],
        "record_next": [SENTENCES[i] for i in picks],
    }


def _held_out(speaker: Speaker, count: int) -> dict[str, Any] | None:
    """The figures of ``count`` of the database's own sentences, each held out, as ``say --audio``
    would render them (None when the database has too little speech to hold any out): selected from
    the index without the sentence's utterance and heard by the lip model fitted without it, the
    mouths reshaped as the renderer reshapes them and the reshaped ones measured again, as
    ``evaluate`` measures them; ``as_selected`` the same before reshaping."""
    try:
        left_out = database_sentences(speaker, count)
    except InputError:
        return None
    if len(left_out) < 2:
        return None
    weights = speaker.meta.selection_weights()
    data = training_data(speaker, left_out, weights)
    selections = select_all(data, weights)
    frames = sum(len(s) for s in selections)
    segments = sum(len(s.segments) for s in selections)
    return {
        "sentences": len(left_out),
        **_figures(_rendered_scores(speaker, data, selections)),
        "mean_segment_frames": round(frames / segments, 2),
        "as_selected": _figures(sentence_scores(data, selections)),
    }


def _figures(scores: list[objective.ObjectiveScores]) -> dict[str, float]:
    summary = objective.aggregate(scores)
    keys = ("closure_match_rate", "r_tp", "f_tp", "r_h", "r_pca")
    return {k: round(float(summary[k]), 4) for k in keys}


def _rendered_scores(
    speaker: Speaker, data: TrainingData, selections: list[Selection]
) -> list[objective.ObjectiveScores]:
    """Every held-out sentence's scores on its mouths as rendered (shape-corrected, measured again)."""
    remeasure = Remeasure.of(speaker, data.linked)
    f = speaker.frames
    scores = []
    for sentence, sel in zip(data.sentences, selections, strict=True):
        shown = shown_trajectory(sel, f.inner_height, f.outer_height, f.pca, data.linked)
        plan = selection_shape_plan(speaker, sel, sentence.phones, sentence.heard_lips, linked=data.linked)
        shown = remeasure.rendered(sel, plan, shown)
        scores.append(objective.score_utterance(shown, sentence.real, sentence.phones, data.mouth_width, sentence.fps))
    return scores


def write_report(path: str | os.PathLike) -> dict[str, Any]:
    """Compute the report of the database at ``path`` and keep it there as :data:`REPORT`."""
    report = capability(open_speaker(path))
    write_text_atomic(Path(path) / REPORT, json.dumps(report, indent=1))
    return report
