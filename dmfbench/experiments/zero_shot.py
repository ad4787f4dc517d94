"""Measuring the transfer matrix (``dmfbench primitives zero-shot``): each complete primitive's
deterministic policy on every target variant before any training there.

The records' layout and reading are :mod:`dmfbench.experiments.transfer`'s.
"""

from __future__ import annotations

import json
import platform
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pandas as pd

from dmfbench.experiments.evaluate import evaluate_run
from dmfbench.experiments.provenance import code_version, host_cpu
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.transfer import COLUMNS, FOLDER, META, TABLE, _meta, read
from dmfbench.rl.training import EVAL_SEED_BASE
from dmfbench.safe_io import atomic_write_text, make_dir


def measure(results: Path, task: str, envs: Sequence[str], episodes: int = 100,
            log: Callable[[str], None] = lambda _: None) -> Path:
    """Evaluate every complete primitive of ``task`` in ``results``' library on ``envs`` and
    write the matrix's records; returns the table's path. Rows of other tasks, and of this
    task's other targets, already recorded are kept, each target with the record of how it
    was measured."""
    version = code_version()  # the code that measures: read before, not after, the minutes
    folders = sorted(p.parent for p in (results / "primitives" / task).glob("*/*/config.json")
                     if RunFolder(p.parent).is_complete(need_model=True))
    if not folders:
        raise ValueError(f"no complete {task} primitives with weights under "
                         f"{results / 'primitives' / task} to evaluate")
    rows = []
    for folder in folders:
        record = RunFolder(folder).read_record()
        for env in envs:
            result = evaluate_run(folder, env, episodes, True, EVAL_SEED_BASE)
            rows.append({"task": task, "primitive": record["env"], "seed": record["seed"],
                         "key": folder.name, "env": env, "episodes": episodes,
                         "success_rate": round(result.success_rate, 6),
                         "sparse_return": round(result.mean("sparse_return"), 6),
                         "mgr_return": round(result.mean("mgr_return"), 6)})
            log(f"{task}/{record['env']} s{record['seed']} ({folder.name}) on {env}: success "
                f"{result.success_rate:.2f}")
    table = pd.DataFrame(rows, columns=list(COLUMNS))
    earlier = read(results)
    if earlier is not None:
        kept = earlier[(earlier.task != task) | ~earlier.env.isin(list(envs))]
        table = pd.concat([kept, table], ignore_index=True)
    table = table.sort_values(["task", "primitive", "seed", "key", "env"]).reset_index(drop=True)
    out = make_dir(results / FOLDER, results)
    meta = _meta(results)
    measurement = {
        "what": "each primitive's success on each target variant before any training there",
        "episodes": episodes, "episode_seeds": f"{EVAL_SEED_BASE}..{EVAL_SEED_BASE + episodes - 1}",
        "deterministic": True, "code_version": version,
        "host": {**host_cpu(), "machine": platform.machine()},
        "measured_at": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    # How each target still in the table was measured: earlier measurements keep the targets
    # this one did not measure again (a record without "envs" measured all the task's rows).
    found = meta.get(task)
    earlier_task: dict[str, Any] = found if isinstance(found, dict) else {}
    history = [m for m in earlier_task.get("measurements", [earlier_task] if earlier_task else [])
               if isinstance(m, dict)]
    remaining = set(table[table.task == task].env) - set(envs)
    kept_history = []
    for old in history:
        old_envs = old.get("envs") or sorted(set(earlier[earlier.task == task].env)
                                             if earlier is not None else [])
        still = [e for e in old_envs if e in remaining]
        if still:
            kept_history.append({**{k: v for k, v in old.items() if k != "measurements"},
                                 "envs": still})
    meta[task] = {**measurement, "envs": sorted(envs),
                  "measurements": [*kept_history, {**measurement, "envs": sorted(envs)}]}
    atomic_write_text(out / TABLE, table.to_csv(index=False, lineterminator="\n"))
    atomic_write_text(out / META, json.dumps(meta, indent=2, sort_keys=True))
    return out / TABLE
