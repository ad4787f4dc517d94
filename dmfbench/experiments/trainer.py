"""Training one run into its folder: to each checkpoint, evaluate, record, snapshot; resume.

The learning itself is :mod:`dmfbench.rl.training` (the model a method and config build, its
evaluation); this module owns the run's records (``config.json``, ``checkpoints.csv``,
``timing.csv``, the manifest), its snapshots and its logs.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import time
from collections.abc import Callable, Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import stable_baselines3
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import HParam, Logger, TensorBoardOutputFormat

from dmfbench.envs import get_variant
from dmfbench.experiments.provenance import (
    blas_version,
    code_digest,
    code_version,
    host_cpu,
)
from dmfbench.experiments.rundir import (
    CHECKPOINTS,
    CONFIG,
    FAILED_MARK,
    MANIFEST,
    MODEL_FILES,
    TIMING,
    CheckpointResult,
    RunFolder,
    rows_digest,
)
from dmfbench.experiments.spec import RunSpec
from dmfbench.rl.algorithms import get_algorithm
from dmfbench.rl.config import TrainConfig
from dmfbench.rl.errors import TrainingDiverged
from dmfbench.rl.learners import resolve_device, use_learner
from dmfbench.rl.methods import Method
from dmfbench.rl.mgr import MGRWrapper
from dmfbench.rl.models import save_policy
from dmfbench.rl.normalize import NormalizerCallback
from dmfbench.rl.snapshot import POINTER, load_snapshot, read_pointer, save_snapshot
from dmfbench.rl.training import build_model, evaluate, make_env
from dmfbench.safe_io import append_text, atomic_write_text, make_dir, open_no_follow


class ProgressCallback(BaseCallback):
    """Call ``report(env_steps)`` every ``every`` env steps (a progress bar hooks in here)."""

    def __init__(self, report: Callable[[int], None], every: int = 50) -> None:
        super().__init__()
        self.report, self.every = report, every

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.report(self.num_timesteps)
        return True


def run_record(run: RunSpec, method: Method, primitive_dirs: Sequence[Path], device: str,
               learner: str, status: str, rows: Sequence[CheckpointResult], wall_s: float
               ) -> dict[str, Any]:
    """The content of ``config.json`` (``learner``: the one that trains the run)."""
    record: dict[str, Any] = {
        "run_id": run.run_id, "status": status, "method": run.method, "task": run.task,
        "env": run.env, "seed": run.seed, "profile": run.profile,
        "config": run.config.to_dict(), "config_digest": run.digest(),
        "reward": method.reward, "init": method.init,
        # Relative to the results root (the library's layout, primitives/<task>/<name>/<key>),
        # so a moved results folder or a run trained in a Ray task's temporary folder still
        # names its primitives.
        "primitives": [Path(*Path(p).parts[-4:]).as_posix() for p in primitive_dirs],
        "variant": get_variant(run.task, run.env).to_dict(),
        "identity": run.identity(),
        "checkpoint_env_steps": {str(r.label): r.env_steps for r in rows},
        "planned_env_steps": dict(zip(map(str, run.config.checkpoints),
                                      run.config.checkpoint_steps())),
        "wall_s": round(wall_s, 3), "device": device,
        "updated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "code_version": code_version(),
        # The package's files: which code exactly, where a `.dirty` version cannot say.
        "code_digest": code_digest(),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__,
                     "mujoco": mujoco.__version__, "blas": blas_version()},
        "host": {"machine": platform.machine(), "processor": platform.processor(),
                 **host_cpu(), "node": platform.node(),
                 "torch_threads": torch.get_num_threads()},
        "learner": learner,
    }
    if reached_stop(run.config, rows) and rows[-1].label != run.config.checkpoints[-1]:
        record["stopped_at"] = rows[-1].label  # the stopping rule ended training here
    return record


def _clear_partial(out: Path) -> None:

    for path in out.glob("state-*"):
        shutil.rmtree(path, ignore_errors=True)
    for name in (CHECKPOINTS, TIMING, POINTER, *MODEL_FILES, MANIFEST, FAILED_MARK):
        (out / name).unlink(missing_ok=True)


def _verified_rows(out: Path, pointer: dict[str, Any],
                   log: Callable[[str], None]) -> list[CheckpointResult] | None:
    """The checkpoint rows a resume continues from, when they are exactly those the snapshot
    was taken after (their digest is in its pointer); None, with a line saying why, when they
    were changed or cannot be read, so the folder trains from the start instead of sealing
    rows nobody computed."""
    try:
        rows = [r for r in RunFolder(out).rows() if r.label <= pointer["label"]]
    except ValueError as exc:
        log(f"{out.name}: {exc}; training it from the start")
        return None
    if rows_digest(rows) != pointer["rows_sha256"]:
        log(f"{out.name}: {CHECKPOINTS} no longer holds the rows its snapshot was taken after; "
            "training it from the start")
        return None
    return rows


def reached_stop(config: TrainConfig, rows: Sequence[CheckpointResult]) -> bool:
    """Whether the stopping rule ends training after the last of ``rows``: its checkpoint is
    ``stop_from`` or later and its success reached ``stop_success``."""
    return config.stop_success > 0 and bool(rows) and rows[-1].label >= config.stop_from \
        and rows[-1].success_rate >= config.stop_success


def _train_checkpoints(model: BaseAlgorithm, run: RunSpec, out: Path, eval_env: MGRWrapper,
                       callbacks: list[BaseCallback], rows: list[CheckpointResult],
                       done_label: int, start: float, train_s: float,
                       log: Callable[[str], None]) -> None:
    """Train to each remaining checkpoint, evaluate, record and snapshot, until the last
    checkpoint or the one the stopping rule ends at (no snapshot there: a run interrupted
    before its final save trains that checkpoint again and stops at it again)."""

    config = run.config

    def checkpoint(label: int) -> CheckpointResult:
        success, sparse_ret, mgr_ret = evaluate(model, eval_env, config.eval_episodes)
        row = CheckpointResult(label, int(model.num_timesteps), success, sparse_ret, mgr_ret,
                               config.eval_episodes, time.perf_counter() - start,
                               model.num_timesteps / max(train_s, 1e-9))
        rows.append(row)
        model.logger.record("eval/success_rate", success)
        model.logger.record("eval/sparse_return", sparse_ret)
        model.logger.record("eval/mgr_return", mgr_ret)
        model.logger.dump(model.num_timesteps)
        RunFolder(out).write_rows(rows)
        log(f"checkpoint {label}: {row.env_steps} env steps, success {success:.3f}, "
            f"return {sparse_ret:.1f} (sparse) / {mgr_ret:.1f} (MGR)"
            + (f", {row.steps_per_s:.0f} env steps/s" if label else " (before any update)"))
        return row

    if not rows:
        # Checkpoint 0: the initial policy, before any update (a transferred policy's skill on
        # arrival, the zero-shot point). The evaluation env has its own seeds and the policy
        # acts deterministically, so training draws the same numbers as without it.
        checkpoint(0)
    for label, target in zip(config.checkpoints, config.checkpoint_steps()):
        if label <= done_label:
            continue
        t0 = time.perf_counter()
        model.learn(total_timesteps=max(target - model.num_timesteps, 0), callback=callbacks,
                    reset_num_timesteps=False)
        train_s += time.perf_counter() - t0
        _check_finite(model)
        checkpoint(label)
        stop = reached_stop(config, rows)
        if label != config.checkpoints[-1] and not stop:
            save_snapshot(model, out, label, rows_digest(rows))
        if stop:
            log(f"stopping: success {rows[-1].success_rate:.3f} reached "
                f"stop_success={config.stop_success}")
            break


TENSORBOARD = "tb"


class _RunTensorBoard(TensorBoardOutputFormat):
    """SB3's TensorBoard writer, opened with ``purge_step``: a resumed run hides what the
    interrupted process logged after its last snapshot, so each step appears once."""

    def __init__(self, folder: str, purge_step: int | None) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self.writer = SummaryWriter(log_dir=folder, purge_step=purge_step)
        self._is_closed = False


def run_logger(folder: Path, run: RunSpec, env_steps: int) -> Logger:
    """One TensorBoard stream per run folder, across all its ``learn`` calls and resumes (SB3
    opens a new event file per ``learn`` unless given a logger), with the run's identity and
    hyperparameters in TensorBoard's HPARAMS tab."""
    # The snapshot was taken after the checkpoint's evaluation was logged at its env step:
    # only later events belong to the work the interrupted process lost.
    writer = _RunTensorBoard(str(folder), purge_step=env_steps + 1 if env_steps else None)
    logger = Logger(str(folder), [writer])
    if env_steps == 0:
        hparams: dict[str, bool | str | float | None] = {
            "method": run.method, "task": run.task, "env": run.env, "seed": run.seed,
            "profile": run.profile}
        for key, value in run.config.to_dict().items():
            hparams[key] = ",".join(map(str, value)) if isinstance(value, list) else value
        logger.record("hparams", HParam(hparams, {"eval/success_rate": 0.0}),
                      exclude=("stdout", "log", "json", "csv"))
        logger.dump(0)
    return logger


def _log_mujoco_warnings(path: Path) -> None:
    """Send MuJoCo's warnings (unstable simulation, contact buffer full) to the run folder
    instead of ``MUJOCO_LOG.TXT`` in whatever folder the user ran from."""
    def warn(message: str) -> None:
        append_text(path, f"{datetime.now(timezone.utc).isoformat(timespec='seconds')} {message}\n")

    mujoco.set_mju_user_warning(warn)


def train_run(run: RunSpec, out: Path, primitive_dirs: Sequence[Path] = (),
              on_progress: Callable[[int, int], None] | None = None,
              log: Callable[[str], None] = print, resume: bool = False) -> list[CheckpointResult]:
    """Train ``run`` into the folder ``out`` and return its checkpoint results.

    ``on_progress(env_steps, total_env_steps)`` is called during training. With ``resume``, a
    partial run continues from its last snapshot (identical results to an uninterrupted run);
    otherwise partial files are cleared and training starts over.
    """

    config = run.config
    code_version()  # pin the recorded version to the code as loaded now
    method = run.parsed_method
    device = resolve_device(config.device)
    torch.set_num_threads(config.torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    _log_mujoco_warnings(out / "mujoco.log")
    env = make_env(run.task, run.env, config, mgr=method.uses_mgr,
                   noise_std=config.mgr_noise_std, seed=run.seed)
    eval_env = make_env(run.task, run.env, config, mgr=True, noise_std=0.0)
    assert isinstance(eval_env, MGRWrapper)
    model = build_model(method, config, env, run.seed, primitive_dirs, device)
    learner = use_learner(model, config, device, log)
    total = config.checkpoint_steps()[-1]
    callbacks: list[BaseCallback] = [NormalizerCallback()]
    if on_progress is not None:
        callbacks.append(ProgressCallback(lambda steps: on_progress(steps, total)))
    rows: list[CheckpointResult] = []
    done_label = 0
    pointer = read_pointer(out)
    verified = _verified_rows(out, pointer, log) if resume and pointer is not None else None
    if verified is not None:
        rows = verified
        done_label = load_snapshot(model, out)
        log(f"resuming {run.run_id} after checkpoint {done_label} ({model.num_timesteps} env steps)")
    else:
        if pointer is not None and not resume:
            log(f"{run.run_id}: discarding its snapshot (--restart); training from the start")
        _clear_partial(out)
    # TensorBoard writes event files itself: a `tb` link planted in the folder is refused.
    model.set_logger(run_logger(make_dir(out / TENSORBOARD, out), run, model.num_timesteps))
    previous_wall = rows[-1].wall_s if rows and np.isfinite(rows[-1].wall_s) else 0.0
    previous_train = (rows[-1].env_steps / rows[-1].steps_per_s
                      if rows and np.isfinite(rows[-1].steps_per_s) else 0.0)
    start = time.perf_counter() - previous_wall
    train_s = previous_train
    atomic_write_text(out / CONFIG, json.dumps(run_record(
        run, method, primitive_dirs, device, learner, "running", rows, previous_wall), indent=2))
    try:
        _train_checkpoints(model, run, out, eval_env, callbacks, rows, done_label, start,
                           train_s, log)
    except BaseException as exc:
        status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        record = run_record(run, method, primitive_dirs, device, learner, status, rows,
                            time.perf_counter() - start)
        record["error"] = f"{type(exc).__name__}: {exc}"
        record["failed_at_env_step"] = int(model.num_timesteps)
        try:
            atomic_write_text(out / CONFIG, json.dumps(record, indent=2))
        except OSError:
            # The disk is full: a status written in place (a few bytes, no temporary file)
            # still tells `status` and the report that this run failed, not that it runs.
            with contextlib.suppress(OSError), os.fdopen(open_no_follow(
                    out / FAILED_MARK, os.O_WRONLY | os.O_CREAT | os.O_TRUNC), "w") as handle:
                handle.write(record["error"][:200])
        raise
    finally:
        model.logger.close()
        env.close()  # on failure too: MuJoCo models and renderers are not left to the GC
        eval_env.close()
    first_layer = get_algorithm(config.algo).first_layer
    save_policy(model.policy, out, {
        "method": run.method, "task": run.task, "variant": run.env, "seed": run.seed,
        "profile": run.profile, "algo": config.algo, "net_arch": list(config.net_arch),
        "obs_clip": config.obs_clip, "first_layer": first_layer if method.init != "dmf" else None,
        "env_steps": int(model.num_timesteps), "code_version": code_version()})
    atomic_write_text(out / CONFIG, json.dumps(
        run_record(run, method, primitive_dirs, device, learner, "done", rows,
                   time.perf_counter() - start), indent=2))
    RunFolder(out).write_manifest()  # last: the run is complete once this verifies
    # The snapshot (replay buffer included) is only needed to resume; a finished run drops it.
    for path in out.glob("state-*"):
        shutil.rmtree(path, ignore_errors=True)
    (out / "state.json").unlink(missing_ok=True)
    return rows


def _check_finite(model: BaseAlgorithm) -> None:
    for name, tensor in model.policy.state_dict().items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise TrainingDiverged(f"non-finite values in {name} at env step "
                                   f"{model.num_timesteps}")
