"""Grids of runs: methods x tasks x envs x seeds, with the primitives they need, in dependency
order, on local worker processes or on Ray.

* Local backend: one process per job (``python -m dmfbench.jobs``), ``workers`` at a time (all cores
  by default), torch at 1 thread each. A killed or crashed worker only fails its job.
* Ray backend: each job is a Ray task (1 CPU, ``gpus_per_run`` GPUs) on an existing cluster
  (``address``) or a local Ray started for the grid. With ``storage="driver"`` (default) a task
  trains in a temporary folder on its node and returns the files, which the driver writes into the
  results folder, so no shared filesystem is needed; with ``storage="shared"`` tasks write straight
  into the results folder, which every node must see at the same path.

Complete jobs are skipped; failed ones are retried (``retries``), resuming from their last snapshot
when ``resume``; their errors stay in the folder's ``errors.log``; one failure never stops the grid.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from .exits import ExitCode, exit_code
from .jobs import ERRORS, Job, is_locked, read_progress
from .methods import parse_arm, parse_method
from .models import atomic_write_text
from .primitives import library_folder, needed_primitives, primitive_recipe, primitive_spec
from .results import ablation_label
from .rundir import CONFIG, FAILED_MARK, MANIFEST, MODEL_FILES, TIMING, RunFolder
from .runs import make_spec

if TYPE_CHECKING:
    from .config import RunSpec, TrainConfig

PLAN = "grid.json"
LOCKED_EXIT = int(ExitCode.LOCKED)
COMPLETE_EXIT = int(ExitCode.COMPLETE)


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


@dataclass
class Outcome:
    """How one job of a grid ended."""

    job: Job
    state: str  # "done", "skipped" or "failed"
    attempts: int = 0
    reason: str = ""


def primitive_job(results: Path, task: str, name: str, profile: str, seed: int,
                  config: TrainConfig) -> Job:
    """The job that trains one primitive into the library."""
    recipe = primitive_recipe(results, task, name, profile, seed, config)
    return Job("primitive", primitive_spec(task, name, profile, seed, recipe),
               library_folder(results, task, name, profile, seed, recipe))


def plan_primitives(results: Path, task: str, names: Sequence[str], profile: str,
                    seeds: Sequence[int], config: TrainConfig,
                    variants_files: Sequence[str] = ()) -> list[Job]:
    """Jobs that train the named primitives of a task for each seed (the library alone)."""
    jobs = [primitive_job(results, task, name, profile, seed, config)
            for seed in seeds for name in names]
    for job in jobs:
        job.variants_files = list(variants_files)
    return jobs


def plan_run(spec: RunSpec, results: Path) -> list[Job]:
    """The jobs one run needs: a job per primitive it fuses or transfers from (into the library
    under ``results``), then the run's own job, which depends on them."""
    names = needed_primitives(parse_method(spec.method), spec.task, spec.config, spec.primitives)
    prims = [primitive_job(results, spec.task, name, spec.profile, spec.seed, spec.config)
             for name in names]
    deps = [str(job.folder) for job in prims]
    return _without_idle_primitives(
        [*prims, Job("run", spec, results / spec.run_id, [j.folder for j in prims], deps)])


def _without_idle_primitives(jobs: list[Job]) -> list[Job]:
    """Drop the primitive jobs that only complete runs depend on: a finished run whose
    primitives are not in this library (exported results, say) needs nothing trained."""
    runs = [j for j in jobs if j.kind == "run"]
    wanted = {d for run in runs if not run.is_complete() for d in run.depends_on}
    return [j for j in jobs if j.kind == "run" or j.key in wanted]


def plan(grid: GridSpec, results: Path) -> list[Job]:
    """Every job of the grid, primitives first (each once), each run depending on its own."""
    primitives: dict[str, Job] = {}
    runs: list[Job] = []
    algos: Sequence[str | None] = list(grid.algos) or [None]
    for task, env, (arm, algo), seed in itertools.product(
            grid.tasks, grid.envs, itertools.product(grid.methods, algos), grid.seeds):
        method, options = parse_arm(arm)
        algo_option = [f"algo={algo}"] if algo else []
        spec = make_spec(method, task, env, seed, grid.profile,
                         [*grid.overrides, *algo_option, *options], grid.primitives)
        *needed, run = plan_run(spec, results)
        for job in needed:
            primitives.setdefault(job.key, job)
        runs.append(run)
    jobs = [*primitives.values(), *runs]  # plan_run has left out primitives nothing needs
    for job in jobs:
        job.variants_files = list(grid.variants_files)
    return jobs


# Env steps per second of one run on one core (torch at 1 thread), measured on the reference
# machine with `benchmarks/throughput.py` at `quick` settings: scratch and TL runs ~120, DMF (3
# branches in the actor) ~85. Used when the results folder holds no timing of its own.
DEFAULT_STEPS_PER_S = {"scratch": 120.0, "tl": 120.0, "dmf": 85.0}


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

    def __str__(self) -> str:
        source = ("the reference machine" if not self.measured else
                  "this results folder's runs on this CPU" if self.same_cpu else
                  "this results folder's timing.csv")
        rates = ", ".join(f"{k} {v:.0f}" for k, v in sorted(self.rates.items()))
        most = f" (at most: {self.stoppable} stop once competent)" if self.stoppable else ""
        return (f"{self.jobs} jobs ({self.primitives} primitives), {self.env_steps:,} env "
                f"steps{most}: "
                f"~{self.core_hours:.1f} core-hours, ~{self.wall_hours:.1f} h on {self.workers} "
                f"workers (env steps/s a core, from {source}: {rates})")


def _init_of(job: Job) -> str:
    return parse_method(job.spec.method).init


def measured_rates(results: Path, profile: str) -> tuple[dict[str, float], bool]:
    """Median env steps/s per kind of run (scratch, tl, dmf) over the folder's timing.csv files
    of ``profile`` (another profile's networks and batches run at another speed), and whether
    they come from this machine's CPU: when some runs name it, only theirs count, because a
    results folder carried between machines holds rates several times apart."""
    import statistics

    from .training import cpu_model

    here = cpu_model()
    samples: dict[str, list[float]] = {}
    same_cpu: dict[str, list[float]] = {}
    for timing in results.glob(f"*/{TIMING}"):
        try:
            record = json.loads((timing.parent / CONFIG).read_text())
            if record.get("profile") != profile:
                continue
            init = parse_method(str(record["method"])).init
            lines = timing.read_text().splitlines()
            rate = float(lines[-1].split(",")[3])
        except (OSError, ValueError, KeyError, IndexError):
            continue
        if rate > 0:
            samples.setdefault(init, []).append(rate)
            if here and (record.get("host") or {}).get("cpu") == here:
                same_cpu.setdefault(init, []).append(rate)
    chosen = same_cpu or samples
    return {k: statistics.median(v) for k, v in chosen.items()}, bool(same_cpu)


def estimate(jobs: Sequence[Job], results: Path, workers: int) -> Estimate:
    """Core-hours and wall time of the jobs not yet complete, from measured throughput."""
    profile = jobs[0].spec.profile if jobs else ""
    measured, same_cpu = measured_rates(results, profile) if results.is_dir() else ({}, False)
    rates = {**DEFAULT_STEPS_PER_S, **measured}
    todo = [j for j in jobs if not j.is_complete()]
    seconds = {j.key: j.spec.config.checkpoint_steps()[-1] / rates[_init_of(j)] for j in todo}
    core = sum(seconds.values())
    # A run waits for its primitives: the longest primitive-then-run chain bounds the wall time.
    chain = max((seconds[j.key] + max((seconds.get(str(d), 0.0) for d in j.depends_on),
                                      default=0.0) for j in todo), default=0.0)
    wall = max(core / max(workers, 1), chain)
    return Estimate(len(todo), sum(j.kind == "primitive" for j in todo),
                    sum(j.spec.config.checkpoint_steps()[-1] for j in todo), core / 3600,
                    wall / 3600, workers, rates, bool(measured),
                    sum(j.spec.config.stop_success > 0 for j in todo), same_cpu)


def write_plan(jobs: Sequence[Job], results: Path) -> None:
    """Record the grid's jobs so ``dmfbench status`` can tell what is missing. The jobs of the
    plan before that are running now (another grid on the same folder) stay listed after them,
    so that status still shows both grids' live runs."""
    entries = [{"kind": j.kind, "folder": str(j.folder), "task": j.spec.task,
                "env": j.spec.env, "method": j.spec.method, "label": j.label,
                "seed": j.spec.seed,
                "total_env_steps": j.spec.config.checkpoint_steps()[-1]} for j in jobs]
    try:
        earlier = _read_plan(results) or []
    except ValueError:  # an unreadable plan is replaced, as before
        earlier = []
    ours = {e["folder"] for e in entries}
    entries += [e for e in earlier if e["folder"] not in ours and is_locked(Path(e["folder"]))]
    atomic_write_text(results / PLAN, json.dumps({"jobs": entries}, indent=1))


def _last_error(folder: Path) -> str:
    try:
        lines = [ln for ln in (folder / ERRORS).read_text().splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1] if lines else ""


def _die_with_parent() -> None:
    """In a worker, before it runs: ask Linux to send SIGTERM when the grid process dies (killed
    with SIGKILL included), so no worker trains on unwatched. A SIGTERM'd run keeps its last
    checkpoint and ``grid --resume`` continues it."""
    import contextlib
    import ctypes
    import signal

    # Not Linux: no prctl; workers are then stopped by run_grid's cleanup instead.
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class Backend(Protocol):
    """Where a grid's jobs run: ``start`` launches one, ``poll`` says whether it ended and how
    (an exit status of ``exits.ExitCode`` and the error's last line), ``close`` cleans up."""

    workers: int

    def start(self, job: Job, resume: bool) -> Any:
        """Launch ``job``; return a handle for ``poll``."""
        ...

    def poll(self, handle: Any) -> tuple[int, str] | None:
        """None while the job runs, else (exit status, error text)."""
        ...

    def close(self) -> None:
        """Release what the backend holds (files, a Ray it started)."""
        ...


BACKENDS = ("local", "ray")


def make_backend(kind: str, workers: int | None = None, address: str | None = None,
                 gpus_per_run: float = 0.0, storage: str = "driver") -> Backend:
    """The backend called ``kind``: ``local`` processes (``workers``, default all cores) or
    ``ray`` tasks (on the cluster at ``address``, or a local Ray)."""
    import os

    if kind == "local":
        return LocalBackend(workers or os.cpu_count() or 1)
    if kind == "ray":
        return RayBackend(address, gpus_per_run, storage)
    raise ValueError(f"--backend {kind!r}; valid: {', '.join(BACKENDS)}")


class LocalBackend:
    """Each job in its own ``python -m dmfbench.jobs`` process."""

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)
        self._tmp = tempfile.TemporaryDirectory(prefix="dmfbench-grid-")

    def start(self, job: Job, resume: bool) -> Any:
        """Launch a worker process for ``job``."""
        path = Path(self._tmp.name) / f"{abs(hash(job.key))}-{time.monotonic_ns()}.json"
        path.write_text(job.to_json())
        args = [sys.executable, "-m", "dmfbench.jobs", str(path)] + (["--resume"] if resume else [])
        job.folder.mkdir(parents=True, exist_ok=True)
        # cwd: MuJoCo writes MUJOCO_LOG.TXT into the working folder on unstable inputs.
        return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                cwd=job.folder, preexec_fn=_die_with_parent)

    def poll(self, handle: Any) -> tuple[int, str] | None:
        """None while running, else (exit code, error text)."""
        code = handle.poll()
        if code is None:
            return None
        err = handle.stderr.read() if handle.stderr else ""
        return code, err.strip().splitlines()[-1] if err.strip() else f"exit code {code}"

    def close(self) -> None:
        """Remove the job files."""
        self._tmp.cleanup()


def _ray_task(job_json: str, resume: bool, shared: bool,
              inputs: dict[str, bytes]) -> dict[str, bytes]:
    """Run a job inside a Ray worker; in driver-storage mode, in a temporary folder."""
    from .jobs import execute_job

    job = Job.from_json(job_json)
    job.load_variants()
    if shared:
        execute_job(job, resume=resume)
        return {}
    with tempfile.TemporaryDirectory(prefix="dmfbench-ray-") as tmp:
        root = Path(tmp)
        deps = []
        for folder in job.primitive_dirs:
            # The library's layout (primitives/<task>/<name>/<key>), so that the run records
            # its primitives as it would on the driver.
            local = root / Path(*folder.parts[-4:])
            local.mkdir(parents=True)
            for name in (*MODEL_FILES, CONFIG):
                (local / name).write_bytes(inputs[f"{folder}/{name}"])
            deps.append(local)
        job.folder, job.primitive_dirs = root / "run", deps
        execute_job(job, resume=False)
        return {str(p.relative_to(job.folder)): p.read_bytes()
                for p in sorted(job.folder.rglob("*"))
                if p.is_file() and p.name != ".lock" and not p.name.startswith("progress")}


class RayBackend:
    """Each job a Ray task of 1 CPU (and ``gpus_per_run`` GPUs)."""

    def __init__(self, address: str | None, gpus_per_run: float = 0.0,
                 storage: str = "driver", num_cpus: int | None = None) -> None:
        import ray

        if storage not in ("driver", "shared"):
            raise ValueError(f"storage {storage!r}; valid: driver, shared")
        self.ray = ray
        self.started_ray = not ray.is_initialized()
        if self.started_ray:
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                ray.init(num_cpus=num_cpus, log_to_driver=False, include_dashboard=False)
        self.shared = storage == "shared"
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self.remote = ray.remote(num_cpus=1, num_gpus=gpus_per_run, max_retries=0)(_ray_task)

    def start(self, job: Job, resume: bool) -> Any:
        """Submit ``job`` as a Ray task."""
        inputs: dict[str, bytes] = {}
        if not self.shared:
            for folder in job.primitive_dirs:
                for name in (*MODEL_FILES, CONFIG):
                    inputs[f"{folder}/{name}"] = (folder / name).read_bytes()
        return job, self.remote.remote(job.to_json(), resume, self.shared, inputs)

    def poll(self, handle: Any) -> tuple[int, str] | None:
        """None while running, else (exit code, error text); writes returned files."""
        job, ref = handle
        ready, _ = self.ray.wait([ref], timeout=0)
        if not ready:
            return None
        try:
            files = self.ray.get(ref)
        except Exception as exc:  # the task's exception, re-raised by Ray
            cause = getattr(exc, "cause", None) or exc
            text = f"{type(cause).__name__}: {cause}".splitlines()[0]
            code = exit_code(cause)
            if code in (ExitCode.LOCKED, ExitCode.COMPLETE):
                return int(code), text
            job.folder.mkdir(parents=True, exist_ok=True)
            with open(job.folder / ERRORS, "a") as handle_:
                handle_.write(f"{text}\n")
            return 1, text
        # The manifest last: the run only counts as complete once everything else is in place.
        for name in sorted(files, key=lambda n: n == MANIFEST):
            path = job.folder / name
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f".{path.name}.tmp")
            tmp.write_bytes(files[name])
            tmp.replace(path)
        return 0, ""

    def close(self) -> None:
        """Leave Ray running if it was there before; shut down a Ray started for the grid."""
        if self.started_ray:
            self.ray.shutdown()


class InProcessBackend:
    """Jobs run one at a time in this process (``dmfbench run``): progress reaches the caller's
    bar, and a failure keeps its exception (``raise_failure``), so a one-job grid reports a bad
    input or a bug exactly as training in place would."""

    workers = 1

    def __init__(self, on_progress: Callable[[Job, int, int], None] | None = None,
                 log: Callable[[str], None] = print) -> None:
        self.on_progress = on_progress
        self.log = log
        self.failures: dict[str, BaseException] = {}

    def start(self, job: Job, resume: bool) -> tuple[int, str]:
        """Train ``job`` now; the handle is its (exit status, error text)."""
        from .jobs import execute_job

        report = self.on_progress
        hook = None if report is None else (lambda steps, total: report(job, steps, total))
        try:
            execute_job(job, resume=resume, on_progress=hook, log=self.log)
        except Exception as exc:
            code = exit_code(exc)
            if code in (ExitCode.LOCKED, ExitCode.COMPLETE):
                return int(code), str(exc)
            self.failures[job.key] = exc
            return int(ExitCode.FAILED), f"{type(exc).__name__}: {exc}"
        return int(ExitCode.OK), ""

    def poll(self, handle: tuple[int, str]) -> tuple[int, str]:
        """The job has ended by the time ``start`` returns."""
        return handle

    def close(self) -> None:
        """Nothing to release."""

    def raise_failure(self, outcomes: Sequence[Outcome]) -> None:
        """Re-raise the exception of the first failed job (a run whose primitive failed raises
        the primitive's)."""
        for outcome in outcomes:
            if outcome.state != "failed":
                continue
            for key in (outcome.job.key, *outcome.job.depends_on):
                if key in self.failures:
                    raise self.failures[key]
            raise RuntimeError(f"{outcome.job.folder}: {outcome.reason}")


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
                self.end(job, "skipped" if self.attempts.get(job.key, 0) == 0 else "done")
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
            if code == COMPLETE_EXIT:
                self.attempts[key] -= 1
                self.end(job, "skipped", detail="completed by another process")
            elif code == 0 and job.is_complete():
                self.end(job, "done")
            elif code == LOCKED_EXIT:
                self.attempts[key] -= 1
                self.pending.append(job)  # someone else has it: wait for them
            elif self.attempts[key] <= self.retries:
                self.on_event("retry", job, message or _last_error(job.folder))
                self.pending.insert(0, job)
            else:
                self.end(job, "failed", message or _last_error(job.folder) or f"exit code {code}")

    def env_steps_done(self) -> int:
        """Env steps of the jobs that ended well plus those of the running ones so far."""
        done = sum(self.totals[k] for k, o in self.outcomes.items() if o.state != "failed")
        for key, (job, _) in self.running.items():
            progress = read_progress(job.folder) or {}
            done += min(int(progress.get("env_steps", 0)), self.totals[key])
        return done


def run_grid(jobs: Sequence[Job], backend: Backend, retries: int = 1, resume: bool = False,
             on_event: Callable[[str, Job, str], None] = lambda *_: None,
             on_progress: Callable[[int, int], None] = lambda *_: None,
             poll_s: float = 0.2) -> list[Outcome]:
    """Run every job once its dependencies are complete; return how each ended. Events:
    started, waiting (another process holds the folder), retry, done, skipped, failed."""
    schedule = _Schedule(jobs, backend, retries, resume, on_event)
    grand_total = sum(schedule.totals.values())
    try:
        while schedule.pending or schedule.running:
            schedule.launch_ready()
            schedule.collect_ended()
            on_progress(schedule.env_steps_done(), grand_total)
            if schedule.pending or schedule.running:
                time.sleep(poll_s)
    finally:
        for _, handle in schedule.running.values():
            if isinstance(handle, subprocess.Popen):
                handle.kill()
        backend.close()
    return [schedule.outcomes[j.key] for j in jobs]


def _recorded_status(folder: Path) -> str:
    """The status ``config.json`` records, or '' when it cannot be read."""
    try:
        record = json.loads((folder / CONFIG).read_text())
    except (OSError, ValueError):
        return ""
    return str(record.get("status", "")) if isinstance(record, dict) else ""


def folder_state(folder: Path) -> str:
    """done, corrupt, running, failed, interrupted (resumable) or missing, from the folder alone."""
    state = RunFolder(folder).state()
    if state:
        return state
    if not folder.exists():
        return "missing"
    if is_locked(folder):
        return "running"
    if (folder / ERRORS).exists() or (folder / FAILED_MARK).exists() or \
            _recorded_status(folder) == "failed":
        return "failed"
    if (folder / "state.json").exists():
        return "interrupted"
    return "missing" if not (folder / CONFIG).exists() else "interrupted"


PLAN_FIELDS = {"kind": str, "folder": str, "task": str, "env": str, "method": str, "seed": int,
               "total_env_steps": int}


def _read_plan(results: Path) -> list[dict[str, Any]] | None:
    """The jobs ``grid.json`` lists, or None when there is none; an unreadable or malformed one is
    a one-line error naming it."""
    path = results / PLAN
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a grid plan ({type(exc).__name__}); delete it or run the "
                         "grid again") from None
    jobs = data.get("jobs") if isinstance(data, dict) else None
    if not isinstance(jobs, list) or not all(
            isinstance(j, dict) and all(isinstance(j.get(k), t) for k, t in PLAN_FIELDS.items())
            for j in jobs):
        raise ValueError(f"{path}: not a grid plan (expected jobs with "
                         f"{', '.join(PLAN_FIELDS)}); delete it or run the grid again")
    return jobs


def status_rows(results: Path) -> list[dict[str, Any]]:
    """The state of every job of the last grid under ``results`` (or of every run folder)."""
    if results.exists() and not results.is_dir():
        raise ValueError(f"--results {results}: is a file, not a results folder")
    planned = _read_plan(results)
    if planned is None:  # no grid ran here: every run folder, described by its own record
        planned = [_entry_from_record(p) for p in sorted(results.iterdir())
                   if (p / CONFIG).exists()] if results.is_dir() else []
    rows = []
    for entry in planned:
        folder = Path(entry["folder"])
        state = folder_state(folder)
        record = _read_record_or_none(folder)
        rows.append({**entry, "label": entry.get("label") or _label_of(entry, record),
                     "state": state, "env_steps": _env_steps(folder, record),
                     "steps_per_s": _live_rate(folder) if state == "running" else None,
                     "error": _last_error(folder) if state == "failed" else ""})
    return rows


def _live_rate(folder: Path) -> float | None:
    """A running job's env steps per second since its process started, from ``progress.json``."""
    rate = (read_progress(folder) or {}).get("steps_per_s")
    return float(rate) if isinstance(rate, (int, float)) and rate > 0 else None


def _entry_from_record(folder: Path) -> dict[str, Any]:
    record = _read_record_or_none(folder) or {}
    planned = record.get("planned_env_steps") or {}
    total = max((int(v) for v in planned.values()), default=0) if isinstance(planned, dict) else 0
    return {"kind": "run", "folder": str(folder), "task": record.get("task", "?"),
            "env": record.get("env", "?"), "method": record.get("method", "?"),
            "seed": record.get("seed", "?"), "total_env_steps": total}


def _read_record_or_none(folder: Path) -> dict[str, Any] | None:
    try:
        return RunFolder(folder).read_record()
    except ValueError:
        return None


def _label_of(entry: dict[str, Any], record: dict[str, Any] | None) -> str:
    """A plan written before grids recorded labels: the label from the run's own record."""
    if entry.get("kind") == "run" and record is not None:
        return ablation_label(record)
    return str(entry.get("method", "?"))


def _env_steps(folder: Path, record: dict[str, Any] | None) -> int:
    """Env steps trained: the live progress, else the record's last checkpoint (an exported or
    copied folder keeps no ``progress.json``)."""
    progress = read_progress(folder)
    if progress and "env_steps" in progress:
        return int(progress["env_steps"])
    steps = (record or {}).get("checkpoint_env_steps") or {}
    return max((int(v) for v in steps.values()), default=0) if isinstance(steps, dict) else 0


__all__ = ["GridSpec", "InProcessBackend", "LocalBackend", "Outcome", "RayBackend", "plan",
           "plan_run", "run_grid", "status_rows", "write_plan"]
