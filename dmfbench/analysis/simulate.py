"""Synthetic results, to measure the report's statistics: interval coverage, the verdicts'
false-positive rate when methods do not differ, and their power when they do.

A simulated run is what a real one records: at each checkpoint the success rate over
``episodes`` evaluation episodes (binomial) of a policy whose true success is drawn per seed.
Seeds carry a shared effect across methods (the same seed shares primitives and evaluation
states), so seed-paired tests see the correlation real runs have.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from dmfbench.analysis.verdicts import judge

LABELS = (50, 100, 150, 200)
# Table I's cells: two tasks of three target envs.
TABLE = {"push": ("env-1", "env-2", "env-3"), "slide": ("env-1", "env-2", "env-3")}
# Success at the checkpoints relative to the last one: a rising curve.
SHAPE = (0.4, 0.7, 0.9, 1.0)


def true_success(rng: np.random.Generator, mean: float, spread: float, size: int) -> np.ndarray:
    """Per-seed true success with the given mean and seed-to-seed spread (Beta distributed)."""
    mean = float(np.clip(mean, 1e-3, 1 - 1e-3))
    if spread <= 0:
        return np.full(size, mean)
    var = min(spread ** 2, mean * (1 - mean) * 0.99)
    k = mean * (1 - mean) / var - 1
    return rng.beta(mean * k, (1 - mean) * k, size=size)


def simulated_frame(rng: np.random.Generator, levels: Mapping[str, float],
                    tasks_envs: Mapping[str, Sequence[str]], seeds: int = 3,
                    episodes: int = 100, spread: float = 0.1,
                    seed_effect: float = 0.05) -> pd.DataFrame:
    """A long results table as ``results.load_results`` gives, for methods whose true final
    success is ``levels[method]`` (methods with equal levels have the same distribution)."""
    parts = []
    shape = np.asarray(SHAPE)
    labels = np.asarray(LABELS)
    for task, envs in tasks_envs.items():
        for env in envs:
            shared = rng.normal(0.0, seed_effect, size=seeds)
            for method, level in levels.items():
                finals = np.clip(true_success(rng, level, spread, seeds) + shared, 0.0, 1.0)
                p = finals[:, None] * shape[None, :]  # seeds x checkpoints
                success = rng.binomial(episodes, p) / episodes
                parts.append(pd.DataFrame({
                    "run_id": [f"{task}_{env}_{method}_s{s}" for s in range(seeds)
                               for _ in labels],
                    "task": task, "env": env, "method": method,
                    "seed": np.repeat(np.arange(seeds), len(labels)), "profile": "sim",
                    "config_digest": "sim", "label": np.tile(labels, seeds),
                    "env_steps": np.tile(labels * 500, seeds),
                    "success_rate": success.ravel(), "sparse_return": 0.0, "mgr_return": 0.0,
                    "eval_episodes": episodes}))
    return pd.concat(parts, ignore_index=True)


# An interval over seeds: (per-seed success, episodes a seed) -> (mean, low, high).
Interval = Callable[[np.ndarray, int], tuple[float, float, float]]


def coverage(rng: np.random.Generator, interval: Interval, mean: float, spread: float, seeds: int,
             episodes: int, trials: int) -> float:
    """Share of trials in which ``interval(values, episodes)`` covers the true mean success over
    seeds (the mean of the seed distribution)."""
    hits = 0
    for _ in range(trials):
        p = true_success(rng, mean, spread, seeds)
        values = rng.binomial(episodes, p) / episodes
        _, low, high = interval(values, episodes)
        hits += int(low - 1e-12 <= mean <= high + 1e-12)
    return hits / trials


def bimodal_coverage(rng: np.random.Generator, interval: Interval, low_p: float, high_p: float,
                     seeds: int, episodes: int, trials: int) -> float:
    """Coverage when each seed either takes off (``high_p``) or stays on the floor (``low_p``)
    with equal chance, as sparse DDPG-HER does on push."""
    truth = (low_p + high_p) / 2
    hits = 0
    for _ in range(trials):
        p = np.where(rng.random(seeds) < 0.5, low_p, high_p)
        values = rng.binomial(episodes, p) / episodes
        _, lo, hi = interval(values, episodes)
        hits += int(lo - 1e-12 <= truth <= hi + 1e-12)
    return hits / trials


def status_counts(claim: str, levels: Mapping[str, float], seeds: int, trials: int,
                  seed: int = 1) -> tuple[Counter[str], int]:
    """How often ``claim`` gets each status over ``trials`` simulated tables (both tasks, 100
    evaluation episodes, seed spread 0.1): (count per status, task verdicts)."""

    rng = np.random.default_rng(seed)
    counts: Counter[str] = Counter()
    total = 0
    for _ in range(trials):
        frame = simulated_frame(rng, levels, TABLE, seeds=seeds, episodes=100, spread=0.1)
        for verdict in judge(frame, TABLE):
            if verdict.claim.startswith(claim):
                total += 1
                counts[verdict.status] += 1
    return counts, total
