"""The main job of the quick start: DMF's effect in minutes, from shipped pretrained primitives.

The three push primitives of seed 0 (MGR, ``quick`` profile: 150k env steps each, p2 trained on
to 187.5k by the competence rule) ship in ``results/quick/primitives/``. The demo trains five
arms on push env-1 for 15k env steps each (checkpoints at 5k, 10k and 15k, 50 evaluation
episodes): training from scratch with MGR, the paper's DMF-3 + MGR, DMF-3 + MGR with the critic
from p1 (``dmf_critic_init=primitive``), p1's critic with an actor from scratch
(``tl_transfer=critic``) and transfer learning from p1, and prints their success side by side
with one line saying what the numbers show. It is an ordinary grid: the primitives are copied
from the shipped library into the results folder, the runs are jobs (``dmfbench status`` and
``dmfbench report`` read the folder).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from dmfbench.analysis.display import arm_title
from dmfbench.experiments.grid import plan_run
from dmfbench.experiments.jobs import Job, Outcome
from dmfbench.experiments.primitives import libraries
from dmfbench.experiments.rundir import RunFolder
from dmfbench.experiments.spec import RunSpec, make_spec
from dmfbench.rl.config import get_profile

PROFILE = "quick"
TASK, ENV, SEED = "push", "env-1", 0
# 5k, 10k and 15k env steps at quick's 500 env steps per checkpoint unit.
OVERRIDES = ("checkpoints=10,20,30",)


# The arms, as (method, options): scratch first and TL last (the conclusion reads them so).
ARMS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("ddpg-her-mgr", ()),
    ("dmf3-mgr", ()),
    ("dmf3-mgr", ("dmf_critic_init=primitive",)),
    ("tl-mgr", ("tl_transfer=critic",)),
    ("tl-mgr", ()),
)


@dataclass(frozen=True)
class Arm:
    """One line of the demo's table: the arm, its run folder and how its job ended."""

    title: str  # display.arm_title of its label: "DMF-3 + MGR, critic from p1"
    folder: Path
    outcome: str
    carries_critic: bool  # starts from p1's trained critic


def carries_primitive_critic(spec: RunSpec) -> bool:
    """Whether a run starts with a primitive's trained critic (TL of all or of the critic, or
    DMF with ``dmf_critic_init=primitive``)."""
    init, config = spec.parsed_method.init, spec.config
    if init == "tl":
        return config.tl_transfer in ("all", "critic")
    return init == "dmf" and config.dmf_critic_init == "primitive"


def plan(out: Path, source: Path | None = None, profile: str = PROFILE,
         overrides: Sequence[str] = OVERRIDES) -> list[Job]:
    """The primitive jobs (copied from ``source``, by default the shipped library) and the
    arms' runs; a one-line error when a primitive is in neither ``out`` nor ``source``."""
    get_profile(profile)
    found = [source] if source is not None else libraries(out)
    primitive_jobs: dict[str, Job] = {}
    runs = []
    for method, options in ARMS:
        spec = make_spec(method, TASK, ENV, SEED, profile, [*overrides, *options])
        *needed, run = plan_run(spec, out, found)
        for job in needed:
            primitive_jobs.setdefault(job.key, job)
        runs.append(run)
    for job in primitive_jobs.values():
        if job.copy_from is None and not job.is_complete():
            where = source if source is not None else "the shipped results/quick"
            raise ValueError(
                f"primitive {TASK}/{job.spec.env} (seed {SEED}) is in neither {out} nor {where}; "
                f"train the primitives with `dmfbench primitives train --task {TASK} --seeds 1 "
                f"--profile {PROFILE}` (about 2 core-hours) or run from a checkout that ships them")
    return [*primitive_jobs.values(), *runs]


def arms(outcomes: Sequence[Outcome]) -> list[Arm]:
    """The demo's arms, in :data:`ARMS`' order, from how the grid's run jobs ended."""
    runs = [o for o in outcomes if o.job.kind == "run"]
    return [Arm(arm_title(o.job.label), o.job.folder, o.state,
                carries_primitive_critic(o.job.spec)) for o in runs]


def table(arms: list[Arm]) -> str:
    """Success at each checkpoint, one arm a row (Markdown)."""
    lines = []
    rows = {arm.title: {r.env_steps: r for r in RunFolder(arm.folder).rows()}
            for arm in arms if arm.outcome != "failed"}
    # Every checkpoint any arm has (an arm trained before checkpoint 0 was recorded lacks it).
    steps = sorted({s for mine in rows.values() for s in mine})
    for arm in arms:
        if arm.outcome == "failed":
            lines.append(f"| {arm.title} | failed (see {arm.folder / 'errors.log'}) |")
            continue
        mine = rows[arm.title]
        lines.append(f"| {arm.title} | " + " | ".join(
            f"{mine[s].success_rate:.2f}" if s in mine else "–" for s in steps) + " |")
    head = "| arm | " + " | ".join("start" if s == 0 else f"{s:,} env steps" for s in steps) + " |"
    return "\n".join([head, "|" + "---|" * (1 + len(steps)), *lines]) + "\n"


# Two first-checkpoint success rates closer than this are "the same start" for the demo's line
# (one seed of 50 episodes: a binomial standard error of up to 0.07).
SEPARATION = 0.2


def conclusion(arms: list[Arm]) -> str:
    """One line on what the first checkpoint shows, computed from it: which arms start near
    transfer learning (the last arm) and which near training from scratch (the first)."""
    done = [a for a in arms if a.outcome != "failed"]
    if len(done) < len(arms) or len(done) < 2:
        return "Some arms failed: the table cannot be read as a comparison."
    # The first trained checkpoint (checkpoint 0, the start, is before any update).
    first = {a.title: next(r for r in RunFolder(a.folder).rows() if r.label > 0) for a in done}
    scratch, tl = done[0], done[-1]
    low, high = first[scratch.title].success_rate, first[tl.title].success_rate
    steps = f"{first[scratch.title].env_steps:,} env steps"
    if high - low < SEPARATION:
        return (f"At {steps} {tl.title} from p1 ({high:.2f}) and {scratch.title} from scratch "
                f"({low:.2f}) have not separated: nothing here shows a jump-start.")
    middle = (low + high) / 2
    others = done[1:-1]
    near_tl = [a for a in others if first[a.title].success_rate >= middle]
    near_scratch = [a for a in others if first[a.title].success_rate < middle]

    def named(group: list[Arm]) -> str:
        return "; ".join(f"{a.title} ({first[a.title].success_rate:.2f})" for a in group)

    text = (f"At {steps}, {len(near_tl)} of {len(others)} arms start near {tl.title} from p1 "
            f"({high:.2f})")
    text += f": {named(near_tl)}" if near_tl else ""
    if near_scratch:
        text += f"; near {scratch.title} from scratch ({low:.2f}): {named(near_scratch)}"
    critic = {a.title for a in others if a.carries_critic}
    if near_tl and critic == {a.title for a in near_tl}:
        text += ". The arms that start high are exactly those that carry p1's critic"
    return text + "."
