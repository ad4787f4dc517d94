"""Reading a results folder: every complete run as rows of one long table.

A run folder is read only when its ``config.json`` says ``done`` and its ``checkpoints.csv`` holds
a row for every planned checkpoint; anything else (running, failed, truncated, corrupted) is
listed in :attr:`Results.skipped` with the reason, never silently pooled.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

RUN_COLUMNS = ("run_id", "task", "env", "method", "seed", "profile", "config_digest")
VALUE_COLUMNS = ("label", "env_steps", "success_rate", "sparse_return", "mgr_return")


class ResultsError(ValueError):
    """A results folder cannot be reported as asked."""


@dataclass
class Results:
    """Complete runs as a long table (one row per run and checkpoint) and what was skipped."""

    frame: pd.DataFrame
    skipped: list[tuple[str, str]] = field(default_factory=list)
    records: dict[str, dict] = field(default_factory=dict)


def _read_run(folder: Path) -> tuple[pd.DataFrame | None, dict | None, str]:
    try:
        record = json.loads((folder / "config.json").read_text())
    except FileNotFoundError:
        return None, None, "no config.json"
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        return None, None, f"config.json is corrupted ({exc})"
    if not isinstance(record, dict) or "status" not in record:
        return None, None, "config.json is not a dmfbench run record"
    if record["status"] != "done":
        return None, record, f"status is {record['status']!r}"
    try:
        table = pd.read_csv(folder / "checkpoints.csv")
    except FileNotFoundError:
        return None, record, "no checkpoints.csv"
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        return None, record, f"checkpoints.csv is corrupted ({exc})"
    missing = [c for c in VALUE_COLUMNS if c not in table.columns]
    if missing:
        return None, record, f"checkpoints.csv lacks columns {missing}"
    planned = [int(c) for c in record.get("config", {}).get("checkpoints", [])]
    if sorted(table["label"].astype(int).tolist()) != sorted(planned):
        return None, record, "checkpoints.csv does not hold every planned checkpoint"
    if table[list(VALUE_COLUMNS)].isna().any().any():
        return None, record, "checkpoints.csv has empty or non-numeric values"
    for column in RUN_COLUMNS:
        table[column] = record.get(column, record.get("run_id"))
    return table[list(RUN_COLUMNS) + list(VALUE_COLUMNS)], record, ""


def load_results(root: Path) -> Results:
    """Every run folder directly under ``root`` (the primitive library is not a result)."""
    if not root.is_dir():
        raise ResultsError(f"results folder {root} does not exist")
    frames, skipped, records = [], [], {}
    for folder in sorted(p for p in root.iterdir() if p.is_dir() and p.name != "primitives"):
        if not (folder / "config.json").exists() and not (folder / "checkpoints.csv").exists():
            continue
        table, record, reason = _read_run(folder)
        if table is None:
            skipped.append((folder.name, reason))
            continue
        frames.append(table)
        records[folder.name] = record or {}
    frame = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(
        columns=list(RUN_COLUMNS) + list(VALUE_COLUMNS))
    return Results(frame, skipped, records)


def select(results: Results, profile: str | None = None) -> tuple[pd.DataFrame, str]:
    """The runs of one profile and config. Mixed profiles or configs are an error naming them,
    unless ``profile`` picks one (and its configs agree)."""
    frame = results.frame
    if frame.empty:
        raise ResultsError("no complete runs to report" + (
            f" ({len(results.skipped)} incomplete or corrupted: see above)" if results.skipped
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
    # A profile's runs may differ only in what methods need (DMF/TL options are per method).
    digests = frame.groupby(["task", "method"])["config_digest"].nunique()
    mixed = digests[digests > 1]
    if not mixed.empty:
        task, method = mixed.index[0]
        rows = frame[(frame.task == task) & (frame.method == method)]
        configs = ", ".join(sorted(rows["config_digest"].unique()))
        raise ResultsError(f"{method} on {task} has runs with different configs ({configs}); "
                           "report them from separate results folders")
    return frame.copy(), profile
