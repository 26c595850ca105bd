"""What a speaker database holds, summarised (``talkinghead info``)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.database.layout import BACKGROUND_EYES, LIP_MODEL, LIP_SOUND_MODEL, PATTERN_SCENE, REPORT
from talkinghead.database.store import Speaker
from talkinghead.speech.lipmodel import LipModel
from talkinghead.speech.phones import SAPI_PHONES


def info(speaker: Speaker) -> dict[str, Any]:
    """Summary for ``talkinghead info DIR --json``.

    ``phones`` and ``visemes`` count the *valid* frames (face found) per SAPI phone (all 43, in
    ``SAPI_PHONES`` order) and per viseme 1–22; ``missing_phones`` have none (their row of ``M``
    is filled from their viseme, see :class:`~talkinghead.models.phone_distance.PhoneDistances`).
    ``av_offsets``: the recordings whose audio–video offset the build corrected, in seconds (the
    sound after the mouth: positive). ``expressions``: frames per expression label, and where the labels
    came from (:func:`_expression_info`). ``head_motion_patterns``: per tag, the count and total seconds
    of the patterns (:mod:`talkinghead.analysis.patterns`); ``head_motion_scenes``: how many scenes
    their recordings form (None: not stored by the build); ``eyes_stored``: whether the build stored how
    far the eyes are open in its background frames (a join begins and ends on open eyes only then).
    """
    f = speaker.frames
    ok = f.valid
    counts = np.bincount(f.phone_index[ok], minlength=len(SAPI_PHONES))
    vis = np.bincount(f.viseme[ok].astype(np.int64), minlength=23)
    expr, expr_n = np.unique(f.expression, return_counts=True)
    pca = speaker.pca()
    meta = speaker.meta
    return {
        "path": str(speaker.path),
        "format_version": speaker.format_version,
        "frames": len(f),
        "valid_frames": int(ok.sum()),
        "utterances": len(speaker.utterances),
        "fps": speaker.fps,
        "mouth_size": list(speaker.mouth_size),
        "duration": round(float(sum(s.duration for s in meta.sources)), 3),
        "expressions": {str(e): int(c) for e, c in zip(expr, expr_n, strict=True)},
        **_expression_info(speaker),
        "phones": {p: int(c) for p, c in zip(SAPI_PHONES, counts, strict=True)},
        "visemes": {v: int(vis[v]) for v in range(1, 23)},
        "missing_phones": [p for p, c in zip(SAPI_PHONES, counts, strict=True) if c == 0],
        "pca_components": pca.n_components,
        "pca_explained_variance": [round(float(r), 6) for r in pca.explained_variance_ratio],
        "models": sorted(meta.models),
        "audio_lip_model": _lip_model_info(speaker),
        "alpha": meta.mouths.get("alpha"),
        "av_offsets": {s.utterance: s.av_offset_s for s in meta.sources if s.av_offset_s},
        "head_motion_patterns": _pattern_info(speaker),
        "head_motion_scenes": _scene_count(speaker),
        "eyes_stored": BACKGROUND_EYES in speaker.backgrounds().column_names,
    }


def _expression_info(speaker: Speaker) -> dict[str, Any]:
    """Where the labels came from: ``expression_sources`` counts the utterances per ``speaker.json``
    source label (``auto``: the smile detector's, :mod:`talkinghead.models.smiles`);
    ``expression_detector`` is what the build says it did (mode, method, thresholds, the smiling frame
    ranges per utterance it labelled; None for older builds); ``smile_intensity`` the mean intensity
    of the valid frames per expression (None when the database does not store it)."""
    f = speaker.frames
    sources: dict[str, int] = {}
    for s in speaker.meta.sources:
        sources[s.expression] = sources.get(s.expression, 0) + 1
    level = None
    if f.smile_intensity is not None:
        level = {str(e): round(float(f.smile_intensity[f.valid & (f.expression == e)].mean()), 3)
                 for e in np.unique(f.expression[f.valid])}  # fmt: skip
    return {"expression_sources": sources, "expression_detector": speaker.meta.analysis.get("expressions"),
            "smile_intensity": level}  # fmt: skip


def _pattern_info(speaker: Speaker) -> dict[str, dict[str, float]]:
    """Per tag of the head-motion patterns: how many, and their total duration in seconds."""
    t = speaker.patterns().to_pydict()
    out: dict[str, dict[str, float]] = {}
    for tag, a, b in zip(t["tag"], t["start_time"], t["end_time"], strict=True):
        entry = out.setdefault(tag, {"count": 0, "seconds": 0.0})
        entry["count"] += 1
        entry["seconds"] = round(entry["seconds"] + (b - a), 2)
    return out


def _scene_count(speaker: Speaker) -> int | None:
    """How many scenes the patterns' recordings form (``vision.scenes``: a text's head moves in one);
    None for a database built before scenes were stored."""
    t = speaker.patterns()
    if PATTERN_SCENE not in t.column_names:
        return None
    return len(set(t.column(PATTERN_SCENE).to_pylist()))


def _lip_model_info(speaker: Speaker) -> dict[str, Any] | None:
    """The audio lip models' context, held-out r and kind (``kind``, ``sound_only_kind``: "network" or
    "ridge"; None for a model the database lacks)."""
    models = {  # each read once
        n: speaker.typed_model(n, _summary) for n in (LIP_MODEL, LIP_SOUND_MODEL) if speaker.has_model(n)
    }
    if not models:
        return None
    out: dict[str, Any] = {"context_frames": next(iter(models.values()))[0]}
    for prefix, name in (("", LIP_MODEL), ("sound_only_", LIP_SOUND_MODEL)):
        m = models.get(name)
        out[prefix + "held_out_r"] = None if m is None else m[1]
        out[prefix + "kind"] = None if m is None else m[2]
    return out


def _summary(arrays: dict[str, np.ndarray]) -> tuple[int, float, str]:
    """An audio lip model's context frames, held-out r (rounded) and kind."""
    return int(arrays["context"]), round(float(arrays["held_out_r"]), 4), LipModel.from_arrays(arrays).kind


def read_report(path: str | os.PathLike) -> dict[str, Any] | None:
    """The capability report kept in the database at ``path`` (:data:`REPORT`; None when there is
    none, or it is unreadable: it is a summary, rebuilt by the next ``build``)."""
    try:
        return json.loads((Path(path) / REPORT).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
