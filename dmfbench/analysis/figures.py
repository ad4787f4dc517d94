"""The report's figures: success and return curves like the paper's Figs. 5-6 (one panel per
cell, a line per arm with a 95% band) and the aggregate IQM; PNG and SVG, byte-stable for the
same results.

:data:`FIGURES` is the list ``write_report`` walks: a new figure is one :class:`Figure` (a
function from :class:`FigureData` to the files it wrote) appended there, plus its test.
"""

from __future__ import annotations

import os
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

from dmfbench.analysis.display import arm_title, method_order, seeds_text, steps_text
from dmfbench.analysis.stats import CONFIDENCE, mean_ci, t_multiplier
from dmfbench.envs import suite_order, task_title


def save_figure(fig: Any, out: Path, stem: str, layout: bool = True) -> list[Path]:
    """PNG and SVG of a figure; SVG without a date and with fixed element ids (matplotlib draws
    them at random otherwise), so the same results give the same files."""

    import matplotlib.pyplot as plt

    if layout:
        fig.tight_layout()
    paths = []
    for suffix in ("png", "svg"):
        path = out / f"{stem}.{suffix}"
        tmp = out / f".{stem}.{os.getpid()}.tmp.{suffix}"  # then renamed: never half a picture
        try:
            with matplotlib.rc_context({"svg.hashsalt": stem}):
                fig.savefig(tmp, dpi=110, metadata={"Date": None} if suffix == "svg" else None)
            os.replace(tmp, path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise OSError(exc.errno, f"cannot write {path}: {exc.strerror or exc}") from None
        paths.append(path)
    plt.close(fig)
    return paths


# Eleven markers against ten colours: a colour comes back with another marker (the 11th method
# is blue like the 1st, but hexagons), so no two of 110 methods look alike.
STYLE_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "h")
STYLE_LINES = ("-", "--", "-.", ":")


def _style(index: int) -> dict[str, Any]:
    """A colour, marker and line style per method, so overlapping lines stay visible."""
    return {"color": matplotlib.colormaps["tab10"](index % 10),
            "marker": STYLE_MARKERS[index % len(STYLE_MARKERS)],
            "linestyle": STYLE_LINES[index % len(STYLE_LINES)], "markersize": 5,
            "markerfacecolor": "none", "linewidth": 1.4}


def _panel_title(panel: pd.DataFrame, task: str, env: str) -> str:
    """A cell's name and the seeds behind it; where arms have different numbers of seeds (a
    table still being measured), the range too, so a one-seed curve is never read as three."""
    counts = panel.groupby("method")["seed"].nunique()
    title = f"{task_title(task)} {env}, {seeds_text([int(s) for s in panel.seed.unique()])}"
    low, high = int(counts.min()), int(counts.max())
    return title if low == high else f"{title} ({low}-{high} an arm)"


# The 95% bands are faint, so that where several overlap the curves still read apart.
BAND_ALPHA = 0.06
# A band needs this many seeds at a checkpoint: from 2 seeds the Student-t interval is the mean
# +- 12.7 standard errors, which fills a panel from 0 to 1 and hides every curve under it (a
# table still being measured has 2-seed arms for months); from 3 it is +- 4.3.
BAND_MIN_SEEDS = 3


def plot_curves(frame: pd.DataFrame, out: Path, value: str, ylabel: str,
                 caption: str, paper: pd.DataFrame | None = None) -> list[Path]:
    """A panel per cell, a curve per arm (mean over seeds, 95% band from
    :data:`BAND_MIN_SEEDS` seeds; the caption says where a 2-seed arm has none); with
    ``paper`` (Table I as data), the paper's values as hollow markers in the arm's colour at
    the same checkpoints."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(t, e) for t, e in zip(frame.task, frame.env)},
                    key=lambda p: suite_order(*p))
    ncols = min(3, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.3 * nrows + 0.9),
                             squeeze=False)
    methods = method_order(sorted(frame.method.unique()))
    handles: dict[str, Any] = {}
    unbanded = False  # whether some arm's 2 seeds at a checkpoint got no band
    for ax, (task, env) in zip(axes.ravel(), panels):
        for index, method in enumerate(methods):
            rows = frame[(frame.task == task) & (frame.env == env) & (frame.method == method)]
            if rows.empty:
                continue
            episodes = int(rows.eval_episodes.iloc[0]) if value == "success_rate" else None
            stats_rows = [(int(g.env_steps.iloc[0]), len(g), *mean_ci(g[value].to_numpy(),
                                                                      episodes=episodes))
                          for _, g in rows.groupby("label")]
            steps, seeds, means, lows, highs = map(np.asarray, zip(*stats_rows))
            unbanded |= bool((seeds == 2).any())
            lows = np.where(seeds >= BAND_MIN_SEEDS, lows, np.nan)
            style = _style(index)
            (line,) = ax.plot(steps, means, label=arm_title(method), **style)
            handles.setdefault(line.get_label(), line)
            ok = np.isfinite(lows) & np.isfinite(highs)
            if ok.any():
                ax.fill_between(steps[ok], lows[ok], highs[ok], alpha=BAND_ALPHA,
                                color=style["color"], linewidth=0)
            if paper is not None:
                at = dict(zip(rows.label.astype(int), rows.env_steps.astype(int)))
                theirs = paper[(paper.task == task) & (paper.env == env) &
                               (paper.method == method) & paper.checkpoint.isin(list(at))]
                if not theirs.empty:
                    ax.plot([at[int(c)] for c in theirs.checkpoint], theirs.success_rate,
                            linestyle="none", marker=style["marker"], markersize=7,
                            markerfacecolor="none", markeredgecolor=style["color"], alpha=0.8)
                    handles.setdefault("the paper's value (hollow)", Line2D(
                        [], [], linestyle="none", marker="o", markerfacecolor="none",
                        markeredgecolor="grey"))
        ax.set_title(_panel_title(frame[(frame.task == task) & (frame.env == env)], task, env),
                     fontsize=10)
        ax.set_xlabel("env steps")
        # 200k, 1M: a pilot's long axis keeps its ticks apart where 1,000,000 would not.
        ax.xaxis.set_major_formatter(FuncFormatter(
            lambda x, _: steps_text(round(x)) if x >= 0 else f"{x:,.0f}"))
        ax.set_ylabel(ylabel)
        if value == "success_rate":
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    if unbanded:
        caption += (f"\nbands: {CONFIDENCE:.0%} Student-t intervals, drawn from {BAND_MIN_SEEDS} "
                    f"seeds (from 2 they span the mean \u00b1 {t_multiplier(2):.1f} standard "
                    "errors)")
    fig.suptitle("\n".join(textwrap.fill(line, max(40 * ncols, 70)) for line in caption.splitlines()),
                 fontsize=9)
    # As many legend columns as the figure's width holds at the longest label (ablation labels
    # are long), and room below the panels for every row of them.
    width, height = fig.get_size_inches()
    width = max(width, 6.5)
    longest = max((len(label) for label in handles), default=1)
    columns = max(1, min(len(handles), int(width // (0.062 * longest + 0.55))))
    rows = -(-len(handles) // columns)
    height += 0.16 * rows  # a row of 8-point legend text
    fig.set_size_inches(width, height)
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=columns,
               fontsize=8, frameon=False)
    # The top edge is the figure's: tight_layout leaves room for the suptitle itself.
    fig.tight_layout(rect=(0, min(0.6, (0.15 + 0.16 * rows) / height), 1, 1))
    return save_figure(fig, out, f"curves_{value}", layout=False)


def plot_aggregate(tables: dict[int, pd.DataFrame], out: Path, caption: str) -> list[Path]:
    """One panel per checkpoint (the first, where a transfer shows, and the last), methods on a
    shared y axis."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(next(iter(tables.values())).method)
    # Wide enough for the longest method label on the y axis (ablation labels are long).
    longest = max((len(arm_title(m)) for m in methods), default=10)
    fig, axes = plt.subplots(1, len(tables), sharey=True, squeeze=False, figsize=(
        max(6.5, 1.5 + 0.075 * longest + 2.6 * len(tables)), max(2.6, 1.0 + 0.45 * len(methods))))
    for ax, (label, table) in zip(axes[0], tables.items()):
        for index, row in enumerate(table.itertuples()):
            style = _style(index)
            low = row.iqm - row.ci_low if np.isfinite(row.ci_low) else 0.0
            high = row.ci_high - row.iqm if np.isfinite(row.ci_high) else 0.0
            ax.errorbar([row.iqm], [index], xerr=[[low], [high]], fmt=style["marker"],
                        color=style["color"], capsize=4, markersize=7)
        ax.set_xlabel(f"IQM success at checkpoint {label}\n(95% stratified bootstrap CI)")
        ax.set_xlim(-0.02, 1.02)
        ax.grid(alpha=0.3, axis="x")
    axes[0][0].set_yticks(np.arange(len(methods)), [arm_title(m) for m in methods])
    axes[0][0].invert_yaxis()
    # Over the whole figure, not the axes: long labels push the axes to the right.
    fig.suptitle("\n".join(textwrap.fill(line, 90) for line in caption.splitlines()), fontsize=8)
    return save_figure(fig, out, "aggregate_iqm")


def plot_seeds(frame: pd.DataFrame, out: Path, caption: str) -> list[Path]:
    """Every seed's success at the last checkpoint, a panel per cell and a row per arm (the
    seed-by-seed table as a picture: a mean over three seeds can hide one seed at zero)."""
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(t, e) for t, e in zip(frame.task, frame.env)},
                    key=lambda p: suite_order(*p))
    methods = method_order(sorted(frame.method.unique()))
    ncols = min(3, len(panels))
    nrows = -(-len(panels) // ncols)
    longest = max((len(arm_title(m)) for m in methods), default=10)
    fig, axes = plt.subplots(nrows, ncols, sharey=True, squeeze=False, figsize=(
        1.5 + 0.075 * longest + 3.0 * ncols, (0.8 + 0.35 * len(methods)) * nrows + 0.9))
    for ax, (task, env) in zip(axes.ravel(), panels):
        cell = frame[(frame.task == task) & (frame.env == env)]
        last = cell[cell.label == cell.label.max()]
        for index, method in enumerate(methods):
            values = last[last.method == method].sort_values("seed").success_rate.to_numpy()
            if not len(values):
                continue
            style = _style(index)
            ax.plot(values, [index] * len(values), linestyle="none", marker=style["marker"],
                    color=style["color"], alpha=0.75, markersize=6)
            ax.plot([values.mean()] * 2, [index - 0.3, index + 0.3], color=style["color"])
        label = int(last.label.max()) if len(last) else 0
        ax.set_title(f"{_panel_title(cell, task, env)}\ncheckpoint {label}", fontsize=9)
        ax.set_xlim(-0.04, 1.04)
        ax.set_xlabel("success rate")
        ax.grid(alpha=0.3, axis="x")
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes[0][0].set_yticks(np.arange(len(methods)), [arm_title(m) for m in methods])
    axes[0][0].invert_yaxis()
    caption += "\na marker per seed, a bar at their mean"
    fig.suptitle("\n".join(textwrap.fill(line, 100) for line in caption.splitlines()), fontsize=8)
    return save_figure(fig, out, "seeds_last")


@dataclass(frozen=True)
class FigureData:
    """What a report's figures draw from: every run's rows, the caption naming the profile,
    seeds and budget, the paper's Table I, and the aggregate IQM tables by checkpoint with the
    cells they pool."""

    frame: pd.DataFrame
    caption: str
    paper: pd.DataFrame
    aggregates: dict[int, pd.DataFrame]
    pooled: str


@dataclass(frozen=True)
class Figure:
    """One figure of the report: its file stem, the ``report.md`` section it sits in
    (``aggregate`` or ``curves``), its alt text, and the function that draws it."""

    stem: str
    section: str
    alt: str
    draw: Callable[[FigureData, Path], list[Path]]


FIGURES: list[Figure] = [
    Figure("aggregate_iqm", "aggregate", "aggregate", lambda d, out: plot_aggregate(
        d.aggregates, out, f"{d.caption}\npooled over the cells {d.pooled}; an arm over the "
                           "cells that ran it")),
    Figure("curves_success_rate", "curves", "success", lambda d, out: plot_curves(
        d.frame, out, "success_rate", "success rate", d.caption, d.paper)),
    Figure("curves_sparse_return", "curves", "return", lambda d, out: plot_curves(
        d.frame, out, "sparse_return", "return (sparse reward)", d.caption)),
    Figure("curves_mgr_return", "curves", "MGR return", lambda d, out: plot_curves(
        d.frame, out, "mgr_return", "return (MGR, noise-free)", d.caption)),
    Figure("seeds_last", "curves", "every seed at the last checkpoint",
           lambda d, out: plot_seeds(d.frame, out, d.caption)),
]


def figure_links(section: str, drawn: bool = True) -> list[str]:
    """``report.md``'s image lines for the figures of ``section``; where they were not drawn,
    a line that says so."""
    if not drawn:
        return ["(figures not drawn: `report --no-figures`)", ""]
    return [line for f in FIGURES if f.section == section
            for line in (f"![{f.alt}]({f.stem}.png)", "")]


def remove_figures(out: Path) -> None:
    """Delete the report's own figure files in ``out`` (a report written without figures
    leaves none of an earlier report's beside its new tables); a link is removed, never what
    it points to."""
    for figure in FIGURES:
        for suffix in ("png", "svg"):
            path = out / f"{figure.stem}.{suffix}"
            try:
                path.unlink(missing_ok=True)
            except OSError as exc:  # a folder in its place, or no permission
                raise OSError(exc.errno, f"cannot remove the earlier report's figure {path}: "
                                         f"{exc.strerror or exc}") from None


__all__ = ["FIGURES", "Figure", "FigureData", "figure_links", "plot_aggregate", "plot_curves",
           "plot_seeds", "remove_figures", "save_figure"]
