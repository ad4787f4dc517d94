"""Jobs: the unit a grid schedules (train one run or one primitive into one folder).

A job is plain JSON, so a local worker process or a Ray task can run it. Running a job takes the
folder's lock, so two processes (or two grids) never train the same folder at once; a failure is
appended to the folder's ``errors.log`` and re-raised.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import json
import os
import traceback
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .config import RunSpec, config_from_dict
from .exits import AlreadyComplete, ExitCode, FolderLocked, exit_code
from .safe_io import (
    RecordError,
    append_text,
    atomic_write_text,
    load_json_object,
    make_dir,
    open_no_follow,
    read_text,
    refuse_links,
    typed,
)

if TYPE_CHECKING:
    from .rundir import CheckpointResult

LOCK = ".lock"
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

    def is_complete(self) -> bool:
        """Finished and intact; a primitive also needs its weights (DMF and TL load them)."""
        from .rundir import RunFolder

        return RunFolder(self.folder).is_complete(need_model=self.kind == "primitive")

    @property
    def label(self) -> str:
        """The method and what its config changes from the profile, as reports label it."""
        from .results import ablation_label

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
                           "variants_files": self.variants_files})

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
                   list(data.get("variants_files", [])))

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
        from .envs import load_variants_file

        for path in self.variants_files:
            load_variants_file(path)


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold an exclusive lock on a run folder; :class:`FolderLocked` if another process has it.
    A folder this call created and that holds nothing but the lock afterwards (the run failed
    before writing anything) is removed, so a bad input never leaves an empty run folder."""
    if folder.is_symlink():
        raise ValueError(f"{folder} is a link; dmfbench never trains through a link inside a "
                         "results folder (remove it, or name the real folder)")
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    # Held for the duration of the block; a planted link is refused, never truncated through.
    handle = os.fdopen(open_no_follow(folder / LOCK, os.O_RDWR | os.O_CREAT), "a+")
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise FolderLocked(f"{folder} is being trained by another process (lock held); "
                               "wait for it or stop it first") from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        yield
    finally:
        handle.close()
        if created and {p.name for p in folder.iterdir()} <= {LOCK}:
            (folder / LOCK).unlink(missing_ok=True)
            with contextlib.suppress(OSError):
                folder.rmdir()


def is_locked(folder: Path) -> bool:
    """Whether some process holds the folder's lock right now."""
    return lock_held(folder / LOCK)


def lock_held(path: Path) -> bool:
    """Whether some process holds an exclusive ``flock`` on ``path`` right now (a lock dies with
    its process, so a crashed holder never reads as alive, and a reused PID cannot fool it)."""
    if not path.is_file():
        return False
    with open(path) as handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return True
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
    return False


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


def execute_job(job: Job, resume: bool = False,
                on_progress: Callable[[int, int], None] | None = None,
                log: Callable[[str], None] = lambda _: None) -> list[CheckpointResult]:
    """Train a job's folder under its lock, the one way every command trains a folder: a
    corrupt folder is set aside first, progress goes to ``progress.json`` (and
    ``on_progress``), a failure's traceback to ``errors.log`` before it is re-raised. Returns
    the checkpoint rows."""
    import time

    from .rundir import RunFolder
    from .training import train_run

    refuse_links(job.folder, job.results_root)  # no folder on the way may be a link
    aside = RunFolder(job.folder).set_aside_if_corrupt()
    if aside is not None:
        log(f"{job.folder.name}: its files fail their manifest; moved to {aside}, training again")
    with folder_lock(job.folder):
        if job.is_complete():
            raise AlreadyComplete(f"{job.folder} is already complete")
        start = time.perf_counter()
        first: list[int] = []  # env steps at this process's first report (a resumed run's start)

        def progress(steps: int, total: int) -> None:
            first[:] = first or [steps]
            rate = (steps - first[0]) / max(time.perf_counter() - start, 1e-9)
            write_progress(job.folder, steps, total, rate)
            if on_progress is not None:
                on_progress(steps, total)

        try:
            return train_run(job.spec, job.folder, job.primitive_dirs, on_progress=progress,
                             log=log, resume=resume)
        except Exception:
            append_text(job.folder / ERRORS, traceback.format_exc() + "\n")
            raise


def main(argv: list[str] | None = None) -> int:
    """``python -m dmfbench.jobs JOB.json [--resume]``: run one job in this process (``-``:
    the job's JSON on standard input, as the local backend passes it)."""
    import sys

    args = sys.argv[1:] if argv is None else argv
    job = Job.from_json(sys.stdin.read() if args[0] == "-" else Path(args[0]).read_text())
    try:
        job.load_variants()
        execute_job(job, resume="--resume" in args)
    except Exception as exc:  # a training failure's traceback is in the folder's errors.log
        code = exit_code(exc)
        if code != ExitCode.COMPLETE:
            print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return int(code if code in (ExitCode.LOCKED, ExitCode.COMPLETE) else ExitCode.FAILED)
    return int(ExitCode.OK)


if __name__ == "__main__":
    raise SystemExit(main())
