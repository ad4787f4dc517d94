"""The main job of the quick start: DMF's effect in minutes, from shipped pretrained primitives.

The three push primitives of seed 0 (MGR, ``quick`` profile: 150k env steps each, p2 trained on
to 187.5k by the competence rule) ship in ``results/quick/primitives/``. The demo trains five
arms on push env-1 for 15k env steps each (checkpoints at 5k, 10k and 15k, 50 evaluation
episodes): training from scratch with MGR, the paper's DMF-3 + MGR, DMF-3 + MGR with the critic
from p1 (``dmf_critic_init=primitive``), p1's critic with an actor from scratch
(``tl_transfer=critic``: the screen's finding that the critic carries the transfer) and transfer
learning from p1, and prints their success side by side.
Everything it writes is an ordinary results folder (``dmfbench report`` reads it).
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from .config import get_profile
from .grid import Outcome, primitive_job, run_grid
from .jobs import Job
from .methods import parse_method
from .primitives import needed_primitives, primitive_recipe
from .rundir import RunFolder
from .runs import make_spec

PROFILE = "quick"
TASK, ENV, SEED = "push", "env-1", 0
# 5k, 10k and 15k env steps at quick's 500 env steps per checkpoint unit.
OVERRIDES = ("checkpoints=10,20,30",)
ARMS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ddpg-her-mgr", ()),
    ("dmf3-mgr", ()),
    ("dmf3-mgr", ("dmf_critic_init=primitive",)),
    ("tl-mgr", ("tl_transfer=critic",)),
    ("tl-mgr", ()),
)


def shipped_results() -> Path:
    """Where a checkout keeps the shipped records and primitives (``results/quick``)."""
    return Path(__file__).resolve().parent.parent / "results" / PROFILE


@dataclass(frozen=True)
class Arm:
    """One line of the demo's table."""

    label: str
    folder: Path
    outcome: str


def plan(out: Path, source: Path, profile: str = PROFILE,
         overrides: Sequence[str] = OVERRIDES) -> list[Job]:
    """The primitive jobs (already complete once copied from ``source``) and the arms' runs."""
    get_profile(profile)
    primitive_jobs: dict[str, Job] = {}
    runs = []
    for method, extra in ARMS:
        spec = make_spec(method, TASK, ENV, SEED, profile, [*overrides, *extra])
        deps = []
        for name in needed_primitives(parse_method(method), TASK, spec.config, None):
            # The recipe as the shipped library resolves it (a primitive trained before the
            # competence rule that reached it serves as it is).
            recipe = primitive_recipe(source, TASK, name, profile, SEED, spec.config)
            job = primitive_job(out, TASK, name, profile, SEED, recipe)
            primitive_jobs.setdefault(job.key, job)
            deps.append(job.folder)
        runs.append(Job("run", spec, out / spec.run_id, deps, [str(d) for d in deps]))
    return [*primitive_jobs.values(), *runs]


def copy_primitives(jobs: list[Job], source: Path) -> None:
    """Copy the shipped primitives the demo needs into ``out``; a one-line error if missing."""
    for job in jobs:
        if job.kind != "primitive" or RunFolder(job.folder).is_complete(need_model=True):
            continue
        shipped = source / job.folder.relative_to(job.folder.parents[3])
        if not RunFolder(shipped).is_complete(need_model=True):
            raise ValueError(
                f"shipped primitive {shipped} is missing or incomplete; train the primitives "
                f"with `dmfbench primitives train --task {TASK} --seeds 1 --profile {PROFILE}`"
                " (about 2 core-hours) or run from a checkout that ships them")
        shutil.copytree(shipped, job.folder, dirs_exist_ok=True)


def run_demo(out: Path, workers: int, source: Path | None = None,
             on_event: Callable[[str, Job, str], None] = lambda *_: None,
             profile: str = PROFILE, overrides: Sequence[str] = OVERRIDES) -> list[Arm]:
    """Train the arms into ``out`` (complete ones are reused) and return them; another
    ``profile`` and ``overrides`` (with primitives trained for them in ``source``) for tests."""
    source = source or shipped_results()
    jobs = plan(out, source, profile, overrides)
    copy_primitives(jobs, source)
    from .backends import LocalBackend

    outcomes: list[Outcome] = run_grid(jobs, LocalBackend(workers), on_event=on_event)
    arms = []
    for outcome, (method, extra) in zip([o for o in outcomes if o.job.kind == "run"], ARMS):
        label = method + (f" [{', '.join(extra)}]" if extra else "")
        arms.append(Arm(label, outcome.job.folder, outcome.state))
    return arms


def table(arms: list[Arm]) -> str:
    """Success at each checkpoint, one arm a row (Markdown)."""
    lines, steps = [], None
    for arm in arms:
        if arm.outcome == "failed":
            lines.append(f"| {arm.label} | failed (see {arm.folder / 'errors.log'}) |")
            continue
        rows = RunFolder(arm.folder).rows()
        steps = steps or [r.env_steps for r in rows]
        lines.append(f"| {arm.label} | " + " | ".join(f"{r.success_rate:.2f}" for r in rows)
                     + " |")
    head = "| method | " + " | ".join(f"{s:,} env steps" for s in steps or []) + " |"
    return "\n".join([head, "|" + "---|" * (1 + len(steps or [])), *lines]) + "\n"
