"""What a run is: a method on a task's variant with a seed, profile and config, and its identity.

``make_spec`` validates every input of a run and freezes its identity; ``RunSpec.run_id`` names
its folder. Runs that compute the same thing share one identity, so a grid reuses them.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dmfbench.envs import get_task, get_variant, primitives
from dmfbench.rl.config import (
    TrainConfig,
    apply_overrides,
    config_from_dict,
    get_profile,
    unread_fields,
)
from dmfbench.rl.methods import Method, parse_method


@dataclass(frozen=True)
class RunSpec:
    """What to run: a method on a task's variant with a seed, under a profile and config."""

    method: str
    task: str
    env: str
    seed: int
    profile: str
    config: TrainConfig
    primitives: tuple[str, ...] | None = field(default=None)
    # ``identity()`` frozen when the spec was made (``frozen``), so that a variant redefined
    # later in the same process cannot change what this spec names.
    identity_json: str = ""

    @functools.cached_property
    def parsed_method(self) -> Method:
        """The method, parsed once for the spec's lifetime: every stage reads this one."""
        return parse_method(self.method)

    def frozen(self) -> RunSpec:
        """This spec with its identity computed now, from the variants registered now."""
        return dataclasses.replace(self, identity_json=json.dumps(self.identity(),
                                                                  sort_keys=True))

    def digest(self) -> str:
        """Short hash of what shapes this run: its config with the fields its method never reads
        set to their defaults, plus its primitives when they are not the method's default
        choice (``make_spec`` stores ``None`` for the default)."""
        text = self.identity_json or json.dumps(self.identity(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:8]

    def identity(self) -> dict[str, Any]:
        """Everything that makes this run what it is: the config fields its method reads, the
        full spec of its variant and of every primitive it uses (a variant redefined under the
        same name is another run), and its primitives when not the default choice."""
        if self.identity_json:
            return dict(json.loads(self.identity_json))
        method = self.parsed_method
        defaults = TrainConfig()
        relevant = dataclasses.replace(self.config, **{
            name: getattr(defaults, name) for name in unread_fields(method, self.config.algo)})
        names = needed_primitives(method, self.task, self.config, self.primitives)
        return {"config": relevant.identity_dict(),
                "variant": get_variant(self.task, self.env).to_dict(),
                "primitives": list(self.primitives) if self.primitives is not None else None,
                "primitive_variants": [get_variant(self.task, n).to_dict() for n in names]}

    @property
    def run_id(self) -> str:
        """Folder name of the run, unique per method, task, env, seed, profile, the config
        fields the method uses and its primitives; the algorithm is named unless DDPG (the
        paper's), e.g. ``push_env-1_dmf3-mgr_sac_s0_quick_1a2b3c4d``."""
        algo = "" if self.config.algo == "ddpg" else f"_{self.config.algo}"
        return (f"{self.task}_{self.env}_{self.method}{algo}_s{self.seed}_{self.profile}_"
                f"{self.digest()}")


def needed_primitives(method: Method, task: str, config: TrainConfig,
                      names: Sequence[str] | None = None) -> list[str]:
    """Names of the primitives a method uses (empty for training from scratch)."""
    if method.init == "scratch":
        return []
    available = [v.name for v in primitives(task)]
    if method.init == "tl":
        if names and len(names) != 1:
            raise ValueError(f"method {method.name!r} starts from one primitive; --primitives "
                             f"names {len(names)} ({', '.join(names)})")
        chosen = [names[0]] if names else [config.tl_source]
    else:
        if names:
            if len(names) != method.n_primitives:
                raise ValueError(f"method {method.name!r} fuses {method.n_primitives} primitives; "
                                 f"--primitives names {len(names)}")
            chosen = list(names)
        else:
            if method.n_primitives > len(available):
                raise ValueError(f"method {method.name!r}: needs {method.n_primitives} "
                                 f"primitives, but task {task!r} has {len(available)} "
                                 f"({', '.join(available)})")
            chosen = available[:method.n_primitives]
    for name in chosen:
        variant = get_variant(task, name)
        if variant.role != "primitive":
            raise ValueError(f"{name!r} is a target variant of {task!r}, not a primitive; "
                             f"primitives: {', '.join(available)}")
    return chosen


def _check_jax_learner(config: TrainConfig) -> None:
    """``learner=jax`` runs DDPG on the CPU: refuse what it cannot train before it starts."""
    from dmfbench.rl.learners import resolve_device, resolve_learner

    resolve_learner(config, resolve_device(config.device))


def make_spec(method: str, task: str, env: str, seed: int = 0, profile: str = "smoke",
              overrides: list[str] | dict[str, Any] | None = None,
              primitive_names: Sequence[str] | None = None) -> RunSpec:
    """Validate every input of a run and return its :class:`RunSpec` (one-line errors)."""
    get_task(task)
    get_variant(task, env)  # validates the env name
    config = apply_overrides(get_profile(profile), overrides or [])
    if not 0 <= seed < 2 ** 31:
        raise ValueError(f"--seed {seed}: must be in 0..{2 ** 31 - 1}")
    if config.device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise ValueError("device=cuda: no CUDA GPU is available here; use auto or cpu")
    names = tuple(primitive_names) if primitive_names else None
    spec = RunSpec(method, task, env, seed, profile, config, names)
    parsed = spec.parsed_method  # validates the method name
    if config.learner == "jax":
        _check_jax_learner(config)
    chosen = needed_primitives(parsed, task, config, names)  # validates the primitive choice
    if names is not None and chosen == needed_primitives(parsed, task, config, None):
        spec = dataclasses.replace(spec, primitives=None)  # the default choice, named: the
        # same run as leaving it out
    return spec.frozen()


def recorded_spec(record: Mapping[str, Any]) -> RunSpec:
    """The spec a run's record (its config.json) was made from, with the identity it recorded:
    how a finished run is read back, so that what follows takes its parsed method and config
    as a run being planned does. A ValueError or KeyError names what the record lacks."""
    identity = record.get("identity")
    primitives = identity.get("primitives") if isinstance(identity, dict) else None
    return RunSpec(str(record["method"]), str(record["task"]), str(record["env"]),
                   int(record["seed"]), str(record["profile"]),
                   config_from_dict(record["config"]),
                   tuple(primitives) if primitives else None,
                   json.dumps(identity, sort_keys=True) if isinstance(identity, dict) else "")
