"""Where a grid's jobs run. A backend starts a job, says when it ended and how (an exit status of
``exits.ExitCode`` and the error's last line), and cleans up:

* ``LocalBackend``: one process per job (``python -m dmfbench.experiments.worker``), ``workers``
  at a time (all cores by default), torch at 1 thread each. A killed or crashed worker only
  fails its job.
* ``RayBackend``: each job is a Ray task (1 CPU, ``gpus_per_run`` GPUs) on an existing cluster
  (``address``) or a local Ray started for the grid. With ``storage="driver"`` (default) a task
  trains in a temporary folder on its node and returns the files, which the driver writes into the
  results folder, so no shared filesystem is needed; with ``storage="shared"`` tasks write straight
  into the results folder, which every node must see at the same path.
* ``InProcessBackend``: one job at a time in this process (``dmfbench run``).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import os
import signal
import site
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol

from dmfbench.experiments.exits import ExitCode, exit_code
from dmfbench.experiments.jobs import ERRORS, Job, Outcome
from dmfbench.experiments.rundir import CONFIG, MANIFEST, MODEL_FILES
from dmfbench.experiments.worker import execute_job, planned_here, refuse_other_code
from dmfbench.safe_io import append_text, atomic_write_bytes, make_dir


def _worker_environment() -> dict[str, str]:
    """The environment of a local worker: the grid's own, with the tree this process imported
    dmfbench from first on PYTHONPATH. A worker starts in its run folder, where ``python -m``
    finds no package, so without it the worker imports whatever PYTHONPATH or the installed
    package names, which need not be the grid's code (a grid started with ``python -m`` in a
    checkout other than its PYTHONPATH plans with the checkout's). An installed package's
    site-packages is left out: it is on every worker's path already, and put first it would
    reorder the user's PYTHONPATH."""
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    sites = {str(Path(p).resolve()) for p in [*site.getsitepackages(), site.getusersitepackages()]}
    if root not in sites:
        env["PYTHONPATH"] = os.pathsep.join([root, *filter(None, [env.get("PYTHONPATH")])])
    return env


def _die_with_parent() -> None:
    """In a worker, before it runs: ask Linux to send SIGTERM when the grid process dies (killed
    with SIGKILL included), so no worker trains on unwatched. A SIGTERM'd run keeps its last
    checkpoint and ``grid --resume`` continues it."""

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
STORAGES = ("driver", "shared")


# More GPUs than any machine holds: a typo, not a request.
MAX_GPUS_PER_RUN = 64


def check_backend_options(kind: str, workers: int | None = None, gpus_per_run: float = 0.0,
                          storage: str = "driver", retries: int = 0,
                          address: str | None = None) -> None:
    """A one-line error (named as the command line names it) for an option no grid can run
    with, or one the chosen backend would ignore; the grid calls it before it plans, so that a
    dry run rejects what a run would."""
    if kind not in BACKENDS:
        raise ValueError(f"--backend {kind!r}; valid: {', '.join(BACKENDS)}")
    if storage not in STORAGES:
        raise ValueError(f"--ray-storage {storage!r}; valid: {', '.join(STORAGES)}")
    if workers is not None and not 1 <= workers <= 4096:
        raise ValueError(f"--workers {workers}: give 1 to 4096 (default: every core)")
    if not 0 <= gpus_per_run <= MAX_GPUS_PER_RUN:  # NaN and inf too
        raise ValueError(f"--gpus-per-run {gpus_per_run}: give 0 to {MAX_GPUS_PER_RUN} (a "
                         "fraction shares one GPU)")
    if not 0 <= retries <= 100:
        raise ValueError(f"--retries {retries}: give 0 (no retry) to 100")
    if kind == "local" and (address is not None or gpus_per_run > 0 or storage != "driver"):
        given = ("--address" if address is not None else
                 "--gpus-per-run" if gpus_per_run > 0 else "--ray-storage")
        raise ValueError(f"{given} is an option of --backend ray; the local backend would "
                         "ignore it (add --backend ray, or leave it out)")


def make_backend(kind: str, workers: int | None = None, address: str | None = None,
                 gpus_per_run: float = 0.0, storage: str = "driver") -> Backend:
    """The backend called ``kind``: ``local`` processes (``workers``, default all cores) or
    ``ray`` tasks (on the cluster at ``address``, or a local Ray)."""

    check_backend_options(kind, workers, gpus_per_run, storage)
    if kind == "local":
        return LocalBackend(workers or os.cpu_count() or 1)
    return RayBackend(address, gpus_per_run, storage)


class LocalBackend:
    """Each job in its own ``python -m dmfbench.experiments.worker`` process."""

    def __init__(self, workers: int) -> None:
        self.workers = max(1, workers)
        self._processes: list[subprocess.Popen[str]] = []

    def start(self, job: Job, resume: bool) -> Any:
        """Launch a worker process for ``job``."""
        # The worker starts in the run folder, not here; it refuses a job of other code.
        job = dataclasses.replace(job.absolute(), planned_by=planned_here())
        # The job goes to the worker on its standard input: no job files to leave behind in the
        # temporary folder when the grid is killed.
        args = [sys.executable, "-m", "dmfbench.experiments.worker", "-",
                *(["--resume"] if resume else [])]
        # cwd: MuJoCo writes MUJOCO_LOG.TXT into the working folder on unstable inputs.
        process = subprocess.Popen(args, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True, cwd=job.make_folder(),
                                   env=_worker_environment(), preexec_fn=_die_with_parent)
        assert process.stdin is not None
        process.stdin.write(job.to_json())
        process.stdin.close()
        self._processes.append(process)
        return process

    def poll(self, handle: Any) -> tuple[int, str] | None:
        """None while running, else (exit code, error text)."""
        code = handle.poll()
        if code is None:
            return None
        if handle in self._processes:
            self._processes.remove(handle)
        err = handle.stderr.read() if handle.stderr else ""
        return code, err.strip().splitlines()[-1] if err.strip() else f"exit code {code}"

    def close(self) -> None:
        """Stop the workers still running (the grid was interrupted: each keeps its last
        checkpoint)."""
        for process in self._processes:
            if process.poll() is None:
                process.kill()
        self._processes.clear()


def _ray_task(job_json: str, resume: bool, shared: bool,
              inputs: dict[str, bytes]) -> dict[str, bytes]:
    """Run a job inside a Ray worker; in driver-storage mode, in a temporary folder. A node whose
    dmfbench is not the driver's refuses the job."""

    job = Job.from_json(job_json)
    refuse_other_code(job.planned_by)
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
        # A primitive keeps its place in a library's layout, as on the driver.
        job.folder = root / (Path(*job.folder.parts[-4:]) if job.kind == "primitive" else "run")
        job.primitive_dirs = deps
        execute_job(job, resume=False)
        return {str(p.relative_to(job.folder)): p.read_bytes()
                for p in sorted(job.folder.rglob("*"))
                if p.is_file() and p.name != ".lock" and not p.name.startswith("progress")}


class RayBackend:
    """Each job a Ray task of 1 CPU (and ``gpus_per_run`` GPUs)."""

    def __init__(self, address: str | None, gpus_per_run: float = 0.0,
                 storage: str = "driver", num_cpus: int | None = None) -> None:
        import ray

        check_backend_options("ray", gpus_per_run=gpus_per_run, storage=storage)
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
        # A Ray task starts in a working folder of Ray's, on a node with its own install.
        job = dataclasses.replace(job.absolute(), planned_by=planned_here())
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
            append_text(job.make_folder() / ERRORS, f"{text}\n")
            return 1, text
        # The manifest last: the run only counts as complete once everything else is in place.
        for name in sorted(files, key=lambda n: n == MANIFEST):
            path = job.make_folder() / name
            atomic_write_bytes(make_dir(path.parent, job.folder) / path.name, files[name])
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


__all__ = ["BACKENDS", "STORAGES", "Backend", "InProcessBackend", "LocalBackend", "RayBackend",
           "check_backend_options", "make_backend"]
