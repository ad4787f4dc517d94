"""What results cost: per arm, the runs, env steps and hours of training behind them, and the
CPUs the records name (the report's ``compute.md``)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.display import fmt, md_text, method_order
from dmfbench.experiments.arms import ablation_label
from dmfbench.experiments.provenance import cpu_label, names_core


def compute_table(runs: list[dict[str, Any]], primitives: list[dict[str, Any]]) -> pd.DataFrame:
    """What the results cost: per arm (and for the primitives), runs, env steps, hours of
    training (each run's recorded wall time, summed: one process and one torch thread per run,
    so about core-hours; time spent waiting for a shared core is included) and the median
    env steps per second of a run, with the CPUs the records name and whether every record
    names its CPU's core."""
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
                     "cpus": "; ".join(cpus),
                     "cores_named": all(names_core(r.get("host")) for r in groups[name])})
    return pd.DataFrame(rows, columns=["arm", "runs", "env_steps", "hours", "steps_per_s", "cpus",
                                       "cores_named"])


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
    if not table.cores_named.all():
        lines += ["", "A CPU shown by its model name alone comes from records made before they "
                  "named the core: one model name can stand for several cores (a VM's \"AMD "
                  "EPYC\" has been a Zen 2, a Zen 3, a Zen 4 and a Zen 5), and their speeds "
                  "differ."]
    return "\n".join(lines) + "\n"
