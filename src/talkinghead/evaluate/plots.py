"""Trajectory plots of a synthesized against a real sequence (thesis Fig. 2.18 and Fig. 5.2).

One PNG with up to three panels over the frame axis: (a) outer lip height with the turning points
marked, (b) inner lip height with the closures shaded and the closure threshold drawn, (c) the first
PCA coefficient (when both sequences have one). Real is blue, synthesized red (as in Fig. 5.2). Phone
boundaries are dashed lines and the phone labels run along the time axis. With
:mod:`~talkinghead.evaluate.motion_plots`, the only module of :mod:`talkinghead.evaluate` that writes
files; it uses matplotlib's Agg canvas directly, so it never touches the global backend.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.transforms import blended_transform_factory

from talkinghead.errors import InputError
from talkinghead.evaluate.correlation import pca_correlation
from talkinghead.evaluate.events import TP_HYSTERESIS, Closures, find_closures, find_turning_points
from talkinghead.evaluate.trajectories import Trajectories
from talkinghead.files import atomic_path
from talkinghead.series import cross_correlation
from talkinghead.speech.timing import SILENCE
from talkinghead.vision.geometry import CLOSURE_THRESHOLD

REAL_COLOUR = "tab:blue"
SYNTH_COLOUR = "tab:red"


def _phone_runs(phones: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start frame, end frame (exclusive) and label of every run of equal phone labels."""
    new = np.concatenate(([True], phones[1:] != phones[:-1]))
    starts = np.flatnonzero(new)
    ends = np.concatenate((starts[1:], [phones.size]))
    return starts, ends, phones[starts]


def _mark_phones(axes: Sequence[Axes], phones: np.ndarray, silence: str) -> None:
    starts, ends, labels = _phone_runs(phones)
    for ax in axes:
        for s in starts[1:]:
            ax.axvline(s - 0.5, color="0.6", linestyle="--", linewidth=0.6, zorder=0)
    bottom = axes[-1]
    trans = blended_transform_factory(bottom.transData, bottom.transAxes)
    for s, e, lab in zip(starts, ends, labels, strict=True):
        bottom.text(
            (s + e - 1) / 2.0,
            -0.13,
            str(lab),
            transform=trans,
            ha="center",
            va="top",
            fontsize=6 if e - s >= 3 else 5,
            color="0.5" if lab == silence else "0.1",
            clip_on=False,
        )


def _shade_closures(ax: Axes, closures: Closures, colour: str, label: str) -> None:
    for i, (s, e) in enumerate(zip(closures.start, closures.end, strict=True)):
        ax.axvspan(s - 0.5, e + 0.5, color=colour, alpha=0.15, linewidth=0, label=label if i == 0 else None)


def plot_trajectories(
    path: str | os.PathLike,
    synth: Trajectories,
    real: Trajectories,
    *,
    phones: Sequence[str] | np.ndarray | None = None,
    mouth_width: float | None = None,
    fps: float = 25.0,
    title: str | None = None,
    closure_threshold: float = CLOSURE_THRESHOLD,
    tp_hysteresis: float = TP_HYSTERESIS,
    tp_feature: Literal["outer", "inner"] = "outer",
    silence: str = SILENCE,
    heard: np.ndarray | None = None,
    dpi: int = 110,
) -> Path:
    """Plot real vs synthesized trajectories like Fig. 5.2 and write them to the PNG ``path``.

    ``mouth_width`` (pixels) scales the closure threshold and the turning-point hysteresis as in
    :func:`talkinghead.evaluate.objective.score_utterance`; without it no closures or turning points
    are marked. ``heard`` ``(N, 2)``: the outer and inner lip heights the audio lip model heard,
    drawn dashed in panels (a) and (b). Returns the written path.
    """
    labels = _check_inputs(synth, real, phones, fps, heard)
    n = synth.n_frames
    valid = synth.mask & real.mask
    has_pca = synth.pca is not None and real.pca is not None
    n_panels = 3 if has_pca else 2

    fig = Figure(figsize=(max(9.0, 1.5 + n / 20.0), 2.6 * n_panels), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(n_panels, 1, sharex=True, squeeze=False)[:, 0])
    _draw_panels(axes, synth, real, valid, heard)
    _title_correlations(axes, synth, real, valid)
    if mouth_width is not None:
        _mark_events(axes, synth, real, valid, mouth_width, closure_threshold, tp_hysteresis, tp_feature)
    for ax in axes:
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    if labels is not None:
        _mark_phones(axes, labels, silence)
    axes[-1].set_xlabel(f"frame ({fps:g} fps)", fontsize=8, labelpad=16 if labels is not None else 4)
    axes[-1].set_xlim(-0.5, n - 0.5)
    if title:
        fig.suptitle(title, fontsize=9)
    return save_png(fig, path, dpi)


def save_png(fig: Figure, path: str | os.PathLike, dpi: int) -> Path:
    """``fig`` laid out tightly and written as a PNG at ``path`` (atomically); returns the path."""
    fig.tight_layout()
    out = Path(path)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi)
    return out


def _check_inputs(
    synth: Trajectories,
    real: Trajectories,
    phones: Sequence[str] | np.ndarray | None,
    fps: float,
    heard: np.ndarray | None,
) -> np.ndarray | None:
    """Refuse inputs :func:`plot_trajectories` cannot draw; the phone labels per frame (or None)."""
    if not isinstance(synth, Trajectories) or not isinstance(real, Trajectories):
        raise InputError("synth and real must be Trajectories")
    n = synth.n_frames
    if real.n_frames != n:
        raise InputError(f"the synthesized sequence has {n} frames but the real one {real.n_frames}")
    labels = None
    if phones is not None:
        labels = np.asarray(phones, dtype=object)
        if labels.shape != (n,):
            raise InputError(f"phones must hold one label per frame ({n}), got shape {labels.shape}")
    if fps <= 0:
        raise InputError(f"fps must be positive, got {fps!r}")
    if heard is not None and np.shape(heard) != (n, 2):
        raise InputError(f"heard must be (frames, 2) = ({n}, 2), got {np.shape(heard)}")
    return labels


def _draw_panels(
    axes: Sequence[Axes], synth: Trajectories, real: Trajectories, valid: np.ndarray, heard: np.ndarray | None
) -> None:
    """The real and synthesized curves of every panel (invalid frames left blank), and the heard lips."""
    frames = np.arange(synth.n_frames)

    def masked(x: np.ndarray) -> np.ndarray:
        return np.where(valid, x, np.nan)

    panels: list[tuple[Axes, str, np.ndarray, np.ndarray]] = [
        (axes[0], "(a) outer lip height [px]", real.outer_height, synth.outer_height),
        (axes[1], "(b) inner lip height [px]", real.inner_height, synth.inner_height),
    ]
    if synth.pca is not None and real.pca is not None:
        panels.append((axes[2], "(c) 1st PCA coefficient", real.pca[:, 0], synth.pca[:, 0]))
    for ax, name, y_real, y_synth in panels:
        ax.plot(frames, masked(y_real), color=REAL_COLOUR, linewidth=1.2, label="real")
        ax.plot(frames, masked(y_synth), color=SYNTH_COLOUR, linewidth=1.2, label="synthesized")
        ax.set_ylabel(name, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25)
    if heard is not None:
        for k, ax in enumerate(axes[:2]):
            ax.plot(
                frames,
                heard[:, k],
                color="0.45",
                linewidth=0.9,
                linestyle="--",
                label="heard (audio lip model)",
            )


def _title_correlations(
    axes: Sequence[Axes], synth: Trajectories, real: Trajectories, valid: np.ndarray
) -> None:
    """r_h over panel (a) and r_pca over panel (c) (Eq. 2.16)."""
    r_h = cross_correlation(synth.outer_height, real.outer_height, valid)
    axes[0].set_title(f"r_h = {r_h:.2f}", fontsize=8, loc="right")
    if synth.pca is not None and real.pca is not None:
        r_pca = pca_correlation(synth.pca, real.pca, valid, components=1)
        axes[2].set_title(f"r_pca = {r_pca:.2f}", fontsize=8, loc="right")


def _mark_events(
    axes: Sequence[Axes],
    synth: Trajectories,
    real: Trajectories,
    valid: np.ndarray,
    mouth_width: float,
    closure_threshold: float,
    tp_hysteresis: float,
    tp_feature: str,
) -> None:
    """The turning points of both sequences, their closures shaded and the closure threshold drawn."""
    if mouth_width <= 0:
        raise InputError(f"mouth_width must be positive, got {mouth_width!r}")
    tp_ax = axes[0] if tp_feature == "outer" else axes[1]
    for t, colour, marker, who in ((real, REAL_COLOUR, "o", "real"), (synth, SYNTH_COLOUR, "x", "synth")):
        x = t.outer_height if tp_feature == "outer" else t.inner_height
        tp = find_turning_points(x, mouth_width, hysteresis=tp_hysteresis, valid=valid)
        tp_ax.scatter(
            tp.index,
            tp.value,
            marker=marker,
            color=colour,
            s=22,
            zorder=3,
            label=f"turning points ({who})",
        )
        cl = find_closures(t.inner_height, mouth_width, threshold=closure_threshold, valid=valid)
        _shade_closures(axes[1], cl, colour, f"closures ({who})")
    axes[1].axhline(closure_threshold * mouth_width, color="0.3", linewidth=0.7, linestyle=":")
