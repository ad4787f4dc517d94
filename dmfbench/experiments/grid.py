"""Grids of runs: methods x tasks x envs x seeds, with the primitives they need, planned and run in
dependency order on a backend (``backends``: local processes, Ray, or in process); ``status``
reads back what a grid has done.

Complete jobs are skipped; failed ones are retried (``retries``), resuming from their last snapshot
when ``resume``; their errors stay in the folder's ``errors.log``; one failure never stops the grid.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dmfbench.experiments.exits import ExitCode
from dmfbench.experiments.jobs import Job, Outcome, last_error, read_progress
from dmfbench.experiments.locks import is_locked
from dmfbench.experiments.primitives import (
    copy_primitive,
    is_complete,
    library_folder,
    primitive_recipe,
    primitive_spec,
)
from dmfbench.experiments.rates import (
    DEFAULT_STEPS_PER_S,
    costed_rate,
    measured_rates,
    rates_text,
)
from dmfbench.experiments.spec import make_spec, needed_primitives
from dmfbench.rl.config import get_profile
from dmfbench.rl.learners import resolve_device, resolve_learner
from dmfbench.rl.methods import parse_arm
from dmfbench.rl.snapshot import read_pointer

if TYPE_CHECKING:
    from dmfbench.experiments.backends import Backend
    from dmfbench.experiments.spec import RunSpec
    from dmfbench.rl.config import TrainConfig

LOCKED_EXIT = int(ExitCode.LOCKED)
COMPLETE_EXIT = int(ExitCode.COMPLETE)


# The order a grid trains in. "cell": each cell's seeds one after another (task, env, arm, seed),
# every primitive first. "seed": the whole grid at one seed before the next (seed, task, env,
# arm), each seed's primitives just before its runs, so that an interrupted grid leaves every
# cell with as many seeds as it reached, rather than some cells complete and others empty.
ORDERS = ("cell", "seed")


@dataclass
class GridSpec:
    """What a grid covers."""

    methods: Sequence[str]  # arms: a method, optionally with options, ``dmf3-mgr[dmf_head=primitive]``
    tasks: Sequence[str]
    envs: Sequence[str]
    seeds: Sequence[int]
    profile: str = "smoke"
    overrides: Sequence[str] = ()
    primitives: Sequence[str] | None = None
    variants_files: Sequence[str] = ()
    algos: Sequence[str] = ()  # an axis of algorithms; empty: the config's (ddpg, the paper's)
    order: str = "cell"  # which jobs come first: one of ORDERS
    # Other primitive libraries (results folders) a primitive may be copied from rather than
    # trained, searched in order after the grid's own: ``--primitives-from``, the shipped one.
    libraries: Sequence[Path] = ()


def primitive_job(results: Path, task: str, name: str, profile: str, seed: int,
                  config: TrainConfig, libraries: Sequence[Path] = ()) -> Job:
    """The job that puts one primitive into the library under ``results``: trains it, or, when
    that library lacks it and one of ``libraries`` holds it complete (the same content key:
    the same task, variant spec, profile, seed and recipe), copies it from there."""
    recipe = primitive_recipe(results, task, name, profile, seed, config)
    own = library_folder(results, task, name, profile, seed, recipe)
    if not is_complete(own):
        for library in libraries:
            found = primitive_recipe(library, task, name, profile, seed, config)
            source = library_folder(library, task, name, profile, seed, found)
            if is_complete(source):
                return Job("primitive", primitive_spec(task, name, profile, seed, found),
                           library_folder(results, task, name, profile, seed, found),
                           copy_from=source)
    return Job("primitive", primitive_spec(task, name, profile, seed, recipe), own)


def plan_primitives(results: Path, task: str, names: Sequence[str], profile: str,
                    seeds: Sequence[int], config: TrainConfig,
                    variants_files: Sequence[str] = ()) -> list[Job]:
    """Jobs that train the named primitives of a task for each seed (the library alone)."""
    jobs = [primitive_job(results, task, name, profile, seed, config)
            for seed in seeds for name in names]
    for job in jobs:
        job.variants_files = list(variants_files)
    return jobs


def plan_run(spec: RunSpec, results: Path, libraries: Sequence[Path] = ()) -> list[Job]:
    """The jobs one run needs: a job per primitive it fuses or transfers from (into the library
    under ``results``, copied from one of ``libraries`` where they hold it), then the run's own
    job, which depends on them."""
    names = needed_primitives(spec.parsed_method, spec.task, spec.config, spec.primitives)
    prims = [primitive_job(results, spec.task, name, spec.profile, spec.seed, spec.config,
                           libraries) for name in names]
    deps = [str(job.folder) for job in prims]
    return _without_idle_primitives(
        [*prims, Job("run", spec, results / spec.run_id, [j.folder for j in prims], deps)])


def rekeyed_primitives(jobs: Sequence[Job], results: Path,
                       libraries: Sequence[Path] = ()) -> list[Job]:
    """The primitive jobs that will be trained only because the run's overrides changed the
    primitives' recipe: under the profile's own config the library (or one of ``libraries``)
    holds them complete. A plan shows these, so that ``--set`` never retrains primitives
    unannounced."""

    rekeyed = []
    for job in jobs:
        if job.kind != "primitive" or job.is_complete() or job.copy_from is not None:
            continue
        spec = job.spec
        plain = primitive_job(results, spec.task, spec.env, spec.profile, spec.seed,
                              get_profile(spec.profile), libraries)
        if plain.folder != job.folder and (plain.is_complete() or plain.copy_from is not None):
            rekeyed.append(job)
    return rekeyed


def _without_idle_primitives(jobs: list[Job]) -> list[Job]:
    """Drop the primitive jobs that only complete runs depend on: a finished run whose
    primitives are not in this library (exported results, say) needs nothing trained."""
    runs = [j for j in jobs if j.kind == "run"]
    wanted = {d for run in runs if not run.is_complete() for d in run.depends_on}
    return [j for j in jobs if j.kind == "run" or j.key in wanted]


def plan(grid: GridSpec, results: Path) -> list[Job]:
    """Every job of the grid in ``grid.order``, each primitive once, each run depending on its
    own primitives."""
    if grid.order not in ORDERS:
        raise ValueError(f"--order {grid.order!r}; valid: {', '.join(ORDERS)}")
    for option, names in (("--methods", grid.methods), ("--tasks", grid.tasks),
                          ("--envs", grid.envs), ("--seeds", grid.seeds)):
        if not names:  # "--methods ," would otherwise be a grid of nothing that "finished"
            raise ValueError(f"{option}: names nothing; give one or more, comma-separated")
        twice = [name for i, name in enumerate(names) if name in names[:i]]
        if twice:  # each job would be planned twice
            raise ValueError(f"{option}: names {twice[0]} twice; give each once")
    twice = [a for i, a in enumerate(grid.algos) if a in grid.algos[:i]]
    if twice:
        raise ValueError(f"--algos: names {twice[0]} twice; give each once")
    primitives: dict[str, Job] = {}
    runs: list[Job] = []
    arms: dict[Path, str] = {}  # each run's folder -> the arm that planned it
    algos: Sequence[str | None] = list(grid.algos) or [None]
    for task, env, (arm, algo), seed in itertools.product(
            grid.tasks, grid.envs, itertools.product(grid.methods, algos), grid.seeds):
        method, options = parse_arm(arm)
        algo_option = [f"algo={algo}"] if algo else []
        spec = make_spec(method, task, env, seed, grid.profile,
                         [*grid.overrides, *algo_option, *options], grid.primitives)
        *needed, run = plan_run(spec, results, grid.libraries)
        for job in needed:
            primitives.setdefault(job.key, job)
        if run.folder in arms:  # e.g. an arm whose options are the profile's own values
            raise ValueError(f"--methods: {arms[run.folder]!r} and {arm!r} are the same run "
                             f"({run.folder.name}); give each arm once")
        arms[run.folder] = arm
        runs.append(run)
    # plan_run has left out the primitives nothing needs. For "seed", each seed's jobs keep
    # their relative order: its primitives (in the order runs first need them), then its runs.
    jobs = [*primitives.values(), *runs]
    if grid.order == "seed":
        jobs = [job for seed in dict.fromkeys(grid.seeds) for job in jobs if job.spec.seed == seed]
    for job in jobs:
        job.variants_files = list(grid.variants_files)
    return jobs


@dataclass(frozen=True)
class Estimate:
    """What a plan costs: env steps, core-hours and wall hours for ``workers``."""

    jobs: int
    primitives: int
    env_steps: int
    core_hours: float
    wall_hours: float
    workers: int
    rates: dict[str, float]
    measured: bool  # rates from this folder's timing.csv files, else the defaults
    stoppable: int = 0  # jobs whose stopping rule may end them early: the steps are at most
    same_cpu: bool = False  # the measured rates are those of runs on this machine's CPU
    resumed: int = 0  # env steps the jobs' snapshots hold: resumed, not trained again
    scaled: tuple[str, ...] = ()  # how jobs on a learner their kind has not run on were costed

    def __str__(self) -> str:
        source = ("the reference machine" if not self.measured else
                  "this results folder's runs on this CPU" if self.same_cpu else
                  "this results folder's timing.csv")
        rates = rates_text(self.rates, self.scaled)
        most = f" (at most: {self.stoppable} stop once competent)" if self.stoppable else ""
        held = f" to train, {self.resumed:,} more resumed from snapshots" if self.resumed else ""
        return (f"{self.jobs} jobs ({self.primitives} primitives), {self.env_steps:,} env "
                f"steps{held}{most}: "
                f"~{self.core_hours:.1f} core-hours, ~{self.wall_hours:.1f} h on {self.workers} "
                f"workers (env steps/s a core, from {source}: {rates})")


def _init_of(job: Job) -> str:
    return job.spec.parsed_method.init


def planned_learner(job: Job) -> str:
    """The learner ``job`` will train with here (what its record will name)."""
    config = job.spec.config
    try:
        return resolve_learner(config, resolve_device(config.device))
    except ValueError:  # not runnable here (a GPU asked for, say): the job itself will say so
        return config.learner


def _resumable_steps(job: Job) -> int:
    """Env steps of ``job`` its folder's snapshot holds (0 without a valid one): a resumed job
    trains only the rest."""
    pointer = read_pointer(job.folder)
    return 0 if pointer is None else min(pointer["label"] * job.spec.config.epoch_steps,
                                         job.spec.config.checkpoint_steps()[-1])


def estimate(jobs: Sequence[Job], results: Path, workers: int, resume: bool = True) -> Estimate:
    """Core-hours and wall time of the jobs not yet complete, from measured throughput; with
    ``resume``, less what their snapshots hold."""
    profile = jobs[0].spec.profile if jobs else ""
    measured, same_cpu = measured_rates(results, profile) if results.is_dir() else ({}, False)
    rates = {**DEFAULT_STEPS_PER_S, **measured}
    todo = [j for j in jobs if not j.is_complete() and j.copy_from is None]
    held = {j.key: _resumable_steps(j) if resume else 0 for j in todo}
    left = {j.key: j.spec.config.checkpoint_steps()[-1] - held[j.key] for j in todo}
    # The job's own learner's rate where the folder has one, else as ``costed_rate`` says.
    costed = {j.key: costed_rate(rates, _init_of(j), planned_learner(j)) for j in todo}
    seconds = {j.key: left[j.key] / costed[j.key][0] for j in todo}
    core = sum(seconds.values())
    # A run waits for its primitives: the longest primitive-then-run chain bounds the wall time.
    chain = max((seconds[j.key] + max((seconds.get(str(d), 0.0) for d in j.depends_on),
                                      default=0.0) for j in todo), default=0.0)
    wall = max(core / max(workers, 1), chain)
    return Estimate(len(todo), sum(j.kind == "primitive" for j in todo), sum(left.values()),
                    core / 3600, wall / 3600, workers, rates, bool(measured),
                    sum(j.spec.config.stop_success > 0 for j in todo), same_cpu,
                    sum(held.values()), tuple(dict.fromkeys(h for _, h in costed.values() if h)))


class _Schedule:
    """The state of one :func:`run_grid` call: jobs waiting, running and ended."""

    def __init__(self, jobs: Sequence[Job], backend: Backend, retries: int, resume: bool,
                 on_event: Callable[[str, Job, str], None]) -> None:
        self.backend, self.retries, self.resume, self.on_event = backend, retries, resume, on_event
        self.pending = list(jobs)
        self.running: dict[str, tuple[Job, Any]] = {}
        self.outcomes: dict[str, Outcome] = {}
        self.attempts: dict[str, int] = {}
        self.waiting: set[str] = set()  # jobs another process holds, announced once
        self.totals = {j.key: j.spec.config.checkpoint_steps()[-1] for j in jobs}
        # The jobs left to train when this call began: whoever trains them (this call, or
        # another on the same grid), their env steps are this grid's progress.
        self.unfinished = {j.key for j in jobs if not j.is_complete()}

    def end(self, job: Job, state: str, reason: str = "", detail: str = "") -> None:
        self.outcomes[job.key] = Outcome(job, state, self.attempts.get(job.key, 0), reason)
        self.on_event(state, job, detail or reason)

    def launch_ready(self) -> None:
        """Start the jobs whose dependencies are complete, while workers are free."""
        for job in list(self.pending):
            if len(self.running) >= self.backend.workers:
                return
            if job.is_complete():
                self.pending.remove(job)
                first = self.attempts.get(job.key, 0) == 0
                self.end(job, "skipped" if first else "done",
                         detail="copied in" if first and job.copy_from is not None else "")
            elif any(self.outcomes[d].state == "failed" for d in job.depends_on
                     if d in self.outcomes):
                self.pending.remove(job)
                self.end(job, "failed", "a primitive it needs failed")
            elif any(d not in self.outcomes for d in job.depends_on):
                continue
            elif is_locked(job.folder):  # another process is training it; look again later
                if job.key not in self.waiting:
                    self.waiting.add(job.key)
                    self.on_event("waiting", job, "another process is training it")
            else:
                self.pending.remove(job)
                self.attempts[job.key] = self.attempts.get(job.key, 0) + 1
                again = self.resume or self.attempts[job.key] > 1
                self.on_event("started", job, f"attempt {self.attempts[job.key]}")
                self.running[job.key] = (job, self.backend.start(job, again))

    def collect_ended(self) -> None:
        """Record how each job that ended since the last look ended; retry or re-queue it."""
        for key, (job, handle) in list(self.running.items()):
            status = self.backend.poll(handle)
            if status is None:
                continue
            del self.running[key]
            code, message = status
            if code in (0, COMPLETE_EXIT) and not job.is_complete():
                # The worker says it finished, yet no complete record is where the job
                # belongs: it wrote somewhere else. Never "skipped", never retried blindly.
                self.end(job, "failed", f"the worker ended with exit status {code} but left "
                                        f"no complete record in {job.folder}")
            elif code == COMPLETE_EXIT:
                self.attempts[key] -= 1
                self.end(job, "skipped", detail="completed by another process")
            elif code == 0:
                self.end(job, "done")
            elif code == LOCKED_EXIT:
                self.attempts[key] -= 1
                self.pending.append(job)  # someone else has it: wait for them
            elif self.attempts[key] <= self.retries:
                self.on_event("retry", job, message or last_error(job.folder))
                self.pending.insert(0, job)
            else:
                self.end(job, "failed", message or last_error(job.folder) or f"exit code {code}")

    def env_steps_done(self) -> int:
        """Env steps the jobs left at the start hold now, whoever trains them: those since
        complete (here, or by another process on the same grid), and the progress of those
        running here or in another process (a job this call waits for). Two calls sharing a
        grid, one a core, so each see the whole grid's progress, and an ETA from its rate is
        the pair's, not one call's."""
        done = sum(self.totals[k] for k, o in self.outcomes.items()
                   if o.state in ("done", "skipped") and k in self.unfinished)
        training = {key: job for key, (job, _) in self.running.items()}
        training.update({job.key: job for job in self.pending if job.key in self.waiting})
        for key, job in training.items():
            progress = read_progress(job.folder) or {}
            done += min(int(progress.get("env_steps", 0)), self.totals[key])
        return done


def run_grid(jobs: Sequence[Job], backend: Backend, retries: int = 1, resume: bool = False,
             on_event: Callable[[str, Job, str], None] = lambda *_: None,
             on_progress: Callable[[int, int], None] = lambda *_: None,
             poll_s: float = 0.2) -> list[Outcome]:
    """Run every job once its dependencies are complete; return how each ended. Events:
    copied (a primitive from another library), started, waiting (another process holds the
    folder), retry, done, skipped, failed."""
    # Primitives found in another library are copied in first, so that the results folder holds
    # everything its runs used and reports from it alone (a folder being trained is left alone).
    for job in jobs:
        if job.copy_from is not None and not job.is_complete() and not is_locked(job.folder):
            copy_primitive(job.copy_from, job.folder)
            on_event("copied", job, f"from {job.copy_from}")
    schedule = _Schedule(jobs, backend, retries, resume, on_event)
    # What the grid has left to train: the jobs not complete already (a partial one counts whole).
    grand_total = sum(schedule.totals[key] for key in schedule.unfinished)
    try:
        while schedule.pending or schedule.running:
            schedule.launch_ready()
            schedule.collect_ended()
            on_progress(schedule.env_steps_done(), grand_total)
            if schedule.pending or schedule.running:
                time.sleep(poll_s)
    finally:
        backend.close()  # stops the jobs still running (an interrupted grid)
    return [schedule.outcomes[j.key] for j in jobs]


__all__ = [
    "ORDERS",
    "GridSpec",
    "Outcome",
    "estimate",
    "plan",
    "plan_primitives",
    "plan_run",
    "planned_learner",
    "rekeyed_primitives",
    "run_grid",
]
