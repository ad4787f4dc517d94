"""Running one method end to end: resolve and train its primitives, then train and record it."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .config import RunSpec, apply_overrides, get_profile
from .envs import get_task, get_variant, primitives
from .exits import AlreadyComplete
from .jobs import Job, execute_job
from .methods import parse_method
from .models import ensure_writable
from .primitives import ensure_primitives, needed_primitives
from .rundir import RunFolder
from .training import CheckpointResult, read_rows

ProgressHook = Callable[[str, int, int], None]


def make_spec(method: str, task: str, env: str, seed: int = 0, profile: str = "smoke",
              overrides: list[str] | dict[str, Any] | None = None,
              primitive_names: Sequence[str] | None = None) -> RunSpec:
    """Validate every input of a run and return its :class:`RunSpec` (one-line errors)."""
    get_task(task)
    get_variant(task, env)  # validates the env name
    parsed = parse_method(method, available_primitives=len(primitives(task)))
    config = apply_overrides(get_profile(profile), overrides or [])
    if not 0 <= seed < 2 ** 31:
        raise ValueError(f"--seed {seed}: must be in 0..{2 ** 31 - 1}")
    if config.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError("device=cuda: no CUDA GPU is available here; use auto or cpu")
    names = tuple(primitive_names) if primitive_names else None
    chosen = needed_primitives(parsed, task, config, names)  # validates the primitive choice
    if names is not None and chosen == needed_primitives(parsed, task, config, None):
        names = None  # the default choice, named: the same run as leaving it out
    return RunSpec(method, task, env, seed, profile, config, names).frozen()


def execute(spec: RunSpec, results: Path, progress: ProgressHook | None = None,
            log: Callable[[str], None] = print,
            resume: bool = False) -> tuple[Path, list[CheckpointResult]]:
    """Train ``spec`` (and any primitives it needs) under ``results``; reuse what is complete.
    With ``resume``, a partial run continues from its last snapshot."""
    ensure_writable(results)
    folder = results / spec.run_id
    if RunFolder(folder).is_complete():
        log(f"{spec.run_id}: already complete, reusing {folder}")
        return folder, read_rows(folder)
    aside = RunFolder(folder).set_aside_if_corrupt()
    if aside is not None:
        log(f"{spec.run_id}: its files fail their manifest; moved to {aside}, training again")

    def train(run: RunSpec, out: Path) -> list[CheckpointResult]:
        hook = None if progress is None else (
            lambda steps, total: progress(f"{run.task}/{run.env} {run.method}", steps, total))
        job = Job("run" if run is spec else "primitive", run, out, train_primitives(run))
        try:
            return execute_job(job, resume=resume, on_progress=hook, log=log)
        except AlreadyComplete:  # another process finished it while this one waited
            return read_rows(out)

    def train_primitives(run: RunSpec) -> list[Path]:
        run_method = parse_method(run.method)
        names = needed_primitives(run_method, run.task, run.config,
                                  run.primitives if run is spec else None)
        return ensure_primitives(run.task, names, run.profile, run.seed, run.config, results,
                                 train, log)

    return folder, train(spec, folder)


def parse_seeds(value: str | int) -> list[int]:
    """``--seeds``: N means seeds 0..N-1; a comma-separated list names them (``0,2,5``)."""
    text = str(value).strip()
    try:
        if "," in text:
            seeds = [int(part) for part in text.split(",") if part.strip()]
        else:
            seeds = list(range(int(text)))
    except ValueError:
        raise ValueError(f"--seeds {text!r}: give N (seeds 0..N-1) or a list such as 0,2,5"
                         ) from None
    if not seeds and "," not in text:
        raise ValueError(f"--seeds {text!r}: N counts seeds (0..N-1) and must be at least 1; "
                         "to name seeds, give a list such as 0, (seed 0 alone) or 0,2,5")
    if not seeds or any(s < 0 or s >= 2 ** 31 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: need at least one seed, each in 0..2**31-1, "
                         "no repeats")
    return seeds
