"""``dmfbench primitives ...``: train, list and measure the primitive library."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from dmfbench.cli.app import console, primitives_app
from dmfbench.cli.options import (
    GridEnvs,
    JsonOpt,
    OldOutOpt,
    OldResultsOpt,
    OutOpt,
    ProfileOpt,
    ReadOpt,
    ResumeOpt,
    SeedsOpt,
    SetOpt,
    TaskOpt,
    VariantsOpt,
    Workers,
    _add_row,
    _load_variants,
    _parse_seeds,
    _renamed,
    _split_list,
    _table,
    log_line,
    user_errors,
)
from dmfbench.cli.runs import _run_jobs_cli
from dmfbench.experiments.exits import ExitCode


@primitives_app.command("train")
@user_errors
def primitives_train(task: TaskOpt = "push",
                     seeds: SeedsOpt = "1",
                     profile: ProfileOpt = "smoke",
                     out: OutOpt = Path("results"), old_results: OldResultsOpt = None,
                     workers: Workers = None,
                     resume: ResumeOpt = True,
                     overrides: SetOpt = None,
                     variants: VariantsOpt = None) -> None:
    """Train a model on every primitive variant of a task for each seed (missing ones only),
    under the same locks and records as a grid.

    Example: dmfbench primitives train --task push --profile quick --seeds 3
    """
    from dmfbench.envs import primitives as primitive_variants
    from dmfbench.experiments.grid import plan_primitives
    from dmfbench.rl.config import apply_overrides, get_profile

    out = _renamed(out, old_results, "--results", "-o/--out")
    _load_variants(variants)
    config = apply_overrides(get_profile(profile), overrides or [])
    names = [v.name for v in primitive_variants(task)]
    jobs = plan_primitives(out, task, names, profile, _parse_seeds(seeds), config,
                           [str(variants.resolve())] if variants else [])
    outcomes = _run_jobs_cli(jobs, out, workers, "local", None, 0.0, "driver", 1, resume)
    for outcome in outcomes:
        typer.echo(f"{outcome.state:>8} {outcome.job.folder}")
    if any(o.state == "failed" for o in outcomes):
        raise typer.Exit(int(ExitCode.FAILED))


@primitives_app.command("list")
@user_errors
def primitives_list(results: ReadOpt = Path("results"), old_out: OldOutOpt = None,
                    as_json: JsonOpt = False) -> None:
    """List the primitives in the library under the results folder.

    Example: dmfbench primitives list --results results
    """
    from dmfbench.analysis.display import steps_text
    from dmfbench.experiments.primitives import list_library

    out = _renamed(results, old_out, "-o/--out", "-r/--results")
    rows = list_library(out)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    if not rows:
        typer.echo(f"no primitives under {out / 'primitives'}")
        return
    table = _table(f"primitives in {out / 'primitives'}")
    # Short cells, so a row fits one line of an 80-column terminal. "until": the budget alone,
    # or the competence rule's success and whether the run met it before its step cap.
    # The state only while some primitive is not done.
    states = any(r["status"] != "done" for r in rows)
    for col in ("primitive", "profile", *(("state",) if states else ()), "env steps", "success",
                "until", "key"):
        table.add_column(col, overflow="fold")
    for r in rows:
        success = "" if r["final_success"] is None else f"{r['final_success']:.2f}"
        until = "budget" if r["until_success"] is None else f"{r['until_success']:.2f}"
        if r["competent"] is not None:
            until += ", met" if r["competent"] else ", not met"
        steps = "" if r["env_steps"] is None else steps_text(int(r["env_steps"]))
        _add_row(table, f"{r['task']}/{r['variant']} s{r['seed']}", r["profile"],
                 *((r["status"],) if states else ()), steps, success, until, r["key"])
    console.print(table)


@primitives_app.command("zero-shot")
@user_errors
def primitives_zero_shot(results: ReadOpt = Path("results"), task: TaskOpt = "push",
                         envs: GridEnvs = None,
                         episodes: Annotated[int, typer.Option(
                             "--episodes", "-n", help="episodes per primitive and target")] = 100
                         ) -> None:
    """Evaluate every primitive in the library on each target before any training there (the
    transfer matrix) and record it in the results folder, where `report` reads it.

    Example: dmfbench primitives zero-shot -r results/quick --task push -n 100
    """
    from dmfbench.experiments.transfer import matrix_markdown
    from dmfbench.experiments.zero_shot import measure

    targets = _split_list(envs, ["env-1", "env-2", "env-3"], "--envs")
    if not 1 <= episodes <= 10_000:
        raise ValueError(f"--episodes {episodes}: give 1 to 10,000")
    path = measure(results, task, targets, episodes, log=log_line)
    typer.echo(matrix_markdown(results) or "")
    typer.echo(f"recorded in {path}")
