"""Which learner and device a run trains with: what ``learner`` and ``device`` in a config mean
on this machine. DDPG's update runs ``eager`` (SB3's modules and optimisers, op by op: the
reference), ``compiled`` (:mod:`dmfbench.rl.compiled_update`, one ``torch.compile`` graph an
update) or ``jax`` (:mod:`dmfbench.rl.jax_update`, one JAX scan a training cycle). Light on
imports, so that a run's inputs can be checked before anything trains."""

from __future__ import annotations

import importlib.util
import os
import shutil
from collections.abc import Callable, Collection
from pathlib import Path
from typing import Any

import torch

from dmfbench.rl.cache import cache_root
from dmfbench.rl.config import TrainConfig
from dmfbench.rl.errors import LearnerUnsupported

# A DDPG run shorter than this trains eagerly under learner=auto: compiling the update costs
# 5-30 s per process (warm or cold inductor cache; JAX's scan ~4 s, docs/PERFORMANCE.md) and
# saves ~0.6 ms an env step, so a run of fewer env steps would not repay it (the smoke profile
# and the tests).
COMPILE_FROM_ENV_STEPS = 50_000


def resolve_device(name: str) -> str:
    """``auto`` is ``cuda`` when a GPU is present, else ``cpu``."""
    if name == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device=cuda: no CUDA GPU is available; use auto or cpu")
    return name


def jax_available() -> bool:
    """Whether ``jax`` can be imported (the optional ``jax`` extra)."""
    return importlib.util.find_spec("jax") is not None


def resolve_learner(config: TrainConfig, device: str, refused: Collection[str] = ()) -> str:
    """``eager``, ``compiled`` or ``jax``: what ``config.learner`` means for this run here.
    ``jax`` needs DDPG on the CPU, the target networks updated once a cycle (then they are
    constant inside it) and the ``jax`` extra installed; ``compiled`` needs DDPG on the CPU and
    a C compiler (inductor builds its kernels with it). ``auto`` takes the faster one whose
    needs hold (``jax``, then ``compiled``; docs/PERFORMANCE.md) for a run of at least
    :data:`COMPILE_FROM_ENV_STEPS` env steps, and ``eager`` otherwise, passing over those in
    ``refused`` (the learners that met something of the model they cannot run:
    :func:`use_learner`)."""
    if config.learner == "eager":
        return "eager"
    possible = config.algo == "ddpg" and device == "cpu"
    if config.learner == "jax":
        if not possible or config.target_update != "cycle":
            raise ValueError(f"learner=jax runs DDPG on the CPU with target_update=cycle (here "
                             f"algo={config.algo}, target_update={config.target_update}, device "
                             f"{device}); use learner=eager or auto")
        if not jax_available():
            raise ValueError("learner=jax needs JAX: pip install 'dmfbench[jax]' (or use "
                             "learner=auto)")
        return "jax"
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
    if not (possible and long_enough):
        return "eager"
    if config.target_update == "cycle" and jax_available() and "jax" not in refused:
        return "jax"
    return "compiled" if compiler and "compiled" not in refused else "eager"


def use_learner(model: Any, config: TrainConfig, device: str,
                log: Callable[[str], None] = lambda _: None) -> str:
    """Put the run's learner in place on ``model`` (a ``HerDDPG`` for ``compiled`` and ``jax``)
    and return its name, as the run's record gives it. Where ``auto``'s pick cannot run the
    model (JAX has no translation of a module of a user's own method, say), ``auto`` takes the
    next learner and says so; an explicit learner fails with the reason."""
    refused: list[str] = []
    while True:
        learner = resolve_learner(config, device, refused)
        try:
            if learner == "compiled":
                os.environ.setdefault("TORCHINDUCTOR_CACHE_DIR", str(compile_cache()))
                model.use_compiled_update()
            elif learner == "jax":
                model.use_jax_update()
            return learner
        except LearnerUnsupported as exc:
            if config.learner != "auto":
                raise
            refused.append(learner)
            log(f"learner=auto: {exc}; taking the next learner")


def compile_cache() -> Path:
    """Where inductor keeps compiled kernels between processes (``inductor/`` of
    :func:`cache_root`), so a machine compiles each update graph once."""
    return cache_root() / "inductor"
