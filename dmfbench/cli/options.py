"""What commands share: option types, parsers and defaults, the one-line error wrapper, and
small printing helpers."""

from __future__ import annotations

import functools
import os
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.markup import escape as _rich_escape
from rich.table import Table

from dmfbench.cli.app import F, console, err_console
from dmfbench.envs import TASK_SPECS
from dmfbench.envs.tasks import paper_tasks
from dmfbench.experiments.exits import exit_code
from dmfbench.rl.config import ALGOS, PROFILES, load_profile_file
from dmfbench.safe_io import os_error_reason

if TYPE_CHECKING:  # imported where used, so that `dmfbench --help` starts fast
    from dmfbench.analysis.report import Report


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


def _choice(*decls: str, names: Sequence[str], help: str, **options: Any) -> Any:
    """An option whose value is one of ``names``: listed in --help and completed by shells; the
    library validates it (a one-line error naming the valid ones)."""
    names = list(names)
    return typer.Option(*decls, metavar="[" + "|".join(names) + "]",
                        autocompletion=lambda: names, help=help, **options)


def _profile_value(value: str | None) -> str | None:
    """A profile's name, or a profile file (``--profile my.toml``), registered for this run
    under the name it gives."""
    if value is None or value in PROFILES or not value.lower().endswith((".toml", ".yaml", ".yml")):
        return value
    try:
        return load_profile_file(value)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


def _method_names() -> list[str]:
    from dmfbench.rl.methods import listed_methods

    return [m.name for m in listed_methods()]


TaskOpt = Annotated[str, _choice("--task", "-t", names=TASK_SPECS, help="the task")]


ProfileOpt = Annotated[str, _choice(
    "--profile", "-p", names=[*PROFILES, "FILE.toml"], callback=_profile_value,
    help="budget and sizes: smoke (seconds, plumbing only), quick (100k env steps), slide "
         "(quick's recipe at 600k env steps, for FetchSlide), paper (the paper's 1M), or a profile file "
         "(a copy of dmfbench/profiles/*.toml, edited); docs/USAGE.md 'Profiles'")]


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
CellsOpt = Annotated[bool, typer.Option(
    "--cells", help="the jobs by cell: a row per arm, a column per target, a mark a seed "
                    "(x done, > running, . queued, ~ interrupted, ! failed, ? missing)")]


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


# Terminal control characters (ESC starts sequences that clear the screen, set the window's
# title or recolour what follows) and bidirectional overrides, which reorder what is shown.
_CONTROL = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u200b-\u200f\u202a-\u202e\u2066-\u2069]")


def plain(text: str) -> str:
    """Text for the terminal as it was written: never rich markup (``[dmf_head=primitive]``
    stays), and a control character shown as its escape (``\\x1b``), since names, labels and
    reasons may come from a folder someone handed you."""
    return _rich_escape(_CONTROL.sub(lambda found: ascii(found.group())[1:-1], text))


def log_line(line: str) -> None:
    """A training or measuring command's log line on stderr, as plain text (``plain``): it may
    name a folder's files or repeat what they held."""
    err_console.print(plain(line), highlight=False)


def _table(title: str, **options: Any) -> Table:
    """The listing commands' table: a rule under the header and no borders, so that rows fit one
    line of an 80-column terminal. ``title`` is plain text (escaped, never rich markup)."""
    from rich import box

    return Table(title=plain(title), box=box.SIMPLE_HEAD, pad_edge=False, collapse_padding=True,
                 show_edge=False, **options)


def _add_row(table: Table, *cells: object) -> None:
    """A table row of plain text: brackets in labels, names and paths are not rich markup."""
    table.add_row(*(plain(str(c)) for c in cells))


def _overrides(config_file: Path | None, overrides: list[str] | None) -> list[str]:
    from dmfbench.rl.config import read_config_file

    items = read_config_file(config_file) if config_file else {}
    return [f"{k}={v}" for k, v in items.items()] + list(overrides or [])


def error_text(exc: BaseException) -> str:
    """An error as its one line: an OS error names its path and what is wrong with it in words
    (``[Errno 17] File exists: 'x'`` says neither that a file is where a folder must go)."""
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {os_error_reason(exc)}"
    if isinstance(exc, OSError) and exc.strerror:  # OSError(errno, text): the text, no [Errno]
        return exc.strerror
    return str(exc)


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
            err_console.print(f"[bold red]error:[/] {plain(error_text(exc))}", highlight=False,
                              soft_wrap=True)
            raise typer.Exit(int(code)) from None

    return wrapper  # type: ignore[return-value]


def _load_variants(path: Path | None) -> None:
    if path is not None:
        from dmfbench.envs import load_variants_file

        load_variants_file(path)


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


def _print_report(report: Report) -> None:
    # The long table: a row per cell and arm reads in a terminal; the paper's 18-column layout
    # is in the report folder's table.md.
    console.print(f"[bold]Table I, measured (profile {report.profile}), the paper's in brackets[/]")
    typer.echo(report.beside_paper)
    for verdict in report.verdicts:
        typer.echo(f"[{verdict.status}] {verdict.task}: {verdict.claim}: {verdict.evidence}")
    for name, why in report.skipped:
        err_console.print(plain(f"skipped {name}: {why}"), highlight=False)
