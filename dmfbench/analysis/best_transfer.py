"""Fusion against transfer from the best primitive: the baseline a fusion of several primitives
must beat to be worth its cost.

Which primitive is best for a target is read from the records themselves: a TL arm's policy at
checkpoint 0 is its source primitive, untouched, so the TL arm that starts highest (its mean over
seeds) is transfer from the primitive with the highest zero-shot success on that target. In a
cell with TL from two or more primitives (``tl-mgr`` and ``tl-mgr [tl_source=p2]``), every fusion
arm (a ``dmf`` method) of the same reward is judged against it, seed by seed, on the area under
the success curve (each seed's success averaged over the trained checkpoints), by the rule of the
paper's claims (:mod:`dmfbench.analysis.verdicts`): the claim "this fusion beats TL from the best
primitive" is *not enough data* where the seed pairs cannot reach p <= ALPHA, *supported* at
p <= ALPHA (one-sided sign-flip test), *no difference measurable* where both arms stay at the
floor at every checkpoint, *contradicted* where TL from the best is ahead at p <= ALPHA, else
*not supported*.

An arm that takes one primitive's network (TL's source, DMF's first primitive for its critic or
its exact head) had to be told which one; where that is not the default first primitive, the
table says so: a fusion that must be told the best primitive has not shown it can choose.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.comparisons import scratch_for
from dmfbench.analysis.display import fmt, method_order, p_text
from dmfbench.analysis.stats import ALPHA, compare, on_common_seeds
from dmfbench.analysis.verdicts import (
    CONTRADICTED,
    FLOOR,
    NO_DATA,
    NO_DIFFERENCE,
    NOT_SUPPORTED,
    SUPPORTED,
)
from dmfbench.envs import primitives, task_title
from dmfbench.rl.config import get_profile
from dmfbench.rl.methods import parse_arm

_TL_METHODS = ("tl", "tl-mgr")


def _options(label: str) -> tuple[str, dict[str, str]]:
    name, options = parse_arm(label)
    return name, dict(option.split("=", 1) for option in options)


def _is_full_transfer(label: str) -> bool:
    """TL of the whole agent from one primitive, with nothing else changed."""
    name, options = _options(label)
    return name in _TL_METHODS and set(options) <= {"tl_source"}


def _reward(label: str) -> str:
    """The arm's reward, named by its from-scratch arm (``comparisons.scratch_for``)."""
    return "mgr" if scratch_for(label) == "ddpg-her-mgr" else "sparse"


def first_primitive(task: str) -> str:
    """The primitive an arm takes unless told another: the task's first."""
    return primitives(task)[0].name


def draws_on(label: str, task: str, profile: str) -> str:
    """The primitive whose network an arm takes as it is, or "" for an arm that takes none or
    fuses them all: TL's source (the profile's unless the label names one); DMF's first
    primitive (the task's first unless the label orders them) where its critic or head comes
    from it."""
    name, options = _options(label)
    if name in _TL_METHODS:
        return options.get("tl_source", get_profile(profile).tl_source)
    takes_one = options.get("dmf_critic_init") == "primitive" or options.get("dmf_head") == "exact"
    if name.startswith("dmf") and takes_one:
        return options.get("primitives", first_primitive(task)).split(",")[0]
    return ""


def best_transfer(start: pd.DataFrame) -> dict[tuple[str, str, str], str]:
    """(task, env, reward) -> the full-TL arm that starts highest, where a cell has TL from two
    or more primitives (checkpoint 0 rows; a tie goes to the arm listed first)."""
    best = {}
    for (task, env), cell in start.groupby(["task", "env"]):
        starts = cell[cell.method.map(_is_full_transfer)].groupby("method").success_rate.mean()
        for reward in ("mgr", "sparse"):
            arms = [m for m in method_order(list(starts.index)) if _reward(m) == reward]
            if len(arms) >= 2:
                best[(task, env, reward)] = max(arms, key=lambda m: starts[m])
    return best


def _auc(frame: pd.DataFrame, arm: str) -> dict[int, float]:
    rows = frame[frame.method == arm]
    return {int(s): float(v) for s, v in rows.groupby("seed").success_rate.mean().items()}


def fusion_against_best_transfer(frame: pd.DataFrame, start: pd.DataFrame) -> pd.DataFrame:
    """Every fusion arm against TL from the best primitive of its cell and reward: the area
    under the curve of each, their paired difference with its 95% interval, the one-sided p
    either way, the verdict, and the first and last trained checkpoints' differences."""
    episodes = int(frame["eval_episodes"].max()) if len(frame) else None
    rows: list[dict[str, Any]] = []
    for (task, env, reward), reference in best_transfer(start).items():
        cell = frame[(frame.task == task) & (frame.env == env)]
        labels = sorted(int(c) for c in cell.label.unique())
        starts = start[(start.task == task) & (start.env == env)]
        arms = [m for m in method_order(sorted(cell.method.unique()))
                if m.startswith("dmf") and _reward(m) == reward]
        profile = str(cell.profile.iloc[0])
        for arm in arms:
            own, other = on_common_seeds({env: _auc(cell, arm)}, {env: _auc(cell, reference)})
            pairs = len(own.get(env, {}))
            row: dict[str, Any] = {"task": task, "env": env, "arm": arm,
                                   "arm_draws_on": draws_on(arm, task, profile),
                                   "best_transfer": reference,
                                   "best_draws_on": draws_on(reference, task, profile),
                                   "first_primitive": first_primitive(task), "seeds": pairs,
                                   "first": labels[0], "last": labels[-1]}
            row["start_arm"] = float(starts[starts.method == arm].success_rate.mean())
            row["start_best"] = float(starts[starts.method == reference].success_rate.mean())
            for which, label in (("first", labels[0]), ("last", labels[-1])):
                at = cell[cell.label == label]
                a, b = on_common_seeds({env: _auc(at, arm)}, {env: _auc(at, reference)})
                row[f"diff_{which}"] = (float(np.mean([a[env][s] - b[env][s] for s in a[env]]))
                                        if a else float("nan"))
            if not pairs:
                rows.append({**row, "verdict": NO_DATA})
                continue
            ahead = compare(own, other, episodes=episodes)
            behind = compare(other, own, episodes=episodes)
            row.update({"auc_arm": float(np.mean(list(own[env].values()))),
                        "auc_best": float(np.mean(list(other[env].values()))),
                        # One pair has no seed-to-seed spread: no interval.
                        "diff": ahead.difference,
                        "low": ahead.ci_low if pairs > 1 else float("nan"),
                        "high": ahead.ci_high if pairs > 1 else float("nan"),
                        "p_arm_ahead": ahead.p_value, "p_best_ahead": behind.p_value})
            at_floor = cell[cell.method.isin([arm, reference])].groupby(
                ["method", "label"]).success_rate.mean().max() <= FLOOR
            # The claims' order: a test that cannot decide, then support, then the floor (no
            # budget to tell), then the opposite.
            if ahead.min_p_value > ALPHA:
                verdict = NO_DATA
            elif ahead.p_value <= ALPHA:
                verdict = SUPPORTED
            elif at_floor:
                verdict = NO_DIFFERENCE
            elif behind.p_value <= ALPHA:
                verdict = CONTRADICTED
            else:
                verdict = NOT_SUPPORTED
            rows.append({**row, "verdict": verdict})
    return pd.DataFrame(rows)


def _signed(value: float) -> str:
    return f"{value:+.2f}" if np.isfinite(value) else "–"


def _source_text(primitive: str, first: str) -> str:
    if not primitive:
        return "none (fuses all)"
    return primitive if primitive == first else f"{primitive} (told)"


def best_transfer_markdown(table: pd.DataFrame) -> str:
    """One Markdown table per cell: each fusion arm against TL from the best primitive."""
    out = []
    for (task, env), cell in table.groupby(["task", "env"], sort=False):
        first = cell.iloc[0]
        out += [f"**{task_title(task)} {env}**: TL from the best primitive is "
                f"`{first.best_transfer}` (starts at {fmt(first.start_best, 2)}; takes "
                f"{_source_text(first.best_draws_on, first.first_primitive)})", "",
                f"| fusion arm | takes one primitive's network | seeds | start | area under the "
                f"curve, arm / best TL | difference [95% CI] | p (arm ahead) | p (best TL "
                f"ahead) | at checkpoint {first['first']} | at {first['last']} | verdict |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for row in cell.itertuples(index=False):
            if not row.seeds:
                source = _source_text(row.arm_draws_on, row.first_primitive)
                out.append(f"| {row.arm} | {source} | 0 | | | | | | | | {row.verdict} |")
                continue
            out.append(
                f"| {row.arm} | {_source_text(row.arm_draws_on, row.first_primitive)} | "
                f"{row.seeds} | "
                f"{fmt(row.start_arm, 2)} | {fmt(row.auc_arm, 2)} / {fmt(row.auc_best, 2)} | "
                f"{row.diff:+.2f} [{_signed(row.low)}, {_signed(row.high)}] | "
                f"{p_text(row.p_arm_ahead, named=False)} | "
                f"{p_text(row.p_best_ahead, named=False)} | "
                f"{row.diff_first:+.2f} | {row.diff_last:+.2f} | {row.verdict} |")
        out.append("")
    return "\n".join(out)


__all__ = ["best_transfer", "best_transfer_markdown", "draws_on", "first_primitive",
           "fusion_against_best_transfer"]
