"""Table I from the records: its rows (the paper's cells and a user's targets), each cell's
seeds, mean and 95% interval at every checkpoint, and the ways the report prints it (the
paper's layout in Markdown and LaTeX, beside the paper's values, first and last checkpoints,
seed by seed). Pure functions of a results frame; ``report`` writes what they return."""

from __future__ import annotations

import numpy as np
import pandas as pd

from dmfbench.analysis.display import arm_title, fmt, method_order, paper_table, steps_text
from dmfbench.analysis.stats import mean_ci
from dmfbench.envs import TASK_SPECS, list_variants, task_title
from dmfbench.rl.methods import TABLE_METHODS, method_title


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
