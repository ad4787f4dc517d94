"""Arms compared seed by seed: any two arms in every cell and checkpoint (``dmfbench compare``),
and every arm against scratch, TL and the method it varies (the report's "Every arm" section).
Both pair the seeds two arms have in common and test with ``stats.compare``, the verdicts' test.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.display import fmt, method_order, p_text
from dmfbench.analysis.results import ResultsError, load_results, select
from dmfbench.analysis.stats import compare, mean_ci, on_common_seeds
from dmfbench.envs import task_title
from dmfbench.experiments.arms import arm_label


def _base_method(label: str) -> str:
    """``dmf3-mgr [dmf_head=primitive]`` -> ``dmf3-mgr``: the method an ablation varies."""
    return label.split(" [", 1)[0]


def scratch_for(label: str) -> str:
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

    paired = on_common_seeds({"cell": own}, {"cell": other})
    nan = float("nan")
    if not paired[0]:
        return {"seeds": 0, "diff": nan, "low": nan, "high": nan, "p": nan}
    result = compare(*paired, episodes=episodes)
    # One pair has no seed-to-seed spread: no interval (the p is then 0.5 or 1).
    low, high = (result.ci_low, result.ci_high) if result.pairs > 1 else (nan, nan)
    return {"seeds": result.pairs, "diff": result.difference, "low": low, "high": high,
            "p": result.p_value}


def compare_arms(frame: pd.DataFrame, arm: str, reference: str) -> pd.DataFrame:
    """``arm`` against ``reference`` (two labels of ``frame``) in every cell both have, at every
    checkpoint: their seed means, the paired difference, its 95% interval and the one-sided
    permutation p (arm > reference) on the seeds both have. Where a task has two or more such
    cells, a row ``env == "pooled"`` per checkpoint tests them together, cells as strata (the
    verdicts' test: in one cell three seeds cannot reach p < 0.125, three cells of three can)."""

    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    rows = []
    pooled: dict[tuple[str, int], dict[str, tuple[Mapping[int, float], Mapping[int, float]]]] = {}
    for (task, env, label), at in frame.groupby(["task", "env", "label"]):
        own, other = _by_seed(at, arm)["cell"], _by_seed(at, reference)["cell"]
        pair = _paired_difference(own, other, episodes)
        if not pair["seeds"]:
            continue
        mine, theirs = (cells["cell"] for cells in on_common_seeds({"cell": own},
                                                                     {"cell": other}))
        pooled.setdefault((task, int(label)), {})[env] = (mine, theirs)
        _, ref_low, ref_high = mean_ci(np.array(list(theirs.values())), episodes=episodes)
        rows.append({"task": task, "env": env, "cells": 1, "checkpoint": int(label),
                     "env_steps": int(at.env_steps.max()), "seeds": pair["seeds"],
                     "seed_list": ",".join(map(str, mine)),
                     "arm": float(np.mean(list(mine.values()))),
                     "reference": float(np.mean(list(theirs.values()))),
                     **{k: v for k, v in pair.items() if k != "seeds"},
                     "reference_low": ref_low, "reference_high": ref_high,
                     "identical": sum(mine[s] == theirs[s] for s in mine)})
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
                     "p": result.p_value, "reference_low": float("nan"),
                     "reference_high": float("nan"),
                     "identical": sum(o[s] == r[s] for o, r in cells.values() for s in o)})
    return pd.DataFrame(rows)


@dataclass(frozen=True)
class ArmComparison:
    """Two arms compared (:func:`compare_arms`'s rows); ``reference_results`` is the folder the
    reference was read from when it is not the arm's."""

    profile: str
    arm: str
    reference: str
    rows: pd.DataFrame
    reference_results: Path | None = None


def _label_in(frame: pd.DataFrame, text: str, profile: str, results: Path) -> str:
    """The label of an arm written as on the command line, checked against a folder's runs."""
    label = arm_label(text, profile)
    present = sorted(frame.method.unique())
    if label not in present:
        raise ResultsError(f"no complete runs of {label!r} in {results} (profile {profile}); "
                           f"present: {'; '.join(present)}")
    return label


def compare_results(results: Path, arm: str, reference: str, profile: str | None = None,
                    reference_results: Path | None = None) -> ArmComparison:
    """Read ``results`` and compare two arms written as on the command line (``grid
    --methods``); a one-line error names an arm with no complete runs and lists those present.

    With ``reference_results`` the reference is read from that folder instead, so one arm can
    be set against itself run elsewhere (a rerun on another CPU against the shipped records):
    the same seeds pair, and the rows say how many seeds gave identical success and whether the
    arm's mean falls inside the reference's 95% interval."""
    frame, profile = select(load_results(results), profile)
    arm_label_ = _label_in(frame, arm, profile, results)
    other = frame if reference_results is None else \
        select(load_results(reference_results), profile)[0]
    ref_label = _label_in(other, reference, profile, reference_results or results)
    # Tagged apart, so that an arm compared with itself (run elsewhere) stays two arms.
    mine = frame[frame.method == arm_label_].assign(method="arm")
    theirs = other[other.method == ref_label].assign(method="reference")
    rows = compare_arms(pd.concat([mine, theirs], ignore_index=True), "arm", "reference")
    if rows.empty:
        where = results if reference_results is None else f"{results} and {reference_results}"
        raise ResultsError(f"{arm_label_!r} and {ref_label!r} share no cell and seed in {where}")
    return ArmComparison(profile, arm_label_, ref_label, rows, reference_results)


def arm_comparisons(frame: pd.DataFrame) -> pd.DataFrame:
    """Every arm (method or ablation label) of every cell at its first and last checkpoints,
    against the from-scratch arm of its reward, a DMF arm also against TL of its reward, and an
    ablation against the method it varies: the difference of seed means, its 95% interval and
    the one-sided permutation p (arm > reference) on the seeds both have."""
    rows = []
    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    for (task, env), cell in frame.groupby(["task", "env"]):
        labels = sorted(int(c) for c in cell.label.unique())
        for arm in method_order(sorted(cell.method.unique())):
            for checkpoint in dict.fromkeys((labels[0], labels[-1])):
                at = cell[cell.label == checkpoint]
                own = _by_seed(at, arm)["cell"]
                if not own:
                    continue
                mean, low, high = mean_ci(np.array(list(own.values())), episodes=episodes)
                row: dict[str, Any] = {"task": task, "env": env, "arm": arm,
                                       "checkpoint": checkpoint, "seeds": len(own),
                                       "success": mean, "ci_low": low, "ci_high": high}
                for column, reference in (("scratch", scratch_for(arm)),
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
            return f"{diff:+.2f} ({paired}), {p_text(p)}"
        return (f"{diff:+.2f} [{getattr(row, f'vs_{column}_low'):+.2f}, "
                f"{getattr(row, f'vs_{column}_high'):+.2f}] ({paired}), {p_text(p)}")

    out = []
    for (task, env), cell in arms.groupby(["task", "env"], sort=False):
        out += [f"**{task_title(task)} {env}**", "",
                "| arm | checkpoint | seeds | success [95% CI] | vs scratch: difference "
                "[95% CI], p | vs TL (DMF arms) | vs the method it varies |",
                "|---|---|---|---|---|---|---|"]
        for row in cell.itertuples(index=False):
            out.append(f"| {row.arm} | {row.checkpoint} | {row.seeds} | {fmt(row.success, 2)} "
                       f"[{fmt(row.ci_low, 2)}, {fmt(row.ci_high, 2)}] | "
                       f"{versus(row, 'scratch')} | {versus(row, 'transfer')} | "
                       f"{versus(row, 'method')} |")
        out.append("")
    return "\n".join(out)


__all__ = ["ArmComparison", "arm_comparisons", "arms_markdown", "compare_arms",
           "compare_results"]
