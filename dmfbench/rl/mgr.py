"""Multi-objective Guided Rewards (MGR), paper Eq. 4, and a gymnasium wrapper that applies it.

    r = a1 * (-[d_og > eta]) + a2 * (-d_oe) + a3 * (-d_og) + [d_es < mu] * (log d_es - log mu)

with d_og the object-goal distance, d_oe the object-gripper (end-effector) distance and d_es the
gripper-obstacle distance (to the nearest obstacle's centre; the term is absent without obstacles).

Hindsight relabelling changes only the goal. The terms in d_oe and d_es do not depend on the goal,
so the wrapper splits the reward into a goal-dependent part, recomputed for any goal, and a
goal-free part that it puts in ``info["mgr_goal_free"]`` at every step. :class:`MGRReplayBuffer`
stores that one float per transition and recomputes Eq. 4 exactly for relabelled goals, without
SB3's slow ``copy_info_dict=True``. With ``copy_info_dict=True`` SB3's own ``HerReplayBuffer`` also
gets Eq. 4 right, from the positions in the copied infos.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import ArrayLike

from dmfbench.rl.buffers import HerBuffer

DEFAULT_ALPHA = (0.3, 0.35, 0.35)
DEFAULT_ETA = 0.05
DEFAULT_MU = 0.1
# d_es is floored here so that touching an obstacle's centre gives a large but finite penalty.
MIN_D_ES = 1e-3


@dataclass(frozen=True)
class MGRParams:
    """Eq. 4's constants and the training noise on the distances (std in metres)."""

    alpha: tuple[float, float, float] = DEFAULT_ALPHA
    eta: float = DEFAULT_ETA
    mu: float = DEFAULT_MU
    noise_std: float = 0.0


def goal_term(d_og: ArrayLike, *, alpha: Sequence[float] = DEFAULT_ALPHA,
              eta: float = DEFAULT_ETA) -> np.ndarray:
    """The goal-dependent part of Eq. 4: ``a1 * -[d_og > eta] + a3 * -d_og``."""
    d_og = np.asarray(d_og, dtype=np.float64)
    return -alpha[0] * (d_og > eta) - alpha[2] * d_og


def goal_free_term(d_oe: ArrayLike, d_es: ArrayLike | None, *,
                   alpha: Sequence[float] = DEFAULT_ALPHA, mu: float = DEFAULT_MU) -> np.ndarray:
    """The goal-free part of Eq. 4: ``a2 * -d_oe + [d_es < mu] * (log d_es - log mu)``."""
    d_oe = np.asarray(d_oe, dtype=np.float64)
    reward = -alpha[1] * d_oe
    if d_es is not None:
        d_es = np.maximum(np.asarray(d_es, dtype=np.float64), MIN_D_ES)
        reward = reward + (d_es < mu) * (np.log(d_es) - np.log(mu))
    return reward


def mgr_reward(d_og: ArrayLike, d_oe: ArrayLike, d_es: ArrayLike | None, *,
               alpha: Sequence[float] = DEFAULT_ALPHA, eta: float = DEFAULT_ETA,
               mu: float = DEFAULT_MU) -> np.ndarray:
    """Eq. 4, vectorised and noise-free, on floats or arrays of distances (metres).
    ``d_es=None`` means the variant has no obstacle."""
    return goal_term(d_og, alpha=alpha, eta=eta) + goal_free_term(d_oe, d_es, alpha=alpha, mu=mu)


def distances(achieved_goal: np.ndarray, desired_goal: np.ndarray, gripper_pos: np.ndarray,
              obstacle_pos: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(d_og, d_oe, d_es) from positions; ``obstacle_pos`` (k, 3), d_es to the nearest obstacle."""
    d_og = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
    d_oe = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(gripper_pos), axis=-1)
    d_es = None
    if obstacle_pos is not None and len(obstacle_pos) > 0:
        gaps = np.asarray(gripper_pos)[..., None, :] - np.asarray(obstacle_pos)
        d_es = np.linalg.norm(gaps, axis=-1).min(axis=-1)
    return d_og, d_oe, d_es


class MGRWrapper(gym.Wrapper):
    """Replace a Fetch variant's sparse reward by MGR (Eq. 4); ``compute_reward`` follows suit.

    The gripper's position comes from ``info["gripper_pos"]`` (dmfbench variants put it there), else
    from the first three entries of ``obs["observation"]``, where every gymnasium-robotics Fetch
    task keeps it, so the stock ``FetchPush-v4`` works as it is. Obstacles: the env exposes
    ``obstacle_positions`` (k, 3); without them the d_es term is absent.
    ``noise_std`` adds seeded Gaussian noise to d_og, d_oe and d_es (training only; use 0 to
    evaluate). Each step's ``info`` gains ``mgr_goal_free`` (the goal-free part, noise included),
    ``sparse_reward`` and the three distances.
    """

    def __init__(self, env: gym.Env, *, alpha: Sequence[float] = DEFAULT_ALPHA,
                 eta: float | None = None, mu: float = DEFAULT_MU, noise_std: float = 0.0,
                 seed: int | None = None) -> None:
        super().__init__(env)
        threshold = getattr(env.unwrapped, "distance_threshold", DEFAULT_ETA)
        self.params = MGRParams(alpha=tuple(alpha), eta=threshold if eta is None else eta,  # type: ignore[arg-type]
                                mu=mu, noise_std=noise_std)
        self.noise_rng = np.random.default_rng(seed)
        obstacles = getattr(env.unwrapped, "obstacle_positions", None)
        self._obstacles = None if obstacles is None or len(obstacles) == 0 else np.asarray(obstacles)

    def _noisy(self, d: np.ndarray) -> np.ndarray:
        if self.params.noise_std <= 0:
            return d
        return np.abs(d + self.noise_rng.normal(0.0, self.params.noise_std, size=np.shape(d)))

    def _goal_free(self, achieved_goal: np.ndarray, gripper_pos: np.ndarray) -> np.ndarray:
        _, d_oe, d_es = distances(achieved_goal, achieved_goal, gripper_pos, self._obstacles)
        d_es = None if d_es is None else self._noisy(d_es)
        return goal_free_term(self._noisy(d_oe), d_es, alpha=self.params.alpha, mu=self.params.mu)

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Any) -> np.ndarray:
        """Eq. 4 for (batches of) goals.

        ``info`` is one info dict, a sequence of them (SB3 with ``copy_info_dict=True``), or a dict
        with the array ``mgr_goal_free`` (what :class:`MGRReplayBuffer` passes).
        """
        p = self.params
        d_og = self._noisy(np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal),
                                          axis=-1))
        reward = goal_term(d_og, alpha=p.alpha, eta=p.eta)
        if isinstance(info, dict) and "mgr_goal_free" in info:
            goal_free = np.asarray(info["mgr_goal_free"], dtype=np.float64)
        elif isinstance(info, dict) and "gripper_pos" in info:
            goal_free = self._goal_free(achieved_goal, info["gripper_pos"])
        elif isinstance(info, (list, tuple, np.ndarray)) and len(info) and "gripper_pos" in info[0]:
            grippers = np.stack([i["gripper_pos"] for i in info])
            goal_free = self._goal_free(achieved_goal, grippers)
        else:
            raise ValueError(
                "MGR needs the gripper position, which this info lacks: use "
                "dmfbench.rl.mgr.MGRReplayBuffer, or HerReplayBuffer(copy_info_dict=True)")
        return (reward + goal_free).astype(np.float32)

    def _augment(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> float:
        achieved, desired = obs["achieved_goal"], obs["desired_goal"]
        if "gripper_pos" not in info:  # a stock Fetch env: the observation starts with it
            info["gripper_pos"] = np.asarray(obs["observation"][:3], dtype=np.float64).copy()
        goal_free = float(self._goal_free(achieved, info["gripper_pos"]))
        info["mgr_goal_free"] = goal_free
        fetch: Any = self.env.unwrapped  # a GoalEnv: it has compute_reward
        info["sparse_reward"] = float(fetch.compute_reward(achieved, desired, {}))
        d_og, d_oe, d_es = distances(achieved, desired, info["gripper_pos"], self._obstacles)
        info["d_og"], info["d_oe"] = float(d_og), float(d_oe)
        info["d_es"] = None if d_es is None else float(d_es)
        return float(self.compute_reward(achieved, desired, {"mgr_goal_free": goal_free}))

    def reset(self, **kwargs: Any) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Reset the env; seeding it also reseeds the noise (``seed + 1``) for reproducibility."""
        if kwargs.get("seed") is not None:
            self.noise_rng = np.random.default_rng(int(kwargs["seed"]) + 1)
        obs, info = self.env.reset(**kwargs)
        self._augment(obs, info)
        return obs, info

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, bool,
                                                dict[str, Any]]:
        """Step the env and return the MGR reward instead of the sparse one."""
        obs, _, terminated, truncated, info = self.env.step(action)
        reward = self._augment(obs, info)
        return obs, reward, terminated, truncated, info


class _GoalFreeInfos:
    """Stands in for SB3's per-transition array of info dicts, keeping one float of each."""

    def __init__(self, buffer_size: int, n_envs: int) -> None:
        self.values = np.zeros((buffer_size, n_envs), dtype=np.float32)

    def __setitem__(self, pos: int, infos: list[dict[str, Any]]) -> None:
        self.values[pos] = [info["mgr_goal_free"] for info in infos]

    def __getitem__(self, index: Any) -> dict[str, np.ndarray]:
        return {"mgr_goal_free": self.values[index]}


class MGRReplayBuffer(HerBuffer):
    """SB3's HerReplayBuffer that recomputes MGR exactly for relabelled goals, fast.

    SB3 hands ``compute_reward`` the stored info of each sampled transition when
    ``copy_info_dict=True``. This buffer keeps that path but stores only the goal-free part of the
    reward (``info["mgr_goal_free"]``, one float per transition) instead of whole info dicts, so
    the "copy" is one small array per batch.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs["copy_info_dict"] = True
        super().__init__(*args, **kwargs)
        self.infos = _GoalFreeInfos(self.buffer_size, self.n_envs)  # type: ignore[assignment]
