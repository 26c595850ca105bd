"""Plots of a text's head motion as planned (thesis Fig. 4.10, 4.13–4.14, 4.16), without rendering.

:func:`motion_series` takes the :class:`~talkinghead.synthesis.backdrop.Backdrop` of every plan of
one text, in order, and lays the same windows out again with every ``α`` schedule
(:data:`~talkinghead.synthesis.transition.SCHEDULES`; each plan's first join from the previous plan's
last frame, as :class:`~talkinghead.synthesis.headtrack.HeadTrack` joins them) and once cut, the
windows' recorded poses end to end without a transition (Fig. 4.10, 4.13). Poses are in the motion
units of :func:`~talkinghead.vision.motion.pose_units` (degrees, hundredths of the camera distance),
speeds by Eq. 4.2–4.13.

* :func:`plot_poses` (``motion_pose.png``, like Fig. 4.10 and 4.16): (a) R_x, R_y, R_z, (b) T_x, T_y,
  (c) T_z over the output frames as planned, the cut poses dotted beneath; windows' starts dashed,
  plans' starts solid, transitions shaded, each window's tag along the top.
* :func:`plot_speeds` (``motion_speed.png``, like Fig. 4.13–4.14): the speed of the dominant rotation
  (the one the joins change most) over the whole text for cut, linear, sine and Hermite ``α``, then
  its pose and speed zoomed around the joins that cross the largest pose steps.
* :func:`series_json`: the plotted numbers.

Like :mod:`talkinghead.evaluate.plots` it draws on matplotlib's Agg canvas directly.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from talkinghead.errors import InputError
from talkinghead.evaluate.plots import save_png
from talkinghead.synthesis.backdrop import Backdrop, plan_backdrop
from talkinghead.synthesis.headmotion import Pattern
from talkinghead.synthesis.transition import SCHEDULES
from talkinghead.vision.motion import motion, pose_units

PARAMETERS = ("rx", "ry", "rz", "tx", "ty", "tz")
"""The pose parameters, in the order of a pose row."""
LAYOUTS = ("cut", "linear", "sine", "hermite")
"""How the windows are joined in :attr:`MotionSeries.poses`: cut (no transition) or an ``α`` schedule."""
COLOURS = {"cut": "black", "linear": "tab:blue", "sine": "tab:green", "hermite": "tab:red"}
PARAMETER_COLOURS = {"rx": "tab:blue", "ry": "tab:orange", "rz": "tab:green", "tx": "tab:blue",
                     "ty": "tab:orange", "tz": "tab:green"}  # fmt: skip
AROUND = 8
"""Frames shown either side of a join in the zoomed panels."""
ZOOMED = 4
"""Joins zoomed in at most (those with the largest pose steps)."""


@dataclass(frozen=True)
class MotionSeries:
    """The head motion of a text's plans: ``plans`` ``(first frame, frames)``; ``windows`` and
    ``joins`` with output frames counted from the text's first; ``planned`` the poses as planned
    (``schedule``) and ``poses`` per :data:`LAYOUTS`, each ``(n, 6)`` in motion units; ``distance``
    the camera distance (the translations' unit, raw)."""

    fps: float
    distance: float
    schedule: str
    plans: tuple[tuple[int, int], ...]
    windows: tuple[dict, ...]
    joins: tuple[dict, ...]
    planned: np.ndarray
    poses: dict[str, np.ndarray]

    @property
    def frames(self) -> int:
        return len(self.planned)

    @property
    def dominant(self) -> int:
        """The rotation (0–2) the joins change most, summed over them (else the one that varies most)."""
        steps = np.zeros(3)
        for j in self.joins:
            steps += np.abs(np.asarray(j["after"]) - np.asarray(j["before"]))[:3]
        return int(np.argmax(steps)) if steps.any() else int(np.argmax(self.planned[:, :3].std(axis=0)))

    def speed(self, layout: str, parameter: int) -> np.ndarray:
        """Speed per frame (forward differences, Eq. 4.2–4.13) of one pose parameter in ``layout``."""
        return motion(self.poses[layout], self.fps)[0][:, parameter]

    def peak_at_joins(self, layout: str, parameter: int) -> list[float]:
        """Per join, the largest absolute speed of the steps into, through and out of its morph (the
        cut's jump from the last frame before the window to its first)."""
        v = np.abs(self.speed(layout, parameter))
        return [float(v[max(j["at"] - 1, 0) : j["at"] + j["frames"]].max()) for j in self.joins]


def motion_series(
    backdrops: Sequence[Backdrop],
    patterns: Sequence[Pattern],
    rows: dict[str, tuple[np.ndarray, np.ndarray, int]],
    fps: float,
    distance: float,
    eyes: dict[str, np.ndarray] | None = None,
) -> MotionSeries:
    """The :class:`MotionSeries` of consecutive plans' ``backdrops`` (laid out from ``patterns`` and the
    database's background ``rows`` at ``fps``; ``distance``: the camera distance of
    :func:`~talkinghead.synthesis.headmotion.camera_distance`; ``eyes``: the eye openness the plans'
    joins were chosen with, :func:`~talkinghead.synthesis.eyes.eyes_against_typical`, so each
    schedule is laid over the very same joins)."""
    if not backdrops:
        raise InputError("head-motion plots: no plans with a moving background to plot")
    if fps <= 0 or not np.isfinite(distance) or distance <= 0:
        raise InputError(f"head-motion plots: fps {fps} and camera distance {distance} must be positive")
    laid: dict[str, list[np.ndarray]] = {k: [] for k in LAYOUTS}
    plans, windows, joins = [], [], []
    offset = 0
    for i, b in enumerate(backdrops):
        before = backdrops[i - 1].last if i else None
        for schedule in SCHEDULES:
            laid[schedule].append(plan_backdrop(patterns, b.windows, rows, fps, schedule, before, eyes=eyes).poses)
        laid["cut"].append(np.vstack([rows[w.utterance][0][w.first : w.first + w.frames] for w in b.windows]))
        plans.append((offset, b.frame_count))
        for w, j, tag, start in zip(b.windows, b.joins, b.tags, b.starts, strict=True):
            windows.append({"plan": i, "start": offset + start, "frames": w.frames, "tag": tag,
                            "utterance": w.utterance, "first": w.first})  # fmt: skip
            if j is not None:
                joins.append({"plan": i, "window": len(windows) - 1, "at": offset + j.at, "frames": j.frames,
                              "pose_step": j.pose_step, "before": j.before.pose.tolist(),
                              "after": j.after.pose.tolist(), "alpha": j.alpha.tolist()})  # fmt: skip
        offset += b.frame_count
    poses = {k: pose_units(np.vstack(v), distance) for k, v in laid.items()}
    planned = pose_units(np.vstack([b.poses for b in backdrops]), distance)
    return MotionSeries(fps, distance, backdrops[0].schedule, tuple(plans), tuple(windows), tuple(joins),
                        planned, poses)  # fmt: skip


def series_json(series: MotionSeries) -> dict:
    """The plotted numbers: poses (motion units) per layout and as planned, the dominant rotation's
    speed per layout and its peak at every join, the windows and the joins."""
    d = series.dominant
    r4 = np.round

    def columns(p: np.ndarray) -> dict[str, list[float]]:
        return {name: r4(p[:, k], 4).tolist() for k, name in enumerate(PARAMETERS)}

    return {
        "fps": series.fps,
        "frames": series.frames,
        "units": {"rotation": "degree", "translation": f"1/100 camera distance ({series.distance:.6g})"},
        "schedule": series.schedule,
        "plans": [{"start": s, "frames": n} for s, n in series.plans],
        "windows": list(series.windows),
        "joins": [{**j, "pose_step": round(j["pose_step"], 4)} for j in series.joins],
        "planned": columns(series.planned),
        "poses": {k: columns(p) for k, p in series.poses.items()},
        "dominant_rotation": PARAMETERS[d],
        "speed": {k: r4(series.speed(k, d), 4).tolist() for k in LAYOUTS},
        "speed_at_joins": {k: [round(v, 4) for v in series.peak_at_joins(k, d)] for k in LAYOUTS},
    }


def _marks(ax: Axes, series: MotionSeries, tags: bool = False) -> None:
    """Plans' starts (solid), windows' starts (dashed), transitions (shaded); the tags along the top."""
    for w in series.windows:
        if w["start"] > 0:
            ax.axvline(w["start"] - 0.5, color="0.55", linestyle="--", linewidth=0.6, zorder=0)
        if tags:
            ax.annotate(w["tag"], (w["start"] + w["frames"] / 2 - 0.5, 1.0), xycoords=("data", "axes fraction"),
                        xytext=(0, 2), textcoords="offset points", ha="center", va="bottom", fontsize=6)  # fmt: skip
    for s, _ in series.plans[1:]:
        ax.axvline(s - 0.5, color="0.2", linewidth=0.8, zorder=0)
    for k, j in enumerate(series.joins):
        ax.axvspan(j["at"] - 1, j["at"] + j["frames"], color="tab:orange", alpha=0.18, linewidth=0,
                   label="transition" if k == 0 else None)  # fmt: skip


def plot_poses(path: str | os.PathLike, series: MotionSeries, dpi: int = 110) -> Path:
    """Fig. 4.10 / 4.16: the pose parameters as planned over the output frames, the cut beneath."""
    n = series.frames
    fig = Figure(figsize=(max(9.0, 1.5 + n / 25.0), 7.2), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = list(fig.subplots(3, 1, sharex=True, squeeze=False)[:, 0])
    frames = np.arange(n)
    groups = [("(a) rotation [°]", (0, 1, 2)), ("(b) translation [1/100 camera distance]", (3, 4)),
              ("(c) translation [1/100 camera distance]", (5,))]  # fmt: skip
    for ax, (label, params) in zip(axes, groups, strict=True):
        for k in params:
            name, colour = PARAMETERS[k], PARAMETER_COLOURS[PARAMETERS[k]]
            ax.plot(frames, series.poses["cut"][:, k], color=colour, linewidth=0.8, linestyle=":", alpha=0.8)
            ax.plot(frames, series.planned[:, k], color=colour, linewidth=1.2, label=name.upper().replace("R", "R_")
                    .replace("T", "T_"))  # fmt: skip
        _marks(ax, series, tags=ax is axes[0])
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.25)
        ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    axes[-1].set_xlabel(
        f"output frame ({series.fps:g} fps); dotted: the windows cut, without transitions", fontsize=8
    )
    axes[-1].set_xlim(-0.5, n - 0.5)
    fig.suptitle(f"head pose as planned ({series.schedule} α): {len(series.windows)} windows, "
                 f"{len(series.joins)} transitions, {len(series.plans)} plans", fontsize=9)  # fmt: skip
    return save_png(fig, path, dpi)


def _zoomed(series: MotionSeries) -> list[dict]:
    """The joins zoomed in: the :data:`ZOOMED` with the largest pose steps, in time order."""
    ranked = sorted(series.joins, key=lambda j: -j["pose_step"])[:ZOOMED]
    return sorted(ranked, key=lambda j: j["at"])


def plot_speeds(path: str | os.PathLike, series: MotionSeries, dpi: int = 110) -> Path:
    """Fig. 4.13–4.14 (and 4.16 zoomed): the dominant rotation's speed for every layout over the
    whole text, then its pose and speed around the largest joins."""
    d = series.dominant
    name = PARAMETERS[d].upper().replace("R", "R_")
    zoom = _zoomed(series)
    cols = max(1, len(zoom))
    fig = Figure(figsize=(max(9.0, 1.5 + series.frames / 25.0, 3.0 * cols), 8.4), dpi=dpi)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(3, cols)
    top = fig.add_subplot(grid[0, :])
    frames = np.arange(series.frames)
    for k in LAYOUTS:
        top.plot(frames, series.speed(k, d), color=COLOURS[k], linewidth=1.0 if k != "cut" else 0.8,
                 linestyle=":" if k == "cut" else "-", label=k)  # fmt: skip
    _marks(top, series)
    top.set_xlim(-0.5, series.frames - 0.5)
    top.set_ylabel(f"speed of {name} [°/s]", fontsize=8)
    top.set_xlabel(f"output frame ({series.fps:g} fps)", fontsize=8)
    top.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.005, 1.0), borderaxespad=0.0)
    for c, j in enumerate(zoom):
        lo, hi = max(0, j["at"] - AROUND), min(series.frames, j["at"] + j["frames"] + AROUND)
        x = np.arange(lo, hi)
        pose_ax, speed_ax = fig.add_subplot(grid[1, c]), fig.add_subplot(grid[2, c])
        for k in LAYOUTS:
            style = {
                "color": COLOURS[k],
                "linewidth": 1.0,
                "linestyle": ":" if k == "cut" else "-",
                "label": k,
            }
            pose_ax.plot(x, series.poses[k][lo:hi, d], marker=".", markersize=3, **style)
            speed_ax.plot(x, series.speed(k, d)[lo:hi], **style)
        for ax in (pose_ax, speed_ax):
            ax.axvspan(j["at"] - 1, j["at"] + j["frames"], color="tab:orange", alpha=0.18, linewidth=0)
            ax.tick_params(labelsize=6)
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.25)
        pose_ax.set_title(
            f"join at frame {j['at']}: {j['frames']} morphed, step {j['pose_step']:.2f}", fontsize=7
        )
        speed_ax.set_xlabel("output frame", fontsize=7)
        if c == 0:
            pose_ax.set_ylabel(f"{name} [°]", fontsize=7)
            speed_ax.set_ylabel(f"speed of {name} [°/s]", fontsize=7)
    if not zoom:
        note = fig.add_subplot(grid[1:, 0])
        note.set_axis_off()
        note.text(0.5, 0.5, "no transitions: every window follows by a cut or starts the text", ha="center",
                  va="center", fontsize=8)  # fmt: skip
    which = "the joins change most" if series.joins else "that varies most"
    fig.suptitle(f"speed of {name}, the rotation {which}: cut (no transition) and linear, sine, Hermite α "
                 "over the same windows", fontsize=9)  # fmt: skip
    return save_png(fig, path, dpi)
