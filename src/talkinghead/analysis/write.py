"""Stage 6 of the build: the database's features and models from every analysed utterance, written
atomically (:class:`~talkinghead.database.writer.SpeakerWriter`): PCA of the mouths, lip geometry,
teeth and tongue, every frame's expression and smile intensity (:mod:`.expressions`), the phone
distance matrix ``M`` (Eq. 2.2), the switching matrix (Eq. 3.1) when two expressions are there,
each utterance's shading, the audio lip models, the AAM and the 3D mask."""

from __future__ import annotations

import dataclasses
import os
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from talkinghead import __version__
from talkinghead.analysis.cache import UtteranceResult, read_utterance
from talkinghead.analysis.expressions import (
    UNLABELLED,
    FrameExpressions,
    frame_expressions,
    label_frames,
    segments_of,
    source_expression,
)
from talkinghead.analysis.lipmodels import fit_audio_lip_model
from talkinghead.analysis.patterns import Recording, Tagged, extract_patterns
from talkinghead.analysis.settings import BuildSettings
from talkinghead.analysis.stages import Progress
from talkinghead.database.layout import PATTERN_SCENE
from talkinghead.database.writer import SpeakerWriter, UtteranceRows
from talkinghead.errors import InputError
from talkinghead.models.phone_distance import PhoneDistances, phone_distance_matrix
from talkinghead.models.switching import SwitchingMatrix, switching_matrix
from talkinghead.models.visual import VisualWeights
from talkinghead.npz import read_npz
from talkinghead.speech.lipmodel import FOLDS, LipModel, lip_heights
from talkinghead.speech.phones import PHONE_VISEME, SAPI_PHONES
from talkinghead.speech.timing import SILENCE, Timing
from talkinghead.vision.aam.scheme import lip_layout
from talkinghead.vision.geometry import LipGeometry, lip_geometry
from talkinghead.vision.mask import FaceMask
from talkinghead.vision.normalize import Normalizer, ViewSpec
from talkinghead.vision.pca import MouthPCA, fit_mouth_pca
from talkinghead.vision.region import SHADING_GRID, lip_zone, paste_region, shading_layout
from talkinghead.vision.scenes import scenes_of
from talkinghead.vision.video import read_frames_at
from talkinghead.vision.visibility import Visibility, teeth_tongue


def phone_segments(timing: Timing, time: np.ndarray, phone: np.ndarray, fps: float) -> np.ndarray:
    """Index of every frame's phone in ``timing.phones`` (``-1`` where none matches).

    The segment holding the frame centre ``time + 0.5 / fps`` (as :meth:`Timing.phones_at_frames`)
    is taken when its label is the frame's phone, else a neighbouring segment with that label.
    """
    if not timing.phones:
        return np.full(len(time), -1, dtype=np.int32)
    starts = np.array([s.start for s in timing.phones])
    labels = np.array([s.label for s in timing.phones])
    j = np.clip(np.searchsorted(starts, np.asarray(time) + 0.5 / fps, side="right") - 1, 0, len(starts) - 1)
    ok = labels[j] == phone
    for off in (-1, 1):
        cand = np.clip(j + off, 0, len(starts) - 1)
        fix = ~ok & (labels[cand] == phone)
        j = np.where(fix, cand, j)
        ok |= fix
    return np.where(ok, j, -1).astype(np.int32)


def utterance_rows(result: UtteranceResult, expressions: np.ndarray | None = None) -> UtteranceRows:
    """An analysed utterance as the database stores it: its phones' segment in the timing, the phone
    context and viseme of every frame, and ``expressions`` per frame (a ``smile_after`` take is
    neutral while it speaks and smiling after; by default every frame has the utterance's)."""
    n = len(result)
    if expressions is not None and len(expressions) != n:
        raise ValueError(f"expressions has {len(expressions)} rows, the utterance {n}")
    uniq, inv = np.unique(result.phone, return_inverse=True)
    bad = [p for p in uniq if p not in PHONE_VISEME]
    if bad:
        raise InputError(f"{result.source}: unknown phones {bad}; SAPI phones are: {' '.join(SAPI_PHONES)}")
    timing = result.timing_value()
    seg = phone_segments(timing, result.time, result.phone, result.fps)
    labels = np.array([s.label for s in timing.phones] + [SILENCE])  # labels[len] = sil
    columns = {
        "frame": result.frame,
        "time": result.time,
        "phone": result.phone,
        "phone_seg": seg,
        "phone_prev": np.where(seg >= 1, labels[np.maximum(seg - 1, 0)], SILENCE),
        "phone_next": np.where(seg >= 0, labels[seg + 1], SILENCE),
        "viseme": np.array([PHONE_VISEME[p] for p in uniq], dtype=np.int8)[inv],
        "word": result.word,
        "valid": result.valid,
        "pose": result.pose,
        "eyes": result.eyes,
        "expression": np.full(n, result.expression or "neutral")
        if expressions is None
        else np.asarray(expressions).astype(str),
    }
    return UtteranceRows(
        utterance=result.utterance,
        source=os.path.abspath(result.source),
        expression=result.expression or "neutral",
        kind=result.kind,
        fps=result.fps,
        timing=timing,
        av_offset=float(result.av_offset),
        mouths=result.mouths,
        alpha=result.alpha,
        columns=columns,
    )


PCA_BOX_MARGIN = 6
"""View pixels around the lips' bounding box that the mouth PCA sees (cheek and chin stay out)."""


def lip_box(
    landmarks: np.ndarray, size: tuple[int, int], margin: int = PCA_BOX_MARGIN, even: int = 2
) -> tuple[int, int, int, int]:
    """Bounding box ``(x0, y0, x1, y1)`` of all lip landmarks ``(N, 20, 2)`` plus ``margin``,
    inside the ``size = (w, h)`` image, sides divisible by ``even`` (the PCA's downsampling)."""
    w, h = size
    if len(landmarks) == 0:
        return 0, 0, w, h
    pts = landmarks.reshape(-1, 2)
    x0, y0 = np.floor(np.percentile(pts, 0.5, axis=0)).astype(int) - margin
    x1, y1 = np.ceil(np.percentile(pts, 99.5, axis=0)).astype(int) + margin
    x0, y0 = max(0, int(x0)), max(0, int(y0))
    x1, y1 = min(w, int(x1)), min(h, int(y1))
    x1 -= (x1 - x0) % even
    y1 -= (y1 - y0) % even
    return x0, y0, x1, y1


def lips_found(order: list[str], lips: dict[str, np.ndarray]) -> np.ndarray:
    """Rows whose AAM lips were found (finite before NaNs were zeroed), in database order."""
    return np.concatenate([np.isfinite(lips[u]).all(axis=(1, 2)) for u in order])


SHADING_SAMPLES = 8
"""Frames per utterance (evenly spread) whose shading layout is averaged into the utterance's."""


def shading_model(
    writer: SpeakerWriter,
    rows: dict[str, slice],
    valid: np.ndarray,
    landmarks: np.ndarray,
    mask: FaceMask,
    settings: BuildSettings,
) -> dict[str, np.ndarray]:
    """The ``shading`` model: every utterance's mean shading layout (vision.region.shading_layout)
    over the skin of the renderer's pasting region, from a few of its frames: tells which recordings
    share a lighting (synthesis.composite.lighting_costs)."""
    w, h = settings.mouth_size
    normalizer = Normalizer(mask, ViewSpec(width=w, height=h, mouth_width=settings.mouth_width))
    zone = lip_zone(landmarks[valid], (h, w))
    skin = paste_region(normalizer, zone) * ~zone
    shared = getattr(writer.alpha, "ndim", 0) == 2
    layouts = np.full((len(rows), SHADING_GRID[0] * SHADING_GRID[1] * 3), np.nan, np.float32)
    for k, span in enumerate(rows.values()):
        seen = np.arange(span.start, span.stop)[valid[span]]
        if len(seen) == 0:
            continue
        pick = seen[np.linspace(0, len(seen) - 1, min(SHADING_SAMPLES, len(seen))).round().astype(int)]
        images = np.asarray(writer.images.oindex[pick])
        alphas = (
            np.broadcast_to(writer.alpha, images.shape[:3])
            if shared
            else np.asarray(writer.alpha.oindex[pick])
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a cell no sampled frame shows: NaN
            layouts[k] = np.nanmean(shading_layout(images, alphas, skin), axis=0)
    return {"utterances": np.array(list(rows)), "layout": layouts}


@dataclass(frozen=True, eq=False)
class _Added:
    """What :func:`_add_utterances` wrote, in database order: each utterance's rows and phones, and
    per row whether its lips were found, the AAM lips (0 where not), MediaPipe's and the manifest's
    expression (:data:`~talkinghead.analysis.expressions.UNLABELLED` where it has none)."""

    spans: dict[str, slice]
    phones: list[np.ndarray]
    valid: np.ndarray
    found: np.ndarray
    landmarks: np.ndarray
    mediapipe: np.ndarray
    given: np.ndarray


def _add_utterances(
    writer: SpeakerWriter,
    order: Sequence[str],
    paths: dict[str, Path],
    lips: dict[str, np.ndarray],
    progress: bool,
    mode: str,
) -> _Added:
    """Every cached utterance into ``writer``, its frames valid only where the AAM found lips, its
    expression as ``mode`` says (the frames of unlabelled ones neutral until they are labelled)."""
    bar = Progress(progress, len(order), "store")
    spans, phones, valid, found, landmarks, mediapipe, given = {}, [], [], [], [], [], []
    for uid in order:
        res = read_utterance(paths[uid])
        mediapipe.append(res.landmarks)
        phones.append(res.phone)
        expr = frame_expressions(res.expression, res.timing_value(), len(res), res.fps, res.changes, res.frame)
        ok = np.isfinite(lips[uid]).all(axis=(1, 2))
        lm = np.nan_to_num(lips[uid])
        stored = replace(
            res, valid=res.valid & ok, landmarks=lm, expression=source_expression(res.expression, mode, res.changes)
        )
        spans[uid] = writer.add_utterance(
            utterance_rows(stored, np.where(expr == UNLABELLED, "neutral", expr))
        )
        valid.append(res.valid & ok)
        found.append(ok)
        landmarks.append(lm)
        given.append(expr)
        bar.update(len(res))
    bar.close()
    return _Added(spans, phones, np.concatenate(valid), np.concatenate(found), np.concatenate(landmarks),
                  np.concatenate(mediapipe), np.concatenate(given))  # fmt: skip


def _pattern_recording(rows: UtteranceRows) -> Recording:
    """What the head-motion patterns need of one stored utterance: its poses, faces and voice."""
    c = rows.columns
    return Recording(rows.utterance, np.asarray(c["pose"]), np.asarray(c["valid"], bool),
                     np.asarray(c["phone"]) != SILENCE)  # fmt: skip


def recording_scenes(rows: Sequence[UtteranceRows], fps: float) -> dict[str, int]:
    """The scene of every utterance (:mod:`talkinghead.vision.scenes`), from its first stored frame."""
    firsts = [next(read_frames_at(r.source, fps, float(r.columns["frame"][0]) / fps)) for r in rows]
    labels = scenes_of([r.source for r in rows], firsts)
    return {r.utterance: int(s) for r, s in zip(rows, labels, strict=True)}


def _features(
    writer: SpeakerWriter, added: _Added, settings: BuildSettings
) -> tuple[MouthPCA, np.ndarray, LipGeometry, Visibility]:
    """The mouth PCA (over the lips' box) and every row's coefficients, lip geometry, teeth and tongue."""
    box = lip_box(added.landmarks[added.found], settings.mouth_size)
    pca = fit_mouth_pca(writer.images, writer.alpha, n_components=settings.pca_components, box=box)
    coeffs = pca.transform(writer.images, writer.alpha)
    layout = lip_layout()
    geometry = lip_geometry(added.landmarks, layout)
    visibility = teeth_tongue(
        writer.images, added.landmarks, layout, alphas=writer.alpha, inner_height=geometry.inner_height
    )
    return pca, coeffs, geometry, visibility


def selection_models(
    rows: Sequence[UtteranceRows],
    coefficients: np.ndarray,
    valid: np.ndarray,
    expression: np.ndarray | None = None,
) -> tuple[PhoneDistances, SwitchingMatrix | None]:
    """The phone distance matrix ``M`` of the target cost (Eq. 2.2) from the rows' PCA ``coefficients``
    over their ``valid`` frames and, when they hold both ``neutral`` and ``smile`` frames (by
    ``expression`` per row, default the rows' own column), the switching matrix (Eq. 3.1–3.2)."""
    column = {
        k: np.concatenate([np.asarray(r.columns[k]) for r in rows])
        for k in ("phone", "viseme", "expression", "frame")
    }
    if expression is not None:
        column["expression"] = np.asarray(expression).astype(str)
    utterance = np.concatenate([np.full(len(r), r.utterance) for r in rows])
    pdist = phone_distance_matrix(column["phone"], coefficients, SAPI_PHONES, PHONE_VISEME, valid=valid)
    if not {"neutral", "smile"} <= set(np.unique(column["expression"][valid]).tolist()):
        return pdist, None
    switching = switching_matrix(
        coefficients,
        column["viseme"],
        column["expression"],
        utterances=utterance,
        frames=column["frame"],
        valid=valid,
    )
    return pdist, switching


def _labels(
    writer: SpeakerWriter, added: _Added, geometry: LipGeometry, coeffs: np.ndarray, fps: float, mode: str
) -> FrameExpressions:
    """Every row's expression and smile intensity (:mod:`.expressions`), handed to the writer, and what
    the detector did in ``speaker.json`` ``analysis.expressions``."""
    rows = writer.utterance_rows
    utterance = np.concatenate([np.full(len(r), r.utterance) for r in rows])
    frames = np.concatenate([np.asarray(r.columns["frame"]) for r in rows])
    viseme = np.concatenate([np.asarray(r.columns["viseme"]) for r in rows])
    segments = segments_of(np.concatenate([np.full(len(r), r.source) for r in rows]), frames)
    pose = np.concatenate([np.asarray(r.columns["pose"]).reshape(-1, 6) for r in rows])
    labels = label_frames(added.given, mode, geometry, added.landmarks, viseme, coeffs, added.valid, segments, fps,
                          pose)  # fmt: skip
    writer.set_expressions(labels.expression, labels.intensity)
    writer.analysis["expressions"] = labels.summary(utterance, frames)
    return labels


def _add_lip_models(
    writer: SpeakerWriter,
    order: Sequence[str],
    added: _Added,
    geometry: LipGeometry,
    spectra: dict[str, np.ndarray],
    fps: float,
    prior: LipModel | None,
    progress: bool,
    warnings_out: list[str],
) -> None:
    """The audio lip models, or the warnings saying why there are none."""
    fits = 2 if prior is None else 4
    bar = Progress(progress and bool(spectra), fits * FOLDS, "lip models", unit="net")
    models = fit_audio_lip_model(
        list(order),
        added.phones,
        spectra,
        lip_heights(geometry),
        added.valid,
        fps,
        prior,
        progress=lambda: bar.update(0),
    )
    bar.close()
    if isinstance(models, list):
        warnings_out.extend(models)
        return
    for name, arrays in models.items():
        writer.add_model(name, arrays)


def write_database(
    out: Path,
    order: Sequence[str],
    paths: dict[str, Path],
    lips: dict[str, np.ndarray],
    mask: FaceMask,
    aam: tuple[Path, dict[str, Any]],
    settings: BuildSettings,
    fps: float,
    spectra: dict[str, np.ndarray],
    lip_prior: LipModel | None,
    progress: bool,
    warnings_out: list[str],
    *,
    motion_tags: Mapping[str, Sequence[Tagged]] | None = None,
    expressions: str = "auto",
) -> int:
    """Stage 6: the utterances ``order`` (cached at ``paths``, their AAM ``lips``), their features
    and every model into the database ``out``, atomically; returns its frame count. ``lip_prior``:
    the speaker-independent lip model the audio lip models may adapt (None: none); ``motion_tags``:
    the head-motion patterns tagged by hand, per utterance (the others are cut from the poses);
    ``expressions``: the mode of the frames' labels (:data:`~talkinghead.analysis.settings.EXPRESSION_MODES`)."""
    aam_path, refinement = aam
    analysis = {"talkinghead_version": __version__, "settings": settings.as_dict(), "aam": refinement}
    weights = {"visual": dataclasses.asdict(VisualWeights())}
    with SpeakerWriter(
        out, fps=fps, mouth_size=settings.mouth_size, analysis=analysis, weights=weights
    ) as writer:
        added = _add_utterances(writer, order, paths, lips, progress, expressions)
        pca, coeffs, geometry, visibility = _features(writer, added, settings)
        writer.set_features(pca=coeffs, geometry=geometry, visibility=visibility, landmarks=added.landmarks)
        labels = _labels(writer, added, geometry, coeffs, fps, expressions)
        writer.set_models(pca, *selection_models(writer.utterance_rows, coeffs.astype(np.float32), added.valid,
                                                 labels.expression))  # fmt: skip
        writer.add_model(
            "shading", shading_model(writer, added.spans, added.valid, added.landmarks, mask, settings)
        )
        _add_lip_models(writer, order, added, geometry, spectra, fps, lip_prior, progress, warnings_out)
        writer.add_model("aam", read_npz(aam_path))
        recs = [_pattern_recording(r) for r in writer.utterance_rows]
        patterns = extract_patterns(recs, fps, motion_tags)
        scene = recording_scenes(writer.utterance_rows, fps)
        writer.set_patterns({**patterns, PATTERN_SCENE: [scene[u] for u in patterns["utterance"]]})
        # MediaPipe's lips in the view: the "manual" landmarks of the AAM study (sec. 2.3.1)
        writer.add_model("lips_mediapipe", {"landmarks": added.mediapipe.astype(np.float32)})
        writer.add_model("mask3d", {"points": np.asarray(mask.points), "rigid": np.asarray(mask.rigid),
                                    "frames": np.asarray(mask.frames), "mouth_width": np.asarray(mask.mouth_width)})  # fmt: skip
        writer.commit()
        return writer.rows
