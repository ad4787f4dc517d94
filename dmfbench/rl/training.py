"""One training run: build the method's SB3 model, train to each checkpoint, evaluate, record.

A run folder holds ``config.json`` (full resolved config, seed, code version, env steps behind each
checkpoint, wall time), ``checkpoints.csv`` (one row per checkpoint), the final policy
(``model.safetensors`` + ``model.json``) and TensorBoard logs (``tb/``).
"""

from __future__ import annotations

import atexit
import shutil
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from dmfbench.envs import get_variant
from dmfbench.rl.algorithms import ALGORITHMS, get_algorithm
from dmfbench.rl.buffers import HerBuffer
from dmfbench.rl.config import TrainConfig
from dmfbench.rl.fusion import (
    PrimitiveWeights,
    critic_from_primitive,
    head_from_primitive,
    transfer_parts,
)
from dmfbench.rl.methods import DDPG_HER, Method
from dmfbench.rl.mgr import MGRReplayBuffer, MGRWrapper
from dmfbench.rl.models import load_state, save_policy
from dmfbench.rl.vec_env import training_vec_env

# Evaluation episodes use env seeds EVAL_SEED_BASE + i for every run, so all methods, seeds and
# checkpoints are scored on the same initial states and goals.
EVAL_SEED_BASE = 10_000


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
                fused: Sequence[PrimitiveWeights] | None = None) -> OffPolicyAlgorithm:
    """The SB3 model of a method: its policy, HER buffer, and initial weights (TL or DMF).

    ``fused`` builds a DMF architecture from these branch weights instead of primitive folders,
    with no TL/DMF initialisation: for loading a trained run's own weights over it."""
    n_actions = int(np.prod(env.action_space.shape or ()))
    policy_kwargs: dict[str, Any] = {"net_arch": list(config.net_arch),
                                     "normalize": config.obs_norm, "obs_clip": config.obs_clip}
    if config.adam_fused:
        policy_kwargs["optimizer_kwargs"] = {"fused": True}
    algorithm = get_algorithm(config.algo)
    policy_class: type = algorithm.policy
    if method.init == "dmf":
        if fused is None and len(primitive_dirs) != method.n_primitives:
            raise ValueError(f"{method.name} needs {method.n_primitives} primitives, "
                             f"got {len(primitive_dirs)}")
        branches = list(fused) if fused is not None else [primitive_weights(p)
                                                          for p in primitive_dirs]
        policy_kwargs.update(primitives=branches,
                             freeze_branches=config.dmf_freeze_branches,
                             branch_norm=config.dmf_branch_norm, terms=config.dmf_terms,
                             fuse_critic=config.dmf_critic_init == "fused",
                             term_norm=config.dmf_term_norm)
        policy_class = algorithm.dmf_policy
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
        **algorithm.options(config),
    }
    if algorithm.action_noise:
        common["action_noise"] = NormalActionNoise(np.zeros(n_actions),
                                                   config.noise_std * np.ones(n_actions))
    model = algorithm.model(policy_class, training_vec_env(env), **common)
    # A logger that writes nowhere until a run gives the model its own (its TensorBoard
    # folder): SB3's default makes an empty folder in the system's temp dir at every learn().
    model.set_logger(Logger(folder=None, output_formats=[]))
    if config.acting != "torch":
        cast(Any, model.policy).acting = config.acting  # GoalTD3Policy.actor_output reads it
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
        if config.dmf_head in ("primitive", "exact"):
            if not algorithm.primitive_head:
                raise ValueError(f"dmf_head={config.dmf_head} is built for deterministic actors "
                                 f"({', '.join(a for a, e in ALGORITHMS.items() if e.primitive_head)}), "
                                 f"not {config.algo}")
            policy: Any = model.policy
            head_from_primitive(policy.actor.mu, state, "actor.mu.", method.n_primitives,
                                exact=config.dmf_head == "exact")
            policy.actor_target.load_state_dict(policy.actor.state_dict())
    return model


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


def untrained_primitives(config: TrainConfig, folder: Path | None, n: int) -> list[Path]:
    """``n`` primitive folders of untrained DDPG-HER models on push p1 (weights and metadata, as
    DMF and TL load them): for measuring a cost or checking a code path, where what the
    primitives learned does not matter. With ``folder`` None, in a temp folder removed when
    the process exits (a model holds their weights once built)."""
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="dmfbench-primitives-"))
        atexit.register(shutil.rmtree, folder, True)
    folders = []
    for i in range(n):
        donor = build_model(DDPG_HER, config,
                            make_env("push", "p1", config, mgr=False, noise_std=0.0), i)
        save_policy(donor.policy, folder / f"p{i}", {"variant": f"p{i}",
                                                     "first_layer": "actor.mu.0"})
        folders.append(folder / f"p{i}")
    return folders


