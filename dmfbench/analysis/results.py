"""Reading a results folder: every complete run as rows of one long table.

A run folder is read only when its manifest verifies (``rundir.RunFolder``: every result file has
the size and SHA-256 recorded when training finished), its record's fields have their types, and
its ``checkpoints.csv`` holds a numeric row for every planned checkpoint; anything else (running,
failed, truncated, corrupted) is listed in :attr:`Results.skipped` with the reason, never
silently pooled, and never aborts the report.
"""

from __future__ import annotations

import contextlib
import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from dmfbench.experiments.arms import ablation_label
from dmfbench.experiments.primitives import copy_primitive
from dmfbench.experiments.rundir import CHECKPOINTS, CONFIG, MANIFEST, RunFolder, refuse_inside_run
from dmfbench.experiments.transfer import FOLDER, META, TABLE
from dmfbench.safe_io import copy_file, make_dir, read_text, refuse_links, results_folder

RUN_COLUMNS = ("run_id", "task", "env", "method", "seed", "profile", "config_digest")
VALUE_COLUMNS = ("label", "env_steps", "success_rate", "sparse_return", "mgr_return")
COLUMNS = (*RUN_COLUMNS, *VALUE_COLUMNS, "eval_episodes")


class ResultsError(ValueError):
    """A results folder cannot be reported as asked."""


@dataclass
class Results:
    """Complete runs as a long table (one row per run and checkpoint) and what was skipped."""

    frame: pd.DataFrame  # the trained checkpoints: what Table I, the curves and verdicts read
    skipped: list[tuple[str, str]] = field(default_factory=list)
    records: dict[str, dict[str, Any]] = field(default_factory=dict[str, Any])
    root: Path | None = None  # the folder read, for messages
    # Checkpoint 0 of the runs that recorded it: the initial policy before any update (a
    # transferred policy's zero-shot skill); the same columns as ``frame``.
    start: pd.DataFrame = field(default_factory=lambda: pd.DataFrame(columns=list(COLUMNS)))


# What a record's names and its config's text values may hold: they become report labels, table
# cells and file text, so nothing in them may act as Markdown or HTML (a results folder can come
# from anyone). Names are variant-name characters; config text adds the separators of values.
_NAME_CHARS = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_")
_VALUE_CHARS = _NAME_CHARS | frozenset(".,=:+/ ")


def _text_problem(where: str, value: object, allowed: frozenset[str], shown: str) -> str:
    if isinstance(value, str) and (len(value) > 200 or set(value) - allowed):
        return f"config.json: {where} {value[:60]!r} may hold only {shown} (at most 200)"
    return ""


def _record_problem(record: dict[str, Any]) -> str:
    """Why a run record's fields cannot be trusted ('' when they can)."""
    for name, kind in (("task", str), ("env", str), ("method", str), ("profile", str),
                       ("config_digest", str), ("run_id", str)):
        if not isinstance(record.get(name), kind):
            return f"config.json: {name} must be a string, got {record.get(name)!r}"
    for name in ("task", "env", "method", "profile", "config_digest"):
        problem = _text_problem(name, record[name], _NAME_CHARS, "letters, digits, - and _")
        if problem:
            return problem
    config = record.get("config")
    for key, value in (config.items() if isinstance(config, dict) else ()):
        for item in value if isinstance(value, list) else [value]:
            problem = _text_problem(f"config.{key}", item, _VALUE_CHARS,
                                    "letters, digits, spaces and - _ . , = : + /")
            if problem:
                return problem
    problem = provenance_problem(record)
    if problem:
        return problem
    if not isinstance(record.get("seed"), int) or isinstance(record.get("seed"), bool):
        return f"config.json: seed must be an integer, got {record.get('seed')!r}"
    checkpoints = record.get("config", {}).get("checkpoints") if isinstance(
        record.get("config"), dict) else None
    if not isinstance(checkpoints, list) or not checkpoints or not all(
            isinstance(c, int) and not isinstance(c, bool) for c in checkpoints):
        return f"config.json: config.checkpoints must be a list of integers, got {checkpoints!r}"
    return ""


def provenance_problem(record: dict[str, Any]) -> str:
    """Why what a record says of its training (code version, date, env steps, wall time, CPU)
    cannot be reported ('' when it can, or when a field is absent: older records lack some).
    The report counts and prints these, so each must be data of its type and its text plain."""
    for name in ("code_version", "updated_at"):
        value = record.get(name)
        if value is not None and not isinstance(value, str):
            return f"config.json: {name} must be a string, got {str(value)[:60]!r}"
        problem = _text_problem(name, value, _VALUE_CHARS, "letters, digits and - _ . : + /")
        if problem:
            return problem
    steps = record.get("checkpoint_env_steps", {})
    if not isinstance(steps, dict) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in steps.values()):
        return ("config.json: checkpoint_env_steps must map checkpoints to env-step counts, got "
                f"{str(steps)[:60]!r}")
    wall = record.get("wall_s", 0.0)
    if isinstance(wall, bool) or not isinstance(wall, int | float) or not 0 <= wall < float("inf"):
        return f"config.json: wall_s must be seconds (a number >= 0), got {str(wall)[:60]!r}"
    host = record.get("host", {})
    if not isinstance(host, dict) or not all(isinstance(host.get(k, ""), str | None)
                                             for k in ("cpu", "cpu_id")):
        return ("config.json: host must be an object whose cpu and cpu_id are text, got "
                f"{str(host)[:60]!r}")
    return ""


def _read_run(folder: Path) -> tuple[pd.DataFrame | None, dict[str, Any] | None, str]:
    run = RunFolder(folder)
    problem = run.problems()
    record = None
    with contextlib.suppress(ValueError):
        record = run.read_record()
    if problem:
        return None, record, problem
    assert record is not None
    problem = _record_problem(record)
    if problem:
        return None, record, problem
    try:
        table = pd.read_csv(io.StringIO(read_text(run.checkpoints_path)))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError) as exc:
        return None, record, f"checkpoints.csv is corrupted ({exc})"
    missing = [c for c in VALUE_COLUMNS if c not in table.columns]
    if missing:
        return None, record, f"checkpoints.csv lacks columns {missing}"
    numeric = table[list(VALUE_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    if numeric.isna().any().any():
        return None, record, "checkpoints.csv has empty or non-numeric values"
    table[list(VALUE_COLUMNS)] = numeric
    planned = [int(c) for c in record["config"]["checkpoints"]]
    # Checkpoint 0 (the initial policy) is recorded by runs since it was added; older records
    # start at the first trained checkpoint.
    if sorted(table["label"].astype(int).tolist()) not in (sorted(planned),
                                                           sorted([0, *planned])):
        return None, record, "checkpoints.csv does not hold every planned checkpoint"
    for column in RUN_COLUMNS:
        table[column] = record.get(column, record.get("run_id"))
    table["method"] = ablation_label(record)
    if "eval_episodes" not in table.columns:
        table["eval_episodes"] = record.get("config", {}).get("eval_episodes", 0)
    return table[list(COLUMNS)], record, ""


def load_results(root: Path) -> Results:
    """Every run folder directly under ``root`` (the primitive library is not a result)."""
    results_folder(root, ResultsError)
    frames, skipped, records = [], [], {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "primitives"):
        if ".corrupt-" in folder.name or not any(
                (folder / name).exists() for name in (CONFIG, CHECKPOINTS, MANIFEST)):
            continue
        table, record, reason = _read_run(folder)
        if table is None:
            skipped.append((folder.name, reason))
            continue
        frames.append(table)
        records[folder.name] = record or {}
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(
        columns=list(COLUMNS))
    start = frame[frame["label"] == 0].reset_index(drop=True)
    frame = frame[frame["label"] != 0].reset_index(drop=True)
    return Results(frame, skipped, records, root, start)


def select(results: Results, profile: str | None = None) -> tuple[pd.DataFrame, str]:
    """The runs of one profile. Mixed profiles are an error naming them, unless ``profile``
    picks one; a method's ablations are labelled apart (:func:`ablation_label`)."""
    frame = results.frame
    if frame.empty:
        where = f" in {results.root}" if results.root is not None else ""
        # The error is all a user sees (no report is written to list them in): name the first.
        shown = "; ".join(f"{name}: {why}" for name, why in results.skipped[:2])
        more = len(results.skipped) - 2
        raise ResultsError(f"no complete runs to report{where}" + (
            f" ({len(results.skipped)} incomplete or corrupted: {shown}"
            f"{f'; and {more} more' if more > 0 else ''})" if results.skipped
            else "; train some with `dmfbench run` or `dmfbench reproduce`"))
    profiles = sorted(frame["profile"].unique())
    if profile is None:
        if len(profiles) > 1:
            raise ResultsError(f"results mix profiles {', '.join(profiles)}; choose one with "
                               "--profile")
        profile = profiles[0]
    elif profile not in profiles:
        raise ResultsError(f"no runs of profile {profile!r}; present: {', '.join(profiles)}")
    frame = frame[frame["profile"] == profile]
    # Runs of one label (a method, or a method with the config changes its label names) in one
    # cell must share a config digest; ablations have their own labels and sit beside the
    # method. The digest covers the variant's full spec, so it differs between cells by design,
    # and within one it tells a redefined variant or changed checkpoints from the rest.
    digests = frame.groupby(["task", "env", "method"])["config_digest"].nunique()
    mixed = digests[digests > 1]
    if not mixed.empty:
        task, env, method = mixed.index[0]
        rows = frame[(frame.task == task) & (frame.env == env) & (frame.method == method)]
        configs = ", ".join(sorted(rows["config_digest"].unique()))
        raise ResultsError(f"{method} on {task} {env} has runs with different configs "
                           f"({configs}); report them from separate results folders")
    check_budgets(frame)
    return frame.copy(), profile


@dataclass(frozen=True)
class Budget:
    """What stands behind a method's numbers: env steps at each checkpoint, evaluation episodes."""

    steps: tuple[tuple[int, int], ...]  # (checkpoint label, env steps)
    eval_episodes: int

    def __str__(self) -> str:
        episodes = f"{self.eval_episodes} eval episodes"
        # A pilot's forty checkpoints listed one by one would fill a figure's title; when the
        # env steps are a fixed multiple of the labels, the multiple and the ends say it all.
        trained = [(label, value) for label, value in self.steps if label]
        if len(self.steps) > 6 and trained:
            first, last = trained[0], trained[-1]
            per = first[1] // first[0]
            if all(value == label * per for label, value in self.steps):
                return (f"checkpoint k is k x {per:,} env steps ({len(trained)} checkpoints, "
                        f"{first[0]} = {first[1]:,} to {last[0]} = {last[1]:,}); {episodes}")
        steps = ", ".join(f"{label} = {value:,}" for label, value in self.steps)
        return f"env steps at checkpoint {steps}; {episodes}"


def method_budgets(frame: pd.DataFrame) -> dict[tuple[str, str], Budget]:
    """Per task and method, its budget; an error when its runs disagree."""
    out = {}
    for (task, method), rows in frame.groupby(["task", "method"]):
        steps = rows.groupby("label")["env_steps"].unique()
        episodes = rows["eval_episodes"].unique()
        if any(len(v) > 1 for v in steps) or len(episodes) > 1:
            raise ResultsError(
                f"{method} on {task} has runs of different budgets (env steps "
                + ", ".join(f"{int(k)}: {'/'.join(str(int(x)) for x in sorted(v))}"
                            for k, v in steps.items())
                + f"; eval episodes {'/'.join(str(int(e)) for e in sorted(episodes))}); "
                "report them from separate results folders")
        out[(str(task), str(method))] = Budget(
            tuple((int(k), int(v[0])) for k, v in steps.items()), int(episodes[0]))
    return out


def check_budgets(frame: pd.DataFrame) -> None:
    """Runs compared in one report must have the same env steps behind each checkpoint and the
    same evaluation episodes; otherwise a one-line error names the methods and their budgets."""
    budgets = method_budgets(frame)
    for task in sorted({t for t, _ in budgets}):
        mine = {m: budget for (t, m), budget in budgets.items() if t == task}
        if len(set(mine.values())) > 1:
            listed = "; ".join(f"{m}: {budget}" for m, budget in sorted(mine.items()))
            raise ResultsError(f"methods on {task} were trained or evaluated on different "
                               f"budgets and cannot be compared ({listed}); report each budget "
                               "from its own results folder")


def primitive_records(root: Path, profile: str) -> list[dict[str, Any]]:
    """The records (``config.json``) of the complete primitives of ``profile`` in ``root``'s
    library: what a report counts as the compute behind its DMF and TL runs."""
    records = []
    for meta in sorted((root / "primitives").glob("*/*/*/config.json")):
        folder = RunFolder(meta.parent)
        # A record is data: one whose provenance fields are not is left out of the count.
        if folder.is_complete() and (record := folder.read_record()).get("profile") == profile \
                and not provenance_problem(record):
            records.append(record)
    return records


def export_results(source: Path, target: Path, profile: str | None = None,
                   primitives: bool = True) -> tuple[list[Path], list[tuple[str, str]]]:
    """Copy what a shipped results folder needs from ``source`` into ``target``: each complete
    run's records (``RunFolder.export_records``: config, checkpoints, timing, a manifest of its
    own; weights listed as not shipped) and each complete primitive whole (weights included:
    DMF and TL runs need them; ``primitives=False`` leaves them out, e.g. when another shipped
    folder holds them). Only ``profile``'s runs when given (a profile no run has is an error
    naming those present). Returns the folders written and those left out, each with why (not
    finished, corrupt, or a record the report would refuse)."""

    results_folder(source, ResultsError)
    if target.resolve() == source.resolve():
        raise ResultsError(f"-o {target} is the results folder itself (--results {source}); "
                           "export into another folder")
    refuse_inside_run(target, "-o")
    runs = [(RunFolder(p), False) for p in sorted(source.iterdir())
            if p.is_dir() and not p.is_symlink() and p.name != "primitives"
            and ".corrupt-" not in p.name and any((p / n).exists() for n in (CONFIG, MANIFEST))]
    if primitives:
        runs += [(RunFolder(meta.parent), True)
                 for meta in sorted((source / "primitives").glob("*/*/*/config.json"))
                 if ".corrupt-" not in meta.parent.name]
    complete = [(run, is_primitive) for run, is_primitive in runs
                if run.is_complete(need_model=is_primitive)]
    if profile is not None:
        present = sorted({str(run.read_record().get("profile")) for run, _ in complete})
        if complete and profile not in present:
            raise ResultsError(f"--profile {profile!r}: no complete run in {source} has it; "
                               f"present: {', '.join(present)}")
    written, left_out = [], []

    if (source / FOLDER / TABLE).is_file():  # the zero-shot matrix's records travel too
        for name in (TABLE, META):
            if (source / FOLDER / name).is_file():
                copy_file(source / FOLDER / name, make_dir(target / FOLDER, target) / name)
        written.append(target / FOLDER)
    for run, is_primitive in runs:
        problem = run.problems(need_model=is_primitive)
        if problem:
            left_out.append((str(run.path.relative_to(source)), problem))
            continue
        record = run.read_record()
        if profile is not None and record.get("profile") != profile:
            continue
        # What the report would refuse is not shipped: the same rule, told at the export.
        problem = provenance_problem(record) if is_primitive else _record_problem(record)
        if problem:
            left_out.append((str(run.path.relative_to(source)), problem))
            continue
        refuse_links(target / run.path.relative_to(source), target)
        written.append(copy_primitive(run.path, target / run.path.relative_to(source))
                       if is_primitive else run.export_records(target / run.name).path)
    return written, left_out
