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

from .envs import TASK_SPECS, list_variants
from .methods import TABLE_METHODS
from .models import atomic_write_text
from .results import (
    ResultsError,
    ablation_label,
    arm_label,
    load_results,
    method_budgets,
    primitive_records,
    select,
)
from .stats import mean_ci, probability_of_improvement, stratified_iqm_ci
from .verdicts import NO_DATA, NO_DIFFERENCE, NOT_SUPPORTED, SUPPORTED, Verdict, judge

METHOD_TITLES = {"ddpg-her": "DDPG-HER", "ddpg-her-mgr": "DDPG-HER + MGR",
                 "dmf2-mgr": "DMF-2 + MGR", "dmf3-mgr": "DMF-3 + MGR", "tl": "T.L",
                 "tl-mgr": "T.L + MGR", "dmf2": "DMF-2", "dmf3": "DMF-3"}


def paper_table() -> pd.DataFrame:
    """The project's copy of the paper's Table I (task, env, method, checkpoint, success_rate)."""
    with resources.files("dmfbench.data").joinpath("paper_table1.csv").open() as handle:
        return pd.read_csv(handle)


def task_title(task: str) -> str:
    """The task's name in Table I ("Push", "Sliding"), from the task registry."""
    return TASK_SPECS[task].title if task in TASK_SPECS else task


def table_envs(frame: pd.DataFrame) -> dict[str, list[str]]:
    """Table I's rows: per task (registry order), the paper's target envs, then any other
    target variant the results hold (a user's), in registry order."""
    paper = paper_table()
    tasks = [t for t in TASK_SPECS if t in set(paper.task) or t in set(frame.task)]
    tasks += sorted(set(frame.task) - set(tasks))
    out = {}
    for task in tasks:
        named = list(dict.fromkeys(paper[paper.task == task].env))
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


def _method_order(methods: list[str]) -> list[str]:
    known = [m for m in (*TABLE_METHODS, "tl", "tl-mgr", "dmf2", "dmf3") if m in methods]
    return known + sorted(m for m in methods if m not in known)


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


def _fmt(value: float, digits: int = 3) -> str:
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def _cell_text(cells: pd.DataFrame, task: str, env: str, method: str, label: int) -> str:
    row = cells[(cells.task == task) & (cells.env == env) & (cells.method == method)
                & (cells.checkpoint == label)]
    return _fmt(float(row["mean"].iloc[0])) if len(row) else "–"


def checkpoint_titles(frame: pd.DataFrame, labels: list[int]) -> dict[int, str]:
    """Each checkpoint's column title: its label and, when every run has the same number behind
    it, the env steps, e.g. ``50 (25k steps)``."""
    titles = {}
    for label in labels:
        steps = {int(s) for s in frame.loc[frame.label == label, "env_steps"]}
        titles[label] = (f"{label} ({steps_text(steps.pop())} steps)" if len(steps) == 1
                         else str(label))
    return titles


def steps_text(steps: int) -> str:
    """Env steps in short, to 3 digits: 25000 -> 25k, 1000000 -> 1M, 12345 -> 12.3k."""
    units = ("", "k", "M", "G")
    for power in range(len(units) - 1, 0, -1):
        if steps >= 1000 ** power:
            text = f"{steps / 1000 ** power:.3g}"
            if "e" in text and power + 1 < len(units):  # 999,999 rounds to 1000k: 1M
                return f"{steps / 1000 ** (power + 1):.3g}{units[power + 1]}"
            return text + units[power]
    return str(steps)


def table_markdown(cells: pd.DataFrame, methods: list[str], labels: list[int],
                   rows: dict[str, list[str]] | None = None,
                   titles: dict[int, str] | None = None) -> str:
    """Table I's layout in Markdown: rows task x env, columns method x checkpoint (``titles``:
    each checkpoint's column title, its label by default)."""
    rows = rows or table_envs(cells)
    titles = titles or {label: str(label) for label in labels}
    header = "| task | env | " + " | ".join(
        f"{METHOD_TITLES.get(m, m)} {titles[label]}" for m in methods for label in labels) + " |"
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
    Narrow enough to read, so it is the one the README shows."""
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
            for arm in _method_order(sorted(set(cell.method) | set(named))):
                have = cell[cell.method == arm].set_index("checkpoint")
                texts = []
                for label in labels:
                    measured = _fmt(float(have.loc[label, "mean"]), 2) if label in have.index \
                        else "–"
                    reference = paper.get((task, env, arm, label))
                    texts.append(measured if reference is None else f"{measured} ({reference:.3f})")
                seeds = int(have.seeds.min()) if len(have) else 0
                out.append(f"| {env} | `{arm}` | {seeds} | " + " | ".join(texts) + " |")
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
            for arm in _method_order(sorted(set(cell.method))):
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
    lines = ["| task | env | " + " | ".join(METHOD_TITLES.get(m, m) for m in methods) + " |",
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
    heads = " & ".join(rf"\multicolumn{{{len(labels)}}}{{c}}{{ \textbf{{{METHOD_TITLES.get(m, m)}}} }}"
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


def _base_method(label: str) -> str:
    """``dmf3-mgr [dmf_head=primitive]`` -> ``dmf3-mgr``: the method an ablation varies."""
    return label.split(" [", 1)[0]


def _scratch_for(label: str) -> str:
    """The from-scratch arm with the same reward: what transfer must beat."""
    return "ddpg-her-mgr" if _base_method(label).endswith("-mgr") else "ddpg-her"


def _transfer_for(label: str) -> str:
    """For a DMF arm, transfer learning with the same reward (the paper's other baseline, Fig. 5);
    '' for any other arm."""
    base = _base_method(label)
    if not base.startswith("dmf"):
        return ""
    return "tl-mgr" if base.endswith("-mgr") else "tl"


def _by_seed(rows: pd.DataFrame, label: str) -> dict[Any, dict[int, float]]:
    """One cell's success per seed for ``label``, in the form ``stats.compare`` takes."""
    chosen = rows[rows.method == label]
    return {"cell": dict(zip(chosen.seed.astype(int), chosen.success_rate))}


def _paired_difference(own: dict[int, float], other: dict[int, float],
                       episodes: int | None) -> dict[str, Any]:
    """``own`` minus ``other`` on the seeds both have: seeds, diff, its 95% interval (low, high)
    and the one-sided permutation p (own > other). Pairing the common seeds means an arm still
    missing seeds is compared on the ones it has, never against an unpaired mix."""
    from .stats import compare

    common = sorted(set(own) & set(other))
    nan = float("nan")
    if not common:
        return {"seeds": 0, "diff": nan, "low": nan, "high": nan, "p": nan}
    result = compare({"cell": {s: own[s] for s in common}},
                     {"cell": {s: other[s] for s in common}}, episodes=episodes)
    # One pair has no seed-to-seed spread: no interval (the p is then 0.5 or 1).
    low, high = (result.ci_low, result.ci_high) if len(common) > 1 else (nan, nan)
    return {"seeds": len(common), "diff": result.difference, "low": low, "high": high,
            "p": result.p_value}


def compare_arms(frame: pd.DataFrame, arm: str, reference: str) -> pd.DataFrame:
    """``arm`` against ``reference`` (two labels of ``frame``) in every cell both have, at every
    checkpoint: their seed means, the paired difference, its 95% interval and the one-sided
    permutation p (arm > reference) on the seeds both have. Where a task has two or more such
    cells, a row ``env == "pooled"`` per checkpoint tests them together, cells as strata (the
    verdicts' test: in one cell three seeds cannot reach p < 0.125, three cells of three can)."""
    from .stats import compare

    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    rows = []
    pooled: dict[tuple[str, int], dict[str, tuple[dict[int, float], dict[int, float]]]] = {}
    for (task, env, label), at in frame.groupby(["task", "env", "label"]):
        own, other = _by_seed(at, arm)["cell"], _by_seed(at, reference)["cell"]
        pair = _paired_difference(own, other, episodes)
        if not pair["seeds"]:
            continue
        common = sorted(set(own) & set(other))
        pooled.setdefault((task, int(label)), {})[env] = (
            {s: own[s] for s in common}, {s: other[s] for s in common})
        rows.append({"task": task, "env": env, "cells": 1, "checkpoint": int(label),
                     "env_steps": int(at.env_steps.max()), "seeds": pair["seeds"],
                     "seed_list": ",".join(map(str, common)),
                     "arm": float(np.mean([own[s] for s in common])),
                     "reference": float(np.mean([other[s] for s in common])),
                     **{k: v for k, v in pair.items() if k != "seeds"}})
    for (task, label), cells in pooled.items():
        if len(cells) < 2:
            continue
        result = compare({e: o for e, (o, _) in cells.items()},
                         {e: r for e, (_, r) in cells.items()}, episodes=episodes)
        at = frame[(frame.task == task) & (frame.label == label)]
        rows.append({"task": task, "env": "pooled", "cells": len(cells), "checkpoint": label,
                     "env_steps": int(at.env_steps.max()), "seeds": result.pairs,
                     "seed_list": "+".join(str(len(o)) for o, _ in cells.values()),
                     "arm": float(np.mean([np.mean(list(o.values())) for o, _ in cells.values()])),
                     "reference": float(np.mean([np.mean(list(r.values()))
                                                 for _, r in cells.values()])),
                     "diff": result.difference, "low": result.ci_low, "high": result.ci_high,
                     "p": result.p_value})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class ArmComparison:
    """Two arms of one results folder, compared (:func:`compare_arms`'s rows)."""

    profile: str
    arm: str
    reference: str
    rows: pd.DataFrame


def compare_results(results: Path, arm: str, reference: str,
                    profile: str | None = None) -> ArmComparison:
    """Read ``results`` and compare two arms written as on the command line (``grid
    --methods``); a one-line error names an arm with no complete runs and lists those present."""
    frame, profile = select(load_results(results), profile)
    present = sorted(frame.method.unique())
    labels = []
    for text in (arm, reference):
        label = arm_label(text, profile)
        if label not in present:
            raise ResultsError(f"no complete runs of {label!r} in {results} (profile {profile}); "
                               f"present: {'; '.join(present)}")
        labels.append(label)
    rows = compare_arms(frame, labels[0], labels[1])
    if rows.empty:
        raise ResultsError(f"{labels[0]!r} and {labels[1]!r} share no cell and seed in {results}")
    return ArmComparison(profile, labels[0], labels[1], rows)


def arm_comparisons(frame: pd.DataFrame) -> pd.DataFrame:
    """Every arm (method or ablation label) of every cell at its first and last checkpoints,
    against the from-scratch arm of its reward, a DMF arm also against TL of its reward, and an
    ablation against the method it varies: the difference of seed means, its 95% interval and
    the one-sided permutation p (arm > reference) on the seeds both have."""
    rows = []
    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    for (task, env), cell in frame.groupby(["task", "env"]):
        labels = sorted(int(c) for c in cell.label.unique())
        for arm in _method_order(sorted(cell.method.unique())):
            for checkpoint in dict.fromkeys((labels[0], labels[-1])):
                at = cell[cell.label == checkpoint]
                own = _by_seed(at, arm)["cell"]
                if not own:
                    continue
                mean, low, high = mean_ci(np.array(list(own.values())), episodes=episodes)
                row: dict[str, Any] = {"task": task, "env": env, "arm": arm,
                                       "checkpoint": checkpoint, "seeds": len(own),
                                       "success": mean, "ci_low": low, "ci_high": high}
                for column, reference in (("scratch", _scratch_for(arm)),
                                          ("transfer", _transfer_for(arm)),
                                          ("method", _base_method(arm))):
                    other = {} if reference == arm else _by_seed(at, reference)["cell"]
                    pair = _paired_difference(own, other, episodes)
                    row.update({f"vs_{column}": reference if pair["seeds"] else "",
                                **{f"vs_{column}_{k}": v for k, v in pair.items()}})
                rows.append(row)
    return pd.DataFrame(rows)


def arms_markdown(arms: pd.DataFrame) -> str:
    """The arm comparisons as one Markdown table per cell."""
    if not len(arms):
        return "(no runs)\n"

    def versus(row: Any, column: str) -> str:
        if not getattr(row, f"vs_{column}"):
            return ""
        diff, p = getattr(row, f"vs_{column}_diff"), getattr(row, f"vs_{column}_p")
        seeds = getattr(row, f"vs_{column}_seeds")
        paired = f"{seeds} paired seeds" if seeds > 1 else "one paired seed: no interval"
        if not np.isfinite(getattr(row, f"vs_{column}_low")):
            return f"{diff:+.2f} ({paired}), p={p:.3f}"
        return (f"{diff:+.2f} [{getattr(row, f'vs_{column}_low'):+.2f}, "
                f"{getattr(row, f'vs_{column}_high'):+.2f}] ({paired}), p={p:.3f}")

    out = []
    for (task, env), cell in arms.groupby(["task", "env"], sort=False):
        out += [f"**{task_title(task)} {env}**", "",
                "| arm | checkpoint | seeds | success [95% CI] | vs scratch: difference "
                "[95% CI], p | vs TL (DMF arms) | vs the method it varies |",
                "|---|---|---|---|---|---|---|"]
        for row in cell.itertuples(index=False):
            out.append(f"| {row.arm} | {row.checkpoint} | {row.seeds} | {_fmt(row.success, 2)} "
                       f"[{_fmt(row.ci_low, 2)}, {_fmt(row.ci_high, 2)}] | "
                       f"{versus(row, 'scratch')} | {versus(row, 'transfer')} | "
                       f"{versus(row, 'method')} |")
        out.append("")
    return "\n".join(out)


def _seed_scores(frame: pd.DataFrame, method: str, label: int | None = None,
                 value: str = "success_rate") -> dict[tuple[str, str], np.ndarray]:
    """Per cell, one score per seed: at checkpoint ``label``, or the mean over checkpoints."""
    rows = frame[frame.method == method]
    if label is not None:
        rows = rows[rows.label == label]
    scores = rows.groupby(["task", "env", "seed"])[value].mean().reset_index()
    return {(t, e): g[value].to_numpy() for (t, e), g in scores.groupby(["task", "env"])}


def compute_table(runs: list[dict], primitives: list[dict]) -> pd.DataFrame:
    """What the results cost: per arm (and for the primitives), runs, env steps, hours of
    training (each run's recorded wall time, summed: one process and one torch thread per run,
    so about core-hours; time spent waiting for a shared core is included) and the median
    env steps per second of a run, with the CPUs the records name."""
    groups: dict[str, list[dict]] = {}
    for record in runs:
        groups.setdefault(ablation_label(record), []).append(record)
    order = _method_order(sorted(groups))
    if primitives:
        groups["primitives"], order = primitives, [*order, "primitives"]
    rows = []
    for name in order:
        steps = [max(map(int, r.get("checkpoint_env_steps", {}).values()), default=0)
                 for r in groups[name]]
        walls = [float(r.get("wall_s", 0.0)) for r in groups[name]]
        rates = [n / w for n, w in zip(steps, walls) if w > 0]
        cpus = sorted({str((r.get("host") or {}).get("cpu") or "not recorded")
                       for r in groups[name]})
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
                     f"{_fmt(row.steps_per_s, 0)} | {row.cpus} |")
    total = table.hours.sum()
    lines += ["", f"In all {table.runs.sum()} trainings, {table.env_steps.sum():,} env steps, "
              f"{total:.1f} hours of training (about core-hours: each run is one process with "
              "one torch thread; a run that shared its core counts its waiting too)."]
    return "\n".join(lines) + "\n"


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


def _save_figure(fig: Any, out: Path, stem: str, layout: bool = True) -> list[Path]:
    """PNG and SVG of a figure; SVG without a date and with fixed element ids (matplotlib draws
    them at random otherwise), so the same results give the same files."""
    import os

    import matplotlib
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
    import matplotlib

    return {"color": matplotlib.colormaps["tab10"](index % 10),
            "marker": STYLE_MARKERS[index % len(STYLE_MARKERS)],
            "linestyle": STYLE_LINES[index % len(STYLE_LINES)], "markersize": 5,
            "markerfacecolor": "none", "linewidth": 1.4}


def _plot_curves(frame: pd.DataFrame, out: Path, value: str, ylabel: str,
                 caption: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = list(TASK_SPECS)
    panels = sorted({(t, e) for t, e in zip(frame.task, frame.env)},
                    key=lambda p: (order.index(p[0]) if p[0] in order else len(order), p[1]))
    ncols = min(3, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(4.4 * ncols, 3.3 * nrows + 0.9),
                             squeeze=False)
    methods = _method_order(sorted(frame.method.unique()))
    handles: dict[str, Any] = {}
    for ax, (task, env) in zip(axes.ravel(), panels):
        for index, method in enumerate(methods):
            rows = frame[(frame.task == task) & (frame.env == env) & (frame.method == method)]
            if rows.empty:
                continue
            episodes = int(rows.eval_episodes.iloc[0]) if value == "success_rate" else None
            stats_rows = [(int(g.env_steps.iloc[0]), *mean_ci(g[value].to_numpy(),
                                                              episodes=episodes))
                          for _, g in rows.groupby("label")]
            steps, means, lows, highs = map(np.asarray, zip(*stats_rows))
            style = _style(index)
            (line,) = ax.plot(steps, means, label=METHOD_TITLES.get(method, method), **style)
            handles.setdefault(line.get_label(), line)
            ok = np.isfinite(lows) & np.isfinite(highs)
            if ok.any():
                ax.fill_between(steps[ok], lows[ok], highs[ok], alpha=0.12, color=style["color"])
        ax.set_title(f"{task_title(task)} {env}")
        ax.set_xlabel("env steps")
        ax.set_ylabel(ylabel)
        if value == "success_rate":
            ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    for ax in axes.ravel()[len(panels):]:
        ax.axis("off")
    import textwrap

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
    return _save_figure(fig, out, f"curves_{value}", layout=False)


def _plot_aggregate(tables: dict[int, pd.DataFrame], out: Path, caption: str) -> list[Path]:
    """One panel per checkpoint (the first, where a transfer shows, and the last), methods on a
    shared y axis."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(next(iter(tables.values())).method)
    # Wide enough for the longest method label on the y axis (ablation labels are long).
    longest = max((len(METHOD_TITLES.get(m, m)) for m in methods), default=10)
    fig, axes = plt.subplots(1, len(tables), sharey=True, squeeze=False, figsize=(
        max(6.5, 1.5 + 0.075 * longest + 2.6 * len(tables)), 1.0 + 0.45 * len(methods)))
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
    axes[0][0].set_yticks(np.arange(len(methods)), [METHOD_TITLES.get(m, m) for m in methods])
    axes[0][0].invert_yaxis()
    # Over the whole figure, not the axes: long labels push the axes to the right.
    fig.suptitle("\n".join(textwrap.fill(line, 90) for line in caption.splitlines()), fontsize=8)
    return _save_figure(fig, out, "aggregate_iqm")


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
            _fmt(v) if isinstance(v, float) else ("–" if v is None or v is pd.NA else str(v))
            for v in row)
            + " |")
    return "\n".join(lines) + "\n"


def _float_text(value: float) -> str:
    """6 significant digits that always read back as a float (``0.0``, never ``0``)."""
    text = f"{value:.6g}"
    return text if any(c in text for c in ".enai") else f"{text}.0"


def _verdict_line(v: Verdict) -> str:
    return f"- **{v.status}** ({task_title(v.task)}) — {v.claim}: {v.evidence}"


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
    rows = table_envs(frame)
    budgets = method_budgets(frame)
    files: list[Path] = []

    def write(name: str, text: str) -> None:
        path = out / name
        atomic_write_text(path, text)
        files.append(path)

    titles = checkpoint_titles(frame, labels)
    md_table = table_markdown(cells, table_methods, labels, rows, titles)
    write("table.md", md_table)
    beside_paper = beside_paper_markdown(cells, rows, titles)
    write("table_beside_paper.md", beside_paper)
    write("table_per_seed.md", per_seed_markdown(frame, rows, titles))
    write("table.tex", table_latex(cells, table_methods, labels, rows))
    write("table.csv", cells.to_csv(index=False, float_format=_float_text))
    comparison = compare_with_paper(cells)
    write("paper_vs_measured.csv", comparison.to_csv(index=False, float_format=_float_text))
    write("paper_vs_measured.md", _markdown_frame(comparison))
    arms = arm_comparisons(frame)
    write("arms.csv", arms.to_csv(index=False, float_format=_float_text))
    seeds_all = sorted({int(s) for s in frame.seed.unique()})
    budget_line = "; ".join(sorted({str(b) for b in budgets.values()}))
    caption = f"profile {profile}, seeds {seeds_all}\n{budget_line}"
    files += _plot_curves(frame, out, "success_rate", "success rate", caption)
    files += _plot_curves(frame, out, "sparse_return", "return (sparse reward)", caption)
    files += _plot_curves(frame, out, "mgr_return", "return (MGR, noise-free)", caption)
    # The first checkpoint shows a jump-start, the last where training ends.
    aggregates = {label: aggregate(frame, label) for label in dict.fromkeys((labels[0], labels[-1]))}
    agg = pd.concat([t.assign(checkpoint=label) for label, t in aggregates.items()],
                    ignore_index=True)[["checkpoint", "method", "cells", "seeds", "iqm", "ci_low",
                                        "ci_high"]]
    files += _plot_aggregate(aggregates, out, caption)
    poi = improvement_probabilities(frame, labels[-1])
    judged = judge(frame, claim_envs(frame))
    write("verdicts.json", json.dumps({
        "profile": profile,
        "budgets": {f"{t}/{m}": {"checkpoint_env_steps": dict(b.steps),
                                 "eval_episodes": b.eval_episodes}
                    for (t, m), b in sorted(budgets.items())},
        "verdicts": [v.to_dict() for v in judged]}, indent=2, default=str))

    records = [r for r in results.records.values() if r.get("profile") == profile]
    compute = compute_table(records, primitive_records(results_dir, profile))
    seeds = sorted({int(s) for s in frame.seed.unique()})
    counts: dict[str, int] = {}
    for record in records:
        counts[str(record.get("code_version"))] = counts.get(str(record.get("code_version")), 0) + 1
    # One version is the protocol (a table from one training code); several are named with
    # their run counts, so a mix is seen at once.
    versions = sorted(counts) if len(counts) <= 1 else [
        f"{v} ({n} run{'s' if n != 1 else ''})" for v, n in sorted(counts.items())]
    dated = max((str(r.get("updated_at", "")) for r in records), default="")
    distinct = sorted({str(b) for b in budgets.values()})
    header = [
        f"# dmfbench report: profile `{profile}`", "",
        f"- runs: {frame.run_id.nunique()} ({len(methods)} method{'s' if len(methods) != 1 else ''}); "
        f"seeds: {seeds}",
        *(f"- budget of every method: {distinct[0]}" if len(distinct) == 1 else
          "- budgets: " + "; ".join(f"{t} {m}: {b}" for (t, m), b in sorted(budgets.items())),),
        f"- code version{'s' if len(versions) > 1 else ''}: {', '.join(versions)}; "
        f"latest result: {dated}",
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
        f"{SUPPORTED}, {NOT_SUPPORTED}, {NO_DIFFERENCE}, {NO_DATA}.", "",
        *[_verdict_line(v) for v in judged], "",
        f"## Aggregate (checkpoint{'s' if len(aggregates) > 1 else ''} "
        + " and ".join(map(str, aggregates)) + ")", "",
        _markdown_frame(agg),
        "![aggregate](aggregate_iqm.png)", "",
        "Probability that DMF-3 + MGR improves on each method:", "",
        _markdown_frame(poi) if len(poi) else "(no dmf3-mgr runs)\n", "",
        "## Every arm against scratch, TL and the method it varies", "",
        "Success at the first and last checkpoints; differences of seed means with 95% "
        "intervals and one-sided permutation p-values (arm above the reference), as in "
        "`arms.csv`. One arm's p-value is one test: read many side by side as a screen, not as "
        "verdicts. In one cell with n paired seeds the smallest p-value is 2^-n (0.125 at 3 "
        "seeds, 0.031 at 5): there the interval says more.", "", arms_markdown(arms),
        "## Curves", "", "![success](curves_success_rate.png)", "",
        "![return](curves_sparse_return.png)", "", "![MGR return](curves_mgr_return.png)", "",
        "## Compute", "", compute_markdown(compute),
    ]
    write("report.md", "\n".join(header + body))
    return Report(profile, md_table, beside_paper, judged, files, results.skipped)


__all__ = ["Report", "ResultsError", "Verdict", "write_report"]
