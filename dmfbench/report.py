"""The report: Table I regenerated beside the paper's, curves like Figs. 5-6, aggregate IQM, and a
verdict on each of the paper's claims. Reads results only; the same results give the same report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .methods import TABLE_METHODS
from .results import ResultsError, load_results, select
from .stats import mean_ci, probability_of_improvement, stratified_iqm_ci

TASK_TITLES = {"push": "Push", "slide": "Sliding"}
TARGET_ENVS = ("env-1", "env-2", "env-3")
METHOD_TITLES = {"ddpg-her": "DDPG-HER", "ddpg-her-mgr": "DDPG-HER + MGR",
                 "dmf2-mgr": "DMF-2 + MGR", "dmf3-mgr": "DMF-3 + MGR", "tl": "T.L",
                 "tl-mgr": "T.L + MGR", "dmf2": "DMF-2", "dmf3": "DMF-3"}
MIN_SEEDS = 3
SUPPORTED, NOT_SUPPORTED, NO_DATA = "supported", "not supported", "not enough data"


@dataclass
class Verdict:
    """One of the paper's claims, judged from the measured results."""

    claim: str
    status: str
    evidence: str


def paper_table() -> pd.DataFrame:
    """The project's copy of the paper's Table I (task, env, method, checkpoint, success_rate)."""
    with resources.files("dmfbench.data").joinpath("paper_table1.csv").open() as handle:
        return pd.read_csv(handle)


def _method_order(methods: list[str]) -> list[str]:
    known = [m for m in (*TABLE_METHODS, "tl", "tl-mgr", "dmf2", "dmf3") if m in methods]
    return known + sorted(m for m in methods if m not in known)


def cell_statistics(frame: pd.DataFrame, value: str = "success_rate") -> pd.DataFrame:
    """Per task, env, method and checkpoint: seeds, mean, 95% bootstrap CI, env steps."""
    rows = []
    for (task, env, method, label), group in frame.groupby(["task", "env", "method", "label"]):
        mean, low, high = mean_ci(group[value].to_numpy())
        rows.append({"task": task, "env": env, "method": method, "checkpoint": int(label),
                     "seeds": int(group["seed"].nunique()), "mean": mean, "ci_low": low,
                     "ci_high": high, "env_steps": int(group["env_steps"].median())})
    return pd.DataFrame(rows).sort_values(["task", "env", "method", "checkpoint"],
                                          ignore_index=True)


def compare_with_paper(cells: pd.DataFrame) -> pd.DataFrame:
    """Every cell of the paper's Table I beside the measured mean, CI, seeds and difference."""
    paper = paper_table().rename(columns={"success_rate": "paper"})
    merged = paper.merge(cells, how="left", on=["task", "env", "method", "checkpoint"])
    merged["difference"] = merged["mean"] - merged["paper"]
    merged["paper_in_ci"] = [
        bool(lo <= p <= hi) if np.isfinite(lo) and np.isfinite(hi) else None
        for p, lo, hi in zip(merged["paper"], merged["ci_low"], merged["ci_high"])]
    merged["seeds"] = merged["seeds"].fillna(0).astype(int)
    return merged[["task", "env", "method", "checkpoint", "paper", "mean", "ci_low", "ci_high",
                   "seeds", "difference", "paper_in_ci", "env_steps"]]


def _fmt(value: float, digits: int = 3) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _cell_text(cells: pd.DataFrame, task: str, env: str, method: str, label: int) -> str:
    row = cells[(cells.task == task) & (cells.env == env) & (cells.method == method)
                & (cells.checkpoint == label)]
    return _fmt(float(row["mean"].iloc[0])) if len(row) else "–"


def table_markdown(cells: pd.DataFrame, methods: list[str], labels: list[int]) -> str:
    """Table I's layout in Markdown: rows task x env, columns method x checkpoint."""
    header = "| task | env | " + " | ".join(
        f"{METHOD_TITLES.get(m, m)} {label}" for m in methods for label in labels) + " |"
    lines = [header, "|" + "---|" * (2 + len(methods) * len(labels))]
    for task in TASK_TITLES:
        for env in TARGET_ENVS:
            values = [_cell_text(cells, task, env, m, label) for m in methods for label in labels]
            lines.append(f"| {TASK_TITLES[task]} | {env} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def table_latex(cells: pd.DataFrame, methods: list[str], labels: list[int]) -> str:
    """Table I's layout in LaTeX (booktabs), as in the paper."""
    ncols = len(methods) * len(labels)
    spec = "c c " + " ".join("c" for _ in range(ncols))
    heads = " & ".join(rf"\multicolumn{{{len(labels)}}}{{c}}{{ \textbf{{{METHOD_TITLES.get(m, m)}}} }}"
                       for m in methods)
    subheads = " & ".join(str(label) for _ in methods for label in labels)
    lines = [r"\begin{tabular}{" + spec + "}", r"\toprule", f"& & {heads} \\\\ \\midrule",
             f"& & {subheads} \\\\ \\midrule"]
    for t_index, task in enumerate(TASK_TITLES):
        for e_index, env in enumerate(TARGET_ENVS):
            first = (rf"\multirow{{3}}{{*}}{{ \textbf{{{TASK_TITLES[task]}}} }}"
                     if e_index == 0 else "")
            values = " & ".join(_cell_text(cells, task, env, m, label).replace("–", "--")
                                for m in methods for label in labels)
            end = r" \\ \midrule" if e_index == 2 and t_index == 0 else r" \\"
            lines.append(f"{first} & {env} & {values}{end}")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


def _seed_scores(frame: pd.DataFrame, method: str, label: int | None = None,
                 value: str = "success_rate") -> dict[tuple[str, str], np.ndarray]:
    """Per cell, one score per seed: at checkpoint ``label``, or the mean over checkpoints."""
    rows = frame[frame.method == method]
    if label is not None:
        rows = rows[rows.label == label]
    scores = rows.groupby(["task", "env", "seed"])[value].mean().reset_index()
    return {(t, e): g[value].to_numpy() for (t, e), g in scores.groupby(["task", "env"])}


def aggregate(frame: pd.DataFrame, label: int) -> pd.DataFrame:
    """Per method: IQM of success over cells and seeds at ``label``, stratified bootstrap CI."""
    rows = []
    for method in _method_order(sorted(frame.method.unique())):
        cells = _seed_scores(frame, method, label)
        point, low, high = stratified_iqm_ci(list(cells.values()))
        rows.append({"method": method, "cells": len(cells),
                     "seeds": int(min((len(v) for v in cells.values()), default=0)),
                     "iqm": point, "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows)


def improvement_probabilities(frame: pd.DataFrame, label: int,
                              reference: str = "dmf3-mgr") -> pd.DataFrame:
    """P(``reference`` > other) at ``label``, averaged over the cells both have."""
    ref = _seed_scores(frame, reference, label)
    rows = []
    for method in _method_order(sorted(frame.method.unique())):
        if method == reference or not ref:
            continue
        other = _seed_scores(frame, method, label)
        common = sorted(set(ref) & set(other))
        rows.append({"reference": reference, "method": method, "cells": len(common),
                     "probability": probability_of_improvement([ref[c] for c in common],
                                                               [other[c] for c in common])})
    return pd.DataFrame(rows)


def _coverage(cells: pd.DataFrame, methods: list[str], labels: list[int],
              all_cells: bool = True) -> str | None:
    """Why there is not enough data for a claim, or None when there is."""
    needed = [(t, e) for t in TASK_TITLES for e in TARGET_ENVS] if all_cells else None
    problems = []
    for method in methods:
        have = cells[cells.method == method]
        if have.empty:
            problems.append(f"no {method} runs")
            continue
        if needed is not None:
            missing = [f"{t}/{e}" for t, e in needed
                       if have[(have.task == t) & (have.env == e)].empty]
            if missing:
                problems.append(f"{method} lacks {len(missing)} cells ({', '.join(missing[:3])}"
                                f"{'...' if len(missing) > 3 else ''})")
        few = have[have.seeds < MIN_SEEDS]
        if not few.empty:
            problems.append(f"{method} has {int(few.seeds.min())} seed(s) in some cells "
                            f"(need {MIN_SEEDS})")
    missing_labels = set(labels) - set(cells.checkpoint.unique())
    if missing_labels:
        problems.append(f"checkpoints {sorted(missing_labels)} missing")
    return "; ".join(problems) if problems else None


def _means(cells: pd.DataFrame, method: str) -> pd.Series:
    rows = cells[cells.method == method]
    return rows.set_index(["task", "env", "checkpoint"])["mean"]


def verdicts(frame: pd.DataFrame, cells: pd.DataFrame) -> list[Verdict]:
    """Claims (1)-(4) of the paper, each supported / not supported / not enough data."""
    labels = sorted(int(c) for c in cells.checkpoint.unique()) if len(cells) else []
    out = []

    claim = ("(1) DMF+MGR (DMF-2 and DMF-3) is above DDPG-HER and DDPG-HER+MGR at every "
             "checkpoint in every cell")
    missing = _coverage(cells, ["ddpg-her", "ddpg-her-mgr", "dmf2-mgr", "dmf3-mgr"], labels)
    if missing:
        out.append(Verdict(claim, NO_DATA, missing))
    else:
        wins, total, margins = 0, 0, []
        for dmf in ("dmf2-mgr", "dmf3-mgr"):
            for base in ("ddpg-her", "ddpg-her-mgr"):
                diff = (_means(cells, dmf) - _means(cells, base)).dropna()
                wins += int((diff > 0).sum())
                total += len(diff)
                margins.append(float(diff.min()))
        status = SUPPORTED if wins == total else NOT_SUPPORTED
        out.append(Verdict(claim, status, f"higher in {wins} of {total} comparisons; smallest "
                                          f"margin {min(margins):+.3f}"))

    claim = "(2) MGR improves DDPG-HER"
    missing = _coverage(cells, ["ddpg-her", "ddpg-her-mgr"], labels, all_cells=False)
    if missing:
        out.append(Verdict(claim, NO_DATA, missing))
    else:
        diff = (_means(cells, "ddpg-her-mgr") - _means(cells, "ddpg-her")).dropna()
        mean, low, high = mean_ci(diff.to_numpy())
        status = SUPPORTED if np.isfinite(low) and low > 0 else NOT_SUPPORTED
        out.append(Verdict(claim, status, f"mean success difference {mean:+.3f} over {len(diff)} "
                                          f"cell-checkpoints, 95% CI [{_fmt(low)}, {_fmt(high)}]"))

    claim = "(3) DMF-3 is at least as good as DMF-2, and converges faster"
    missing = _coverage(cells, ["dmf2-mgr", "dmf3-mgr"], labels, all_cells=False)
    if missing:
        out.append(Verdict(claim, NO_DATA, missing))
    else:
        diff = (_means(cells, "dmf3-mgr") - _means(cells, "dmf2-mgr")).dropna()
        final = diff.xs(labels[-1], level="checkpoint").mean()
        early = diff.xs(labels[0], level="checkpoint").mean()
        status = SUPPORTED if final >= 0 and early > 0 else NOT_SUPPORTED
        out.append(Verdict(claim, status, f"DMF-3 - DMF-2: {final:+.3f} at checkpoint "
                                          f"{labels[-1]}, {early:+.3f} at checkpoint {labels[0]}"))

    claim = "(4) DMF learns faster than transfer learning and training from scratch (Fig. 5)"
    present = [m for m in ("dmf2", "dmf3") if m in set(cells.method)]
    missing = _coverage(cells, [*(present or ["dmf3"]), "tl", "ddpg-her"], labels,
                        all_cells=False)
    if missing:
        out.append(Verdict(claim, NO_DATA, missing))
    else:
        # Learning speed = the area under the success curve (mean over checkpoints), per cell.
        parts, wins, total = [], 0, 0
        for dmf in present:
            auc = _seed_scores(frame, dmf)
            for base in ("tl", "ddpg-her"):
                other = _seed_scores(frame, base)
                common = sorted(set(auc) & set(other))
                total += len(common)
                wins += sum(int(auc[c].mean() > other[c].mean()) for c in common)
                chance = probability_of_improvement([auc[c] for c in common],
                                                    [other[c] for c in common])
                parts.append(f"{dmf} vs {base}: P(improvement) {chance:.2f}")
        status = SUPPORTED if total and wins == total else NOT_SUPPORTED
        out.append(Verdict(claim, status, f"higher area under the success curve in {wins} of "
                                          f"{total} cells; " + "; ".join(parts)))
    return out


def _save_figure(fig: Any, out: Path, stem: str) -> list[Path]:
    """PNG and SVG of a figure; SVG without a date, so the same results give the same files."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    paths = []
    for suffix in ("png", "svg"):
        path = out / f"{stem}.{suffix}"
        fig.savefig(path, dpi=110, metadata={"Date": None} if suffix == "svg" else None)
        paths.append(path)
    plt.close(fig)
    return paths


def _plot_curves(frame: pd.DataFrame, out: Path, value: str, ylabel: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(t, e) for t, e in zip(frame.task, frame.env)},
                    key=lambda p: (list(TASK_TITLES).index(p[0]) if p[0] in TASK_TITLES else 9,
                                   p[1]))
    ncols = min(3, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.2 * ncols, 3.2 * nrows), squeeze=False)
    methods = _method_order(sorted(frame.method.unique()))
    for ax, (task, env) in zip(axes.ravel(), panels):
        for method in methods:
            rows = frame[(frame.task == task) & (frame.env == env) & (frame.method == method)]
            if rows.empty:
                continue
            stats_rows = [(int(g.env_steps.median()), *mean_ci(g[value].to_numpy()))
                          for _, g in rows.groupby("label")]
            steps, means, lows, highs = map(np.asarray, zip(*stats_rows))
            ax.plot(steps, means, marker="o", label=METHOD_TITLES.get(method, method))
            ok = np.isfinite(lows) & np.isfinite(highs)
            if ok.any():
                ax.fill_between(steps[ok], lows[ok], highs[ok], alpha=0.2)
        ax.set_title(f"{TASK_TITLES.get(task, task)} {env}")
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    axes.ravel()[0].legend(fontsize=7)
    return _save_figure(fig, out, f"curves_{value}")


def _plot_aggregate(table: pd.DataFrame, out: Path, label: int) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 0.5 + 0.45 * len(table)))
    y = np.arange(len(table))
    lows = np.nan_to_num(table.iqm - table.ci_low)
    highs = np.nan_to_num(table.ci_high - table.iqm)
    ax.barh(y, table.iqm, xerr=[lows, highs], color="tab:blue", alpha=0.7, capsize=3)
    ax.set_yticks(y, [METHOD_TITLES.get(m, m) for m in table.method])
    ax.set_xlabel(f"IQM success at checkpoint {label} (95% stratified bootstrap CI)")
    ax.set_xlim(0, 1)
    ax.invert_yaxis()
    return _save_figure(fig, out, "aggregate_iqm")


@dataclass
class Report:
    """What ``write_report`` produced."""

    profile: str
    table_markdown: str
    verdicts: list[Verdict]
    files: list[Path]
    skipped: list[tuple[str, str]]


def _markdown_frame(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(
            _fmt(v) if isinstance(v, float) else ("–" if v is None else str(v)) for v in row)
            + " |")
    return "\n".join(lines) + "\n"


def write_report(results_dir: Path, out_dir: Path | None = None,
                 profile: str | None = None) -> Report:
    """Write the report files for the runs under ``results_dir`` into ``out_dir``."""
    results = load_results(results_dir)
    frame, profile = select(results, profile)
    out = out_dir or results_dir / "report" / profile
    out.mkdir(parents=True, exist_ok=True)
    cells = cell_statistics(frame)
    labels = sorted(int(c) for c in cells.checkpoint.unique())
    methods = [m for m in _method_order(sorted(frame.method.unique()))]
    table_methods = [m for m in TABLE_METHODS if m in methods] or methods
    files: list[Path] = []

    def write(name: str, text: str) -> None:
        path = out / name
        path.write_text(text)
        files.append(path)

    md_table = table_markdown(cells, table_methods, labels)
    write("table.md", md_table)
    write("table.tex", table_latex(cells, table_methods, labels))
    write("table.csv", cells.to_csv(index=False, float_format="%.6g"))
    comparison = compare_with_paper(cells)
    write("paper_vs_measured.csv", comparison.to_csv(index=False, float_format="%.6g"))
    write("paper_vs_measured.md", _markdown_frame(comparison))
    files += _plot_curves(frame, out, "success_rate", "success rate")
    files += _plot_curves(frame, out, "sparse_return", "return (sparse)")
    agg = aggregate(frame, labels[-1])
    files += _plot_aggregate(agg, out, labels[-1])
    poi = improvement_probabilities(frame, labels[-1])
    judged = verdicts(frame, cells)
    write("verdicts.json", json.dumps([v.__dict__ for v in judged], indent=2))

    records = [r for r in results.records.values() if r.get("profile") == profile]
    steps = cells.groupby("checkpoint")["env_steps"].median().astype(int)
    seeds = sorted({int(s) for s in frame.seed.unique()})
    versions = sorted({str(r.get("code_version")) for r in records})
    dated = max((str(r.get("updated_at", "")) for r in records), default="")
    header = [
        f"# dmfbench report: profile `{profile}`", "",
        f"- runs: {frame.run_id.nunique()} ({len(methods)} methods); seeds: {seeds}",
        "- env steps per checkpoint: " + ", ".join(f"{k} → {v}" for k, v in steps.items()),
        f"- code version: {', '.join(versions)}; latest result: {dated}",
    ]
    if profile != "paper":
        header.append(f"- **These numbers come from the `{profile}` profile, a far smaller budget "
                      "than the paper's: they are not comparable with the paper's values.** "
                      "Run `dmfbench reproduce --profile paper --seeds 3` for the paper's budget.")
    if results.skipped:
        header.append(f"- skipped {len(results.skipped)} incomplete or corrupted runs: "
                      + "; ".join(f"{n} ({why})" for n, why in results.skipped))
    body = [
        "", "## Table I (measured success rate, mean over seeds)", "", md_table,
        "95% bootstrap CIs and seeds per cell: `table.csv`; beside the paper's values: "
        "[paper_vs_measured.md](paper_vs_measured.md).", "",
        "## Verdicts on the paper's claims", "",
        *[f"- **{v.status}** — {v.claim}: {v.evidence}" for v in judged], "",
        f"## Aggregate (checkpoint {labels[-1]})", "", _markdown_frame(agg),
        "![aggregate](aggregate_iqm.png)", "",
        "Probability that DMF-3 + MGR improves on each method:", "",
        _markdown_frame(poi) if len(poi) else "(no dmf3-mgr runs)\n", "",
        "## Curves", "", "![success](curves_success_rate.png)", "",
        "![return](curves_sparse_return.png)", "",
    ]
    write("report.md", "\n".join(header + body))
    return Report(profile, md_table, judged, files, results.skipped)


__all__ = ["Report", "ResultsError", "Verdict", "verdicts", "write_report"]
