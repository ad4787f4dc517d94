"""Training commands: ``run``, ``grid``, ``status``, ``demo``, ``reproduce``."""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.table import Table

from dmfbench.cli.app import app, console, err_console
from dmfbench.cli.options import (
    Address,
    AlgoOpt,
    Backend,
    CellsOpt,
    ConfigOpt,
    DryRunOpt,
    GpusPerRun,
    GridAlgos,
    GridEnvs,
    GridMethods,
    GridPrimitives,
    GridTasks,
    JsonOpt,
    MethodOpt,
    OldOutOpt,
    OldResultsOpt,
    OrderOpt,
    OutOpt,
    PrimitivesFromOpt,
    ProfileOpt,
    ReadOpt,
    ResumeOpt,
    RetriesOpt,
    SeedsOpt,
    SetOpt,
    Storage,
    TaskOpt,
    VariantsOpt,
    Workers,
    _add_row,
    _load_variants,
    _overrides,
    _parse_seeds,
    _print_report,
    _renamed,
    _split_list,
    _table,
    log_line,
    plain,
    user_errors,
)
from dmfbench.envs.tasks import paper_tasks
from dmfbench.experiments.exits import ExitCode

if TYPE_CHECKING:  # imported where used, so that `dmfbench --help` starts fast
    from dmfbench.experiments.grid import GridSpec
    from dmfbench.experiments.jobs import Job, Outcome
    from dmfbench.experiments.rundir import CheckpointResult
    from dmfbench.experiments.status import StatusSummary


def _progress_runner(func: Callable[[Callable[[str, int, int], None]], Any]) -> Any:
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("env steps"), TimeElapsedColumn(), TextColumn("ETA"),
                  TimeRemainingColumn(), console=err_console, transient=False,
                  disable=not err_console.is_terminal) as progress:
        bars: dict[str, Any] = {}

        def hook(label: str, steps: int, total: int) -> None:
            if label not in bars:
                bars[label] = progress.add_task(label, total=total)
            progress.update(bars[label], completed=steps)

        return func(hook)


def _print_checkpoints(title: str, rows: list[CheckpointResult]) -> None:
    table = Table(title=plain(title))
    for col in ("checkpoint", "env steps", "success", "return (sparse)", "return (MGR)",
                "env steps/s"):
        table.add_column(col, justify="right")
    for r in rows:
        _add_row(table, r.label, r.env_steps, f"{r.success_rate:.3f}", f"{r.sparse_return:.1f}",
                 f"{r.mgr_return:.1f}", f"{r.steps_per_s:.0f}")
    console.print(table)


@app.command("run")
@user_errors
def run_command(
    method: MethodOpt,
    task: TaskOpt = "push",
    env: Annotated[str, typer.Option("--env", "-e", help="variant, e.g. env-1")] = "env-1",
    seed: Annotated[int, typer.Option("--seed", "-s", help="seed of training (0..2**31-1)")] = 0,
    profile: ProfileOpt = "smoke",
    out: OutOpt = Path("results"),
    old_results: OldResultsOpt = None,
    overrides: SetOpt = None,
    algo: AlgoOpt = None,
    primitives: Annotated[str | None, typer.Option(
        "--primitives", help="comma-separated primitives for TL/DMF, e.g. p1,p3")] = None,
    primitives_from: PrimitivesFromOpt = None,
    resume: ResumeOpt = True,
    config_file: ConfigOpt = None,
    variants: VariantsOpt = None,
    dry_run: DryRunOpt = False,
) -> None:
    """Train one method on one variant, evaluated at the profile's checkpoints (Table I's
    50/100/150/200 unless --set checkpoints=... says otherwise). The primitives a TL or DMF
    run needs are taken from the results folder's library, copied from --primitives-from or
    the shipped results/quick, or trained first (the plan says which, and what it costs).

    Example: dmfbench run --method dmf3-mgr --task push --env env-1 --profile smoke
    """
    from dmfbench.experiments.grid import plan_run
    from dmfbench.experiments.primitives import libraries
    from dmfbench.experiments.runs import execute
    from dmfbench.experiments.spec import make_spec

    out = _renamed(out, old_results, "--results", "-o/--out")
    _load_variants(variants)
    names = _split_list(primitives, [], "--primitives") if primitives is not None else None
    options = [*([f"algo={algo}"] if algo else []), *_overrides(config_file, overrides)]
    spec = make_spec(method, task, env, seed, profile, options, names)
    found = libraries(out, primitives_from or [])
    jobs = plan_run(spec, out, found)
    if _show_plan(jobs, out, 1, dry_run, found, always=False, resume=resume):
        return
    folder, rows = _progress_runner(lambda hook: execute(spec, out, hook, log=log_line,
                                                         resume=resume, jobs=jobs))
    _print_checkpoints(f"{method} on {task}/{env}, seed {seed}, profile {profile}", rows)
    typer.echo(f"results in {folder}")


def _grid_spec(methods: str | None, tasks: str | None, envs: str | None, seeds: str,
               profile: str, overrides: list[str] | None, variants: Path | None,
               algos: str | None = None, primitives: str | None = None,
               order: str = "cell", out: Path = Path("results"),
               primitives_from: Sequence[Path] = ()) -> GridSpec:
    from dmfbench.experiments.grid import GridSpec
    from dmfbench.experiments.primitives import libraries
    from dmfbench.rl.methods import TABLE_METHODS, split_arms

    _load_variants(variants)
    return GridSpec(methods=split_arms(methods) if methods is not None else list(TABLE_METHODS),
                    algos=_split_list(algos, [], "--algos"),
                    primitives=_split_list(primitives, [], "--primitives") or None,
                    tasks=_split_list(tasks, paper_tasks(), "--tasks"),
                    envs=_split_list(envs, ["env-1", "env-2", "env-3"], "--envs"),
                    seeds=_parse_seeds(seeds), profile=profile, overrides=overrides or [],
                    variants_files=[str(variants.resolve())] if variants else [], order=order,
                    libraries=libraries(out, primitives_from))


def _run_grid_cli(grid: GridSpec, out: Path, workers: int | None, backend: str, address: str | None,
                  gpus_per_run: float, storage: str, retries: int, resume: bool,
                  dry_run: bool = False) -> list[Outcome]:

    from dmfbench.experiments.backends import check_backend_options
    from dmfbench.experiments.grid import plan

    # Before any plan is printed, dry run or not.
    check_backend_options(backend, workers, gpus_per_run, storage, retries, address)
    jobs = plan(grid, out)
    if _show_plan(jobs, out, workers or os.cpu_count() or 1, dry_run, grid.libraries,
                  resume=resume):
        return []
    return _run_jobs_cli(jobs, out, workers, backend, address, gpus_per_run, storage, retries,
                         resume)


def _show_plan(jobs: list[Job], out: Path, workers: int, dry_run: bool,
               libraries: Sequence[Path] = (), always: bool = True, resume: bool = True) -> bool:
    """Print what a plan trains and costs: every job on a dry run (then True: train nothing);
    otherwise the estimate (``always``, or when primitives are to be trained or copied), and a
    warning for each primitive that overrides re-key."""
    from dmfbench.experiments.grid import estimate, rekeyed_primitives

    cost = estimate(jobs, out, workers, resume)
    rekeyed = rekeyed_primitives(jobs, out, libraries)
    if dry_run:
        typer.echo(f"plan: {cost}")
        for job in jobs:
            state = ("complete" if job.is_complete() else
                     f"copied from {job.copy_from}" if job.copy_from else "to train")
            typer.echo(f"  {job.kind:<9} {job.spec.task}/{job.spec.env} {job.label} "
                       f"s{job.spec.seed}: {job.spec.config.checkpoint_steps()[-1]:,} env steps, "
                       f"{state}  {job.folder}")
    elif always or any(j.kind == "primitive" and not j.is_complete() for j in jobs):
        err_console.print(f"plan: {cost}", highlight=False)
    for job in rekeyed:
        err_console.print(
            f"warning: primitive {job.spec.task}/{job.spec.env} s{job.spec.seed} will be trained "
            "anew: the overrides change the primitives' recipe, and the library holds it for the "
            "profile's own; to keep it, set only run options (primitive_set holds the "
            "primitives' own)", highlight=False)
    return dry_run


# Where stderr is not a terminal (a log file, CI), the bar cannot redraw: a plain line this
# often says how far the grid is instead.
LOG_PROGRESS_EVERY_S = 60.0


def _progress_log(jobs: int, finished: Callable[[], int]) -> Callable[[int, int], None]:
    """A progress hook that, when stderr is not a terminal, prints ``progress: jobs 2/5, env
    steps 30,000/75,000, elapsed 3:10, ETA 5:00`` once every :data:`LOG_PROGRESS_EVERY_S`."""
    import time

    from dmfbench.experiments.jobs import RecentRate

    start = time.monotonic()
    last = {"at": start, "steps": -1}
    # The rate counts only the steps trained since this grid began (a resumed run reports the
    # steps its snapshot holds at once, and counting them would promise an ETA of minutes),
    # over the last half hour: a grid paused for a while (kill -STOP) is not slow ever after.
    rate = RecentRate(window_s=1800.0)

    def clock(seconds: float) -> str:
        minutes, secs = divmod(int(seconds), 60)
        return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"

    def hook(done: int, total: int) -> None:
        now = time.monotonic()
        speed = rate.update(done, now)
        if err_console.is_terminal or now - last["at"] < LOG_PROGRESS_EVERY_S or \
                done == last["steps"]:
            return
        last.update(at=now, steps=done)
        elapsed = now - start
        eta = clock((total - done) / speed) if speed > 0 else "unknown"
        err_console.print(f"progress: jobs {finished()}/{jobs}, env steps {done:,}/{total:,}, "
                          f"elapsed {clock(elapsed)}, ETA {eta}", highlight=False)

    return hook


def _run_jobs_cli(jobs: list[Job], out: Path, workers: int | None, backend: str,
                  address: str | None, gpus_per_run: float, storage: str, retries: int,
                  resume: bool) -> list[Outcome]:

    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from dmfbench.experiments.backends import make_backend
    from dmfbench.experiments.grid import planned_learner, run_grid
    from dmfbench.experiments.rundir import refuse_inside_run
    from dmfbench.experiments.status import running_grid
    from dmfbench.safe_io import ensure_writable

    refuse_inside_run(out, "-o")
    ensure_writable(out)
    runner = make_backend(backend, workers, address, gpus_per_run, storage)
    err_console.print(f"grid: {len(jobs)} jobs ({sum(j.kind == 'primitive' for j in jobs)} "
                      f"primitives) on {backend} with {runner.workers} workers")
    with Progress(TextColumn("grid"), BarColumn(), TextColumn("{task.percentage:>3.0f}%"),
                  TextColumn("jobs {task.fields[finished]}/{task.fields[jobs]}"),
                  TextColumn("env steps {task.completed:.0f}/{task.total:.0f}"),
                  TextColumn("elapsed"), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=err_console) as progress, \
            running_grid(jobs, out, learner_of=planned_learner):
        bar = progress.add_task("grid", total=sum(j.spec.config.checkpoint_steps()[-1]
                                                  for j in jobs), finished=0, jobs=len(jobs))
        finished = {"n": 0}

        def event(state: str, job: Job, detail: str) -> None:
            name = plain(job.name)  # an arm's [options] are text, not rich markup
            if state in ("done", "skipped", "failed"):
                finished["n"] += 1
                progress.update(bar, finished=finished["n"])
            colour = {"done": "green", "skipped": "cyan", "failed": "red", "retry": "yellow",
                      "copied": "cyan"}
            progress.console.print(f"[{colour.get(state, 'white')}]{state:>8}[/] {name}"
                                   + (f": {plain(detail)}" if detail else ""), highlight=False)

        log_line = _progress_log(len(jobs), lambda: finished["n"])

        def on_progress(done: int, total: int) -> None:
            progress.update(bar, completed=done, total=total)
            log_line(done, total)

        outcomes = run_grid(jobs, runner, retries=retries, resume=resume, on_event=event,
                            on_progress=on_progress)
    counts = {state: sum(o.state == state for o in outcomes) for state in ("done", "skipped",
                                                                          "failed")}
    err_console.print(f"grid finished: {counts['done']} done, {counts['skipped']} skipped, "
                      f"{counts['failed']} failed")
    for o in outcomes:
        if o.state == "failed":
            err_console.print(plain(f"  failed {o.job.folder.name}: {o.reason}"), highlight=False)
    return outcomes


@app.command("grid")
@user_errors
def grid_command(methods: GridMethods = None, algos: GridAlgos = None, tasks: GridTasks = None,
                 envs: GridEnvs = None, primitives: GridPrimitives = None,
                 seeds: SeedsOpt = "1", order: OrderOpt = "cell",
                 profile: ProfileOpt = "smoke",
                 out: OutOpt = Path("results"), old_results: OldResultsOpt = None,
                 workers: Workers = None,
                 backend: Backend = "local", address: Address = None,
                 gpus_per_run: GpusPerRun = 0.0, ray_storage: Storage = "driver",
                 retries: RetriesOpt = 1,
                 resume: ResumeOpt = True,
                 overrides: SetOpt = None,
                 config_file: ConfigOpt = None,
                 variants: VariantsOpt = None,
                 primitives_from: PrimitivesFromOpt = None,
                 dry_run: DryRunOpt = False) -> None:
    """Run methods x tasks x envs x seeds (and their primitives) on all cores or on Ray.

    Example: dmfbench grid --methods ddpg-her,dmf3-mgr --tasks push --envs env-1,env-2 --seeds 3
    """
    out = _renamed(out, old_results, "--results", "-o/--out")
    grid = _grid_spec(methods, tasks, envs, seeds, profile, _overrides(config_file, overrides),
                      variants, algos, primitives, order, out, primitives_from or [])
    outcomes = _run_grid_cli(grid, out, workers, backend, address, gpus_per_run, ray_storage,
                             retries, resume, dry_run)
    if any(o.state == "failed" for o in outcomes):
        raise typer.Exit(int(ExitCode.FAILED))


@app.command("status")
@user_errors
def status_command(results: ReadOpt = Path("results"), old_out: OldOutOpt = None,
                   as_json: JsonOpt = False, cells: CellsOpt = False) -> None:
    """Show the state of the last grid (done, running, queued, failed, interrupted, missing).

    Example: dmfbench status --results results --cells
    """
    from dmfbench.experiments.status import status_rows, summarize

    out = _renamed(results, old_out, "-o/--out", "-r/--results")
    rows = status_rows(out)
    summary = summarize(out, rows)
    if as_json:
        typer.echo(json.dumps({"jobs": rows, "summary": asdict(summary)}, indent=2))
        return
    console.print(_cells_table(out, rows) if cells else _jobs_table(out, rows, summary))
    # A cell's mark says a job runs; how far it is and when it ends are the next questions.
    for r in rows if cells else []:
        if r["state"] == "running":
            left = _pace_text(r)
            console.print(plain(f"running: {_job_text(r)} {_steps_text(r)}"
                                + (f", {left}" if left else "")), highlight=False,
                          soft_wrap=True)  # one line a job, however long its label
    for line in _summary_lines(summary):
        typer.echo(line)


def _summary_lines(summary: StatusSummary) -> list[str]:
    """What ``status`` says under its table: the jobs in each state, the code versions, the env
    steps done and the time the rest takes at the running jobs' pace, and its cost."""
    from dmfbench.analysis.display import steps_text
    from dmfbench.experiments.rates import rates_text

    lines = [", ".join(f"{n} {state}" for state, n in summary.states.items()) or "no runs"]
    if summary.code_versions:
        unsaid = summary.jobs_without_code
        lines.append("code: " + ", ".join(_jobs(v, n) for v, n in summary.code_versions.items())
                     + (f"; {unsaid} planned before plans named their code" if unsaid else ""))
    done, total = summary.env_steps_done, summary.env_steps_total
    if total:
        pace = (f"; at the running jobs' {summary.running_steps_per_s:,.0f} env steps/s "
                f"together, the rest takes ~{summary.hours_at_running_rate:.1f} h"
                if summary.hours_at_running_rate is not None else "")
        lines.append(f"env steps {steps_text(done)} of {steps_text(total)} "
                     f"({done / total:.0%})" + pace)
    if summary.core_hours_left is not None:
        source = (("this CPU's" if summary.rates_from_this_cpu else "all CPUs'") + " runs: "
                  + rates_text(summary.rates, summary.rates_scaled)
                  ) if summary.rates else "the defaults"
        lines.append(f"at the rates of this folder's runs so far (env steps/s a core, each "
                     f"run's median between checkpoints, weighted by its env steps, {source}), "
                     f"the jobs left need ~{summary.core_hours_left:.1f} core-hours")
    return lines


def _cells_table(out: Path, rows: list[dict[str, Any]]) -> Table:
    """``status --cells``: a row per arm, a column per target, a mark a seed (``by_cell``), and
    the primitives under it; names are plain text (a plan's labels come from the folder)."""
    from dmfbench.experiments.status import STATE_MARKS, by_cell

    view = by_cell(rows)
    legend = ", ".join(f"{mark} {state}" for state, mark in STATE_MARKS.items())
    seeds = " ".join(map(str, view.seeds))
    primitives = "  ".join(f"{p} {marks}" for p, marks in view.primitives.items())
    table = _table(f"grid status in {out} by cell (seeds {seeds}; {legend})",
                   caption=plain(f"primitives: {primitives}") if primitives else None,
                   caption_justify="left")
    for col in ("arm", *view.cells):
        table.add_column(col, overflow="fold")
    for arm, marks in view.arms.items():
        _add_row(table, arm, *(marks.get(cell, "") for cell in view.cells))
    return table


def _jobs_table(out: Path, rows: list[dict[str, Any]], summary: StatusSummary) -> Table:
    """A row a job: its state, name, env steps, live rate and time left, code, error."""
    table = _table(f"grid status in {out}")
    errors = any(r["error"] for r in rows)
    live = any(r.get("steps_per_s") or r.get("since_report_s") for r in rows)
    # Grids of two code versions may share a folder (a compared set finished with the code that
    # began it, the next seeds with newer code): then each job names the commit that trains it.
    mixed = len(summary.code_versions) > 1
    # Four narrow columns and the job's one-line name, as the grid's log writes it: fits 80.
    for col in ("state", "job", "env steps", *(("rate, left",) if live else ()),
                *(("code",) if mixed else ()), *(("error",) if errors else ())):
        table.add_column(col, overflow="fold")  # labels and errors whole, never cut with ...
    for r in rows:
        _add_row(table, r["state"], _job_text(r), _steps_text(r),
                 *((_pace_text(r),) if live else ()),
                 *((_commit(r["code_version"]),) if mixed else ()),
                 *((r["error"],) if errors else ()))
    return table


def _job_text(row: dict[str, Any]) -> str:
    """A status row's job as the grid's log names it: ``push/env-1 ddpg-her s0``."""
    from dmfbench.experiments.jobs import job_name

    return job_name(row["kind"], row["task"], row["env"], row.get("label") or row["method"],
                    row["seed"])


def _steps_text(row: dict[str, Any]) -> str:
    from dmfbench.analysis.display import steps_text

    return f"{steps_text(row['env_steps'])}/{steps_text(row['total_env_steps'])}"


def _pace_text(row: dict[str, Any]) -> str:
    """A running job's live rate and the time left at it (``155/s, 39 min``); how long it has
    been silent where it has not reported for a while; '' otherwise."""
    from dmfbench.experiments.status import QUIET_AFTER_S

    rate, quiet = row.get("steps_per_s"), row.get("since_report_s")
    if rate:
        left_s = max(row["total_env_steps"] - row["env_steps"], 0) / rate
        return f"{rate:.0f}/s, {left_s / 60:.0f} min"
    if quiet is not None and quiet >= QUIET_AFTER_S:
        return f"no report for {quiet / 60:.0f} min"
    return ""


def _jobs(what: str, n: int) -> str:
    return f"{what} ({n} job{'s' if n != 1 else ''})"


def _commit(version: str) -> str:
    """``0.1.0+ge9037d0`` as ``e9037d0`` (the version stays whole outside git)."""
    return version.rpartition("+g")[2] or version


@app.command("demo")
@user_errors
def demo_command(out: OutOpt = Path("results/demo"), old_results: OldResultsOpt = None,
                 workers: Workers = None, dry_run: DryRunOpt = False) -> None:
    """DMF's effect in minutes: scratch, DMF-3 (paper), DMF-3 (critic from p1), p1's critic
    alone and TL on push env-1, 15k env steps each, from the shipped pretrained primitives
    (seed 0), side by side, and one line on what they show.

    Example: dmfbench demo
    """

    from dmfbench.cli.demo import arms, conclusion, plan, table
    from dmfbench.experiments.backends import check_backend_options

    out = _renamed(out, old_results, "--results", "-o/--out")
    check_backend_options("local", workers)
    jobs = plan(out)
    if _show_plan(jobs, out, workers or os.cpu_count() or 1, dry_run):
        return
    err_console.print("demo: push env-1, seed 0, five arms of 15k env steps, from the shipped "
                      f"primitives ({DEMO_MINUTES} on 2 idle cores)", highlight=False)
    outcomes = _run_jobs_cli(jobs, out, workers, "local", None, 0.0, "driver", 1, True)
    result = arms(outcomes)
    typer.echo("\nSuccess rate (50 evaluation episodes; one seed, so a demonstration, not a "
               "result: docs/RESULTS.md has the measured table):\n")
    typer.echo(table(result))
    typer.echo(conclusion(result))
    typer.echo(f"\nruns in {out}; `dmfbench report -r {out}` draws their curves")
    if any(a.outcome == "failed" for a in result):
        raise typer.Exit(int(ExitCode.FAILED))


@app.command("reproduce")
@user_errors
def reproduce_command(profile: ProfileOpt = "smoke",
                      tasks: GridTasks = None, envs: GridEnvs = None, methods: GridMethods = None,
                      algos: GridAlgos = None,
                      seeds: SeedsOpt = "1", order: OrderOpt = "cell",
                      workers: Workers = None, out: OutOpt = Path("results"),
                      old_results: OldResultsOpt = None,
                      backend: Backend = "local", address: Address = None,
                      gpus_per_run: GpusPerRun = 0.0, ray_storage: Storage = "driver",
                      retries: RetriesOpt = 1,
                      resume: ResumeOpt = True,
                      overrides: SetOpt = None,
                      config_file: ConfigOpt = None, variants: VariantsOpt = None,
                      primitives_from: PrimitivesFromOpt = None,
                      dry_run: DryRunOpt = False) -> None:
    """Train what is missing (primitives, then runs), then write the report and print Table I.

    Example (the smoke profile, minutes on 2 cores): dmfbench reproduce

    Example (the paper's budget on a Ray cluster): dmfbench reproduce --profile paper --seeds 3
    --backend ray --address auto
    """
    from dmfbench.analysis.report import write_report
    from dmfbench.rl.config import get_profile

    out = _renamed(out, old_results, "--results", "-o/--out")

    get_profile(profile)
    grid = _grid_spec(methods, tasks, envs, seeds, profile, _overrides(config_file, overrides),
                      variants, algos, order=order, out=out,
                      primitives_from=primitives_from or [])
    _run_grid_cli(grid, out, workers, backend, address, gpus_per_run, ray_storage, retries,
                  resume, dry_run)
    if dry_run:
        return
    report = write_report(out, None, profile)
    _print_report(report)
    if profile != "paper":
        typer.echo(f"\nNote: the '{profile}' profile is a tiny budget: these numbers are NOT "
                   "comparable with the paper's. For the paper's budget run:\n"
                   "  dmfbench reproduce --profile paper --seeds 3")
    typer.echo(f"report in {report.files[-1].parent}")


# What the demo took on 2 idle cores (the README says on which CPU and commit).
DEMO_MINUTES = "about 5 minutes"
