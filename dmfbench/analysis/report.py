"""The report: Table I regenerated beside the paper's (in its layout, the long way and seed by
seed), the verdicts, the aggregate IQM, every arm against its references (``comparisons``), the
curves (``figures``) and the compute. Reads results only; the same results give the same report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.best_transfer import best_transfer_markdown, fusion_against_best_transfer
from dmfbench.analysis.comparisons import arm_comparisons, arms_markdown
from dmfbench.analysis.display import (
    arm_title,
    fmt,
    md_text,
    method_order,
    p_text,
    paper_table,
    seeds_text,
    steps_text,
)
from dmfbench.analysis.figures import FIGURES, FigureData, figure_links, remove_figures
from dmfbench.analysis.results import (
    ResultsError,
    load_results,
    method_budgets,
    primitive_records,
    select,
)
from dmfbench.analysis.stats import (
    ALPHA,
    mean_ci,
    probability_of_improvement,
    stratified_iqm_ci,
)
from dmfbench.analysis.transfer_metrics import (
    THRESHOLDS,
    time_to_threshold,
    time_to_threshold_markdown,
    transfer_metrics,
    transfer_metrics_markdown,
)
from dmfbench.analysis.verdicts import (
    CONTRADICTED,
    NO_DATA,
    NO_DIFFERENCE,
    NON_INFERIORITY_MARGIN,
    NOT_SUPPORTED,
    SUPPORTED,
    Verdict,
    judge,
)
from dmfbench.envs import TASK_SPECS, list_variants, task_title
from dmfbench.experiments.arms import ablation_label
from dmfbench.experiments.provenance import cpu_label
from dmfbench.experiments.rundir import CONFIG, refuse_inside_run
from dmfbench.experiments.transfer import matrix_markdown
from dmfbench.rl.methods import TABLE_METHODS, method_title
from dmfbench.safe_io import atomic_write_text, make_dir


def table_envs(frame: pd.DataFrame) -> dict[str, list[str]]:
    """Table I's rows: per task (registry order), the paper's target envs, then any other
    target variant the results hold (a user's), in registry order. Results of a Table I grid
    (any of the paper's cells measured) show every paper cell of the tasks they hold, an empty
    one as a gap to fill (a grid of one task, as the sliding half's, shows that task's alone);
    results of other targets alone (a study of shift targets) show only what they hold."""
    paper = paper_table()
    in_paper = set(zip(paper.task, paper.env))
    table_grid = any(cell in in_paper for cell in zip(frame.task, frame.env))
    tasks = [t for t in TASK_SPECS if t in set(frame.task)]
    tasks += sorted(set(frame.task) - set(tasks))
    out = {}
    for task in tasks:
        named = list(dict.fromkeys(paper[paper.task == task].env)) if table_grid else []
        measured = set(frame[frame.task == task].env)
        targets = [v.name for v in list_variants(task, role="target")] \
            if task in TASK_SPECS else []
        out[task] = named + [e for e in targets if e in measured and e not in named]
    return out


def claim_envs(frame: pd.DataFrame) -> dict[str, list[str]]:
    """The cells the paper's claims name: its Table I envs, per task the results hold."""
    paper = paper_table()
    return {t: list(dict.fromkeys(paper[paper.task == t].env))
            for t in table_envs(frame) if t in set(frame.task) and t in set(paper.task)}


def cell_statistics(frame: pd.DataFrame, value: str = "success_rate") -> pd.DataFrame:
    """Per task, env, method and checkpoint: seeds, mean, 95% bootstrap CI, env steps."""
    rows = []
    for (task, env, method, label), group in frame.groupby(["task", "env", "method", "label"]):
        episodes = int(group["eval_episodes"].iloc[0]) if value == "success_rate" else None
        mean, low, high = mean_ci(group[value].to_numpy(), episodes=episodes)
        rows.append({"task": task, "env": env, "method": method, "checkpoint": int(label),
                     "seeds": int(group["seed"].nunique()), "mean": mean, "ci_low": low,
                     "ci_high": high, "env_steps": int(group["env_steps"].iloc[0])})
    return pd.DataFrame(rows).sort_values(["task", "env", "method", "checkpoint"],
                                          ignore_index=True)


def compare_with_paper(cells: pd.DataFrame) -> pd.DataFrame:
    """Every cell of the paper's Table I beside the measured mean, CI, seeds and difference."""
    paper = paper_table().rename(columns={"success_rate": "paper"})
    merged = paper.merge(cells, how="left", on=["task", "env", "method", "checkpoint"])
    merged["difference"] = merged["mean"] - merged["paper"]
    # Text, not bool/None: the column keeps one dtype whether or not any cell has an interval.
    merged["paper_in_ci"] = [
        ("yes" if lo <= p <= hi else "no") if np.isfinite(lo) and np.isfinite(hi) else "no interval"
        for p, lo, hi in zip(merged["paper"], merged["ci_low"], merged["ci_high"])]
    merged["seeds"] = merged["seeds"].fillna(0).astype(int)
    # A cell with no runs has no budget: nullable integers, so the others stay whole numbers.
    merged["env_steps"] = merged["env_steps"].astype("Int64")
    return merged[["task", "env", "method", "checkpoint", "paper", "mean", "ci_low", "ci_high",
                   "seeds", "difference", "paper_in_ci", "env_steps"]]


def _cell_text(cells: pd.DataFrame, task: str, env: str, method: str, label: int) -> str:
    row = cells[(cells.task == task) & (cells.env == env) & (cells.method == method)
                & (cells.checkpoint == label)]
    return fmt(float(row["mean"].iloc[0])) if len(row) else "–"


def checkpoint_titles(frame: pd.DataFrame, labels: list[int]) -> dict[int, str]:
    """Each checkpoint's column title: its label and, when every run has the same number behind
    it, the env steps, e.g. ``50 (25k steps)``; checkpoint 0 is ``0 (start)``."""
    titles = {}
    for label in labels:
        steps = {int(s) for s in frame.loc[frame.label == label, "env_steps"]}
        if label == 0:  # the policy before any update
            titles[label] = "0 (start)"
            continue
        titles[label] = (f"{label} ({steps_text(steps.pop())} steps)" if len(steps) == 1
                         else str(label))
    return titles


def table_markdown(cells: pd.DataFrame, methods: list[str], labels: list[int],
                   rows: dict[str, list[str]] | None = None,
                   titles: dict[int, str] | None = None) -> str:
    """Table I's layout in Markdown: rows task x env, columns method x checkpoint (``titles``:
    each checkpoint's column title, its label by default)."""
    rows = rows or table_envs(cells)
    titles = titles or {label: str(label) for label in labels}
    header = "| task | env | " + " | ".join(
        f"{method_title(m)} {titles[label]}" for m in methods for label in labels) + " |"
    lines = [header, "|" + "---|" * (2 + len(methods) * len(labels))]
    for task, envs in rows.items():
        for env in envs:
            values = [_cell_text(cells, task, env, m, label) for m in methods for label in labels]
            lines.append(f"| {task_title(task)} | {env} | " + " | ".join(values) + " |")
    return "\n".join(lines) + "\n"


def beside_paper_markdown(cells: pd.DataFrame, rows: dict[str, list[str]],
                          titles: dict[int, str]) -> str:
    """Table I the long way, one table per task: a row per env and arm (Table I's four methods
    first, measured or not, then every other arm measured in that cell), its seeds, and at each
    checkpoint the mean over seeds with the paper's value in brackets where the paper has one.
    Narrow enough to read, so it is the one docs/RESULTS.md shows."""
    paper = paper_table().set_index(["task", "env", "method", "checkpoint"]).success_rate
    labels = sorted(titles)
    out = []
    for task, envs in rows.items():
        in_task = cells[cells.task == task]
        if in_task.empty:
            continue
        out += [f"| {task_title(task)} | arm | seeds | "
                + " | ".join(titles[label] for label in labels) + " |",
                "|" + "---|" * (3 + len(labels))]
        for env in envs:
            cell = in_task[in_task.env == env]
            named = [m for m in TABLE_METHODS if (task, env, m, labels[0]) in paper.index]
            for arm in method_order(sorted(set(cell.method) | set(named))):
                have = cell[cell.method == arm].set_index("checkpoint")
                texts = []
                for label in labels:
                    measured = fmt(float(have.loc[label, "mean"]), 2) if label in have.index \
                        else "–"
                    reference = paper.get((task, env, arm, label))
                    texts.append(measured if reference is None else f"{measured} ({reference:.3f})")
                seeds = int(have.seeds.min()) if len(have) else 0
                out.append(f"| {env} | `{arm}` | {seeds} | " + " | ".join(texts) + " |")
        out.append("")
    return "\n".join(out)


def first_last_markdown(cells: pd.DataFrame, rows: dict[str, list[str]],
                        titles: dict[int, str]) -> str:
    """Table I in brief, one table per task: a row per arm, and for each env its success at the
    first checkpoint (where a transfer shows) and the last (where training ends), the mean over
    seeds with the paper's value in brackets where it has one; the seeds behind each row. The
    README's headline table."""
    paper = paper_table().set_index(["task", "env", "method", "checkpoint"]).success_rate
    labels = sorted(titles)
    first, last = labels[0], labels[-1]
    out = []
    for task, envs in rows.items():
        in_task = cells[cells.task == task]
        if in_task.empty:
            continue
        heads = [f"{env} {titles[label]}" for env in envs for label in (first, last)]
        out += [f"| {task_title(task)} | " + " | ".join(heads) + " | seeds |",
                "|" + "---|" * (2 + len(heads))]
        for arm in method_order(sorted(set(in_task.method))):
            texts, seeds = [], []
            for env in envs:
                have = in_task[(in_task.env == env) & (in_task.method == arm)].set_index(
                    "checkpoint")
                for label in (first, last):
                    measured = fmt(float(have.loc[label, "mean"]), 2) if label in have.index \
                        else "–"
                    reference = paper.get((task, env, arm, label))
                    texts.append(measured if reference is None else f"{measured} ({reference:.2f})")
                seeds += [int(have.seeds.min())] if len(have) else []
            spread = f"{min(seeds)}" if min(seeds) == max(seeds) else f"{min(seeds)}-{max(seeds)}"
            out.append(f"| {arm_title(arm)} | " + " | ".join(texts) + f" | {spread} |")
        out.append("")
    return "\n".join(out)


def per_seed_markdown(frame: pd.DataFrame, rows: dict[str, list[str]],
                      titles: dict[int, str]) -> str:
    """Each cell's success seed by seed: a table per task and env, a row per arm, at each
    checkpoint the seeds' values in seed order (``0.06 / 0.04 / 0.00``); an arm that lacks some
    of the cell's seeds names the ones it has. Three seeds' spread says more than their mean."""
    labels = sorted(titles)
    out = []
    for task, envs in rows.items():
        for env in envs:
            cell = frame[(frame.task == task) & (frame.env == env)]
            if cell.empty:
                continue
            seeds = sorted(int(x) for x in cell.seed.unique())
            out += [f"**{task_title(task)} {env}**, seeds {' / '.join(map(str, seeds))}:", "",
                    "| arm | " + " | ".join(titles[label] for label in labels) + " |",
                    "|" + "---|" * (1 + len(labels))]
            for arm in method_order(sorted(set(cell.method))):
                runs = cell[cell.method == arm].sort_values("seed")
                own = sorted(int(x) for x in runs.seed.unique())
                name = f"`{arm}`" + ("" if own == seeds else
                                     f" (seed{'s' if len(own) > 1 else ''} "
                                     f"{' / '.join(map(str, own))})")
                values = [" / ".join(f"{v:.2f}" for v in runs[runs.label == label].success_rate)
                          or "–" for label in labels]
                out.append(f"| {name} | " + " | ".join(values) + " |")
            out.append("")
    return "\n".join(out)


def seeds_markdown(cells: pd.DataFrame, methods: list[str],
                   rows: dict[str, list[str]]) -> str:
    """Seeds behind each Table I cell (the fewest over its checkpoints)."""
    lines = ["| task | env | " + " | ".join(method_title(m) for m in methods) + " |",
             "|" + "---|" * (2 + len(methods))]
    for task, envs in rows.items():
        for env in envs:
            counts = []
            for m in methods:
                have = cells[(cells.task == task) & (cells.env == env) & (cells.method == m)]
                counts.append(str(int(have.seeds.min())) if len(have) else "0")
            lines.append(f"| {task_title(task)} | {env} | " + " | ".join(counts) + " |")
    return "\n".join(lines) + "\n"


def table_latex(cells: pd.DataFrame, methods: list[str], labels: list[int],
                rows: dict[str, list[str]] | None = None) -> str:
    """Table I's layout in LaTeX (booktabs), as in the paper."""
    ncols = len(methods) * len(labels)
    spec = "c c " + " ".join("c" for _ in range(ncols))
    heads = " & ".join(rf"\multicolumn{{{len(labels)}}}{{c}}{{ \textbf{{{method_title(m)}}} }}"
                       for m in methods)
    subheads = " & ".join(str(label) for _ in methods for label in labels)
    lines = [r"\begin{tabular}{" + spec + "}", r"\toprule", f"& & {heads} \\\\ \\midrule",
             f"& & {subheads} \\\\ \\midrule"]
    rows = rows or table_envs(cells)
    for t_index, (task, envs) in enumerate(rows.items()):
        for e_index, env in enumerate(envs):
            first = (rf"\multirow{{{len(envs)}}}{{*}}{{ \textbf{{{task_title(task)}}} }}"
                     if e_index == 0 else "")
            values = " & ".join(_cell_text(cells, task, env, m, label).replace("–", "--")
                                for m in methods for label in labels)
            last = e_index == len(envs) - 1 and t_index < len(rows) - 1
            end = r" \\ \midrule" if last else r" \\"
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


def compute_table(runs: list[dict[str, Any]], primitives: list[dict[str, Any]]) -> pd.DataFrame:
    """What the results cost: per arm (and for the primitives), runs, env steps, hours of
    training (each run's recorded wall time, summed: one process and one torch thread per run,
    so about core-hours; time spent waiting for a shared core is included) and the median
    env steps per second of a run, with the CPUs the records name."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for record in runs:
        groups.setdefault(ablation_label(record), []).append(record)
    order = method_order(sorted(groups))
    if primitives:
        groups["primitives"], order = primitives, [*order, "primitives"]
    rows = []
    for name in order:
        steps = [max(map(int, r.get("checkpoint_env_steps", {}).values()), default=0)
                 for r in groups[name]]
        walls = [float(r.get("wall_s", 0.0)) for r in groups[name]]
        rates = [n / w for n, w in zip(steps, walls) if w > 0]
        cpus = sorted({cpu_label(r.get("host")) or "not recorded" for r in groups[name]})
        rows.append({"arm": name, "runs": len(steps), "env_steps": sum(steps),
                     "hours": sum(walls) / 3600,
                     "steps_per_s": float(np.median(rates)) if rates else float("nan"),
                     "cpus": "; ".join(cpus)})
    return pd.DataFrame(rows, columns=["arm", "runs", "env_steps", "hours", "steps_per_s", "cpus"])


def compute_markdown(table: pd.DataFrame) -> str:
    lines = ["| arm | runs | env steps | hours of training | env steps/s a run (median) | CPU |",
             "|---|---|---|---|---|---|"]
    for row in table.itertuples(index=False):
        lines.append(f"| {row.arm} | {row.runs} | {row.env_steps:,} | {row.hours:.2f} | "
                     f"{fmt(row.steps_per_s, 0)} | {md_text(row.cpus)} |")
    total = table.hours.sum()
    lines += ["", f"In all {table.runs.sum()} trainings, {table.env_steps.sum():,} env steps, "
              f"{total:.1f} hours of training (about core-hours: each run is one process with "
              "one torch thread; a run that shared its core counts its waiting too)."]
    return "\n".join(lines) + "\n"


def aggregate(frame: pd.DataFrame, label: int) -> pd.DataFrame:
    """Per method: IQM of success over cells and seeds at ``label``, stratified bootstrap CI."""
    rows = []
    for method in method_order(sorted(frame.method.unique())):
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
    for method in method_order(sorted(frame.method.unique())):
        if method == reference or not ref:
            continue
        other = _seed_scores(frame, method, label)
        common = sorted(set(ref) & set(other))
        rows.append({"reference": reference, "method": method, "cells": len(common),
                     "probability": probability_of_improvement([ref[c] for c in common],
                                                               [other[c] for c in common])})
    return pd.DataFrame(rows)


@dataclass
class Report:
    """What ``write_report`` produced."""

    profile: str
    table_markdown: str  # Table I in the paper's layout
    beside_paper: str  # every arm of each cell, the paper's value in brackets
    verdicts: list[Verdict]
    files: list[Path]
    skipped: list[tuple[str, str]]


def _markdown_frame(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(
            fmt(v) if isinstance(v, float) else ("–" if v is None or v is pd.NA else str(v))
            for v in row)
            + " |")
    return "\n".join(lines) + "\n"


def _float_text(value: float) -> str:
    """6 significant digits that always read back as a float (``0.0``, never ``0``)."""
    text = f"{value:.6g}"
    return text if any(c in text for c in ".enai") else f"{text}.0"


def _verdict_line(v: Verdict) -> str:
    return f"- **{v.status}** ({task_title(v.task)}) — {v.claim}: {v.evidence}"


def verdicts_markdown(verdicts: list[Verdict]) -> str:
    """One short line a verdict: its status and, where it was tested, the weakest of its
    comparisons (the largest p: an intersection-union test stands or falls with it); where
    data are missing, what is missing. ``verdicts.json`` and report.md hold every number."""
    lines = []
    for v in verdicts:
        head = f"- **{v.status}** ({task_title(v.task)}) {v.claim}"
        if not v.tests or v.status == NO_DATA:  # what is missing, or why it cannot decide
            lines.append(f"{head}: {v.evidence}")
            continue
        # The weakest: a comparison that fails before any that holds, then the largest p.
        weakest = max(v.tests, key=lambda t: (not t.significant, t.p_value, -t.difference))
        won = sum(t.significant for t in v.tests)
        interval = (f" [{weakest.ci_low:+.2f}, {weakest.ci_high:+.2f}]"
                    if np.isfinite(weakest.ci_low) else "")
        judged = (f"non-inferior by the margin -{NON_INFERIORITY_MARGIN}: "
                  f"{'yes' if weakest.significant else 'no'}"
                  if weakest.kind == "non-inferiority" else p_text(weakest.p_value))
        text = (f"{won} of {len(v.tests)} comparisons hold at {v.alpha}; the weakest, "
                f"`{weakest.a}` - `{weakest.b}` at {weakest.where}: "
                f"{weakest.difference:+.2f}{interval}, {judged}")
        if v.status == NO_DIFFERENCE:
            text = f"every score compared at the floor or equal; {text}"
        if v.opposite is not None:  # contradicted: the reversed comparison that shows it
            o = v.opposite
            text += (f"; the opposite holds, `{o.a}` - `{o.b}` at {o.where}: {o.difference:+.2f} "
                     f"[{o.ci_low:+.2f}, {o.ci_high:+.2f}], "
                     f"{p_text(o.p_value)} (<= {v.opposite_alpha:.3g})")
        lines.append(f"{head}: {text}")
    return "\n".join(lines) + "\n"


def _check_report_folder(out: Path) -> None:
    """A report is never written into a results folder or a run folder (``-o`` once named the
    folder ``report`` reads: an old command line must not scatter report files among runs)."""

    holds_runs = out.is_dir() and ((out / CONFIG).is_file() or (out / "primitives").is_dir()
                                   or any(out.glob(f"*/{CONFIG}")))
    if holds_runs:
        raise ValueError(f"-o {out}: holds runs, not a report; -o names the folder the report is "
                         f"written into (read a results folder with -r/--results {out})")
    refuse_inside_run(out, "-o")


def write_report(results_dir: Path, out_dir: Path | None = None,
                 profile: str | None = None, figures: bool = True) -> Report:
    """Write the report files for the runs under ``results_dir`` into ``out_dir``; without
    ``figures``, every file but the figures (drawing them is most of a report's time)."""
    if out_dir is not None:
        _check_report_folder(out_dir)  # before reading: a wrong -o costs nothing
    results = load_results(results_dir)
    frame, profile = select(results, profile)
    out = out_dir or results_dir / "report" / profile
    make_dir(out, results_dir)  # a `report` link planted in the results folder is refused
    if not figures:
        remove_figures(out)  # first: one that cannot go stops the report before it writes
    # Checkpoint 0 (the policy before any update) where the records have it: Table I, the
    # per-seed table, the curves and the transfer metrics (its jumpstart) show it; the
    # verdicts, the arm comparisons and the aggregates judge the trained checkpoints.
    start = results.start[results.start.run_id.isin(set(frame.run_id))]
    shown = pd.concat([start, frame], ignore_index=True) if not start.empty else frame
    cells = cell_statistics(shown)
    labels = sorted(int(c) for c in cells.checkpoint.unique())
    trained = [label for label in labels if label != 0]
    methods = [m for m in method_order(sorted(frame.method.unique()))]
    table_methods = [m for m in TABLE_METHODS if m in methods] or methods
    rows = table_envs(frame)
    budgets = method_budgets(frame)
    files: list[Path] = []

    def write(name: str, text: str) -> None:
        path = out / name
        atomic_write_text(path, text)
        files.append(path)

    titles = checkpoint_titles(shown, labels)
    trained_titles = {label: title for label, title in titles.items() if label != 0}
    md_table = table_markdown(cells, table_methods, labels, rows, titles)
    write("table.md", md_table)
    # The paper's checkpoints and the first trained one (where a jump-start shows) with the last.
    beside_paper = beside_paper_markdown(cells, rows, trained_titles)
    write("table_beside_paper.md", beside_paper)
    write("table_per_seed.md", per_seed_markdown(shown, rows, titles))
    write("table_first_last.md", first_last_markdown(cells, rows, trained_titles))
    write("table.tex", table_latex(cells, table_methods, labels, rows))
    write("table.csv", cells.to_csv(index=False, float_format=_float_text))
    comparison = compare_with_paper(cells)
    write("paper_vs_measured.csv", comparison.to_csv(index=False, float_format=_float_text))
    write("paper_vs_measured.md", _markdown_frame(comparison))
    arms = arm_comparisons(frame)
    write("arms.csv", arms.to_csv(index=False, float_format=_float_text))
    # Only where a cell has TL from two or more primitives (a study of fusion against the best).
    against_best = fusion_against_best_transfer(frame, start)
    if len(against_best):
        write("fusion_vs_best_tl.csv", against_best.to_csv(index=False, float_format=_float_text))
        write("fusion_vs_best_tl.md", best_transfer_markdown(against_best))
    metrics = transfer_metrics(shown)
    write("transfer_metrics.csv", metrics.to_csv(index=False, float_format=_float_text))
    metrics_md = transfer_metrics_markdown(metrics)
    write("transfer_metrics.md", metrics_md)
    times = time_to_threshold(shown)
    write("time_to_threshold.csv", times.to_csv(index=False, float_format=_float_text))
    write("time_to_threshold.md", time_to_threshold_markdown(times))
    budget_line = "; ".join(sorted({str(b) for b in budgets.values()}))
    caption = f"profile {profile}, {seeds_text([int(s) for s in frame.seed.unique()])}\n" \
        f"{budget_line}"
    # The first checkpoint shows a jump-start, the last where training ends.
    aggregates = {label: aggregate(frame, label) for label in dict.fromkeys((trained[0],
                                                                             trained[-1]))}
    agg = pd.concat([t.assign(checkpoint=label) for label, t in aggregates.items()],
                    ignore_index=True)[["checkpoint", "method", "cells", "seeds", "iqm", "ci_low",
                                        "ci_high"]]
    pooled = ", ".join(f"{task_title(t)} {e}" for t, e in sorted(set(zip(frame.task, frame.env))))
    figure_data = FigureData(shown, caption, paper_table(), aggregates, pooled)
    if figures:
        for figure in FIGURES:
            files += figure.draw(figure_data, out)
    poi = improvement_probabilities(frame, labels[-1])
    judged = judge(frame, claim_envs(frame))
    write("verdicts.md", verdicts_markdown(judged))
    write("verdicts.json", json.dumps({
        "profile": profile,
        "budgets": {f"{t}/{m}": {"checkpoint_env_steps": dict(b.steps),
                                 "eval_episodes": b.eval_episodes}
                    for (t, m), b in sorted(budgets.items())},
        "verdicts": [v.to_dict() for v in judged]}, indent=2, default=str))

    records = [r for r in results.records.values() if r.get("profile") == profile]
    compute = compute_table(records, primitive_records(results_dir, profile))
    write("compute.md", compute_markdown(compute))
    transfer = matrix_markdown(results_dir)  # the zero-shot matrix of the runs' primitives
    if transfer is not None:
        write("transfer_matrix.md", transfer)
    seeds = sorted({int(s) for s in frame.seed.unique()})
    counts: dict[str, int] = {}
    for record in records:
        counts[str(record.get("code_version"))] = counts.get(str(record.get("code_version")), 0) + 1
    # One version is the protocol (a table from one training code); several are named with
    # their run counts, so a mix is seen at once.
    versions = sorted(counts) if len(counts) <= 1 else [
        f"{v} ({n} run{'s' if n != 1 else ''})" for v, n in sorted(counts.items())]
    dated = max((str(r.get("updated_at", "")) for r in records), default="")
    machines: dict[str, int] = {}
    for record in records:
        cpu = cpu_label(record.get("host"))
        machines[cpu or "not recorded"] = machines.get(cpu or "not recorded", 0) + 1
    distinct = sorted({str(b) for b in budgets.values()})
    header = [
        f"# dmfbench report: profile `{profile}`", "",
        f"- runs: {frame.run_id.nunique()} ({len(methods)} method{'s' if len(methods) != 1 else ''}); "
        f"seeds: {seeds}",
        *(f"- budget of every method: {distinct[0]}" if len(distinct) == 1 else
          "- budgets: " + "; ".join(f"{t} {m}: {b}" for (t, m), b in sorted(budgets.items())),),
        f"- code version{'s' if len(versions) > 1 else ''}: {', '.join(versions)}; "
        f"latest result: {dated}",
        "- machines (CPU, runs): " + "; ".join(
            f"{md_text(cpu)} ({n} run{'s' if n != 1 else ''})" for cpu, n in sorted(
                machines.items())) + (" (records made before runs recorded their CPU: "
                                      "docs/TABLE.md's run log names each grid's machine; "
                                      "float results differ between CPUs)"
                                      if "not recorded" in machines else
                                      " (float results differ between CPUs)"),
    ]
    if profile != "paper":
        header.append(f"- **These numbers come from the `{profile}` profile, a far smaller budget "
                      "than the paper's: they are not comparable with the paper's values.** "
                      "Run `dmfbench reproduce --profile paper --seeds 3` for the paper's budget.")
    if results.skipped:
        header.append(f"- skipped {len(results.skipped)} incomplete or corrupted runs: "
                      + "; ".join(md_text(f"{n} ({why})") for n, why in results.skipped))
    body = [
        "", "## Table I (measured success rate, mean over seeds)", "", md_table,
        "Seeds per cell:", "", seeds_markdown(cells, table_methods, rows),
        "95% Student-t intervals over seeds: `table.csv`; beside the paper's values: "
        "[paper_vs_measured.md](paper_vs_measured.md).", "",
        "Every arm of each cell, the mean over seeds with the paper's value in brackets "
        "(`table_beside_paper.md`; seed by seed: [table_per_seed.md](table_per_seed.md)):", "",
        beside_paper,
        "## Verdicts on the paper's claims (and on dmfbench's variant B, where it ran)", "",
        f"Each verdict is a one-sided permutation test per comparison (seed as the unit, cells "
        f"as strata), supported only when every comparison it needs is significant at "
        f"{judged[0].alpha if judged else 0.05} (false-positive rate at most that); statuses: "
        f"{SUPPORTED}, {CONTRADICTED} (the opposite of one comparison significant at "
        f"{judged[0].alpha if judged else 0.05} over the number of comparisons), "
        f"{NOT_SUPPORTED}, {NO_DIFFERENCE}, {NO_DATA}.", "",
        *[_verdict_line(v) for v in judged], "",
        "In short (`verdicts.md`):", "", verdicts_markdown(judged),
        f"## Aggregate (checkpoint{'s' if len(aggregates) > 1 else ''} "
        + " and ".join(map(str, aggregates)) + ")", "",
        _markdown_frame(agg),
        *figure_links("aggregate", figures),
        "Probability that DMF-3 + MGR improves on each method:", "",
        _markdown_frame(poi) if len(poi) else "(no dmf3-mgr runs)\n", "",
        "## Every arm against scratch, TL and the method it varies", "",
        "Success at the first and last checkpoints; differences of seed means with 95% "
        "intervals and one-sided permutation p-values (arm above the reference), as in "
        "`arms.csv`. One arm's p-value is one test: read many side by side as a screen, not as "
        "verdicts. In one cell with n paired seeds the smallest p-value is 2^-n (0.125 at 3 "
        "seeds, 0.031 at 5): there the interval says more.", "", arms_markdown(arms),
        *([] if not len(against_best) else [
            "## Fusion against TL from the best primitive", "",
            "In each cell with TL from two or more primitives, the TL arm that starts highest "
            "(its source primitive's zero-shot success) is TL from the best primitive; every "
            "fusion arm of the same reward against it on the area under the success curve "
            "(each seed's success averaged over the trained checkpoints), paired by seed, "
            f"one-sided sign-flip p either way, judged as the claims are (supported or "
            f"contradicted at p <= {ALPHA}; `fusion_vs_best_tl.csv`). An arm told a primitive "
            "other than the first had to be told which one is best.", "",
            best_transfer_markdown(against_best)]),
        # What each arm's start owes to its primitives' own skill on the target.
        *([] if transfer is None else ["## Transfer matrix", "", transfer]),
        "## Transfer metrics (Taylor & Stone 2009)", "",
        "Each arm against the from-scratch arm of its reward, seed by seed, over the "
        "checkpoints both have (`transfer_metrics.csv`): jumpstart (success at checkpoint 0, "
        "the policy before any update on the target, over scratch's), the area under the "
        "success curve (success averaged over that span), the transfer ratio (area over "
        "scratch's area, 95% bootstrap interval over paired seeds; it grows without bound as "
        "scratch's area nears 0), the final checkpoint's difference and how many seeds reach "
        f"each of {' and '.join(f'{t:g}' for t in THRESHOLDS)} success, and by when (median). "
        "Differences carry 95% intervals and one-sided permutation p (arm above scratch).", "",
        metrics_md,
        "Each seed's own time to those thresholds, its best and its last success, every arm "
        "(scratch too): `time_to_threshold.md`.", "",
        "## Curves", "", *figure_links("curves", figures),
        "## Compute", "", compute_markdown(compute),
    ]
    write("report.md", "\n".join(header + body))
    return Report(profile, md_table, beside_paper, judged, files, results.skipped)


__all__ = ["Report", "ResultsError", "Verdict", "write_report"]
