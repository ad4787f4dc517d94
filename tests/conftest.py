"""Shared fixtures: a tiny training budget and one primitive library for the whole session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Generated MJCF goes to a per-session cache, never to the user's home.
os.environ.setdefault("DMFBENCH_CACHE", str(Path(__file__).parent.parent / ".pytest_cache"
                                            / "dmfbench-cache"))

# pytest-xdist's workers start with COLUMNS=80 and LINES=24 set, which rich freezes into the
# CLI's console when it is built (at import): tests that give a command a wide terminal of
# their own (CliRunner's env) would get 80 columns. A serial run has neither set.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for name in ("COLUMNS", "LINES"):
        os.environ.pop(name, None)

import dmfbench  # noqa: F401  (registers the environments)

# 2 env steps per checkpoint unit = one cycle of 2 episodes per checkpoint: 400 steps a run.
TINY = ["epoch_steps=2", "eval_episodes=2", "primitive_steps=400", "learning_starts=50",
        "updates_per_cycle=4", "net_arch=32,32", "batch_size=32", "buffer_size=5000"]


@pytest.fixture(scope="session")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A results folder whose primitive library holds the push primitives p1-p3 (seed 0)."""
    from dmfbench.experiments.backends import InProcessBackend
    from dmfbench.experiments.grid import plan_primitives, run_grid
    from dmfbench.experiments.spec import make_spec

    results = tmp_path_factory.mktemp("results")
    spec = make_spec("ddpg-her", "push", "env-1", 0, "smoke", TINY)
    jobs = plan_primitives(results, "push", ["p1", "p2", "p3"], "smoke", [0], spec.config)
    backend = InProcessBackend(log=lambda _: None)
    backend.raise_failure(run_grid(jobs, backend, retries=0, poll_s=0.0))
    return results
