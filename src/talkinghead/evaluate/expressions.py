"""Neutral against smiling mouths of one speaker database (thesis sec. 3.2, Fig. 3.4–3.8, Eq. 3.1–3.2).

:func:`expression_report` reads the database's valid frames (speech and conversation alike, the frames
the switching matrix is built from) and its switching matrix (:mod:`talkinghead.models.switching`;
computed anew when a threshold is given or none is stored) into an :class:`ExpressionReport`:

* per viseme and expression the mean and standard deviation of the mouth width and the outer lip
  height, pixels of the normalized mouth image (Fig. 3.5), and the width of both at equal heights
  (frames binned by outer height, Fig. 3.4);
* the visemes with the most frames of both expressions, whose first two PCA coefficients are
  scattered (Fig. 3.6);
* ``p_{v_i,v_j}`` both ways (Eq. 3.1–3.2, Fig. 3.7) and per image whether it is *switchable*: has an
  image of the other expression (of any viseme, and of its own) closer than the threshold in the
  matrix's PCA space; the shares of switchable images each way and their mean width and height
  against the non-switchable ones (Fig. 3.8).

:func:`plot_geometry`, :func:`plot_scatter` and :func:`plot_switching` draw them like
:mod:`talkinghead.evaluate.motion_plots` does (matplotlib's Agg canvas), :func:`report_json` gives
the numbers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from talkinghead.database.frames import Frames
from talkinghead.errors import InputError
from talkinghead.evaluate.plots import save_png
from talkinghead.models.switching import N_VISEMES, SwitchingMatrix, switching_matrix

EXPRESSIONS = ("neutral", "smile")
"""The two expressions compared: the switching matrix's source and target."""
COLOURS = {"neutral": "tab:red", "smile": "tab:blue"}
"""As in the thesis' figures: red neutral, blue smile."""
SCATTERED = 4
"""Visemes whose frames are scattered (Fig. 3.4, 3.6): those with the most frames of both expressions."""
HEIGHT_BINS = 8
"""Outer-height bins (quantiles of both expressions' frames) the widths are compared in."""
MIN_IN_BIN = 3
"""Frames of each expression a height bin needs to be compared."""


@dataclass(frozen=True, eq=False)
class ExpressionReport:
    """The valid frames' ``viseme``, ``expression``, ``width``, ``height`` (outer) and ``pca``
    coefficients; the ``switching`` matrix the ``switchable`` flags (per direction ``"neutral_to_smile"``,
    ``"smile_to_neutral"``: per frame of the source expression, to an image of any viseme) and
    ``switchable_same`` (to an image of the frame's own viseme) were computed with; ``threshold_given``:
    the threshold was asked for, not the stored one."""

    viseme: np.ndarray
    expression: np.ndarray
    width: np.ndarray
    height: np.ndarray
    pca: np.ndarray
    switching: SwitchingMatrix
    switchable: dict[str, np.ndarray]
    switchable_same: dict[str, np.ndarray]
    threshold_given: bool

    def of(self, expression: str) -> np.ndarray:
        return self.expression == expression

    def per_viseme(self, values: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per viseme 1–22 the count, mean and (population) standard deviation of ``values[mask]``;
        NaN where a viseme has no frame."""
        v = self.viseme[mask] - 1
        x = np.asarray(values, np.float64)[mask]
        n = np.bincount(v, minlength=N_VISEMES)
        s = np.bincount(v, weights=x, minlength=N_VISEMES)
        s2 = np.bincount(v, weights=x * x, minlength=N_VISEMES)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = s / n
            std = np.sqrt(np.maximum(s2 / n - mean * mean, 0.0))
        return n, mean, std

    @property
    def scattered(self) -> list[int]:
        """The :data:`SCATTERED` visemes with the most frames among those with frames of both expressions."""
        n = {e: np.bincount(self.viseme[self.of(e)] - 1, minlength=N_VISEMES) for e in EXPRESSIONS}
        both = [v for v in range(N_VISEMES) if n["neutral"][v] and n["smile"][v]]
        ranked = sorted(both, key=lambda v: -(n["neutral"][v] + n["smile"][v]))[:SCATTERED]
        return [v + 1 for v in sorted(ranked)]

    def width_at_equal_height(self) -> dict:
        """Mean width per expression in outer-height bins (quantiles of all frames), and the
        difference smile − neutral averaged over the bins with :data:`MIN_IN_BIN` frames of each,
        weighted by their frames."""
        edges = np.unique(np.quantile(self.height, np.linspace(0, 1, HEIGHT_BINS + 1)))
        which = np.clip(np.searchsorted(edges, self.height, side="right") - 1, 0, len(edges) - 2)
        bins, diffs, weights = [], [], []
        for b in range(len(edges) - 1):
            row: dict = {
                "height_low": round(float(edges[b]), 3),
                "height_high": round(float(edges[b + 1]), 3),
            }
            for e in EXPRESSIONS:
                m = (which == b) & self.of(e)
                row[e] = int(m.sum())
                row[f"{e}_width"] = round(float(self.width[m].mean()), 3) if m.any() else None
            if row["neutral"] >= MIN_IN_BIN and row["smile"] >= MIN_IN_BIN:
                diffs.append(row["smile_width"] - row["neutral_width"])
                weights.append(row["neutral"] + row["smile"])
            bins.append(row)
        mean = float(np.average(diffs, weights=weights)) if diffs else None
        return {"bins": bins, "smile_minus_neutral": None if mean is None else round(mean, 3),
                "bins_compared": len(diffs), "wider_smiling_bins": int(sum(d > 0 for d in diffs))}  # fmt: skip


def expression_report(
    frames: Frames, stored: SwitchingMatrix | None, threshold: float | None = None
) -> ExpressionReport:
    """The :class:`ExpressionReport` of a database's ``frames``; its ``stored`` switching matrix is used
    unless ``threshold`` is given or none is stored (then it is computed, with the stored matrix's
    threshold or, without one, :func:`~talkinghead.models.switching.natural_step`'s). A database
    without valid frames of both expressions is an :class:`InputError` naming the missing one."""
    keep = np.asarray(frames.valid, bool)
    expr = np.asarray(frames.expression).astype(str)
    counts = {e: int((keep & (expr == e)).sum()) for e in EXPRESSIONS}
    missing = [e for e in EXPRESSIONS if counts[e] == 0]
    if missing:
        held = sorted(set(expr[keep].tolist()))
        raise InputError(f"the database has no valid {' or '.join(missing)} frames (it holds "
                         f"{', '.join(held) or 'no valid frames'}); the expression report compares neutral "
                         "with smiling mouths: build it from recordings with smiling takes (NAME_smile)")  # fmt: skip
    if threshold is not None and not (np.isfinite(threshold) and threshold > 0):
        raise InputError(f"switching threshold {threshold}: give a positive number")
    sw = stored
    if sw is None or threshold is not None or (sw.source, sw.target) != EXPRESSIONS:
        n_pca = sw.n_pca if sw is not None else None
        sw = switching_matrix(frames.pca, frames.viseme, expr, source="neutral", target="smile",
                              threshold=threshold if threshold is not None else (sw.threshold if sw else None),
                              utterances=frames.utterance, frames=frames.frame, valid=keep,
                              **({"n_pca": n_pca} if n_pca else {}))  # fmt: skip
    vis = np.asarray(frames.viseme, np.int64)[keep]
    pca = np.asarray(frames.pca, np.float64)[keep]
    ex = expr[keep]
    any_viseme, same = _switchable(pca[:, : sw.n_pca], vis, ex, sw.threshold)
    return ExpressionReport(vis, ex, np.asarray(frames.mouth_width, np.float64)[keep],
                            np.asarray(frames.outer_height, np.float64)[keep], pca, sw, any_viseme, same,
                            threshold is not None)  # fmt: skip


DIRECTIONS = {"neutral_to_smile": ("neutral", "smile"), "smile_to_neutral": ("smile", "neutral")}


def _switchable(c: np.ndarray, vis: np.ndarray, expr: np.ndarray, threshold: float) -> tuple[dict, dict]:
    """Per direction and source frame: an image of the target expression closer than ``threshold``
    (of any viseme; of the frame's own viseme), as Eq. 3.1 counts ``m_ij``."""
    # heavy: SciPy loads only where this is computed, as in models.switching
    from scipy.spatial import cKDTree

    bound = np.nextafter(threshold, np.inf)
    anyv, same = {}, {}
    for name, (a, b) in DIRECTIONS.items():
        src, tgt = expr == a, expr == b
        d, _ = cKDTree(c[tgt]).query(c[src], k=1, distance_upper_bound=bound)
        anyv[name] = d < threshold
        own = np.zeros(int(src.sum()), bool)
        for v in np.unique(vis[src]):
            cand = tgt & (vis == v)
            if cand.any():
                rows = vis[src] == v
                d, _ = cKDTree(c[cand]).query(c[src][rows], k=1, distance_upper_bound=bound)
                own[rows] = d < threshold
        same[name] = own
    return anyv, same


def _r(values: np.ndarray, digits: int = 3) -> list:
    a = np.asarray(values, np.float64)
    if a.ndim > 1:
        return [_r(row, digits) for row in a]
    return [None if not np.isfinite(x) else round(float(x), digits) for x in a]


def _mean_std(x: np.ndarray) -> dict:
    if len(x) == 0:
        return {"frames": 0, "mean": None, "std": None}
    return {"frames": len(x), "mean": round(float(x.mean()), 3), "std": round(float(x.std()), 3)}


def _direction_json(rep: ExpressionReport, name: str) -> dict:
    source = DIRECTIONS[name][0]
    src = rep.of(source)
    ok, own = rep.switchable[name], rep.switchable_same[name]
    w, h = rep.width[src], rep.height[src]
    sub = np.zeros(len(rep.viseme), bool)
    sub[np.flatnonzero(src)[ok]] = True
    n, _, _ = rep.per_viseme(rep.width, src)
    k, wm, ws = rep.per_viseme(rep.width, sub)
    _, hm, hs = rep.per_viseme(rep.height, sub)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = k / n
    return {
        "images": int(src.sum()), "switchable": int(ok.sum()), "share": round(float(ok.mean()), 4),
        "share_same_viseme": round(float(own.mean()), 4),
        "switchable_width": _mean_std(w[ok]), "non_switchable_width": _mean_std(w[~ok]),
        "switchable_height": _mean_std(h[ok]), "non_switchable_height": _mean_std(h[~ok]),
        "per_viseme": {"share": _r(share, 4), "width_mean": _r(wm), "width_std": _r(ws), "height_mean": _r(hm),
                       "height_std": _r(hs)},
    }  # fmt: skip


def report_json(rep: ExpressionReport) -> dict:
    """The plotted numbers: per viseme (index ``v − 1`` of every list) and expression the frames, mean
    and standard deviation of width and outer height; widths at equal heights; the switching
    matrices (rows: source viseme, columns: target viseme) and their threshold; per direction the
    switchable images."""
    sw = rep.switching
    geometry, overall = {}, {}
    for e in EXPRESSIONS:
        m = rep.of(e)
        n, wm, ws = rep.per_viseme(rep.width, m)
        _, hm, hs = rep.per_viseme(rep.height, m)
        geometry[e] = {"frames": n.tolist(), "width_mean": _r(wm), "width_std": _r(ws), "height_mean": _r(hm),
                       "height_std": _r(hs)}  # fmt: skip
        overall[e] = {
            "frames": int(m.sum()),
            "width": _mean_std(rep.width[m]),
            "height": _mean_std(rep.height[m]),
        }
    return {
        "units": "pixels of the normalized mouth image; height: outer lip height",
        "frames": "valid frames of the database (speech and conversation)",
        "visemes": list(range(1, N_VISEMES + 1)),
        "threshold": sw.threshold,
        "threshold_source": "given (--threshold)" if rep.threshold_given else "the database's switching matrix",
        "n_pca": sw.n_pca,
        "geometry": geometry,
        "overall": overall,
        "width_at_equal_height": rep.width_at_equal_height(),
        "pca_scatter_visemes": rep.scattered,
        "switching": {"neutral_to_smile": _r(sw.forward, 4), "smile_to_neutral": _r(sw.backward, 4),
                      "neutral_counts": sw.source_counts.tolist(), "smile_counts": sw.target_counts.tolist()},
        "switchable": {name: _direction_json(rep, name) for name in DIRECTIONS},
    }  # fmt: skip


def plot_geometry(path: str | os.PathLike, rep: ExpressionReport, dpi: int = 110) -> Path:
    """Fig. 3.5: per viseme the mean (bars) and standard deviation (error bars) of (a) the mouth
    width and (b) the outer height, neutral and smile side by side."""
    fig = Figure(figsize=(11.0, 6.4), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 1, sharex=True)
    x = np.arange(1, N_VISEMES + 1)
    for ax, (values, label) in zip(axes, ((rep.width, "(a) mouth width [px]"), (rep.height, "(b) outer height [px]")),
                                   strict=True):  # fmt: skip
        for k, e in enumerate(EXPRESSIONS):
            n, mean, std = rep.per_viseme(values, rep.of(e))
            ax.bar(x + (k - 0.5) * 0.4, np.nan_to_num(mean), 0.4, yerr=np.nan_to_num(std), color=COLOURS[e],
                   alpha=0.75, capsize=2, error_kw={"linewidth": 0.7}, label=f"{e} ({int(n.sum())} frames)")  # fmt: skip
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(axis="y", alpha=0.25)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xticks(x)
    axes[-1].set_xlabel("viseme (mean ± standard deviation of its valid frames)", fontsize=8)
    fig.suptitle("mouth geometry of neutral and smiling visemes (Fig. 3.5)", fontsize=9)
    return save_png(fig, path, dpi)


def plot_scatter(path: str | os.PathLike, rep: ExpressionReport, dpi: int = 110) -> Path:
    """Fig. 3.4 (top row, width against outer height) and Fig. 3.6 (bottom row, the first two PCA
    coefficients) of the visemes with the most frames, neutral red, smile blue."""
    visemes = rep.scattered
    fig = Figure(figsize=(3.0 * max(1, len(visemes)), 6.2), dpi=dpi)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, max(1, len(visemes)), squeeze=False)
    for c, v in enumerate(visemes):
        for e in EXPRESSIONS:
            m = rep.of(e) & (rep.viseme == v)
            style = {
                "s": 7,
                "alpha": 0.6,
                "color": COLOURS[e],
                "linewidths": 0,
                "label": f"{e} ({int(m.sum())})",
            }
            axes[0, c].scatter(rep.width[m], rep.height[m], **style)
            axes[1, c].scatter(rep.pca[m, 0], rep.pca[m, 1], **style)
        axes[0, c].set_title(f"viseme {v}", fontsize=8)
        axes[0, c].set_xlabel("mouth width [px]", fontsize=7)
        axes[0, c].set_ylabel("outer height [px]", fontsize=7)
        axes[1, c].set_xlabel("PCA coefficient 1", fontsize=7)
        axes[1, c].set_ylabel("PCA coefficient 2", fontsize=7)
        for ax in axes[:, c]:
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.25)
            ax.legend(fontsize=6, markerscale=2)
    fig.suptitle("neutral and smiling mouths of the visemes with the most frames: geometry (Fig. 3.4), "
                 "PCA space (Fig. 3.6)", fontsize=9)  # fmt: skip
    return save_png(fig, path, dpi)


def plot_switching(path: str | os.PathLike, rep: ExpressionReport, dpi: int = 110) -> Path:
    """Fig. 3.7: ``p_{v_i,v_j}`` neutral → smile and smile → neutral as heatmaps; Fig. 3.8: per viseme
    the mean width and outer height of the switchable images each way, all images' grey."""
    sw = rep.switching
    fig = Figure(figsize=(11.0, 9.6), dpi=dpi)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, height_ratios=(1.15, 1.0))
    ticks = np.arange(0, N_VISEMES, 3)
    for c, (name, p) in enumerate((("neutral_to_smile", sw.forward), ("smile_to_neutral", sw.backward))):
        a, b = DIRECTIONS[name]
        ax = fig.add_subplot(grid[0, c])
        im = ax.imshow(p, vmin=0, vmax=1, cmap="viridis", origin="upper")
        ax.set_xticks(ticks, [str(t + 1) for t in ticks], fontsize=6)
        ax.set_yticks(ticks, [str(t + 1) for t in ticks], fontsize=6)
        ax.set_xlabel(f"{b} viseme j", fontsize=7)
        ax.set_ylabel(f"{a} viseme i", fontsize=7)
        share = float(rep.switchable[name].mean())
        ax.set_title(f"({'ab'[c]}) {a} → {b}: p_(vi,vj); {share:.0%} of {a} images switchable", fontsize=8)
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.03).ax.tick_params(labelsize=6)
    x = np.arange(1, N_VISEMES + 1)
    for c, (values, label) in enumerate(((rep.width, "mouth width [px]"), (rep.height, "outer height [px]"))):
        ax = fig.add_subplot(grid[1, c])
        for name, style in (("neutral_to_smile", "-"), ("smile_to_neutral", "--")):
            source = DIRECTIONS[name][0]
            src = rep.of(source)
            _, all_mean, _ = rep.per_viseme(values, src)
            ax.plot(x, all_mean, color="0.6", linestyle=style, linewidth=1.0, label=f"all {source}")
            sub = np.zeros(len(rep.viseme), bool)
            sub[np.flatnonzero(src)[rep.switchable[name]]] = True
            _, mean, std = rep.per_viseme(values, sub)
            ax.errorbar(x, mean, yerr=std, color=COLOURS[source], linestyle=style, marker=".", markersize=4,
                        linewidth=1.0, elinewidth=0.6, capsize=2, label=f"switchable {source}")  # fmt: skip
        ax.set_xticks(x[::2])
        ax.tick_params(labelsize=6)
        ax.set_xlabel("viseme", fontsize=7)
        ax.set_ylabel(label, fontsize=7)
        ax.set_title(f"({'cd'[c]}) {label.split(' [')[0]} of the switchable images (mean ± sd)", fontsize=8)
        ax.grid(alpha=0.25)
        ax.legend(fontsize=6)
    fig.suptitle(f"switching ability between neutral and smiling visemes (Eq. 3.1–3.2, Fig. 3.7–3.8): "
                 f"threshold {sw.threshold:.4g} in the first {sw.n_pca} PCA coefficients", fontsize=9)  # fmt: skip
    return save_png(fig, path, dpi)
