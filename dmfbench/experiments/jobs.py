"""Jobs: the unit a grid schedules (train one run or one primitive into one folder).

A job is plain JSON, so a local worker process or a Ray task can run it. Running a job takes the
folder's lock, so two processes (or two grids) never train the same folder at once; a failure is
appended to the folder's ``errors.log`` and re-raised.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dmfbench.envs import load_variants_file
from dmfbench.experiments.arms import ablation_label
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.spec import RunSpec
from dmfbench.rl.config import config_from_dict
from dmfbench.safe_io import (
    RecordError,
    atomic_write_text,
    load_json_object,
    make_dir,
    read_text,
    typed,
)

PROGRESS = "progress.json"
ERRORS = "errors.log"


def last_error(folder: Path) -> str:
    """The last line of the folder's ``errors.log`` (why its job failed), or ''."""
    try:
        lines = [ln for ln in read_text(folder / ERRORS).splitlines() if ln.strip()]
    except (OSError, RecordError):
        return ""
    return lines[-1] if lines else ""


def job_name(kind: str, task: str, env: str, label: str, seed: object) -> str:
    """``push/env-3 dmf3-mgr [dmf_critic_init=primitive] s2``; a primitive is named by its
    variant alone (``primitive push/p1 s2``), its recipe being the profile's."""
    if kind == "primitive":
        return f"primitive {task}/{env} s{seed}"
    return f"{task}/{env} {label} s{seed}"


@dataclass
class Job:
    """Train ``spec`` into ``folder``, using the primitives in ``primitive_dirs``."""

    kind: str  # "run" or "primitive"
    spec: RunSpec
    folder: Path
    primitive_dirs: list[Path] = field(default_factory=list)
    depends_on: list[str] = field(default_factory=list)  # keys of jobs that must finish first
    variants_files: list[str] = field(default_factory=list)  # user variants the job needs
    # A complete primitive in another library (``--primitives-from``, the shipped one) that
    # this job copies instead of training; the driver copies it, so workers never see it.
    copy_from: Path | None = None
    # The code of the grid that planned the job, which chose its folder by that code's run
    # keys: its ``version`` and ``digest`` (provenance.code_version, code_digest). A worker
    # of other code refuses the job (``worker.refuse_other_code``).
    planned_by: dict[str, str] | None = None

    def is_complete(self) -> bool:
        """Finished and intact; a primitive also needs its weights (DMF and TL load them)."""

        return RunFolder(self.folder).is_complete(need_model=self.kind == "primitive")

    @property
    def label(self) -> str:
        """The method and what its config changes from the profile, as reports label it."""

        if self.kind == "primitive":
            return self.spec.method
        return ablation_label({"method": self.spec.method, "profile": self.spec.profile,
                               "config": self.spec.config.to_dict(),
                               "identity": self.spec.identity()})

    @property
    def name(self) -> str:
        """What the grid's log and ``status`` call the job."""
        return job_name(self.kind, self.spec.task, self.spec.env, self.label, self.spec.seed)

    @property
    def key(self) -> str:
        """Unique name of the job: its folder."""
        return str(self.folder)

    def absolute(self) -> Job:
        """This job with absolute paths, for a worker that starts in another working folder
        (a local worker runs in its run folder, a Ray task wherever Ray puts it): a relative
        ``results`` would otherwise be read from there."""
        return dataclasses.replace(self, folder=self.folder.absolute(),
                                   primitive_dirs=[p.absolute() for p in self.primitive_dirs],
                                   variants_files=[str(Path(v).absolute())
                                                   for v in self.variants_files])

    def to_json(self) -> str:
        """Serialise (the config as its dict)."""
        spec = dataclasses.asdict(self.spec)
        spec["config"] = self.spec.config.to_dict()
        return json.dumps({"kind": self.kind, "spec": spec, "folder": str(self.folder),
                           "primitive_dirs": [str(p) for p in self.primitive_dirs],
                           "depends_on": self.depends_on,
                           "variants_files": self.variants_files,
                           "planned_by": self.planned_by})

    @classmethod
    def from_json(cls, text: str) -> Job:
        """Inverse of :meth:`to_json`."""
        data = json.loads(text)
        spec = dict(data["spec"])
        spec["config"] = config_from_dict(spec["config"])
        if spec.get("primitives") is not None:
            spec["primitives"] = tuple(spec["primitives"])
        return cls(data["kind"], RunSpec(**spec), Path(data["folder"]),
                   [Path(p) for p in data["primitive_dirs"]], list(data["depends_on"]),
                   list(data.get("variants_files", [])), planned_by=data.get("planned_by"))

    @property
    def results_root(self) -> Path:
        """The results folder the job's folder belongs to: a run's parent, a primitive's
        library three levels up (``primitives/<task>/<variant>/<key>``)."""
        return self.folder.parents[3 if self.kind == "primitive" else 0]

    def make_folder(self) -> Path:
        """Create the job's folder, refusing any link between the results folder and it
        (a planted link would receive the run's files)."""
        return make_dir(self.folder, self.results_root)

    def load_variants(self) -> None:
        """Register the user variants this job's env may come from (in a fresh worker)."""

        for path in self.variants_files:
            load_variants_file(path)


class RecentRate:
    """Env steps per second over about the last ``window_s`` seconds of progress reports.

    A rate averaged since the process started stays low long after a pause (a ``kill -STOP``
    to free the cores for a measurement, a laptop asleep): stopped for 15 of its 30 minutes,
    a run would report half its speed, and ``status`` twice the time left. Over a window, the
    rate is the run's own again ``window_s`` after it resumes."""

    def __init__(self, window_s: float = 300.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.window_s, self.clock = window_s, clock
        self.samples: deque[tuple[float, int]] = deque()

    def update(self, steps: int, now: float | None = None) -> float:
        """Record a report of ``steps`` env steps done (at ``now``, by default the clock's
        time); the rate over the window up to it."""
        now = self.clock() if now is None else now
        self.samples.append((now, steps))
        # Keep one report at least window_s old, so the rate spans the whole window.
        while len(self.samples) > 2 and now - self.samples[1][0] >= self.window_s:
            self.samples.popleft()
        then, steps_then = self.samples[0]
        return (steps - steps_then) / max(now - then, 1e-9)


def write_progress(folder: Path, steps: int, total: int, steps_per_s: float) -> None:
    """Record a run's progress for the grid's bar and ``dmfbench status``."""
    atomic_write_text(folder / PROGRESS, json.dumps(
        {"env_steps": steps, "total_env_steps": total, "steps_per_s": round(steps_per_s, 2)}))


def read_progress(folder: Path) -> dict[str, Any] | None:
    """A run's last progress record, if any: its fields as numbers, or None when it cannot be
    read or its values are not what :func:`write_progress` writes (it is not in the manifest,
    so it is read as data, never trusted)."""
    try:
        data = load_json_object(folder / PROGRESS)
    except (OSError, RecordError):
        return None
    steps, total = typed(data.get("env_steps"), int), typed(data.get("total_env_steps"), int)
    rate = typed(data.get("steps_per_s"), float)
    if steps is None or total is None or rate is None or min(steps, total, rate) < 0:
        return None
    return {"env_steps": steps, "total_env_steps": total, "steps_per_s": rate}


@dataclass
class Outcome:
    """How one job of a grid ended."""

    job: Job
    state: str  # "done", "skipped" or "failed"
    attempts: int = 0
    reason: str = ""
