"""A run folder as a type: its files, its record, its integrity manifest and its state.

A run (or a primitive) is complete only when ``manifest.json`` verifies: it is written last, when
training has finished, and lists every result file with its size and SHA-256. Anything else (a
truncated CSV, flipped bytes in the weights, a deleted model, a manifest that does not match) is
*corrupt*: the report skips and names it, ``run`` and ``grid`` move it aside (``.corrupt-N``, never
deleting evidence) and train it again, and ``status`` shows it.

The record files (``config.json``, ``checkpoints.csv``, ``timing.csv``) are what a report needs;
``records_only`` exports them with a manifest of their own, so a results folder can be shipped in
git without weights (the model files are then listed as not shipped, with their hashes).
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dmfbench.experiments.locks import is_locked
from dmfbench.rl.policy_files import META as WEIGHTS_META
from dmfbench.rl.policy_files import WEIGHTS
from dmfbench.safe_io import RecordError, atomic_write_text, load_json_object, read_text

CONFIG, CHECKPOINTS, TIMING = "config.json", "checkpoints.csv", "timing.csv"
MANIFEST = "manifest.json"
# Written in place of the failed record when even that cannot be written (a full disk).
FAILED_MARK = "FAILED"
RECORD_FILES = (CONFIG, CHECKPOINTS, TIMING)
MODEL_FILES = (WEIGHTS, WEIGHTS_META)
MANIFEST_VERSION = 1


@dataclass
class CheckpointResult:
    """The evaluation of one checkpoint."""

    label: int
    env_steps: int
    success_rate: float
    sparse_return: float
    mgr_return: float
    eval_episodes: int
    wall_s: float
    steps_per_s: float


CHECKPOINT_FIELDS = ("label", "env_steps", "success_rate", "sparse_return", "mgr_return",
                     "eval_episodes")


def _reason(exc: Exception) -> str:
    """An error's message without the path it starts with (the caller names the file)."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return text.split(": ", 1)[1] if text.startswith("/") and ": " in text else text


def row_problem(row: CheckpointResult) -> str:
    """Why a checkpoint row's values are impossible ('' when they are not): every value is
    finite, success a rate, env steps and labels non-negative, at least one episode; the
    returns are sums of per-step rewards in [-1, 0] (sparse) and finite (MGR)."""
    if row.label < 0 or row.env_steps < 0:
        return f"label {row.label} and env steps {row.env_steps} must be non-negative"
    if not 0.0 <= row.success_rate <= 1.0:
        return f"success rate {row.success_rate} is not in [0, 1]"
    if not 1 <= row.eval_episodes <= 10_000:
        return f"eval_episodes {row.eval_episodes} is not in 1..10000"
    if not (math.isfinite(row.sparse_return) and row.sparse_return <= 0.0):
        return f"sparse return {row.sparse_return} is not a finite value <= 0"
    if not math.isfinite(row.mgr_return):
        return f"MGR return {row.mgr_return} is not finite"
    for name in ("wall_s", "steps_per_s"):
        value = getattr(row, name)
        if not (math.isnan(value) or 0.0 <= value < math.inf):
            return f"{name} {value} is negative or infinite"
    return ""


def refuse_inside_run(folder: Path, option: str) -> None:
    """A one-line error when ``folder`` lies inside a run or primitive folder (one holding a
    ``config.json``): an output named there would mix into that run's files and manifest."""
    for parent in [folder.absolute(), *folder.absolute().parents]:
        if (parent / CONFIG).is_file() and (parent / CHECKPOINTS).exists():
            raise ValueError(f"{option} {folder}: inside the run folder {parent}; name a folder "
                             "of its own")


def checkpoints_text(rows: Sequence[CheckpointResult]) -> str:
    """``checkpoints.csv`` for ``rows``: the values a result is made of, without wall time."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=CHECKPOINT_FIELDS, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        values = dataclasses.asdict(row)
        writer.writerow({k: (round(values[k], 6) if isinstance(values[k], float) else values[k])
                         for k in CHECKPOINT_FIELDS})
    return buffer.getvalue()


def rows_digest(rows: Sequence[CheckpointResult]) -> str:
    """The SHA-256 of :func:`checkpoints_text`: a snapshot holds it for the rows it continues
    from, so a resume can tell them from rows changed since."""
    return hashlib.sha256(checkpoints_text(rows).encode()).hexdigest()


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class RunFolder:
    """One run or primitive folder."""

    path: Path

    @property
    def name(self) -> str:
        return self.path.name

    def file(self, name: str) -> Path:
        return self.path / name

    @property
    def config_path(self) -> Path:
        return self.path / CONFIG

    @property
    def checkpoints_path(self) -> Path:
        return self.path / CHECKPOINTS

    def exists(self) -> bool:
        return self.path.is_dir()

    # ---------------------------------------------------------------- record

    def read_record(self) -> dict[str, Any]:
        """``config.json`` as a dict; ``ValueError`` naming the file when it is not one."""
        try:
            record = load_json_object(self.config_path)
        except FileNotFoundError:
            raise ValueError(f"{self.config_path}: missing") from None
        except RecordError as exc:
            raise ValueError(f"{self.config_path}: corrupted ({_reason(exc)})") from None
        if "status" not in record:
            raise ValueError(f"{self.config_path}: not a dmfbench run record")
        return record

    # ------------------------------------------------------------------ rows

    def rows(self) -> list[CheckpointResult]:
        """The checkpoint rows, timing included when recorded; a ``ValueError`` naming the file
        when one cannot be read or holds a value outside its domain (a success of 1.5, negative
        env steps, no evaluation episodes)."""
        path = self.checkpoints_path
        try:
            rows = list(csv.DictReader(io.StringIO(read_text(path))))
            timing: dict[str, dict[str, str]] = {}
            if self.file(TIMING).is_file():
                path = self.file(TIMING)
                timing = {r["label"]: r for r in csv.DictReader(io.StringIO(read_text(path)))}
            path = self.checkpoints_path
            results = [CheckpointResult(
                int(r["label"]), int(r["env_steps"]), float(r["success_rate"]),
                float(r["sparse_return"]), float(r["mgr_return"]), int(r["eval_episodes"]),
                float(timing.get(r["label"], {}).get("wall_s", "nan")),
                float(timing.get(r["label"], {}).get("steps_per_s", "nan"))) for r in rows]
        except FileNotFoundError:
            raise ValueError(f"{path}: missing") from None
        except (KeyError, TypeError, ValueError, csv.Error) as exc:
            raise ValueError(f"{path}: unreadable ({_reason(exc)})") from None
        for row in results:
            problem = row_problem(row)
            if problem:
                raise ValueError(f"{self.checkpoints_path}: checkpoint {row.label}: {problem}")
        return results

    def write_rows(self, rows: Sequence[CheckpointResult]) -> None:
        """Rewrite ``checkpoints.csv`` (deterministic: the same seed and config give the same
        bytes) and ``timing.csv`` (wall time and throughput, kept apart), each atomically."""
        atomic_write_text(self.checkpoints_path, checkpoints_text(rows))
        lines = ["label,env_steps,wall_s,steps_per_s"] + [
            f"{r.label},{r.env_steps},{r.wall_s:.3f},{r.steps_per_s:.2f}" for r in rows]
        atomic_write_text(self.file(TIMING), "\n".join(lines) + "\n")

    # -------------------------------------------------------------- manifest

    def write_manifest(self, files: tuple[str, ...] = RECORD_FILES + MODEL_FILES,
                       not_shipped: dict[str, dict[str, Any]] | None = None) -> None:
        """List ``files`` (those present) with size and SHA-256; written last, atomically."""
        entries = {name: {"size": self.file(name).stat().st_size,
                          "sha256": sha256(self.file(name))}
                   for name in files if self.file(name).is_file()}
        data: dict[str, Any] = {"version": MANIFEST_VERSION, "files": entries}
        if not_shipped:
            data["not_shipped"] = not_shipped
        atomic_write_text(self.file(MANIFEST), json.dumps(data, indent=2, sort_keys=True))

    def read_manifest(self) -> dict[str, Any]:
        try:
            data = load_json_object(self.file(MANIFEST))
        except FileNotFoundError:
            raise ValueError("no manifest (training did not finish)") from None
        except RecordError as exc:
            raise ValueError(f"{MANIFEST} is corrupted ({_reason(exc)})") from None
        files = data.get("files")
        if not isinstance(files, dict):
            raise ValueError(f"{MANIFEST} is not a dmfbench manifest")
        # A manifest lists the files of its own folder, by dmfbench's names: never a path that
        # would make verifying it read elsewhere.
        strangers = sorted(set(files) - set(RECORD_FILES + MODEL_FILES))
        if strangers:
            raise ValueError(f"{MANIFEST} lists {strangers[0][:80]!r}, not a run file "
                             f"(one of {', '.join(RECORD_FILES + MODEL_FILES)})")
        return data

    def problems(self, need_model: bool = False) -> str:
        """Why this folder is not a complete, intact result ('' when it is)."""
        if not self.exists():
            return "missing"
        try:
            manifest = self.read_manifest()
        except ValueError as exc:
            return str(exc)
        files = manifest["files"]
        required = RECORD_FILES[:2] + (MODEL_FILES if need_model else ())
        for name in required:
            if name not in files:
                return f"{name} is not in the manifest"
        for name, entry in sorted(files.items()):
            path = self.file(name)
            if not isinstance(entry, dict) or not path.is_file():
                return f"{name} is missing"
            if path.stat().st_size != entry.get("size"):
                return f"{name} has {path.stat().st_size} bytes, the manifest says {entry.get('size')}"
            if sha256(path) != entry.get("sha256"):
                return f"{name} does not match its SHA-256 in the manifest"
        try:
            record = self.read_record()
        except ValueError as exc:
            return str(exc)
        if record.get("status") != "done":
            return f"status is {record.get('status')!r}"
        try:
            self.rows()  # every value in its domain
        except ValueError as exc:
            return str(exc)
        return ""

    def is_complete(self, need_model: bool = False) -> bool:
        """Finished and intact (``need_model``: the weights are there too, as DMF and TL need)."""
        return self.problems(need_model) == ""

    def state(self) -> str:
        """done, corrupt (finished once, fails its manifest now, or says done without one), or ''
        (not finished)."""
        if self.is_complete():
            return "done"
        if self.file(MANIFEST).exists():
            return "corrupt"
        try:
            return "corrupt" if self.read_record().get("status") == "done" else ""
        except ValueError:
            return ""

    def quarantine(self) -> Path:
        """Move a corrupt folder aside (``<name>.corrupt-N``) so it can be trained again."""
        n = 1
        while (target := self.path.with_name(f"{self.path.name}.corrupt-{n}")).exists():
            n += 1
        os.replace(self.path, target)
        return target

    def set_aside_if_corrupt(self) -> Path | None:
        """Before training into this folder: move it aside when it is corrupt (so the evidence is
        kept and training starts clean); return where it went, or None."""

        if self.state() == "corrupt" and not is_locked(self.path):
            return self.quarantine()
        return None

    def export_records(self, target: Path) -> RunFolder:
        """Copy the record files into ``target`` with a manifest of their own; the model files
        are listed under ``not_shipped`` with their sizes and hashes (carried over when this
        folder is itself an export, so a round trip through a results folder keeps them)."""
        if not self.is_complete():
            raise ValueError(f"{self.path}: not complete ({self.problems()})")
        manifest = self.read_manifest()
        files, earlier = manifest["files"], manifest.get("not_shipped") or {}
        target.mkdir(parents=True, exist_ok=True)
        for name in RECORD_FILES:
            if self.file(name).is_file():
                atomic_write_text(target / name, read_text(self.file(name)))
        out = RunFolder(target)
        out.write_manifest(RECORD_FILES, {n: files.get(n, earlier.get(n)) for n in MODEL_FILES
                                          if n in files or n in earlier})
        return out
