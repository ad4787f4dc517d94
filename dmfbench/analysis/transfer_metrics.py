"""The transfer metrics of the RL transfer literature (Taylor & Stone 2009, JMLR 10, Sec. 2.1),
per arm and cell, each against the from-scratch arm of the same reward, seed by seed.

- **jumpstart**: success at checkpoint 0 (the policy before any update on the target) over
  scratch's; only where both arms' records have checkpoint 0 (records made before it was added
  do not);
- **area under the curve**: success averaged over the training the records cover (trapezoids
  over env steps on the checkpoints both arms have, divided by their span), so 1.0 is a run
  that succeeds from the first checkpoint on;
- **transfer ratio**: the arm's area over scratch's (their seed means), with a percentile
  bootstrap interval over paired seeds; above 1 is positive transfer;
- **asymptotic performance**: success at the last checkpoint over scratch's;
- **time to threshold**: the first checkpoint's env steps at which a seed reaches a success
  threshold (:data:`THRESHOLDS`), shown as how many seeds reach it and their median.

Differences are seed-paired, with ``stats.compare``'s intervals and one-sided permutation p (arm
above scratch), the test every other comparison in the report uses.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.comparisons import scratch_for
from dmfbench.analysis.display import fmt, md_text, method_order, p_text, steps_text
from dmfbench.analysis.stats import SEED, compare
from dmfbench.envs import suite_order, task_title

# Success rates a "time to threshold" is read at: the paper's and Table I's working range.
THRESHOLDS = (0.5, 0.8)
BOOTSTRAP = 10_000  # resamples of the paired seeds for the transfer ratio's interval


def _curves(cell: pd.DataFrame, arm: str) -> dict[int, pd.Series]:
    """seed -> success rate indexed by env steps, for one arm of one cell."""
    rows = cell[cell.method == arm]
    return {int(seed): at.set_index("env_steps").success_rate.sort_index()
            for seed, at in rows.groupby("seed")}


def area(curve: pd.Series) -> float:
    """Mean success over the span of ``curve``'s env steps (trapezoids); one point is itself."""
    steps, success = curve.index.to_numpy(dtype=float), curve.to_numpy(dtype=float)
    if steps.size < 2:
        return float(success[0]) if steps.size else float("nan")
    return float(np.trapezoid(success, steps) / (steps[-1] - steps[0]))


def time_to(curve: pd.Series, threshold: float) -> float:
    """Env steps of the first checkpoint at or above ``threshold``; inf when none is."""
    reached = curve[curve >= threshold]
    return float(reached.index[0]) if len(reached) else float("inf")


def _ratio_interval(own: np.ndarray, other: np.ndarray) -> tuple[float, float, float]:
    """mean(own) / mean(other) and its 95% percentile bootstrap interval over paired seeds."""
    if not other.mean() > 0:
        return float("nan"), float("nan"), float("nan")
    ratio = float(own.mean() / other.mean())
    if own.size < 2:
        return ratio, float("nan"), float("nan")
    picks = np.random.default_rng(SEED).integers(0, own.size, size=(BOOTSTRAP, own.size))
    tops, bottoms = own[picks].mean(axis=1), other[picks].mean(axis=1)
    ratios = tops[bottoms > 0] / bottoms[bottoms > 0]
    low, high = np.percentile(ratios, [2.5, 97.5])
    return ratio, float(low), float(high)


def _difference(own: dict[int, float], other: dict[int, float],
                episodes: int | None) -> dict[str, float]:
    result = compare({"cell": own}, {"cell": other}, episodes=episodes)
    nan = float("nan")
    low, high = (result.ci_low, result.ci_high) if result.pairs > 1 else (nan, nan)
    return {"diff": result.difference, "low": low, "high": high, "p": result.p_value}


def transfer_metrics(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per cell and non-scratch arm that shares seeds with its scratch arm."""
    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    rows: list[dict[str, Any]] = []
    for (task, env), cell in frame.groupby(["task", "env"]):
        for arm in method_order(sorted(cell.method.unique())):
            reference = scratch_for(arm)
            if arm == reference:
                continue
            mine, theirs = _curves(cell, arm), _curves(cell, reference)
            seeds = sorted(set(mine) & set(theirs))
            if not seeds:
                continue
            # The checkpoints every paired seed of both arms has: areas over the same span.
            steps = sorted(set.intersection(*(set(c[s].index) for c in (mine, theirs)
                                              for s in seeds)))
            if not steps:
                continue
            row: dict[str, Any] = {"task": task, "env": env, "arm": arm, "scratch": reference,
                                   "seeds": len(seeds), "first_steps": steps[0],
                                   "last_steps": steps[-1]}
            own_area = {s: area(mine[s].loc[steps]) for s in seeds}
            ref_area = {s: area(theirs[s].loc[steps]) for s in seeds}
            row["area"], row["scratch_area"] = (float(np.mean(list(d.values())))
                                                for d in (own_area, ref_area))
            row.update({f"area_{k}": v for k, v in _difference(own_area, ref_area, None).items()})
            row["ratio"], row["ratio_low"], row["ratio_high"] = _ratio_interval(
                np.array([own_area[s] for s in seeds]), np.array([ref_area[s] for s in seeds]))
            for name, at in (("jumpstart", 0), ("final", steps[-1])):
                if at not in steps:
                    row.update({f"{name}_{k}": float("nan") for k in ("diff", "low", "high", "p")})
                    continue
                own = {s: float(mine[s].loc[at]) for s in seeds}
                other = {s: float(theirs[s].loc[at]) for s in seeds}
                row.update({f"{name}_{k}": v for k, v in _difference(own, other, episodes).items()})
            for threshold in THRESHOLDS:
                for who, curves in (("arm", mine), ("scratch", theirs)):
                    times = [time_to(curves[s].loc[steps], threshold) for s in seeds]
                    reached = [t for t in times if np.isfinite(t)]
                    row[f"to{threshold * 100:.0f}_{who}_reached"] = len(reached)
                    row[f"to{threshold * 100:.0f}_{who}_median"] = (float(np.median(reached)) if reached
                                                            else float("nan"))
            rows.append(row)
    return pd.DataFrame(rows)


def _difference_text(row: Any, name: str) -> str:
    diff = getattr(row, f"{name}_diff")
    if not np.isfinite(diff):
        return "no checkpoint 0" if name == "jumpstart" else ""
    low, high = getattr(row, f"{name}_low"), getattr(row, f"{name}_high")
    interval = f" [{low:+.2f}, {high:+.2f}]" if np.isfinite(low) else ""
    return f"{diff:+.2f}{interval}, {p_text(getattr(row, f'{name}_p'), named=False)}"


def _time_text(row: Any, threshold: float) -> str:
    parts = []
    for who in ("arm", "scratch"):
        reached = getattr(row, f"to{threshold * 100:.0f}_{who}_reached")
        median = getattr(row, f"to{threshold * 100:.0f}_{who}_median")
        parts.append(f"{reached}/{row.seeds}" + (f" at {steps_text(int(median))}"
                                                 if reached else ""))
    return " vs ".join(parts)


def transfer_metrics_markdown(metrics: pd.DataFrame) -> str:
    """The metrics as one Markdown table per task."""
    if not len(metrics):
        return "(no arm shares seeds with its from-scratch arm)\n"
    out = []
    for task, rows in metrics.groupby("task", sort=False):
        out += [f"**{task_title(task)}**", "",
                "| cell | arm (vs scratch) | seeds | jumpstart | area: arm vs scratch | "
                "area difference [95% CI], p | transfer ratio [95% CI] | final difference "
                "[95% CI], p | " + " | ".join(f"seeds reaching {t:g} (median env steps): arm "
                                               "vs scratch" for t in THRESHOLDS) + " |",
                "|---|---|---|---|---|---|---|---|" + "---|" * len(THRESHOLDS)]
        for row in rows.itertuples(index=False):
            ratio = fmt(row.ratio, 2) + (f" [{fmt(row.ratio_low, 2)}, {fmt(row.ratio_high, 2)}]"
                                         if np.isfinite(row.ratio_low) else "")
            out.append(
                f"| {row.env} | {md_text(row.arm)} (vs {row.scratch}) | {row.seeds} | "
                f"{_difference_text(row, 'jumpstart')} | {fmt(row.area, 2)} vs "
                f"{fmt(row.scratch_area, 2)} | {_difference_text(row, 'area')} | {ratio} | "
                f"{_difference_text(row, 'final')} | "
                + " | ".join(_time_text(row, t) for t in THRESHOLDS) + " |")
        out.append("")
    return "\n".join(out)


def time_to_threshold(frame: pd.DataFrame) -> pd.DataFrame:
    """One row per cell, arm and seed: the env steps of the first trained checkpoint at or
    above each of :data:`THRESHOLDS` (inf when none is), the best success and where, the last.
    Every arm, scratch included: a pilot of scratch runs asks exactly this (is a target
    learnable within a budget?), and a run that reaches a threshold may fall back below it."""
    rows: list[dict[str, Any]] = []
    cells = sorted(frame.groupby(["task", "env"]), key=lambda c: suite_order(*map(str, c[0])))
    for (task, env), cell in cells:
        for arm in method_order(sorted(cell.method.unique())):
            for seed, curve in sorted(_curves(cell, arm).items()):
                trained = curve[curve.index > 0]
                if trained.empty:
                    continue
                row: dict[str, Any] = {"task": task, "env": env, "arm": arm, "seed": seed}
                for threshold in THRESHOLDS:
                    row[f"to{threshold * 100:.0f}"] = time_to(trained, threshold)
                best = trained.idxmax()  # the first checkpoint of the highest success
                row.update({"best": float(trained[best]), "best_steps": int(best),
                            "last": float(trained.iloc[-1]), "last_steps": int(trained.index[-1])})
                rows.append(row)
    return pd.DataFrame(rows)


def time_to_threshold_markdown(times: pd.DataFrame) -> str:
    """:func:`time_to_threshold` as one Markdown table per task."""
    if not len(times):
        return "(no trained checkpoints)\n"
    out = []
    for task, rows in times.groupby("task", sort=False):
        out += [f"**{task_title(task)}**", "",
                "| cell | arm | seed | " + " | ".join(f"first reaches {t:g}" for t in THRESHOLDS)
                + " | best (at) | last (at) |",
                "|---|---|---|" + "---|" * len(THRESHOLDS) + "---|---|"]
        for row in rows.itertuples(index=False):
            reached = [getattr(row, f"to{t * 100:.0f}") for t in THRESHOLDS]
            out.append(f"| {row.env} | {md_text(row.arm)} | {row.seed} | "
                       + " | ".join(steps_text(int(r)) if np.isfinite(r) else "not within"
                                    for r in reached)
                       + f" | {fmt(row.best, 2)} ({steps_text(row.best_steps)}) | "
                       f"{fmt(row.last, 2)} ({steps_text(row.last_steps)}) |")
        out.append("")
    return "\n".join(out)


__all__ = ["THRESHOLDS", "area", "time_to", "time_to_threshold", "time_to_threshold_markdown",
           "transfer_metrics", "transfer_metrics_markdown"]
