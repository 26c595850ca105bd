"""Objective evaluation against real recordings (thesis sec. 5.1, Fig. 2.18, 5.2).

For every recording left out of the speaker database: analyse its real video with the database's
own models (:func:`~talkinghead.analysis.recording.analyse_recording`: the same landmarks, pose,
normalization, AAM and PCA as the build), drive the unit selection with its *real* audio and
alignment (and, when the database has an audio lip model, the lip heights its sound predicts:
:func:`~talkinghead.synthesis.targets.audio_target`, as ``say --audio`` does), and compare the
trajectories of the mouths the rendered video shows, the recording's expression given as the tags
of a user would give it (:mod:`talkinghead.evaluate.expressed`; the share of frames whose mouth has
the recording's expression is reported too)
(:func:`shown_trajectory`: the selected frames' measured features, blended where the renderer morphs
across a junction) with the real ones (:mod:`talkinghead.evaluate.objective`). Two baselines run on
the same input: the target cost of Eq. 2.1 alone (no concatenation cost, no audio target, as in the
thesis), and one fixed mouth image per viseme with cross-fades; and an ablation, the target cost with
the audio target but no concatenation cost.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead.analysis.recording import Analysed, analyse_recording
from talkinghead.analysis.recordings import Recording, discover
from talkinghead.database.store import Speaker
from talkinghead.errors import InputError
from talkinghead.evaluate.composite import RenderedLook
from talkinghead.evaluate.expressed import AFTER, NEUTRAL, RecordingTags, expression_right, recording_tags
from talkinghead.evaluate.objective import aggregate, score_utterance
from talkinghead.evaluate.plots import plot_trajectories
from talkinghead.evaluate.reanalysis import Remeasure
from talkinghead.evaluate.trajectories import Trajectories
from talkinghead.models.weights import Weights
from talkinghead.speech.lipmodel import lip_heights
from talkinghead.speech.phones import PHONE_VISEME
from talkinghead.synthesis.index import SelectionIndex
from talkinghead.synthesis.morph import junction_plan, linked_rows, morphed_features, morphed_mouths
from talkinghead.synthesis.mouth import Selection, select_mouths
from talkinghead.synthesis.render import default_background
from talkinghead.synthesis.shape import (
    DEFAULT_BOUNDS,
    ShapeBounds,
    ShapePlan,
    reshaped_mouths,
    selection_shape_plan,
)
from talkinghead.synthesis.smiles import smile_patterns
from talkinghead.synthesis.targets import heard_target

log = logging.getLogger(__name__)

METHODS = ("unit_selection", "target_only", "viseme_images", "heard_target_only")
"""The unit selection, the two baselines of the thesis' comparison (the target cost of Eq. 2.1 alone;
one image per viseme) and, not a baseline, an ablation: the target cost with the audio target but no
concatenation cost (the same as ``target_only`` when the database has no audio lip model)."""
CROSSFADE_FRAMES = 2
"""Frames over which the viseme-image baseline cross-fades from one image to the next."""


def real_trajectory(a: Analysed) -> Trajectories:
    return Trajectories(a.inner_height, a.outer_height, a.pca, a.valid)


def shown_trajectory(
    selection: Selection,
    inner_height: np.ndarray,
    outer_height: np.ndarray,
    pca: np.ndarray,
    linked: np.ndarray | None = None,
) -> Trajectories:
    """The trajectories of what the rendered video of ``selection`` shows, from the database's per-row
    features: the selected rows', and on the frames the renderer morphs across a junction (its
    default :func:`~talkinghead.synthesis.morph.junction_plan`, rows continued along ``linked``) the
    blend of the two rows' (:func:`~talkinghead.synthesis.morph.morphed_features`)."""
    plan = junction_plan(selection, linked=linked)
    rows = selection.rows
    return Trajectories(
        morphed_features(inner_height, rows, plan),
        morphed_features(outer_height, rows, plan),
        morphed_features(pca, rows, plan),
    )


def viseme_images(speaker: Speaker) -> dict[int, int]:
    """For each viseme, the database row closest (in PCA space) to the mean of its valid frames."""
    f = speaker.frames
    out: dict[int, int] = {}
    for v in np.unique(f.viseme[f.valid]):
        rows = np.flatnonzero(f.valid & (f.viseme == v))
        mean = f.pca[rows].mean(axis=0)
        out[int(v)] = int(rows[np.argmin(np.linalg.norm(f.pca[rows] - mean, axis=1))])
    return out


def viseme_trajectory(speaker: Speaker, phones: Sequence[str], images: dict[int, int]) -> Trajectories:
    """Baseline: one fixed image per viseme, cross-faded linearly over :data:`CROSSFADE_FRAMES`
    frames at each change (the parameters of a cross-fade are the blend of the two images')."""
    f = speaker.frames
    fallback = images.get(1, next(iter(images.values())))
    rows = np.array([images.get(PHONE_VISEME[p], fallback) for p in phones])
    feats = np.column_stack([f.inner_height[rows], f.outer_height[rows], f.pca[rows]])
    out = feats.copy()
    for i in range(1, len(rows)):
        if rows[i] != rows[i - 1]:
            for k in range(CROSSFADE_FRAMES):
                j = i + k
                if j >= len(rows) or rows[j] != rows[i]:
                    break
                t = (k + 1) / (CROSSFADE_FRAMES + 1)
                out[j] = (1 - t) * feats[i - 1] + t * feats[j]
    return Trajectories(out[:, 0], out[:, 1], out[:, 2:])


def check_left_out(speaker: Speaker, recordings: Sequence[Recording]) -> None:
    """Refuse recordings that are part of the database: comparing with them would leak."""
    sources = {os.path.realpath(s.source) for s in speaker.meta.sources}
    inside = [r.id for r in recordings if os.path.realpath(r.video) in sources]
    if inside:
        raise InputError(
            f"{', '.join(inside[:5])}{' …' if len(inside) > 5 else ''}: part of the speaker database "
            f"{speaker.path}; evaluate with recordings left out of it"
        )


@dataclass(frozen=True, eq=False)
class _Context:
    """What every recording's comparison needs of the speaker and the weights."""

    speaker: Speaker
    index: SelectionIndex
    weights: Weights
    images: dict[int, int]
    heights: np.ndarray
    linked: np.ndarray
    shape: ShapeBounds | None = DEFAULT_BOUNDS
    remeasure: Remeasure | None = None  # with ``shape``: the corrected mouths measured again

    def shown(self, selection: Selection) -> Trajectories:
        f = self.speaker.frames
        return shown_trajectory(selection, f.inner_height, f.outer_height, f.pca, self.linked)

    def shape_plan(self, selection: Selection, phones: Sequence[str], heard: np.ndarray | None) -> ShapePlan | None:
        """The shape corrections ``say`` would apply to ``selection`` (None when they are off)."""
        if self.shape is None:
            return None
        return selection_shape_plan(self.speaker, selection, phones, heard, self.shape, linked=self.linked)

    def trajectories(
        self, real: Analysed, look: RenderedLook | None, video: Path, tags: RecordingTags
    ) -> tuple[dict[str, Trajectories], Selection]:
        """What each method shows for the recording ``real`` spoken with ``tags`` (the unit selection
        rendered into ``look``), and the unit selection."""
        phones = list(real.timing.phones_at_frames(real.fps, len(real.valid)))
        w = self.weights
        target_only = replace(w, wcc=0.0)
        heard = heard_target(
            self.heights, real.heard_lips, self.speaker.view_mouth_width, w, real.phones_recognised
        )
        chosen = select_mouths(self.index, phones, w, tags.stages, heard, tags.pinned)
        plan = self.shape_plan(chosen, phones, None if heard is None else real.heard_lips)
        shown = self.shown(chosen)
        if look is not None or plan is not None:  # rendered once, for the look and the measurement
            mouths = list(reshaped_mouths(morphed_mouths(self.speaker, chosen), plan))
            if look is not None:
                look.add(mouths, video)
            if plan is not None and self.remeasure is not None:
                shown = self.remeasure(chosen, plan, shown, mouths)
        return {
            "unit_selection": shown,
            "target_only": self.shown(select_mouths(self.index, phones, target_only, tags.stages, None, tags.pinned)),
            "viseme_images": viseme_trajectory(self.speaker, phones, self.images),
            "heard_target_only": self.shown(
                select_mouths(self.index, phones, target_only, tags.stages, heard, tags.pinned)
            ),
        }, chosen


def evaluate(
    speaker: Speaker,
    inputs: Sequence[str | os.PathLike],
    *,
    weights: Weights | None = None,
    plots: Path | None = None,
    progress: Callable[[str], None] | None = None,
    composite: bool = True,
    shape: ShapeBounds | None = DEFAULT_BOUNDS,
) -> dict[str, Any]:
    """The sec. 5.1 comparison for every recording in ``inputs``; a JSON-ready report. With
    ``composite``, the unit selection is also rendered and its look measured beside the recording
    (:class:`~talkinghead.evaluate.composite.RenderedLook`: seam, flicker, sharpness). The unit
    selection's mouths are shape-corrected within ``shape`` as ``say`` corrects them (None: not),
    and the corrected ones measured again (:mod:`talkinghead.evaluate.reanalysis`)."""
    recordings = discover(list(inputs))
    check_left_out(speaker, recordings)
    index = SelectionIndex.from_speaker(speaker, weights, background=default_background(speaker))
    linked = linked_rows(speaker)
    ctx = _Context(speaker, index, weights or index.weights, viseme_images(speaker), lip_heights(speaker.frames),
                   linked, shape, None if shape is None else Remeasure.of(speaker, linked))  # fmt: skip
    mouth_width = speaker.view_mouth_width
    look = RenderedLook(speaker) if composite else None
    per_method: dict[str, list[Any]] = {m: [] for m in METHODS}
    utterances: list[dict[str, Any]] = []
    skipped: list[str] = []
    rights: list[tuple[float, int]] = []
    patterns = smile_patterns(speaker) if any((r.expression or "").endswith(AFTER) for r in recordings) else []
    for rec in recordings:
        if progress:
            progress(rec.id)
        try:
            real = analyse_recording(rec, speaker)
        except InputError as exc:
            skipped.append(f"{rec.id}: {exc}")
            continue
        phones = real.timing.phones_at_frames(real.fps, len(real.valid))
        tags = recording_tags(rec.expression, real.timing, len(real.valid), real.fps, patterns,
                              changes=rec.changes, first_frame=round(rec.start * real.fps))  # fmt: skip
        synth, chosen = ctx.trajectories(real, look, rec.video, tags)
        row: dict[str, Any] = {"utterance": rec.id, "frames": len(real.valid), "expression": rec.expression or NEUTRAL,
                               "expression_right": round(expression_right(chosen.expressions, tags.truth), 4)}  # fmt: skip
        rights.append((row["expression_right"], len(real.valid)))
        real_t = real_trajectory(real)
        for m, traj in synth.items():
            scores = score_utterance(traj, real_t, phones, mouth_width, real.fps)
            per_method[m].append(scores)
            row[m] = _finite(scores.to_dict())
        utterances.append(row)
        if plots is not None:
            plots.mkdir(parents=True, exist_ok=True)
            plot_trajectories(plots / f"{rec.id}.png", synth["unit_selection"], real_t, phones=phones,
                              mouth_width=mouth_width, fps=real.fps, title=rec.id, heard=real.heard_lips)  # fmt: skip
    if not utterances:
        raise InputError("no recording could be evaluated: " + "; ".join(skipped[:5]))
    return {
        "speaker": str(speaker.path),
        "recordings": len(utterances),
        "skipped": skipped,
        "summary": {m: _finite(aggregate(per_method[m])) for m in METHODS},
        "expression_right": round(sum(r * n for r, n in rights) / sum(n for _, n in rights), 4),
        "composite": None if look is None else look.report(),
        "utterances": utterances,
    }


def _finite(d: dict[str, Any]) -> dict[str, Any]:
    """NaN (undefined rates) as None, so the report is valid JSON."""
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in d.items()}
