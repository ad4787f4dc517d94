"""The transfer matrix: each primitive's zero-shot success on every target variant.

How much a learned policy already solves a new environment before any training there is what
transfer is measured against: a target a primitive solves zero-shot leaves little to transfer.
:func:`dmfbench.experiments.zero_shot.measure` evaluates every complete primitive of a library
on the target variants (the runs' evaluation seeds, deterministic actions) and records the result
in the results folder
(``transfer/zero_shot.csv``, with ``zero_shot.json`` saying how, where and by which code it was
measured), so that a report regenerates the matrix from records alone (``matrix_markdown``).

A library can hold more than one primitive of a variant and seed (one trained before a recipe
change, one after), so each row names the primitive's library key, and the matrix a folder's
runs are judged against holds only the primitives those runs used (``used_primitives``): a
superseded primitive's skill says nothing about the runs' starts.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from dmfbench.envs import suite_order, task_title
from dmfbench.experiments.primitives import shipped_library
from dmfbench.experiments.provenance import cpu_label
from dmfbench.safe_io import load_json_object, read_text

_NAME = re.compile(r"[A-Za-z0-9_-]{1,64}")
FOLDER = "transfer"
TABLE, META = "zero_shot.csv", "zero_shot.json"
_KEY = re.compile(r"[0-9a-f]{12}")  # a library key (dmfbench.experiments.primitives)
COLUMNS = ("task", "primitive", "seed", "key", "env", "episodes", "success_rate",
           "sparse_return", "mgr_return")


def _meta(results: Path) -> dict[str, Any]:
    """How each task's rows were measured, by task (``zero_shot.json``)."""
    path = results / FOLDER / META
    return load_json_object(path) if path.exists() else {}


def read(results: Path) -> pd.DataFrame | None:
    """The recorded matrix of a results folder, or None when it has none; a table that is not
    one (columns, values out of their domain) is a one-line error naming it."""
    path = results / FOLDER / TABLE
    if not path.exists():
        return None
    try:
        table = pd.read_csv(io.StringIO(read_text(path)), dtype={"key": str})
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        raise ValueError(f"{path}: not a zero-shot table ({exc})") from None
    if "key" not in table.columns:  # measured before rows named their primitive: any run's
        table["key"] = ""
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing or not pd.to_numeric(table["success_rate"], errors="coerce").between(0, 1).all():
        raise ValueError(f"{path}: not a zero-shot table (columns {list(COLUMNS)}, success in "
                         "[0, 1])")
    # Names become report text: variant-name characters only, as for run records.
    for column in ("task", "primitive", "env"):
        bad = [v for v in table[column].astype(str) if not _NAME.fullmatch(v)]
        if bad:
            raise ValueError(f"{path}: {column} {bad[0][:40]!r} may hold only letters, digits, "
                             "- and _")
    keys = table["key"].fillna("").astype(str)
    bad = [k for k in keys if k and not _KEY.fullmatch(k)]
    if bad:
        raise ValueError(f"{path}: key {bad[0][:40]!r} is not a library key (12 hex digits)")
    table["key"] = keys
    return table[list(COLUMNS)]


def used_primitives(results: Path) -> set[tuple[str, str, str]]:
    """(task, variant, key) of every primitive a run directly under ``results`` took (its
    record's ``primitives``: ``primitives/<task>/<variant>/<key>``); empty when no run took one.
    A record that cannot be read, or an entry that is not such a path, counts for nothing."""
    used: set[tuple[str, str, str]] = set()
    for config in results.glob("*/config.json"):
        try:
            record = load_json_object(config)
        except (OSError, ValueError):
            continue
        entries = record.get("primitives")
        for entry in entries if isinstance(entries, list) else ():
            parts = entry.split("/") if isinstance(entry, str) else []
            if len(parts) == 4 and parts[0] == "primitives" and _KEY.fullmatch(parts[3]) and \
                    all(_NAME.fullmatch(p) for p in parts[1:3]):
                used.add((parts[1], parts[2], parts[3]))
    return used


@dataclass(frozen=True)
class UsedMatrix:
    """The matrix a folder's runs are judged against."""

    table: pd.DataFrame
    left_out: int  # rows of the library's other primitives (superseded or unused)
    source: Path  # the folder whose records hold it: the folder itself or the shipped library


def read_used(results: Path) -> UsedMatrix | None:
    """The recorded matrix restricted to the primitives ``results``' runs took: the folder's
    own, else the shipped library's (``results/quick``) where the runs took their primitives
    from it (a grid copies them with their keys; an exported folder keeps only the records);
    None when neither holds those primitives. The whole matrix when no run took a primitive,
    or when its rows do not name their primitives (measured by an older dmfbench)."""
    used = used_primitives(results)
    shipped = shipped_library()
    sources = [results, *([shipped] if shipped is not None and used and
                          shipped.resolve() != results.resolve() else [])]
    for source in sources:
        table = read(source)
        if table is None:
            continue
        if not used or not table.key.astype(bool).all():
            return UsedMatrix(table, 0, source) if source == results else None
        mine = [(t, p, k) in used for t, p, k in zip(table.task, table.primitive, table.key)]
        if any(mine):
            return UsedMatrix(table[mine].reset_index(drop=True), len(table) - sum(mine), source)
    return None


def zero_shot_means(results: Path) -> dict[tuple[str, str], dict[str, float]]:
    """(task, target) -> primitive -> zero-shot success, mean over the primitive's seeds, from
    a results folder's matrix of the primitives its runs used (empty when it has none)."""
    used = read_used(results)
    if used is None:
        return {}
    means = used.table.groupby(["task", "env", "primitive"]).success_rate.mean()
    out: dict[tuple[str, str], dict[str, float]] = {}
    for (task, env, primitive), value in means.items():
        out.setdefault((str(task), str(env)), {})[str(primitive)] = float(value)
    return out


def _text(value: object) -> str:
    """A value read from a record as report text: plain characters only."""
    text = str(value) if value is not None else "?"
    return text if re.fullmatch(r"[A-Za-z0-9 _.:+()/-]{1,80}", text) else "?"


def matrix_markdown(results: Path) -> str | None:
    """Per task, a row per primitive and a column per target variant: the mean zero-shot
    success over the primitive's seeds (those the folder's runs took, ``read_used``), with the
    lowest and highest seed; None without records."""
    used = read_used(results)
    if used is None or used.table.empty:
        return None
    table, left_out, meta = used.table, used.left_out, _meta(used.source)
    # No headings: the text is quoted inside other documents.
    lines = ["**Transfer matrix**: zero-shot success of each primitive on each target. "
             "Each primitive's deterministic policy on the target variant before any training "
             "there, on the runs' own evaluation seeds; mean over the primitive's seeds, their "
             "lowest and highest in brackets (`dmfbench primitives zero-shot`)." +
             (f" Only the primitives this folder's runs took ({left_out} rows of other "
              "primitives of the library, superseded or unused, left out)." if left_out else "") +
             ("" if used.source == results else
              " Measured in the shipped primitive library (`results/quick`), where these runs "
              "took their primitives from."),
             ""]
    for task, rows in table.groupby("task", sort=True):
        # The suite's order (the paper's targets, then the shift set by kind), then the rest.
        envs = sorted(rows.env.unique(), key=lambda e: suite_order(str(task), e))
        found = meta.get(str(task))
        how: dict[str, Any] = found if isinstance(found, dict) else {}
        measurements = [m for m in how.get("measurements", [how]) if isinstance(m, dict)]
        when = "; ".join(
            (f"{', '.join(_text(e) for e in m['envs'])} " if len(measurements) > 1 and
             isinstance(m.get("envs"), list) else "") +
            f"measured {_text(m.get('measured_at'))} at {_text(m.get('code_version'))} on "
            f"{_text(cpu_label(m.get('host')))}" for m in measurements)
        lines += [f"*{task_title(str(task))}*: "
                  f"{int(rows.episodes.iloc[0])} episodes a cell (seeds "
                  f"{_text(how.get('episode_seeds'))}), {when}.", "",
                  "| primitive | seeds | " + " | ".join(envs) + " |",
                  "|---|---|" + "---|" * len(envs)]
        for primitive, mine in rows.groupby("primitive", sort=True):
            cells = []
            for env in envs:
                values = mine[mine.env == env].success_rate
                cells.append(f"{values.mean():.2f} [{values.min():.2f}-{values.max():.2f}]"
                             if len(values) else "–")
            seeds = ",".join(str(s) for s in sorted(mine.seed.unique()))
            runs = mine[mine.key != ""].groupby(["seed", "key"]).ngroups
            if runs > mine.seed.nunique():  # a seed with two primitives: say so, not hide it
                seeds += f" ({runs} runs)"
            lines.append(f"| {primitive} | {seeds} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)
