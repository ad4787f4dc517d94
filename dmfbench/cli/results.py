"""Commands that read results: ``report``, ``compare``, ``export``, ``evaluate``, ``render``."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated

import typer

from dmfbench.cli.app import app, console, err_console
from dmfbench.cli.options import (
    EpisodeSeedOpt,
    JsonOpt,
    OldOutOpt,
    OldSeedOpt,
    OnlyProfileOpt,
    ReadOpt,
    VariantsOpt,
    _add_row,
    _load_variants,
    _path_option,
    _print_report,
    _renamed,
    _table,
    plain,
    user_errors,
)
from dmfbench.experiments.exits import ExitCode


@app.command("export")
@user_errors
def export_command(source: Annotated[Path, _path_option("--results", "-r",
                                                        help="results folder to read")],
                   target: Annotated[Path | None, _path_option(
                       "--out", "-o", help="folder to write, e.g. results/quick")] = None,
                   old_to: Annotated[Path | None, _path_option(
                       "--to", hidden=True, help="deprecated spelling of -o/--out")] = None,
                   profile: OnlyProfileOpt = None,
                   with_primitives: Annotated[bool, typer.Option(
                       "--primitives/--no-primitives",
                       help="copy the complete primitives too (weights included)")] = True
                   ) -> None:
    """Copy complete runs' records (no weights, snapshots or logs) and complete primitives into
    a folder that can be committed and reported from.

    Example: dmfbench export --results runs --out results/quick --profile quick
    """
    from dmfbench.analysis.results import export_results

    target = _renamed(target, old_to, "--to", "-o/--out")
    if target is None:
        raise ValueError("export: give the folder to write with -o/--out, e.g. -o results/quick")
    written, left_out = export_results(source, target, profile, primitives=with_primitives)
    for name, why in left_out:
        err_console.print(plain(f"left out {name}: {why}"), highlight=False)
    typer.echo(f"exported {len(written)} folders from {source} to {target}"
               + (f"; {len(left_out)} left out (see above)" if left_out else ""))
    if _any_unreadable(source, [name for name, _ in left_out]):
        raise typer.Exit(int(ExitCode.SKIPPED))


@app.command("report")
@user_errors
def report_command(results: ReadOpt = Path("results"),
                   report_dir: Annotated[Path | None, _path_option(
                       "--out", "-o", help="the folder to write the report into (default "
                                           "RESULTS/report/PROFILE)")] = None,
                   old_report_dir: Annotated[Path | None, _path_option(
                       "--report-dir", hidden=True,
                       help="deprecated spelling of -o/--out")] = None,
                   profile: OnlyProfileOpt = None,
                   figures: Annotated[bool, typer.Option(
                       "--figures/--no-figures",
                       help="draw the figures (PNG and SVG); --no-figures writes the tables "
                            "and verdicts alone, in less than half the time")] = True
                   ) -> None:
    """Regenerate Table I, the curves and the verdicts from the results folder alone.

    Example: dmfbench report --results results/quick -o results/report/quick
    """
    from dmfbench.analysis.report import write_report

    report_dir = _renamed(report_dir, old_report_dir, "--report-dir", "-o/--out")

    report = write_report(results, report_dir, profile, figures=figures)
    _print_report(report)
    typer.echo(f"report in {report.files[-1].parent}")
    if _any_unreadable(results, [name for name, _ in report.skipped]):
        raise typer.Exit(int(ExitCode.SKIPPED))


def _any_unreadable(results: Path, names: Sequence[str]) -> bool:
    """Whether any of the folders a command skipped is damaged, not merely unfinished (a run
    still training, failed or interrupted is left out without changing the exit status)."""
    from dmfbench.experiments.status import folder_state

    return any(folder_state(results / name) not in ("running", "failed", "interrupted", "missing")
               for name in names)


@app.command("compare")
@user_errors
def compare_command(arm: Annotated[str, typer.Argument(
                        help="an arm as in grid --methods, e.g. 'dmf3-mgr[dmf_critic_init=primitive]'")],
                    reference: Annotated[str, typer.Argument(help="the arm to compare it with")],
                    results: ReadOpt = Path("results"), old_out: OldOutOpt = None,
                    reference_results: Annotated[Path | None, _path_option(
                        "--reference-results", help="read REFERENCE from this folder instead "
                        "(the same arm elsewhere: a rerun on another CPU against the shipped "
                        "records)")] = None,
                    profile: OnlyProfileOpt = None,
                    as_json: JsonOpt = False) -> None:
    """ARM against REFERENCE in every cell and checkpoint both have: paired difference of
    success over their common seeds, 95% interval, one-sided permutation p (ARM above); with
    two or more cells of a task, also the cells pooled (cells as strata, as the verdicts test).
    With --reference-results, also how many seeds gave identical success and whether ARM's
    mean lies inside REFERENCE's 95% interval (a statistical reproduction).

    Example: dmfbench compare "dmf3-mgr[dmf_critic_init=primitive]" tl-mgr --results results/ablations

    Example: dmfbench compare tl-mgr tl-mgr -r results/cross-machine --reference-results results/quick
    """
    import numpy as np

    from dmfbench.analysis.comparisons import compare_results
    from dmfbench.analysis.display import p_text, steps_text

    results = _renamed(results, old_out, "-o/--out", "-r/--results")
    found = compare_results(results, arm, reference, profile, reference_results)
    rows = found.rows
    elsewhere = found.reference_results is not None
    if as_json:
        typer.echo(json.dumps({"profile": found.profile, "arm": found.arm,
                               "reference": found.reference, "results": str(results),
                               "reference_results": str(found.reference_results or results),
                               "rows": json.loads(rows.to_json(orient="records"))}, indent=2))
        return
    where = f" from {found.reference_results}" if elsewhere else ""
    table = _table(f"arm: {found.arm}; ref: {found.reference}{where} (profile {found.profile}; "
                   "success over paired seeds, one-sided p: arm above ref)")
    columns = ["cell", "checkpoint", "seeds", "arm", "ref", "arm - ref [95% CI]", "p"]
    if elsewhere:
        columns += ["identical seeds", "ref's 95% CI", "arm inside"]
    for col in columns:
        table.add_column(col, no_wrap=True)
    for r in rows.itertuples(index=False):
        interval = (f" [{r.low:+.2f}, {r.high:+.2f}]" if np.isfinite(r.low) else
                    " (1 seed)")
        cell = f"{r.task} {r.env}" if r.cells == 1 else f"{r.task} pooled"
        values = [cell, f"{r.checkpoint} ({steps_text(r.env_steps)})", r.seed_list,
                  f"{r.arm:.2f}", f"{r.reference:.2f}", f"{r.diff:+.2f}{interval}",
                  p_text(r.p, named=False)]
        if elsewhere:
            known = np.isfinite(r.reference_low)
            values += [f"{r.identical} of {r.seeds}",
                       f"[{r.reference_low:.2f}, {r.reference_high:.2f}]" if known else "",
                       ("yes" if r.reference_low <= r.arm <= r.reference_high else "no")
                       if known else ""]
        _add_row(table, *values)
    console.print(table)


@app.command("evaluate")
@user_errors
def evaluate_command(
        run: Annotated[Path, _path_option("--run", help="a complete run folder")],
        env: Annotated[str | None, typer.Option(
            "--env", "-e", help="another variant of the run's task (default: its own)")] = None,
        episodes: Annotated[int, typer.Option("--episodes", "-n", help="episodes")] = 20,
        stochastic: Annotated[bool, typer.Option(
            "--stochastic", help="sample exploration noise instead of the deterministic "
                                 "policy")] = False,
        seed: EpisodeSeedOpt = 10_000,
        old_seed: OldSeedOpt = None,
        csv_out: Annotated[Path | None, _path_option(
            "--csv", help="per-episode CSV (- for standard output)")] = None,
        video: Annotated[Path | None, _path_option("--video", help=".gif or .mp4 of the "
                                                   "episodes (render extra)")] = None,
        variants: VariantsOpt = None) -> None:
    """Evaluate a trained policy: success and returns over N episodes, on its variant or another.

    Example: dmfbench evaluate --run results/push_env-1_dmf3-mgr_s0_quick_xxxx --env env-2 -n 50
    """
    from dmfbench.experiments.evaluate import evaluate_run
    from dmfbench.safe_io import write_output

    seed = _renamed(seed, old_seed, "--seed", "--episode-seed")
    _load_variants(variants)
    result = evaluate_run(run, env, episodes, not stochastic, seed, video)
    if csv_out == Path("-"):
        typer.echo(result.to_csv(), nl=False)
        return
    if csv_out is not None:
        write_output(csv_out, result.to_csv())
    typer.echo(f"{result.run} on {result.task}/{result.env}, {len(result.episodes)} "
               f"{'deterministic' if result.deterministic else 'stochastic'} episodes: "
               f"success {result.success_rate:.3f}, return {result.mean('sparse_return'):.2f} "
               f"(sparse) / {result.mean('mgr_return'):.2f} (MGR)")
    if csv_out is not None:
        typer.echo(f"per-episode results in {csv_out}")
    if video is not None:
        typer.echo(f"video in {video}")


@app.command("render")
@user_errors
def render_command(run: Annotated[Path, _path_option("--run", help="a run folder")],
                   output: Annotated[Path, _path_option(
                       "--out", "-o", "--output", help="the GIF to write")] = Path("rollout.gif"),
                   episodes: Annotated[int, typer.Option(
                       "--episodes", "-n", help="episodes to record")] = 1,
                   seed: EpisodeSeedOpt = 10_000,
                   old_seed: OldSeedOpt = None,
                   variants: VariantsOpt = None) -> None:
    """Render a rollout of a run's trained policy in its variant as a GIF (render extra).

    Example: dmfbench render --run results/push_env-1_dmf3-mgr_s0_smoke_xxxx -o rollout.gif
    """
    from dmfbench.experiments.evaluate import render_rollout

    seed = _renamed(seed, old_seed, "--seed", "--episode-seed")
    _load_variants(variants)
    typer.echo(f"wrote {render_rollout(run, output, episodes, seed)}")
