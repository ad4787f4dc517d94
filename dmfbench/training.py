"""One training run: build the method's SB3 model, train to each checkpoint, evaluate, record.

A run folder holds ``config.json`` (full resolved config, seed, code version, env steps behind each
checkpoint, wall time), ``checkpoints.csv`` (one row per checkpoint), the final policy
(``model.safetensors`` + ``model.json``) and TensorBoard logs (``tb/``).
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import platform
import re
import shutil
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import HParam, Logger, TensorBoardOutputFormat
from stable_baselines3.common.noise import NormalActionNoise

from . import __version__
from .buffers import HerBuffer
from .config import RunSpec, TrainConfig
from .ddpg import HerDDPG, TrainingDiverged
from .envs import get_variant
from .fusion import (
    DMFPolicy,
    DMFSACPolicy,
    GoalSACPolicy,
    GoalTD3Policy,
    PrimitiveWeights,
    critic_from_primitive,
    head_from_primitive,
    transfer_parts,
)
from .methods import Method, parse_method
from .mgr import MGRReplayBuffer, MGRWrapper
from .models import load_state, save_policy
from .normalize import NormalizerCallback
from .rundir import (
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
from .safe_io import append_text, atomic_write_text, make_dir, open_no_follow

# Evaluation episodes use env seeds EVAL_SEED_BASE + i for every run, so all methods, seeds and
# checkpoints are scored on the same initial states and goals.
EVAL_SEED_BASE = 10_000


def resolve_device(name: str) -> str:
    """``auto`` is ``cuda`` when a GPU is present, else ``cpu``."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device=cuda: no CUDA GPU is available; use auto or cpu")
    return name


# A DDPG run shorter than this trains eagerly under learner=auto: compiling the update costs
# 5-30 s per process (warm or cold inductor cache, docs/PERFORMANCE.md) and saves ~0.6 ms an env
# step, so a run of fewer env steps would not repay it (the smoke profile and the tests).
COMPILE_FROM_ENV_STEPS = 50_000


def resolve_learner(config: TrainConfig, device: str) -> str:
    """``eager`` or ``compiled``: what ``config.learner`` means for this run here. ``compiled``
    needs DDPG on the CPU and a C compiler (inductor builds its kernels with it); ``auto`` takes
    it when those hold and the run is at least :data:`COMPILE_FROM_ENV_STEPS` long."""
    if config.learner == "eager":
        return "eager"
    possible = config.algo == "ddpg" and device == "cpu"
    compiler = any(shutil.which(cc) for cc in ("g++", "c++", "clang++"))
    if config.learner == "compiled":
        if not possible:
            raise ValueError(f"learner=compiled runs DDPG on the CPU (here algo={config.algo}, "
                             f"device {device}); use learner=eager or auto")
        if not compiler:
            raise ValueError("learner=compiled needs a C++ compiler (g++ or clang++) to build its "
                             "kernels; install one or use learner=eager")
        return "compiled"
    long_enough = config.checkpoint_steps()[-1] >= COMPILE_FROM_ENV_STEPS
    return "compiled" if possible and compiler and long_enough else "eager"


def compile_cache() -> Path:
    """Where inductor keeps compiled kernels between processes (``$DMFBENCH_CACHE/inductor``,
    default ``~/.cache/dmfbench/inductor``), so a machine compiles each update graph once."""

    root = Path(os.environ.get("DMFBENCH_CACHE", Path.home() / ".cache" / "dmfbench"))
    return root / "inductor"


def isa_flags() -> list[str]:
    """The vector instruction sets of this CPU that change float results and speed (AVX2,
    AVX-512, AMX), as /proc/cpuinfo names them; empty where the system does not say."""
    wanted = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16")
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                return [f for f in wanted if f in flags]
    return []


@functools.cache
def blas_version() -> str:
    """The BLAS torch's CPU GEMMs run on, as its build names it (MKL's version line, or the
    BLAS_INFO build setting): a float result depends on it as much as on the CPU."""
    config = torch.__config__.show()
    for line in config.splitlines():
        if "Math Kernel Library" in line or "OpenBLAS" in line:
            return line.strip(" -")
    found = re.search(r"BLAS_INFO=([^,\s]+)", config)
    return found.group(1) if found else "unknown"


@functools.cache
def code_version() -> str:
    """Package version plus the git commit of the source tree when there is one.

    Read once per process (the first run it trains calls it), so a long run records the code it
    loaded, not a commit made while it was training."""
    return source_version(Path(__file__).parent)


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (``platform.processor()`` is empty on Linux), so a run's wall time
    can be read against the machine that spent it; '' when the system does not say."""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return " ".join(line.split(":", 1)[1].split())
    return platform.processor()


def source_version(package_dir: Path) -> str:
    """``<version>+g<commit>`` for the git checkout holding ``package_dir``, ``.dirty`` appended
    when files under ``package_dir`` have uncommitted changes; the bare version outside git.

    Only the package's own files count: the learning harness rewrites tracked CSVs under
    ``docs/``, which must not mark the runs that follow as trained by modified code."""
    def git(*args: str) -> str:
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=5,
                              cwd=package_dir).stdout.strip()

    try:
        commit = git("rev-parse", "--short", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        commit, dirty = "", ""
    if not commit:
        return __version__
    return f"{__version__}+g{commit}{'.dirty' if dirty else ''}"


def make_env(task: str, env_name: str, config: TrainConfig, *, mgr: bool,
             noise_std: float, seed: int | None = None) -> gym.Env:
    """The variant's env, wrapped with MGR when ``mgr`` (noise ``noise_std`` on the distances)."""
    env = gym.make(get_variant(task, env_name).gym_id)
    if mgr:
        env = MGRWrapper(env, alpha=config.mgr_alpha, mu=config.mgr_mu, noise_std=noise_std,
                         seed=seed)
    return env


def primitive_weights(folder: Path) -> PrimitiveWeights:
    """Read the first actor layer and input statistics of a saved primitive."""
    state, meta = load_state(folder)
    return PrimitiveWeights.from_state_dict(state, str(meta.get("variant", folder.name)),
                                            meta.get("first_layer", "actor.mu.0"),
                                            float(meta.get("obs_clip", 5.0)))


def build_model(method: Method, config: TrainConfig, env: gym.Env, seed: int,
                primitive_dirs: Sequence[Path] = (), device: str = "cpu",
                fused: Sequence[PrimitiveWeights] | None = None) -> BaseAlgorithm:
    """The SB3 model of a method: its policy, HER buffer, and initial weights (TL or DMF).

    ``fused`` builds a DMF architecture from these branch weights instead of primitive folders,
    with no TL/DMF initialisation: for loading a trained run's own weights over it."""
    n_actions = int(np.prod(env.action_space.shape or ()))
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch),
                                     "normalize": config.obs_norm, "obs_clip": config.obs_clip}
    if config.adam_fused:
        policy_kwargs["optimizer_kwargs"] = {"fused": True}
    sac = config.algo == "sac"
    policy_class: type = GoalSACPolicy if sac else GoalTD3Policy
    if method.init == "dmf":
        if fused is None and len(primitive_dirs) != method.n_primitives:
            raise ValueError(f"{method.name} needs {method.n_primitives} primitives, "
                             f"got {len(primitive_dirs)}")
        branches = list(fused) if fused is not None else [primitive_weights(p)
                                                          for p in primitive_dirs]
        policy_kwargs.update(primitives=branches,
                             freeze_branches=config.dmf_freeze_branches,
                             branch_norm=config.dmf_branch_norm, terms=config.dmf_terms,
                             fuse_critic=config.dmf_critic_init == "fused")
        policy_class = DMFSACPolicy if sac else DMFPolicy
    common: dict[str, Any] = {
        "learning_rate": config.learning_rate, "buffer_size": config.buffer_size,
        "learning_starts": config.learning_starts, "batch_size": config.batch_size,
        "tau": config.tau, "gamma": config.gamma,
        "train_freq": (config.episodes_per_cycle, "episode"),
        "gradient_steps": config.updates_per_cycle,
        "replay_buffer_class": MGRReplayBuffer if method.uses_mgr else HerBuffer,
        "replay_buffer_kwargs": {"n_sampled_goal": config.n_sampled_goal,
                                 "goal_selection_strategy": config.goal_selection_strategy},
        "policy_kwargs": policy_kwargs, "seed": seed, "device": device, "verbose": 0,
    }
    noise = NormalActionNoise(np.zeros(n_actions), config.noise_std * np.ones(n_actions))
    model: BaseAlgorithm
    if config.algo == "ddpg":
        model = HerDDPG(policy_class, env, action_noise=noise, random_eps=config.random_eps,
                        action_l2=config.action_l2, clip_return=config.clip_return,
                        target_update=config.target_update, **common)
    elif config.algo == "td3":
        model = TD3(policy_class, env, action_noise=noise, **common)
    else:
        model = SAC(policy_class, env, **common)
    if fused is not None or (method.init != "scratch" and not primitive_dirs):
        return model  # the caller loads the run's own weights
    if method.init == "tl":
        state, _ = load_state(primitive_dirs[0])
        if config.tl_transfer == "all":
            model.policy.load_state_dict(state, strict=True)
        else:
            transfer_parts(model.policy, state, (config.tl_transfer,))
    elif method.init == "dmf":
        state, _ = load_state(primitive_dirs[0])
        if config.dmf_critic_init == "primitive":
            critic_from_primitive(model.policy, state)
        if config.dmf_head == "primitive":
            if sac:
                raise ValueError("dmf_head=primitive is built for ddpg and td3 actors")
            policy: Any = model.policy
            head_from_primitive(policy.actor.mu, state, "actor.mu.", method.n_primitives)
            policy.actor_target.load_state_dict(policy.actor.state_dict())
    return model


class ProgressCallback(BaseCallback):
    """Call ``report(env_steps)`` every ``every`` env steps (a progress bar hooks in here)."""

    def __init__(self, report: Callable[[int], None], every: int = 50) -> None:
        super().__init__()
        self.report, self.every = report, every

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every == 0:
            self.report(self.num_timesteps)
        return True


@dataclass(frozen=True)
class Episode:
    """One evaluation episode."""

    seed: int
    success: float
    sparse_return: float
    mgr_return: float
    length: int


def rollouts(model: BaseAlgorithm, env: MGRWrapper, episodes: int,
             seed_base: int = EVAL_SEED_BASE, deterministic: bool = True,
             on_frame: Callable[[], None] | None = None) -> list[Episode]:
    """The policy on ``episodes`` episodes seeded ``seed_base``, ``seed_base + 1``, ...; success
    is ``is_success`` at the episode's last step. ``on_frame`` is called before every step (a
    video recorder renders there)."""
    out = []
    for i in range(episodes):
        obs, _ = env.reset(seed=seed_base + i)
        done, sparse_ret, mgr_ret, steps = False, 0.0, 0.0, 0
        info: dict[str, Any] = {}
        while not done:
            if on_frame is not None:
                on_frame()
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, terminated, truncated, info = env.step(action)
            sparse_ret += info["sparse_reward"]
            mgr_ret += float(reward)
            steps += 1
            done = terminated or truncated
        out.append(Episode(seed_base + i, float(info["is_success"]), sparse_ret, mgr_ret, steps))
    return out


def evaluate(model: BaseAlgorithm, env: MGRWrapper, episodes: int) -> tuple[float, float, float]:
    """Deterministic policy on the evaluation seeds: (success rate, sparse return, MGR return)."""
    results = rollouts(model, env, episodes)
    return (float(np.mean([e.success for e in results])),
            float(np.mean([e.sparse_return for e in results])),
            float(np.mean([e.mgr_return for e in results])))


def run_record(run: RunSpec, method: Method, primitive_dirs: Sequence[Path], device: str,
               status: str, rows: Sequence[CheckpointResult], wall_s: float) -> dict[str, Any]:
    """The content of ``config.json``."""
    import mujoco
    import stable_baselines3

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
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__,
                     "mujoco": mujoco.__version__, "blas": blas_version()},
        "host": {"machine": platform.machine(), "processor": platform.processor(),
                 "cpu": cpu_model(), "isa": isa_flags(), "node": platform.node(),
                 "torch_threads": torch.get_num_threads()},
        "learner": resolve_learner(run.config, device),
    }
    if reached_stop(run.config, rows) and rows[-1].label != run.config.checkpoints[-1]:
        record["stopped_at"] = rows[-1].label  # the stopping rule ended training here
    return record


def untrained_primitives(config: TrainConfig, folder: Path, n: int) -> list[Path]:
    """``n`` primitive folders of untrained DDPG-HER models on push p1 (weights and metadata, as
    DMF and TL load them): for measuring a cost or checking a code path, where what the
    primitives learned does not matter."""
    folders = []
    for i in range(n):
        donor = build_model(parse_method("ddpg-her"), config,
                            make_env("push", "p1", config, mgr=False, noise_std=0.0), i)
        save_policy(donor.policy, folder / f"p{i}", {"variant": f"p{i}",
                                                     "first_layer": "actor.mu.0"})
        folders.append(folder / f"p{i}")
    return folders


def _check_finite(model: BaseAlgorithm) -> None:
    for name, tensor in model.policy.state_dict().items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise TrainingDiverged(f"non-finite values in {name} at env step "
                                   f"{model.num_timesteps}")


def _clear_partial(out: Path) -> None:
    from .snapshot import POINTER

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
    from .snapshot import save_snapshot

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
    import mujoco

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
    from .snapshot import load_snapshot, read_pointer

    config = run.config
    code_version()  # pin the recorded version to the code as loaded now
    method = parse_method(run.method)
    device = resolve_device(config.device)
    torch.set_num_threads(config.torch_threads)
    out.mkdir(parents=True, exist_ok=True)
    _log_mujoco_warnings(out / "mujoco.log")
    env = make_env(run.task, run.env, config, mgr=method.uses_mgr,
                   noise_std=config.mgr_noise_std, seed=run.seed)
    eval_env = make_env(run.task, run.env, config, mgr=True, noise_std=0.0)
    assert isinstance(eval_env, MGRWrapper)
    model = build_model(method, config, env, run.seed, primitive_dirs, device)
    if resolve_learner(config, device) == "compiled":
        os.environ.setdefault("TORCHINDUCTOR_CACHE_DIR", str(compile_cache()))
        model.use_compiled_update()  # type: ignore[attr-defined]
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
    atomic_write_text(out / CONFIG, json.dumps(
        run_record(run, method, primitive_dirs, device, "running", rows, previous_wall), indent=2))
    try:
        _train_checkpoints(model, run, out, eval_env, callbacks, rows, done_label, start,
                           train_s, log)
    except BaseException as exc:
        status = "interrupted" if isinstance(exc, KeyboardInterrupt) else "failed"
        record = run_record(run, method, primitive_dirs, device, status, rows,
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
    first_layer = "actor.latent_pi.0" if config.algo == "sac" else "actor.mu.0"
    save_policy(model.policy, out, {
        "method": run.method, "task": run.task, "variant": run.env, "seed": run.seed,
        "profile": run.profile, "algo": config.algo, "net_arch": list(config.net_arch),
        "obs_clip": config.obs_clip, "first_layer": first_layer if method.init != "dmf" else None,
        "env_steps": int(model.num_timesteps), "code_version": code_version()})
    atomic_write_text(out / CONFIG, json.dumps(
        run_record(run, method, primitive_dirs, device, "done", rows,
                   time.perf_counter() - start), indent=2))
    RunFolder(out).write_manifest()  # last: the run is complete once this verifies
    # The snapshot (replay buffer included) is only needed to resume; a finished run drops it.
    for path in out.glob("state-*"):
        shutil.rmtree(path, ignore_errors=True)
    (out / "state.json").unlink(missing_ok=True)
    return rows
