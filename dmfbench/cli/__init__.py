"""The ``dmfbench`` command line: parses arguments and delegates to the library modules."""

from __future__ import annotations

import functools
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, TypeVar

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from dmfbench import __version__
from dmfbench.envs import TASK_SPECS
from dmfbench.envs.tasks import paper_tasks
from dmfbench.experiments.exits import ExitCode, exit_code
from dmfbench.rl.config import ALGOS, PROFILES

if TYPE_CHECKING:  # imported where used, so that `dmfbench --help` starts fast
    from dmfbench.analysis.report import Report
    from dmfbench.experiments.grid import GridSpec
    from dmfbench.experiments.jobs import Job, Outcome
    from dmfbench.experiments.rundir import CheckpointResult

# Plain click help (rich_markup_mode=None): typer's rich help shows a <bool> metavar on every
# flag and reads brackets in help text ([[variant]]) as markup.
app = typer.Typer(help="Reproduce and extend Deep Model Fusion RL (Wang et al., ROBIO 2019).",
                  no_args_is_help=True, add_completion=False, rich_markup_mode=None)
envs_app = typer.Typer(help="The environment suite: FetchPush and FetchSlide variants.",
                       no_args_is_help=True, rich_markup_mode=None)
methods_app = typer.Typer(help="The methods of the paper's Table I and Figs. 5-6.",
                          no_args_is_help=True, rich_markup_mode=None)
primitives_app = typer.Typer(help="The primitive models DMF fuses and TL starts from.",
                             no_args_is_help=True, rich_markup_mode=None)
app.add_typer(envs_app, name="envs")
app.add_typer(methods_app, name="methods")
app.add_typer(primitives_app, name="primitives")

console = Console()
# Messages are whole lines in a log (a path is never cut in two); a terminal wraps them itself.
err_console = Console(stderr=True, soft_wrap=True)
F = TypeVar("F", bound=Callable[..., Any])


def _path(value: str | Path) -> Path:
    """A file or folder option: an empty value is an error, never the working folder (``-o ''``
    once trained into whatever folder the user stood in)."""
    if isinstance(value, Path):  # a default
        return value
    if not value.strip():
        raise typer.BadParameter("empty; name a file or folder")
    return Path(value)


def _path_option(*decls: str, **options: Any) -> Any:
    """``typer.Option`` for a file or folder (:func:`_path`)."""
    return typer.Option(*decls, parser=_path, **options)

def _choice(*decls: str, names: Sequence[str], help: str) -> Any:
    """An option whose value is one of ``names``: listed in --help and completed by shells; the
    library validates it (a one-line error naming the valid ones)."""
    names = list(names)
    return typer.Option(*decls, metavar="[" + "|".join(names) + "]",
                        autocompletion=lambda: names, help=help)


def _method_names() -> list[str]:
    from dmfbench.rl.methods import listed_methods

    return [m.name for m in listed_methods()]


TaskOpt = Annotated[str, _choice("--task", "-t", names=TASK_SPECS, help="the task")]
ProfileOpt = Annotated[str, _choice(
    "--profile", "-p", names=PROFILES,
    help="budget and sizes: smoke (seconds, plumbing only), quick (100k env steps), paper "
         "(the paper's 1M); docs/USAGE.md 'Profiles'")]
MethodOpt = Annotated[str, typer.Option(
    "--method", "-m", metavar="METHOD", autocompletion=_method_names,
    help="ddpg-her, ddpg-her-mgr, tl, tl-mgr, dmfN, dmfN-mgr (N >= 2); dmfbench methods list")]
SetOpt = Annotated[list[str] | None, typer.Option(
    "--set", metavar="KEY=VALUE",
    help="override one config field (repeatable), e.g. --set action_l2=1; docs/USAGE.md "
         "'Hyperparameters'")]
VariantsOpt = Annotated[Path | None, _path_option(
    "--variants", help="TOML/YAML file of extra variants ([[variant]] tables)")]
# One meaning per option name, in every command: -o/--out is where output goes (the results
# folder a training command writes, the file or folder a report, render or export writes);
# -r/--results is the results folder a command reads.
OutOpt = Annotated[Path, _path_option(
    "--out", "-o", help="results folder to train into (complete runs and primitives in it are "
                        "reused)")]
ReadOpt = Annotated[Path, _path_option("--results", "-r", help="results folder to read")]
# The spellings these options had before, kept hidden for one release with a warning.
OldResultsOpt = Annotated[Path | None, _path_option(
    "--results", hidden=True, help="deprecated spelling of -o/--out")]
OldOutOpt = Annotated[Path | None, _path_option(
    "--out", "-o", hidden=True, help="deprecated spelling of -r/--results")]
OldSeedOpt = Annotated[int | None, typer.Option(
    "--seed", hidden=True, help="deprecated spelling of --episode-seed")]
EpisodeSeedOpt = Annotated[int, typer.Option(
    "--episode-seed", help="seed of the first episode (the next ones count up from it)")]


def _renamed(value: Any, old_value: Any, old: str, new: str) -> Any:
    """``old_value`` when the deprecated spelling ``old`` was given (with a warning), else
    ``value``."""
    if old_value is None:
        return value
    err_console.print(f"warning: {old} is deprecated here; use {new} (the old spelling is "
                      "removed in the next release)", highlight=False)
    return old_value
ConfigOpt = Annotated[Path | None, _path_option(
    "--config", help="TOML/YAML file of config overrides (key = value); --set wins")]
OnlyProfileOpt = Annotated[str | None, _choice(
    "--profile", "-p", names=PROFILES, help="only runs of this profile (default: the one profile "
                                            "the folder holds)")]
JsonOpt = Annotated[bool, typer.Option("--json", help="JSON for scripts")]

GridMethods = Annotated[str | None, typer.Option(
    "--methods", metavar="ARMS",
    help="comma-separated methods, each optionally with its own options as a report labels it, "
         "e.g. 'dmf3-mgr,dmf3-mgr[dmf_head=primitive, dmf_terms=sum,fc]' "
         "(default: Table I's ddpg-her,ddpg-her-mgr,dmf2-mgr,dmf3-mgr)")]
GridAlgos = Annotated[str | None, typer.Option(
    "--algos", metavar="ALGOS",
    help=f"comma-separated algorithms, an axis of the grid ({', '.join(ALGOS)}; default: the "
         "config's, ddpg as the paper)")]
AlgoOpt = Annotated[str | None, _choice(
    "--algo", names=ALGOS, help="the learner under the method (default: the config's, ddpg as "
                                "the paper); shorthand for --set algo=...")]
GridPrimitives = Annotated[str | None, typer.Option(
    "--primitives", metavar="NAMES",
    help="comma-separated primitives every TL/DMF run uses, e.g. p1,p3 (default: the first N)")]
GridTasks = Annotated[str | None, typer.Option(
    "--tasks", metavar="TASKS",
    help=f"comma-separated tasks, of {', '.join(TASK_SPECS)} (default: the paper's, "
         f"{','.join(paper_tasks())})")]
GridEnvs = Annotated[str | None, typer.Option(
    "--envs", metavar="ENVS", help="comma-separated variants (default: env-1,env-2,env-3)")]
Workers = Annotated[int | None, typer.Option("--workers", "-j", help="local processes (default: "
                                                                       "all cores)")]
Backend = Annotated[str, _choice("--backend", names=("local", "ray"),
                                 help="local processes or a Ray cluster")]
Address = Annotated[str | None, typer.Option("--address", help="Ray cluster: auto or HOST:PORT")]
GpusPerRun = Annotated[float, typer.Option("--gpus-per-run", help="GPU fraction per Ray task")]
Storage = Annotated[str, _choice("--ray-storage", names=("driver", "shared"),
                                 help="driver: files returned to the driver; shared: every node "
                                      "writes the results folder at one path")]
RetriesOpt = Annotated[int, typer.Option("--retries", help="attempts after a failure, each "
                                                           "resuming from the last snapshot")]
DryRunOpt = Annotated[bool, typer.Option(
    "--dry-run", help="print the plan and its estimated cost; train nothing")]
ResumeOpt = Annotated[bool, typer.Option(
    "--resume/--restart", help="continue a partial run from its last snapshot (default), or "
                               "discard the snapshot and start over")]
# grid.ORDERS, written out: importing grid here would load torch for `dmfbench --help`.
OrderOpt = Annotated[str, _choice(
    "--order", names=("cell", "seed"),
    help="cell: each cell's seeds in turn, every primitive first; seed: the whole grid at one "
         "seed before the next, so an interrupted grid leaves every cell with the seeds it "
         "reached")]
PrimitivesFromOpt = Annotated[list[Path] | None, _path_option(
    "--primitives-from", metavar="FOLDER",
    help="another results folder whose complete primitives are copied instead of trained "
         "(repeatable; the checkout's shipped results/quick is always searched last)")]
SeedsOpt = Annotated[str, typer.Option(
    "--seeds", metavar="N|LIST", help="N (seeds 0..N-1), a comma-separated list such as 0,2,5 "
                                      "or a range such as 3-4")]



def _table(title: str, **options: Any) -> Table:
    """The listing commands' table: a rule under the header and no borders, so that rows fit one
    line of an 80-column terminal. ``title`` is plain text (escaped, never rich markup)."""
    from rich import box

    return Table(title=escape(title), box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True,
                 show_edge=False, **options)


def _add_row(table: Table, *cells: object) -> None:
    """A table row of plain text: brackets in labels, names and paths are not rich markup."""
    table.add_row(*(escape(str(c)) for c in cells))

def _overrides(config_file: Path | None, overrides: list[str] | None) -> list[str]:
    from dmfbench.rl.config import read_config_file

    items = read_config_file(config_file) if config_file else {}
    return [f"{k}={v}" for k, v in items.items()] + list(overrides or [])


def user_errors(func: F) -> F:
    """Turn errors a user can fix into a one-line error and the exit status ``exits`` gives
    them (2 for bad input); any other exception keeps its traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except (typer.Exit, typer.Abort, typer.BadParameter):
            # typer's own exits and usage errors (typer >= 0.29 carries its own click, so the
            # click package is not a dependency): each keeps its own exit code and message.
            raise
        except KeyboardInterrupt:
            err_console.print("interrupted: finished runs are kept, a partial run keeps its last "
                              "checkpoint; the same command continues from there", highlight=False)
            raise typer.Exit(130) from None  # 128 + SIGINT, as a shell reports Ctrl-C
        except BrokenPipeError:
            # The reader stopped reading (``dmfbench status | head``): end quietly, as Unix
            # tools do; stdout goes to /dev/null so that Python's own flush at exit is quiet too.
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
            raise typer.Exit(141) from None  # 128 + SIGPIPE
        except Exception as exc:
            code = exit_code(exc)
            if code is None:
                raise  # not an error a user can fix: a bug, with its traceback
            err_console.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False,
                              soft_wrap=True)
            raise typer.Exit(int(code)) from None

    return wrapper  # type: ignore[return-value]


def _load_variants(path: Path | None) -> None:
    if path is not None:
        from dmfbench.envs import load_variants_file

        load_variants_file(path)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"dmfbench {__version__}")
        raise typer.Exit()


@app.callback()
def main_options(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="Print the version and exit.")] = False
) -> None:
    """dmfbench: DMF, MGR and DDPG-HER on FetchPush/FetchSlide variants.

    Example: dmfbench run --method dmf3-mgr --task push --env env-1 --profile smoke
    """


# ----------------------------------------------------------------------------- envs


@envs_app.command("list")
@user_errors
def envs_list(task: Annotated[str | None, _choice("--task", "-t", names=TASK_SPECS,
                                                  help="one task (default: all)")] = None,
              as_json: JsonOpt = False,
              variants: VariantsOpt = None) -> None:
    """List every variant: task, name, role, object, surface, contact friction, obstacles.

    Example: dmfbench envs list --task push
    """
    from dmfbench.envs import list_variants

    _load_variants(variants)
    rows: list[dict[str, Any]] = [
            {"task": v.task, "name": v.name, "role": v.role, "object": v.object.shape,
             "surface": v.surface.name, "surface_friction": v.surface.friction,
             "object_friction": v.object.friction,
             "table_contact_friction": v.table_contact_friction,
             "obstacles": len(v.obstacles), "gym_id": v.gym_id, "description": v.description}
            for v in list_variants(task)]
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = _table("dmfbench environment suite")
    # Narrow columns, one line a variant in 80 columns; the gym id is in --json and envs show.
    for col in ("variant", "role", "object", "friction", "surface", "contact", "obstacles"):
        table.add_column(col, overflow="fold")
    for r in rows:
        _add_row(table, f"{r['task']}/{r['name']}", r["role"], r["object"],
                 f"{r['object_friction']:g}", r["surface"], f"{r['table_contact_friction']:g}",
                 r["obstacles"])
    console.print(table)
    console.print("friction: the object's; contact: the object-table friction MuJoCo uses (the "
                  "surface's, set by an explicit contact pair). The object's own friction applies "
                  "against the gripper and obstacles (MuJoCo takes the larger value there). Gym ids: "
                  "dmfbench/<Task>-<variant>-v0 (--json lists them).", highlight=False)


@envs_app.command("show")
@user_errors
def envs_show(name: Annotated[str, typer.Argument(help="variant name, e.g. env-3")],
              task: TaskOpt = "push",
              as_json: JsonOpt = False,
              variants: VariantsOpt = None) -> None:
    """Show a variant's full spec, its contact friction and its observation/action dimensions.

    Example: dmfbench envs show env-3 --task push
    """
    import gymnasium as gym
    from gymnasium import spaces

    from dmfbench.envs import get_task, get_variant
    from dmfbench.envs.fetch import fetch_env
    from dmfbench.envs.probe import table_contact_friction

    _load_variants(variants)
    spec = get_variant(task, name)
    env = gym.make(spec.gym_id)
    base = fetch_env(env)
    obs_space = env.observation_space
    assert isinstance(obs_space, spaces.Dict)
    info = {**spec.to_dict(), "gym_id": spec.gym_id,
            "observation_dims": {k: list(obs_space[k].shape or ()) for k in obs_space.spaces},
            "action_dims": list(env.action_space.shape or ()),
            "max_episode_steps": get_task(task).max_episode_steps,
            "success_threshold_m": base.distance_threshold,
            "table_contact_friction": table_contact_friction(base.model),
            "obstacle_positions": base.obstacle_positions.tolist()}
    env.close()
    if as_json:
        typer.echo(json.dumps(info, indent=2))
        return
    table = Table(title=f"{task} {name} ({spec.gym_id})", show_header=False)
    table.add_column("field", style="bold")
    table.add_column("value")
    for key, value in _flatten(info):
        _add_row(table, key, value)
    console.print(table)


def _rounded(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_rounded(v) for v in value) + "]"
    return str(value)


def _flatten(data: dict[str, Any], prefix: str = "") -> list[tuple[str, str]]:
    """``a.b``-keyed rows of a nested spec, numbers rounded for reading (``--json`` is exact)."""
    rows: list[tuple[str, str]] = []
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            rows += _flatten(value, f"{name}.")
        elif isinstance(value, (list, tuple)) and value and isinstance(value[0], dict):
            for i, item in enumerate(value):
                rows += _flatten(item, f"{name}[{i}].")
        else:
            rows.append((name, _rounded(value)))
    return rows


@envs_app.command("render")
@user_errors
def envs_render(name: Annotated[str, typer.Argument(help="variant name, e.g. env-1")],
                task: TaskOpt = "push",
                output: Annotated[Path, _path_option(
                    "--out", "-o", "--output", help="the PNG to write")] = Path("variant.png"),
                width: Annotated[int, typer.Option(help="image width in pixels (16-4096)")] = 640,
                height: Annotated[int, typer.Option(help="image height in pixels (16-4096)")] = 480,
                episode_seed: Annotated[int, typer.Option(
                    "--episode-seed", help="seed of the reset that places object and goal")] = 0,
                old_seed: OldSeedOpt = None,
                variants: VariantsOpt = None) -> None:
    """Render a headless picture of a variant (needs OSMesa or EGL; the `render` extra).

    Example: dmfbench envs render env-1 --task push -o bread.png
    """
    from dmfbench.experiments.render import render_variant

    seed = _renamed(episode_seed, old_seed, "--seed", "--episode-seed")
    _load_variants(variants)
    path = render_variant(task, name, output, width, height, seed)
    typer.echo(f"wrote {path}")


@envs_app.command("xml")
@user_errors
def envs_xml(write: Annotated[bool, typer.Option(help="regenerate envs_xml/*.xml")] = False,
             link: Annotated[bool, typer.Option(
                 help="link envs_xml/fetch_assets to gymnasium-robotics' robot assets")] = False,
             folder: Annotated[Path, _path_option(help="the envs_xml folder")] = Path("envs_xml"),
             variants: VariantsOpt = None) -> None:
    """Check (default), regenerate or make viewable the variants' MuJoCo XML files.

    Example: dmfbench envs xml --link && python -m mujoco.viewer --mjcf=envs_xml/push-env-3.xml
    """
    from dmfbench.envs import load_variants_file
    from dmfbench.envs.mjcf import link_assets, variant_xml, xml_filename
    from dmfbench.envs.suite import builtin_variants
    from dmfbench.safe_io import atomic_write_text, read_text

    specs = builtin_variants() + (load_variants_file(variants) if variants else [])
    stale = []
    for spec in specs:
        path = folder / xml_filename(spec)
        text = variant_xml(spec)
        if write:
            atomic_write_text(path, text)  # a link there is replaced, never written through
        elif not path.is_file() or read_text(path) != text:
            stale.append(str(path))
    if link:
        typer.echo(f"linked {link_assets(folder)}")
    if stale:
        raise ValueError(f"out of date: {', '.join(stale)}; run `dmfbench envs xml --write`")
    typer.echo(f"{len(specs)} variant files in {folder} are "
               f"{'written' if write else 'up to date'}")


# -------------------------------------------------------------------------- methods


@methods_app.command("list")
def methods_list() -> None:
    """List the methods, one line each (dmfN / dmfN-mgr work for any N >= 2).

    Example: dmfbench methods list
    """
    from dmfbench.rl.methods import listed_methods

    table = Table(title="methods")
    table.add_column("method")
    table.add_column("what it is")
    for method in listed_methods():
        _add_row(table, method.name, method.description)
    console.print(table)


# ------------------------------------------------------------------------ training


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
    table = Table(title=escape(title))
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
    if _show_plan(jobs, out, 1, dry_run, found, always=False):
        return
    folder, rows = _progress_runner(lambda hook: execute(spec, out, hook, log=err_console.print,
                                                         resume=resume, jobs=jobs))
    _print_checkpoints(f"{method} on {task}/{env}, seed {seed}, profile {profile}", rows)
    typer.echo(f"results in {folder}")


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
        if r["until_success"] is not None and r["final_success"] is not None:
            # Done under the competence rule: it got there, or its step cap ended it short.
            reached = r["final_success"] >= r["until_success"]
            until += ", met" if reached else ", not met"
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
    path = measure(results, task, targets, episodes, log=lambda line: err_console.print(
        escape(line), highlight=False))
    typer.echo(matrix_markdown(results) or "")
    typer.echo(f"recorded in {path}")


def _parse_seeds(value: str) -> list[int]:
    from dmfbench.experiments.runs import parse_seeds

    return parse_seeds(value)


def _split_list(value: str | None, default: list[str], option: str) -> list[str]:
    """A comma-separated option: its default when not given; given, it must name something
    (``--tasks ''`` once planned every task)."""
    if value is None:
        return default
    names = [v.strip() for v in value.split(",") if v.strip()]
    if not names:
        raise ValueError(f"{option}: names nothing; give one or more, comma-separated")
    return names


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
    import os

    from dmfbench.experiments.backends import check_backend_options
    from dmfbench.experiments.grid import plan

    # Before any plan is printed, dry run or not.
    check_backend_options(backend, workers, gpus_per_run, storage, retries, address)
    jobs = plan(grid, out)
    if _show_plan(jobs, out, workers or os.cpu_count() or 1, dry_run, grid.libraries):
        return []
    return _run_jobs_cli(jobs, out, workers, backend, address, gpus_per_run, storage, retries,
                         resume)


def _show_plan(jobs: list[Job], out: Path, workers: int, dry_run: bool,
               libraries: Sequence[Path] = (), always: bool = True) -> bool:
    """Print what a plan trains and costs: every job on a dry run (then True: train nothing);
    otherwise the estimate (``always``, or when primitives are to be trained or copied), and a
    warning for each primitive that overrides re-key."""
    from dmfbench.experiments.grid import estimate, rekeyed_primitives

    cost = estimate(jobs, out, workers)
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

    start = time.monotonic()
    last = {"at": start, "steps": -1}

    def clock(seconds: float) -> str:
        minutes, secs = divmod(int(seconds), 60)
        return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"

    def hook(done: int, total: int) -> None:
        now = time.monotonic()
        if err_console.is_terminal or now - last["at"] < LOG_PROGRESS_EVERY_S or \
                done == last["steps"]:
            return
        last.update(at=now, steps=done)
        elapsed = now - start
        eta = clock(elapsed * (total - done) / done) if done > 0 else "unknown"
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
    from dmfbench.experiments.grid import run_grid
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
            running_grid(jobs, out):
        bar = progress.add_task("grid", total=sum(j.spec.config.checkpoint_steps()[-1]
                                                  for j in jobs), finished=0, jobs=len(jobs))
        finished = {"n": 0}

        def event(state: str, job: Job, detail: str) -> None:
            name = escape(job.name)  # an arm's [options] are text, not rich markup
            if state in ("done", "skipped", "failed"):
                finished["n"] += 1
                progress.update(bar, finished=finished["n"])
            colour = {"done": "green", "skipped": "cyan", "failed": "red", "retry": "yellow",
                      "copied": "cyan"}
            progress.console.print(f"[{colour.get(state, 'white')}]{state:>8}[/] {name}"
                                   + (f": {escape(detail)}" if detail else ""), highlight=False)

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
            err_console.print(escape(f"  failed {o.job.folder.name}: {o.reason}"), highlight=False)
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
                   as_json: JsonOpt = False) -> None:
    """Show the state of the last grid (done, running, queued, failed, interrupted, missing).

    Example: dmfbench status --results results
    """
    from dmfbench.analysis.display import steps_text
    from dmfbench.experiments.jobs import job_name
    from dmfbench.experiments.status import status_rows

    out = _renamed(results, old_out, "-o/--out", "-r/--results")
    rows = status_rows(out)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    counts: dict[str, int] = {}
    table = _table(f"grid status in {out}")
    errors = any(r["error"] for r in rows)
    live = any(r.get("steps_per_s") for r in rows)
    # Four narrow columns and the job's one-line name, as the grid's log writes it: fits 80.
    for col in ("state", "job", "env steps", *(("rate, left",) if live else ()),
                *(("error",) if errors else ())):
        table.add_column(col, overflow="fold")  # labels and errors whole, never cut with ...
    for r in rows:
        counts[r["state"]] = counts.get(r["state"], 0) + 1
        steps = f"{steps_text(r['env_steps'])}/{steps_text(r['total_env_steps'])}"
        rate = r.get("steps_per_s")
        left = (f"{rate:.0f}/s, {max(r['total_env_steps'] - r['env_steps'], 0) / rate / 60:.0f} min"
                if rate else "")
        name = job_name(r["kind"], r["task"], r["env"], r.get("label") or r["method"], r["seed"])
        _add_row(table, r["state"], name, steps, *((left,) if live else ()),
                 *((r["error"],) if errors else ()))
    console.print(table)
    typer.echo(", ".join(f"{n} {state}" for state, n in sorted(counts.items())) or "no runs")


def _print_report(report: Report) -> None:
    # The long table: a row per cell and arm reads in a terminal; the paper's 18-column layout
    # is in the report folder's table.md.
    console.print(f"[bold]Table I, measured (profile {report.profile}), the paper's in brackets[/]")
    typer.echo(report.beside_paper)
    for verdict in report.verdicts:
        typer.echo(f"[{verdict.status}] {verdict.task}: {verdict.claim}: {verdict.evidence}")
    for name, why in report.skipped:
        err_console.print(escape(f"skipped {name}: {why}"), highlight=False)


@app.command("demo")
@user_errors
def demo_command(out: OutOpt = Path("results/demo"), old_results: OldResultsOpt = None,
                 workers: Workers = None, dry_run: DryRunOpt = False) -> None:
    """DMF's effect in minutes: scratch, DMF-3 (paper), DMF-3 (critic from p1), p1's critic
    alone and TL on push env-1, 15k env steps each, from the shipped pretrained primitives
    (seed 0), side by side, and one line on what they show.

    Example: dmfbench demo
    """
    import os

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
        err_console.print(escape(f"left out {name}: {why}"), highlight=False)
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
                   profile: OnlyProfileOpt = None) -> None:
    """Regenerate Table I, the curves and the verdicts from the results folder alone.

    Example: dmfbench report --results results/quick -o results/report/quick
    """
    from dmfbench.analysis.report import write_report

    report_dir = _renamed(report_dir, old_report_dir, "--report-dir", "-o/--out")

    report = write_report(results, report_dir, profile)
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
                    profile: OnlyProfileOpt = None,
                    as_json: JsonOpt = False) -> None:
    """ARM against REFERENCE in every cell and checkpoint both have: paired difference of
    success over their common seeds, 95% interval, one-sided permutation p (ARM above); with
    two or more cells of a task, also the cells pooled (cells as strata, as the verdicts test).

    Example: dmfbench compare "dmf3-mgr[dmf_critic_init=primitive]" tl-mgr --results results/ablations
    """
    import numpy as np

    from dmfbench.analysis.comparisons import compare_results
    from dmfbench.analysis.display import p_text, steps_text

    results = _renamed(results, old_out, "-o/--out", "-r/--results")
    found = compare_results(results, arm, reference, profile)
    rows = found.rows
    if as_json:
        typer.echo(json.dumps({"profile": found.profile, "arm": found.arm,
                               "reference": found.reference,
                               "rows": json.loads(rows.to_json(orient="records"))}, indent=2))
        return
    table = _table(f"arm: {found.arm}; ref: {found.reference} (profile {found.profile}; success "
                   "over paired seeds, one-sided p: arm above ref)")
    for col in ("cell", "checkpoint", "seeds", "arm", "ref", "arm - ref [95% CI]", "p"):
        table.add_column(col, no_wrap=True)
    for r in rows.itertuples(index=False):
        interval = (f" [{r.low:+.2f}, {r.high:+.2f}]" if np.isfinite(r.low) else
                    " (1 seed)")
        cell = f"{r.task} {r.env}" if r.cells == 1 else f"{r.task} pooled"
        _add_row(table, cell, f"{r.checkpoint} ({steps_text(r.env_steps)})",
                 r.seed_list, f"{r.arm:.2f}", f"{r.reference:.2f}", f"{r.diff:+.2f}{interval}",
                 p_text(r.p, named=False))
    console.print(table)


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


# What the demo took on 2 idle cores (the README says on which CPU and commit).
DEMO_MINUTES = "about 5 minutes"


def main() -> None:
    """Entry point of the ``dmfbench`` script."""
    app()

