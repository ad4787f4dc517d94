"""Running one method end to end: resolve and train its primitives, then train and record it."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from dmfbench.experiments.backends import InProcessBackend
from dmfbench.experiments.grid import plan_run, run_grid
from dmfbench.experiments.jobs import Job
from dmfbench.experiments.rundir import CheckpointResult, RunFolder, refuse_inside_run
from dmfbench.experiments.spec import RunSpec
from dmfbench.safe_io import ensure_writable

ProgressHook = Callable[[str, int, int], None]


def execute(spec: RunSpec, results: Path, progress: ProgressHook | None = None,
            log: Callable[[str], None] = print, resume: bool = False,
            jobs: list[Job] | None = None) -> tuple[Path, list[CheckpointResult]]:
    """Train ``spec`` (and any primitives it needs) under ``results``; reuse what is complete.
    With ``resume``, a partial run continues from its last snapshot. This is a one-job grid
    (``jobs``, or :func:`grid.plan_run` of ``spec``) on the in-process backend, so ``run`` and
    ``grid`` share one scheduler: dependencies, locks, skips, corrupt folders set aside,
    primitives copied from other libraries. A failure re-raises its own exception."""

    refuse_inside_run(results, "-o")
    ensure_writable(results)
    jobs = jobs if jobs is not None else plan_run(spec, results)

    def on_progress(job: Job, steps: int, total: int) -> None:
        if progress is not None:
            progress(f"{job.spec.task}/{job.spec.env} {job.spec.method}", steps, total)

    def on_event(state: str, job: Job, detail: str) -> None:
        name = _describe(job)
        if state == "skipped":
            log(f"{name}: found {job.folder}" if job.kind == "primitive"
                else f"{spec.run_id}: already complete, reusing {job.folder}")
        elif state == "copied":
            log(f"{name}: {detail}")
        elif state == "started" and job.kind == "primitive":
            log(f"{name}: not in the library, training it first")
        elif state == "waiting":
            log(f"{name}: {job.folder} is being trained by another process; waiting for it")

    backend = InProcessBackend(on_progress, log)
    outcomes = run_grid(jobs, backend, retries=0, resume=resume, on_event=on_event, poll_s=1.0)
    backend.raise_failure(outcomes)
    return jobs[-1].folder, RunFolder(jobs[-1].folder).rows()


def _describe(job: Job) -> str:
    spec = job.spec
    if job.kind == "primitive":
        return f"primitive {spec.task}/{spec.env} (seed {spec.seed}, {spec.profile})"
    return spec.run_id


_SEEDS_USAGE = "give N (seeds 0..N-1), a list such as 0,2,5 or a range such as 3-4"


# More seeds than this in one command is a typo (a grid of 1,000 seeds is weeks of 2 cores).
MAX_SEEDS = 1000
_SEED_LIMIT = 2 ** 31


def _seed_number(text: str, part: str, digits: str) -> int:
    """One seed of ``--seeds``, checked before any list is built from it."""
    if not digits.isdigit() or len(digits) > 10:
        raise ValueError(f"--seeds {text!r}: {part!r} is not a seed (0..{_SEED_LIMIT - 1}); "
                         f"{_SEEDS_USAGE}")
    value = int(digits)
    if value >= _SEED_LIMIT:
        raise ValueError(f"--seeds {text!r}: {value} is not a seed (0..{_SEED_LIMIT - 1})")
    return value


def _seed_part(text: str, part: str) -> list[int]:
    """One comma-separated part of ``--seeds``: a seed, or an inclusive range ``A-B``."""
    first, dash, last = part.partition("-")
    low = _seed_number(text, part, first)
    high = _seed_number(text, part, last) if dash else low
    if high < low:
        raise ValueError(f"--seeds {text!r}: range {part!r} runs backwards; {_SEEDS_USAGE}")
    if high - low + 1 > MAX_SEEDS:
        raise ValueError(f"--seeds {text!r}: {high - low + 1:,} seeds; at most {MAX_SEEDS:,} "
                         "in one command")
    return list(range(low, high + 1))


def parse_seeds(value: str | int) -> list[int]:
    """``--seeds``: N means seeds 0..N-1; a comma-separated list names them (``0,2,5``), and a
    range ``A-B`` names A..B inclusive (``3-4``, ``0,3-4``)."""
    text = str(value).strip()
    if "," in text or "-" in text:
        seeds = [s for part in text.split(",") if part.strip()
                 for s in _seed_part(text, part.strip())]
    else:
        if not text.isdigit() or len(text) > 10:
            raise ValueError(f"--seeds {text!r}: {_SEEDS_USAGE}")
        if int(text) > MAX_SEEDS:
            raise ValueError(f"--seeds {text}: at most {MAX_SEEDS:,} seeds in one command "
                             "(N counts seeds 0..N-1)")
        seeds = list(range(int(text)))
        if not seeds:
            raise ValueError(f"--seeds {text!r}: N counts seeds (0..N-1) and must be at least 1; "
                             "to name seeds, give a list such as 0, (seed 0 alone), 0,2,5 or 3-4")
    if len(seeds) > MAX_SEEDS:
        raise ValueError(f"--seeds {text!r}: {len(seeds):,} seeds; at most {MAX_SEEDS:,} in one "
                         "command")
    if not seeds or any(s < 0 or s >= 2 ** 31 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: need at least one seed, each in 0..2**31-1, "
                         "no repeats")
    return seeds
