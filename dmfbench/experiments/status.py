"""What a grid has done, from its results folder alone: the plan it wrote (``grid.json``), each
folder's state (done, corrupt, running, failed, interrupted, queued, missing), and the rows
``dmfbench status`` prints, with a running job's live rate.

Several grids may share a results folder (two one-worker chains keep two cores busy to the end).
Each holds a lock in ``.grids/`` while it runs and tags its plan's entries with it, so the plan a
later grid writes keeps every job of a grid still running, started or not."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import re
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dmfbench.experiments.arms import ablation_label
from dmfbench.experiments.jobs import ERRORS, PROGRESS, Job, last_error, read_progress
from dmfbench.experiments.locks import is_locked, lock_held
from dmfbench.experiments.provenance import code_version
from dmfbench.experiments.rates import costed_rate, measured_rates
from dmfbench.experiments.rundir import CONFIG, FAILED_MARK, RunFolder
from dmfbench.rl.config import LEARNERS
from dmfbench.rl.methods import find_method
from dmfbench.safe_io import (
    RecordError,
    atomic_write_text,
    load_json,
    load_json_object,
    results_folder,
    typed,
)

PLAN = "grid.json"
GRIDS = ".grids"  # one lock file a running grid, named by the token its plan entries carry
_TOKEN = re.compile(r"[0-9]+-[0-9a-f]{8}")
_VERSION = re.compile(r"[0-9A-Za-z.+_-]{1,80}")  # what ``provenance.source_version`` writes


@contextlib.contextmanager
def running_grid(jobs: Sequence[Job], results: Path,
                 learner_of: Callable[[Job], str] | None = None) -> Iterator[None]:
    """Write the grid's plan (``write_plan``) and hold its lock for the block (the grid's run),
    so that a grid started meanwhile on the same folder keeps this one's jobs in the plan it
    writes."""
    token = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
    lock = results / GRIDS / f"{token}.lock"
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "w") as handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            write_plan(jobs, results, grid=token, learner_of=learner_of)
            yield
        finally:
            lock.unlink(missing_ok=True)
            with contextlib.suppress(OSError):  # the last grid out leaves no trace
                lock.parent.rmdir()


def grid_running(results: Path, token: object) -> bool:
    """Whether the grid whose plan entries carry ``token`` is running now (its lock held). A
    token that is not one :func:`running_grid` makes (a hand-edited plan) names no grid."""
    return (isinstance(token, str) and _TOKEN.fullmatch(token) is not None
            and lock_held(results / GRIDS / f"{token}.lock"))


def write_plan(jobs: Sequence[Job], results: Path, grid: str | None = None,
               learner_of: Callable[[Job], str] | None = None) -> None:
    """Record the grid's jobs so ``dmfbench status`` can tell what is missing, which code will
    train each and, given ``learner_of`` (``grid.planned_learner``), with which learner, so a
    job not started is costed at its learner's rate. The jobs of the plan before that whose grid
    is still running (another grid on the same folder, perhaps of other code), or whose folder
    another process trains now, stay listed after them."""
    code = code_version()  # the planner's: its workers train with it (``refuse_other_code``)
    entries = [{"kind": j.kind, "folder": _plan_path(results, j.folder), "task": j.spec.task,
                "env": j.spec.env, "method": j.spec.method, "label": j.label,
                "seed": j.spec.seed, "total_env_steps": j.spec.config.checkpoint_steps()[-1],
                "code": code, **({"learner": learner_of(j)} if learner_of else {}),
                **({"grid": grid} if grid else {})} for j in jobs]
    try:
        earlier = read_plan(results) or []
    except ValueError:  # an unreadable plan is replaced, as before
        earlier = []
    ours = {e["folder"] for e in entries}
    entries += [e for e in earlier if e["folder"] not in ours
                and (grid_running(results, e.get("grid"))
                     or is_locked(plan_folder(results, e["folder"])))]
    atomic_write_text(results / PLAN, json.dumps({"jobs": entries}, indent=1))


def _plan_path(results: Path, folder: Path) -> str:
    """How the plan names a job's folder: relative to the results folder, so that the plan reads
    the same from any working folder and after the results folder moves."""
    try:
        return folder.absolute().relative_to(results.absolute()).as_posix()
    except ValueError:  # a folder outside the results folder: named as it is
        return str(folder)


def plan_folder(results: Path, name: str) -> Path:
    """The folder a plan entry names (relative entries are under the results folder)."""
    path = Path(name)
    return path if path.is_absolute() else results / path


def _recorded_status(folder: Path) -> str:
    """The status ``config.json`` records, or '' when it cannot be read."""
    try:
        record = load_json_object(folder / CONFIG)
    except (OSError, ValueError):
        return ""
    return typed(record.get("status"), str) or ""


def folder_state(folder: Path) -> str:
    """done, corrupt, running, failed, interrupted (resumable) or missing, from the folder alone
    (status calls a missing job of a grid still running "queued")."""
    state = RunFolder(folder).state()
    if state:
        return state
    if not folder.exists():
        return "missing"
    if is_locked(folder):
        return "running"
    if (folder / ERRORS).exists() or (folder / FAILED_MARK).exists() or \
            _recorded_status(folder) == "failed":
        return "failed"
    if (folder / "state.json").exists():
        return "interrupted"
    return "missing" if not (folder / CONFIG).exists() else "interrupted"


PLAN_FIELDS = {"kind": str, "folder": str, "task": str, "env": str, "method": str, "seed": int,
               "total_env_steps": int}


def read_plan(results: Path) -> list[dict[str, Any]] | None:
    """The jobs ``grid.json`` lists, or None when there is none; an unreadable or malformed one is
    a one-line error naming it."""
    path = results / PLAN
    if not path.exists():
        return None
    try:
        data = load_json(path)
    except RecordError as exc:
        raise ValueError(f"{exc}; not a grid plan: delete it or run the grid again") from None
    jobs = data.get("jobs") if isinstance(data, dict) else None
    if not isinstance(jobs, list) or not all(
            isinstance(j, dict) and all(isinstance(j.get(k), t) for k, t in PLAN_FIELDS.items())
            for j in jobs):
        raise ValueError(f"{path}: not a grid plan (expected jobs with "
                         f"{', '.join(PLAN_FIELDS)}); delete it or run the grid again")
    for job in jobs:
        # A plan names folders inside its results folder; one naming any other place is not
        # one dmfbench wrote, and status never reads or locks through it.
        folder = Path(job["folder"])
        if folder.is_absolute():  # plans written before they named folders relatively
            folder = Path(os.path.relpath(folder, results.absolute()))
        if ".." in folder.parts or not folder.parts:
            raise ValueError(f"{path}: job folder {job['folder'][:80]!r} is outside the results "
                             "folder; delete the plan or run the grid again")
    return jobs


def status_rows(results: Path) -> list[dict[str, Any]]:
    """The state of every job of the last grid under ``results`` (or of every run folder)."""
    results_folder(results)
    planned = read_plan(results)
    if planned is None:  # no grid ran here: every run folder, described by its own record
        planned = [_entry_from_record(results, p) for p in sorted(results.iterdir())
                   if (p / CONFIG).exists()]
    else:
        planned += _running_unplanned(results, planned)
    rows = []
    for entry in planned:
        folder = plan_folder(results, entry["folder"])
        state = folder_state(folder)
        if state == "missing" and grid_running(results, entry.get("grid")):
            state = "queued"
        record = _read_record_or_none(folder)
        quiet = _since_report_s(folder) if state == "running" else None
        rows.append({**entry, "folder": str(folder),
                     "label": entry.get("label") or _label_of(entry, record),
                     "state": state, "env_steps": _env_steps(folder, record),
                     "steps_per_s": (_live_rate(folder) if state == "running"
                                     and (quiet or 0.0) < QUIET_AFTER_S else None),
                     "since_report_s": quiet,
                     "error": last_error(folder) if state == "failed" else "",
                     "code_version": _code_of(entry, record),
                     "profile": typed((record or {}).get("profile"), str),
                     "learner": _learner(entry, record)})
    return rows


# One character a job's state, for ``status --cells``: a table's 60 jobs on one screen.
STATE_MARKS = {"done": "x", "running": ">", "queued": ".", "interrupted": "~", "failed": "!",
               "missing": "?"}


@dataclass(frozen=True)
class CellView:
    """The jobs of ``status_rows`` by cell: a row per arm (its label), a column per target
    (``task/env``, in plan order), and in each cell one mark a seed of ``seeds`` (the grid's,
    in order; ``STATE_MARKS``, a space where the arm has no job at that seed); the primitives
    by variant (``task/p1``) the same way."""

    seeds: list[int]
    cells: list[str]
    arms: dict[str, dict[str, str]]
    primitives: dict[str, str]


def by_cell(rows: Sequence[dict[str, Any]]) -> CellView:
    """``rows`` (``status_rows``) as a :class:`CellView`."""
    seeds = sorted({int(r["seed"]) for r in rows})
    at = {seed: i for i, seed in enumerate(seeds)}
    cells: list[str] = []
    arms: dict[str, dict[str, list[str]]] = {}
    primitives: dict[str, list[str]] = {}
    for r in rows:
        where = f"{r['task']}/{r['env']}"
        if r["kind"] == "primitive":
            marks = primitives.setdefault(where, [" "] * len(seeds))
        else:
            cells += [where] if where not in cells else []
            row = arms.setdefault(r.get("label") or r["method"], {})
            marks = row.setdefault(where, [" "] * len(seeds))
        marks[at[int(r["seed"])]] = STATE_MARKS.get(r["state"], "?")
    return CellView(seeds, cells,
                    {arm: {c: "".join(m) for c, m in row.items()} for arm, row in arms.items()},
                    {p: "".join(m) for p, m in primitives.items()})


@dataclass(frozen=True)
class StatusSummary:
    """What ``dmfbench status`` says under its table, as data (``--json`` gives it whole)."""

    states: dict[str, int]  # jobs in each state
    code_versions: dict[str, int]  # jobs each code version trained or will train
    jobs_without_code: int  # planned before plans named their code
    env_steps_done: int
    env_steps_total: int
    # The running jobs' live rates together, and the hours the rest takes at it: a grid whose
    # next jobs are slower (DMF after DDPG) or stop early (a primitive once competent) differs.
    running_steps_per_s: float
    hours_at_running_rate: float | None
    # The jobs not done at the folder's measured rates (``core_hours_left``); None where the
    # records name no profile or several, or nothing is left.
    core_hours_left: float | None
    rates: dict[str, float]  # env steps/s a core by kind of run (``dmf``) and learner
    # (``dmf/jax``), as measured
    rates_from_this_cpu: bool
    rates_scaled: list[str]  # how jobs on a learner their kind has not run on were costed


def summarize(results: Path, rows: list[dict[str, Any]]) -> StatusSummary:
    """The counts, progress and cost of the jobs ``status_rows`` lists."""
    states: dict[str, int] = {}
    codes: dict[str, int] = {}
    for row in rows:
        states[row["state"]] = states.get(row["state"], 0) + 1
        if row["code_version"]:
            codes[row["code_version"]] = codes.get(row["code_version"], 0) + 1
    total = sum(r["total_env_steps"] for r in rows)
    done = sum(min(r["env_steps"], r["total_env_steps"]) for r in rows)
    pace = sum(r.get("steps_per_s") or 0.0 for r in rows)
    cost = core_hours_left(results, rows) if done < total else None
    hours, rates, here, scaled = cost if cost is not None else (None, {}, False, [])
    return StatusSummary(
        states=dict(sorted(states.items())), code_versions=dict(sorted(codes.items())),
        jobs_without_code=sum(not r["code_version"] for r in rows) if codes else 0,
        env_steps_done=done, env_steps_total=total, running_steps_per_s=pace,
        hours_at_running_rate=(total - done) / pace / 3600 if pace else None,
        core_hours_left=hours, rates=rates, rates_from_this_cpu=here, rates_scaled=scaled)


def core_hours_left(results: Path, rows: list[dict[str, Any]]
                    ) -> tuple[float, dict[str, float], bool, list[str]] | None:
    """Core-hours the jobs not done need at the rates this folder's runs trained at
    (their kind's, and learner's where a job's record or plan entry names it:
    ``rates.costed_rate``, as a grid costs its plan), with those rates, whether they are this
    CPU's and how the jobs on a learner their kind has not run on were costed. Steadier than
    the running jobs' rate, which a job beside them slows. None where the records name no
    profile or several (another profile's runs train at another speed)."""
    profiles = {r["profile"] for r in rows if r["profile"]}
    if len(profiles) != 1:
        return None
    measured, same_cpu = measured_rates(results, profiles.pop())
    seconds = 0.0
    scaled: dict[str, None] = {}  # each way of scaling once, in the order the jobs need them
    for row in rows:
        method = find_method(row["method"])
        if row["state"] == "done" or method is None:
            continue
        rate, how = costed_rate(measured, method.init, row["learner"])
        seconds += max(row["total_env_steps"] - row["env_steps"], 0) / rate
        if how:
            scaled[how] = None
    return seconds / 3600, measured, same_cpu, list(scaled)


def _learner(entry: dict[str, Any], record: dict[str, Any] | None) -> str | None:
    """The learner that trained a job (its record's), or that will (its plan entry's); None
    where neither names one that exists (older plans, a hand-edited file)."""
    said = typed((record or {}).get("learner"), str) or typed(entry.get("learner"), str)
    return said if said in LEARNERS else None


def _code_of(entry: dict[str, Any], record: dict[str, Any] | None) -> str:
    """The code version that trained a job (its record's), or that will (its plan entry's, for a
    job not started; plans written before entries named it say nothing: '')."""
    said = typed((record or {}).get("code_version"), str) or typed(entry.get("code"), str) or ""
    # Read from a folder that may come from anyone, and printed: a version's characters only.
    return said if _VERSION.fullmatch(said) else ("?" if said else "")


# A running job reports every 50 env steps; its longest silence is an evaluation (seconds to a
# minute or two). One quiet for longer is stopped (kill -STOP), starved or hung: its last rate
# is not its rate now, so status leaves it out of the time left and says how long it has been.
QUIET_AFTER_S = 600.0


def _since_report_s(folder: Path) -> float | None:
    """Seconds since a running job last wrote ``progress.json`` (None before its first)."""
    try:
        return max(time.time() - (folder / PROGRESS).lstat().st_mtime, 0.0)  # no link followed
    except OSError:
        return None


def _running_unplanned(results: Path, planned: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Folders another process is training now that the plan does not list: a grid that started
    them after a later grid wrote its plan, or a ``dmfbench run``. Each described by its record."""
    known = {plan_folder(results, e["folder"]).resolve() for e in planned}
    library = results / "primitives"
    candidates = [p for p in results.iterdir() if p.is_dir() and p != library]
    candidates += [p for p in library.glob("*/*/*") if p.is_dir()]
    out = []
    for folder in sorted(candidates):
        if folder.resolve() in known or not is_locked(folder):
            continue
        entry = _entry_from_record(results, folder)
        if folder.is_relative_to(library):
            entry["kind"] = "primitive"
        out.append(entry)
    return out


def _live_rate(folder: Path) -> float | None:
    """A running job's env steps per second over its last minutes (``RecentRate``), from
    ``progress.json``."""
    rate = (read_progress(folder) or {}).get("steps_per_s", 0.0)
    return rate if rate > 0 else None


def _entry_from_record(results: Path, folder: Path) -> dict[str, Any]:
    """A plan entry for a folder no plan lists, from its own record; its folder named as a
    plan names one (relative to ``results``, which ``status_rows`` joins it to again)."""
    record = _read_record_or_none(folder) or {}
    def field(name: str, kind: type) -> Any:
        value = typed(record.get(name), kind)
        return "?" if value is None else value

    return {"kind": "run", "folder": _plan_path(results, folder), "task": field("task", str),
            "env": field("env", str), "method": field("method", str),
            "seed": field("seed", int), "total_env_steps": _largest(record.get("planned_env_steps"))}


def _largest(steps: object) -> int:
    """The largest env-step count of a record's ``{label: env steps}`` map; 0 when it is not
    one (a record is read as data: ``null``, ``[1]`` or ``1e400`` there are nothing)."""
    values = [typed(v, int) for v in steps.values()] if isinstance(steps, dict) else []
    return max((v for v in values if v is not None and v >= 0), default=0)


def _read_record_or_none(folder: Path) -> dict[str, Any] | None:
    try:
        return RunFolder(folder).read_record()
    except ValueError:
        return None


def _label_of(entry: dict[str, Any], record: dict[str, Any] | None) -> str:
    """A plan written before grids recorded labels: the label from the run's own record."""
    if entry.get("kind") == "run" and record is not None and isinstance(record.get("method"), str):
        return ablation_label(record)
    return str(entry.get("method", "?"))


def _env_steps(folder: Path, record: dict[str, Any] | None) -> int:
    """Env steps trained: the live progress, else the record's last checkpoint (an exported or
    copied folder keeps no ``progress.json``)."""
    progress = read_progress(folder)
    if progress:
        return int(progress["env_steps"])
    return _largest((record or {}).get("checkpoint_env_steps"))


__all__ = ["GRIDS", "PLAN", "StatusSummary", "core_hours_left", "folder_state", "grid_running",
           "read_plan", "running_grid", "status_rows", "summarize", "write_plan"]
