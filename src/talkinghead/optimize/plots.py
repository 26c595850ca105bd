"""Figures of the Pareto optimisation (thesis Fig. 2.16 a, b and Fig. 2.17), as PNG files.

* ``pareto_vc_sl.png`` (Fig. 2.16 a): the evaluation space ``VC_avg`` × ``SL_avg`` — every evaluated
  individual in grey, the points of the (three-objective) Pareto front as red dots, the front of this
  two-objective projection as a red curve (as the thesis draws it), the chosen point as a star, the
  speaker's weights before the optimisation as a black square; some front points are labelled with
  their ``(r_pca, r_h)`` as in the thesis.
* ``pareto_vc_tc.png`` (Fig. 2.16 b): the same for ``VC_avg`` × ``TC_avg``.
* ``front_similarity.png`` (Fig. 2.17): r_pca (red), r_h (blue) and the closure match (green, Eq. 5.1;
  part of the choice's criterion) of the front points ordered by ``VC_avg``, the best point marked.

When no front point beats the weights before (``kept``), the star is labelled "best on the front
(not better: kept the weights before)".

The front is the non-dominated set in all three objectives, so in a 2-D projection some front points
lie inside the cloud, away from the curve. matplotlib's Agg canvas is used directly (the global backend is not touched).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from talkinghead.files import atomic_path
from talkinghead.optimize.objectives import Evaluation
from talkinghead.optimize.pareto import RunResult, non_dominated

FILES = ("pareto_vc_sl.png", "pareto_vc_tc.png", "front_similarity.png")


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)


def _star_label(kept: bool) -> str:
    return "best on the front (not better: kept the weights before)" if kept else "chosen"


def _space(
    result: RunResult, reference: Evaluation | None, y: str, ylabel: str, title: str, kept: bool = False
) -> Figure:
    ev = result.evaluations
    fig = Figure(figsize=(6.4, 4.6))
    ax = fig.add_subplot()
    ax.scatter([e.vc_avg for e in ev], [getattr(e, y) for e in ev], s=8, c="0.7", label="evaluated")
    front = list(result.front)
    fx = [ev[i].vc_avg for i in front]
    fy = [getattr(ev[i], y) for i in front]
    ax.plot(fx, fy, "o", color="tab:red", ms=4, label="Pareto front (3 objectives)")
    sign = -1.0 if y == "sl_avg" else 1.0  # SL_avg is maximised
    pts = np.array([[e.vc_avg, sign * getattr(e, y)] for e in ev])
    curve = pts[non_dominated(pts)]
    curve = curve[np.argsort(curve[:, 0])]
    ax.plot(curve[:, 0], sign * curve[:, 1], "-", color="tab:red", lw=1.2, label="front of this projection")
    step = max(1, len(front) // 6)
    for i in front[::step]:
        e = ev[i]
        if np.isfinite(e.r_pca) and np.isfinite(e.r_h):
            ax.annotate(f"({e.r_pca:.2f}, {e.r_h:.2f})", (e.vc_avg, getattr(e, y)), fontsize=7,
                        xytext=(4, 4), textcoords="offset points")  # fmt: skip
    c = ev[result.chosen]
    ax.plot([c.vc_avg], [getattr(c, y)], "*", color="gold", mec="k", ms=14, label=_star_label(kept))
    if reference is not None:
        ax.plot([reference.vc_avg], [getattr(reference, y)], "s", color="k", ms=6, label="before")
    ax.set_xlabel("average visual difference at joints VC_avg (Eq. 2.14)")
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _similarity(result: RunResult, kept: bool = False) -> Figure:
    ev = result.evaluations
    front = list(result.front)
    x = [ev[i].vc_avg for i in front]
    fig = Figure(figsize=(6.4, 4.0))
    ax = fig.add_subplot()
    ax.plot(x, [ev[i].r_pca for i in front], "-o", color="tab:red", ms=3, label="r_pca (appearance)")
    ax.plot(x, [ev[i].r_h for i in front], "-o", color="tab:blue", ms=3, label="r_h (movement)")
    ax.plot(x, [ev[i].closure_match_rate for i in front], "-o", color="tab:green", ms=3,
            label="closure match (Eq. 5.1)")  # fmt: skip
    c = ev[result.chosen]
    ax.axvline(c.vc_avg, color="0.4", ls="--", lw=1)
    ax.plot([c.vc_avg] * 3, [c.r_pca, c.r_h, c.closure_match_rate], "*", color="gold", mec="k", ms=12,
            label=_star_label(kept))  # fmt: skip
    ax.set_xlabel("VC_avg of the Pareto points")
    ax.set_ylabel("similarity with the real sequences (Eq. 2.16, 5.1)")
    ax.set_title("Fig. 2.17: similarity along the Pareto front", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_run(
    folder: Path, result: RunResult, reference: Evaluation | None = None, *, kept: bool = False
) -> list[Path]:
    """Write the three figures into ``folder`` (created); their paths. ``kept``: the run kept the
    weights before (no front point beat them)."""
    folder.mkdir(parents=True, exist_ok=True)
    figures = (
        _space(result, reference, "sl_avg", "average segment length SL_avg (Eq. 2.13, frames)",
               "Fig. 2.16 a: evaluation space VC_avg × SL_avg", kept),
        _space(result, reference, "tc_avg", "average target cost TC_avg (Eq. 2.12)",
               "Fig. 2.16 b: evaluation space VC_avg × TC_avg", kept),
        _similarity(result, kept),
    )  # fmt: skip
    paths = [folder / name for name in FILES]
    for fig, path in zip(figures, paths, strict=True):
        _save(fig, path)
    return paths
