"""Running a job: the one way every command trains a folder, in this process or a worker's.

``python -m dmfbench.experiments.worker JOB.json [--resume]`` runs one job (``-``: its JSON on
standard input, as the local backend passes it) and exits with :class:`~.exits.ExitCode`; a job
that a grid of other code planned (the JSON's ``planned_by``) is refused.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from dmfbench.experiments.exits import AlreadyComplete, ExitCode, exit_code
from dmfbench.experiments.jobs import ERRORS, Job, RecentRate, write_progress
from dmfbench.experiments.locks import folder_lock
from dmfbench.experiments.provenance import code_digest, code_version
from dmfbench.experiments.rundir import CheckpointResult, RunFolder
from dmfbench.experiments.trainer import train_run
from dmfbench.safe_io import append_text, refuse_links


class OtherCode(ValueError):
    """The worker's code is not the code of the grid that planned its job."""


def planned_here() -> dict[str, str]:
    """What a job planned by this process records of its code (``Job.planned_by``)."""
    return {"version": code_version(), "digest": code_digest()}


def refuse_other_code(planned_by: dict[str, str] | None) -> None:
    """Refuse a job that a grid of other code planned (``planned_by``: :func:`planned_here` in
    the grid's process): the plan chose the folder by that code's run keys, so this code's
    training would be recorded under a key it did not make. It happens when the planner and
    its workers import dmfbench from different trees (a Ray node with another install; a tree
    edited while its grid runs). The package's files decide, not the commit's name."""
    if planned_by is not None and planned_by.get("digest") != code_digest():
        raise OtherCode(f"the grid that planned this job runs dmfbench "
                        f"{planned_by.get('version')} (files {planned_by.get('digest')}), this "
                        f"worker {code_version()} (files {code_digest()}): give the workers the "
                        "grid's code (run grids from a worktree at a fixed commit, and install "
                        "that commit on every node)")


def execute_job(job: Job, resume: bool = False,
                on_progress: Callable[[int, int], None] | None = None,
                log: Callable[[str], None] = lambda _: None) -> list[CheckpointResult]:
    """Train a job's folder under its lock, the one way every command trains a folder: a
    corrupt folder is set aside first, progress goes to ``progress.json`` (and
    ``on_progress``), a failure's traceback to ``errors.log`` before it is re-raised. Returns
    the checkpoint rows."""
    refuse_links(job.folder, job.results_root)  # no folder on the way may be a link
    aside = RunFolder(job.folder).set_aside_if_corrupt()
    if aside is not None:
        log(f"{job.folder.name}: its files fail their manifest; moved to {aside}, training again")
    with folder_lock(job.folder):
        if job.is_complete():
            raise AlreadyComplete(f"{job.folder} is already complete")
        rate = RecentRate()  # from this process's first report on (a resumed run's start)

        def progress(steps: int, total: int) -> None:
            write_progress(job.folder, steps, total, rate.update(steps))
            if on_progress is not None:
                on_progress(steps, total)

        try:
            return train_run(job.spec, job.folder, job.primitive_dirs, on_progress=progress,
                             log=log, resume=resume)
        except Exception:
            append_text(job.folder / ERRORS, traceback.format_exc() + "\n")
            raise


def main(argv: list[str] | None = None) -> int:
    """``python -m dmfbench.experiments.worker JOB.json [--resume]``: run one job here, refusing
    it when the grid that planned it ran other code."""
    args = sys.argv[1:] if argv is None else argv
    job = Job.from_json(sys.stdin.read() if args[0] == "-" else Path(args[0]).read_text())
    try:
        refuse_other_code(job.planned_by)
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
