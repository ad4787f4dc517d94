"""Run configuration: one plain dataclass of hyperparameters, three profiles, ``--set`` overrides.

Profiles differ only in budget and size. ``paper`` follows the OpenAI/stable-baselines HER + DDPG
recipe the paper used (3x256 networks, batch 256, 40 updates per cycle of 2 episodes, gamma 0.98,
polyak 0.95, noise 0.2, 30% random actions); Table I's "episodes" are read as HER *epochs* of
``epoch_steps`` env steps (50 cycles x 2 episodes x 50 steps = 5000 with one worker), so checkpoint
200 is 1M env steps. Every run records the env steps behind each checkpoint.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import itertools
import json
import math
import os
import re
import typing
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import tomllib

from dmfbench.rl.fusion_terms import PAPER_TERMS, check_terms
from dmfbench.rl.methods import Method
from dmfbench.safe_io import RecordError, load_table

PAPER_CHECKPOINTS = (50, 100, 150, 200)
ALGOS = ("ddpg", "td3", "sac")
# When DDPG's target networks move: OpenAI's once per cycle, or SB3's after every update.
TARGET_UPDATES = ("cycle", "step")
# Which statistics normalise a DMF branch's input: its own primitive's, or the run's.
BRANCH_NORMS = ("own", "target")
# How each fused term is scaled before the concatenation (fusion.FusionLayer).
TERM_NORMS = ("none", "layer")


# Which part of the config each field belongs to. A method reads some sections (``methods.py``)
# and an algorithm some more (``ALGO_SECTIONS``); a run's identity hashes exactly the fields of
# the sections it reads, so a new option only declares its section where it is defined.
SECTIONS = ("budget", "learner", "exploration", "ddpg", "her", "mgr", "primitives", "tl", "dmf",
            "compute")
# The sections only some algorithms read: Gaussian action noise (DDPG, TD3; SAC explores by its
# entropy) and the OpenAI recipe's extras, which dmfbench.rl.ddpg adds to SB3's DDPG alone.
ALGO_SECTIONS = {"ddpg": ("exploration", "ddpg"), "td3": ("exploration",), "sac": ()}


def _in(section: str, default: Any, *, added_later: bool = False) -> Any:
    """A config field of ``section``. ``added_later`` marks a field added after results were
    shipped: it is left out of run and primitive identities while it holds its default, so
    adding an option never re-keys (and so never retrains) what exists."""
    assert section in SECTIONS, section
    return field(default=default, metadata={"section": section, "added_later": added_later})


@dataclass(frozen=True)
class TrainConfig:
    """Every hyperparameter of a run, by section; each can be changed with ``--set name=value``."""

    # Budget and evaluation.
    epoch_steps: int = _in("budget", 5000)
    checkpoints: tuple[int, ...] = _in("budget", PAPER_CHECKPOINTS)
    eval_episodes: int = _in("budget", 100)
    # A stopping rule: training ends at the first checkpoint, from label ``stop_from`` on, whose
    # evaluation reaches ``stop_success`` (0: every checkpoint is trained). The run is complete
    # with fewer rows than checkpoints. Primitives use it to train until competent (below); the
    # table's runs never do, so that every method is compared at the same budgets.
    stop_success: float = _in("budget", 0.0, added_later=True)
    stop_from: int = _in("budget", 0, added_later=True)
    # Learner (SB3 DDPG by default; td3 and sac use the same networks and buffer).
    algo: str = _in("learner", "ddpg")
    net_arch: tuple[int, ...] = _in("learner", (256, 256, 256))
    learning_rate: float = _in("learner", 1e-3)
    batch_size: int = _in("learner", 256)
    buffer_size: int = _in("learner", 1_000_000)
    gamma: float = _in("learner", 0.98)
    tau: float = _in("learner", 0.05)
    learning_starts: int = _in("learner", 1000)
    episodes_per_cycle: int = _in("learner", 2)
    updates_per_cycle: int = _in("learner", 40)
    obs_norm: bool = _in("learner", True)
    obs_clip: float = _in("learner", 5.0)
    # Exploration noise (DDPG and TD3).
    noise_std: float = _in("exploration", 0.2)
    # The OpenAI HER recipe's extras on DDPG (see dmfbench.rl.ddpg).
    random_eps: float = _in("ddpg", 0.3)
    # No action penalty, as the paper's stable-baselines DDPG (OpenAI's HER uses 1.0): measured
    # in docs/LEARNING.md, MGR twice as fast without it, sparse DDPG-HER at its floor either way
    # within the quick budget.
    action_l2: float = _in("ddpg", 0.0)
    clip_return: bool = _in("ddpg", True)
    target_update: str = _in("ddpg", "cycle")
    # A critic warm-up: for the first ``critic_warmup`` env steps the updates train the critic
    # only and hold the actor (0: off). The usual remedy when a transferred actor (TL of the
    # actor, DMF) meets a fresh critic, whose first gradients would otherwise undo it.
    critic_warmup: int = _in("ddpg", 0, added_later=True)
    # HER.
    n_sampled_goal: int = _in("her", 4)
    goal_selection_strategy: str = _in("her", "future")
    # MGR (paper Eq. 4); every run reads it: its evaluation reports the MGR return too.
    mgr_alpha: tuple[float, ...] = _in("mgr", (0.3, 0.35, 0.35))
    mgr_mu: float = _in("mgr", 0.1)
    mgr_noise_std: float = _in("mgr", 0.005)
    # The primitives a TL or DMF run starts from: their budget in env steps (apart from the
    # run's epoch_steps and checkpoints, so that changing a target run's budget never retrains
    # the primitives it shares), their reward, and their own recipe as ``key=value`` overrides
    # of this config (recorded in each primitive's config.json), e.g. ("action_l2=0",).
    primitive_steps: int = _in("primitives", 1_000_000)
    primitive_reward: str = _in("primitives", "sparse")
    primitive_set: tuple[str, ...] = _in("primitives", ())
    # Train a primitive until competent: past ``primitive_steps``, training goes on (in steps of
    # a quarter of it) until its evaluation reaches ``primitive_min_success``, up to
    # ``primitive_max_steps`` (whole quarters; 0 or 0.0: ``primitive_steps`` exactly).
    primitive_min_success: float = _in("primitives", 0.0, added_later=True)
    primitive_max_steps: int = _in("primitives", 0, added_later=True)
    # Transfer learning's source primitive, and what it transfers: the whole policy (``all``,
    # the TL arm of Figs. 5-6) or one part, the other starting from scratch (``actor`` or
    # ``critic``: controls that say which part carries a transfer, e.g. whether DMF with the
    # primitive's critic owes its jump-start to the critic alone). The shared input normaliser
    # always starts from the primitive's statistics, which its weights read inputs by.
    tl_source: str = _in("tl", "p1")
    tl_transfer: str = _in("tl", "all", added_later=True)
    # DMF choices the paper leaves open.
    dmf_freeze_branches: bool = _in("dmf", False)
    dmf_branch_norm: str = _in("dmf", "own")
    # The critic: from scratch (the paper), ``primitive`` (the first primitive's critic with the
    # input statistics it was trained on, which the run's running normaliser then continues
    # from), or ``fused`` from the primitives' critics the way the actor is (fusion.py).
    dmf_critic_init: str = _in("dmf", "scratch")
    # Which of Eq. 2's terms the fusion keeps (an ablation), and how the actor's layers above the
    # fusion start: from scratch (the paper) or from the first primitive reading the branches'
    # mean (``primitive``: a DMF that starts where the primitives are).
    dmf_terms: tuple[str, ...] = _in("dmf", PAPER_TERMS)
    # ``exact``: the layers above the fusion are the first primitive's and the FC term starts
    # passing its branch through, so the fused actor at step 0 acts as that primitive does.
    dmf_head: str = _in("dmf", "scratch")
    # Scale-aware fusion: ``layer`` normalises each kept term's block per sample (a layer norm
    # without parameters) before the concatenation, so that the product term's scale (mean
    # 1.4, p99 37 on push env-1) does not swamp the next layer; ``none`` is Eq. 2 as written.
    dmf_term_norm: str = _in("dmf", "none", added_later=True)
    # Compute. ``adam_fused`` uses torch's fused Adam kernel: the same update in one pass over
    # memory (~2x faster optimiser steps), equal to the default kernel up to float rounding.
    adam_fused: bool = _in("compute", False)
    device: str = _in("compute", "auto")
    torch_threads: int = _in("compute", 1)
    # How DDPG's update runs: ``eager`` (the reference: SB3's modules and optimisers, op by op),
    # ``compiled`` (the same update as one torch.compile graph on the same tensors; equal up to
    # float rounding), ``jax`` (a cycle's updates as one JAX scan, written back to the same
    # tensors; the optional ``jax`` extra) or ``auto`` (for a DDPG run on the CPU long enough to
    # repay a compile: jax where the extra is installed, else compiled where a C compiler is;
    # eager otherwise). docs/PERFORMANCE.md has what each costs.
    learner: str = _in("compute", "auto", added_later=True)
    # How the actor computes an action on the CPU: ``torch`` (the reference: its modules, the
    # bits of SB3's ``predict``) or ``numpy`` (the same forward pass on numpy views of the same
    # tensors, dmfbench.rl.acting: equal up to float rounding, at about half the cost of
    # the modules; DDPG and TD3). docs/PERFORMANCE.md has what each costs.
    acting: str = _in("compute", "torch", added_later=True)

    def checkpoint_steps(self) -> list[int]:
        """Env steps behind each checkpoint label."""
        return [label * self.epoch_steps for label in self.checkpoints]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (tuples as lists)."""
        return json.loads(json.dumps(dataclasses.asdict(self)))

    def identity_dict(self) -> dict[str, Any]:
        """``to_dict`` less the fields added later that hold their defaults: what names a run."""
        data = self.to_dict()
        for f in dataclasses.fields(self):
            if f.metadata["added_later"] and getattr(self, f.name) == f.default:
                del data[f.name]
        return data

    def digest(self) -> str:
        """Short hash of the full config; runs with different configs never share a folder."""
        text = json.dumps(self.identity_dict(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:8]


def fields_in(*sections: str) -> tuple[str, ...]:
    """The names of the config fields in ``sections``, in definition order."""
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown config sections {sorted(unknown)}; valid: {', '.join(SECTIONS)}")
    return tuple(f.name for f in dataclasses.fields(TrainConfig)
                 if f.metadata["section"] in sections)


def unread_fields(method: Method, algo: str) -> tuple[str, ...]:
    """The config fields a run of ``method`` with ``algo`` never reads: left out of its
    identity, so changing them (e.g. ``dmf_head`` for a scratch run) forces no rerun."""
    read = set(method.sections) | set(ALGO_SECTIONS[algo])
    return fields_in(*(s for s in SECTIONS if s not in read))


PROFILE_NAMES = ("smoke", "quick", "slide", "paper")
_PROFILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,39}")


@functools.cache
def _field_types() -> dict[str, Any]:
    return typing.get_type_hints(TrainConfig)


def _typed(name: str, value: Any, source: str) -> Any:
    """A TOML value as the field's type (an integer where a float belongs is that float, so a
    profile file names the same run however its numbers are written)."""
    annotation = _field_types()[name]
    if isinstance(value, list):
        return tuple(_typed_item(name, v, source, typing.get_args(annotation)[0]) for v in value)
    return _typed_item(name, value, source, annotation)


def _typed_item(name: str, value: Any, source: str, kind: Any) -> Any:
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ValueError(f"{source}: {name} = {value!r}: expected {getattr(kind, '__name__', kind)}")
    return value


def config_from_table(data: dict[str, Any], source: str,
                      base: TrainConfig | None = None) -> TrainConfig:
    """A config from a profile file's tables (``[budget]``, ``[learner]``, ... as in
    ``dmfbench/profiles/*.toml``) over ``base`` (default: the paper's values); one-line errors
    name the file, the table and the field."""
    changes: dict[str, Any] = {}
    for section, table in data.items():
        if section in ("name", "description"):
            continue
        if section not in SECTIONS or not isinstance(table, dict):
            raise ValueError(f"{source}: [{section}]: not a section; valid: {', '.join(SECTIONS)}")
        valid = fields_in(section)
        for key, value in table.items():
            if key not in valid:
                raise ValueError(f"{source}: [{section}] {key}: unknown field; valid: "
                                 f"{', '.join(valid)}")
            changes[key] = _typed(key, value, source)
    return apply_overrides(base or TrainConfig(), changes)


def _builtin_profiles() -> dict[str, TrainConfig]:
    folder = resources.files("dmfbench").joinpath("profiles")
    return {name: config_from_table(tomllib.loads(folder.joinpath(f"{name}.toml").read_text()),
                                    f"profiles/{name}.toml")
            for name in PROFILE_NAMES}


# The shipped profiles are data: dmfbench/profiles/<name>.toml, every field by section.
PROFILES: dict[str, TrainConfig] = {}


def load_profile_file(path: str | Path) -> str:
    """Register the profile in a TOML file (a copy of one in ``dmfbench/profiles/``, edited;
    fields it leaves out keep the paper's values) under its ``name``, for this process; returns
    the name. A shipped profile's name is refused unless the file holds exactly that profile."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"profile file {path} not found")
    try:
        data = load_table(path)
    except (RecordError, OSError) as exc:
        raise ValueError(f"profile file {exc}") from None
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not _PROFILE_NAME.fullmatch(name):
        raise ValueError(f"{path}: name = {name!r}: a profile's name is letters, digits, - and _ "
                         "(it names run folders)")
    config = config_from_table(data, str(path))
    if name in PROFILES and PROFILES[name] != config:
        raise ValueError(f"{path}: name = {name!r} is a profile already, with other values; "
                         "give the file a name of its own")
    PROFILES[name] = config
    return name


def get_profile(name: str) -> TrainConfig:
    """The :class:`TrainConfig` of a profile; a one-line error lists the valid names otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown profile {name!r}; valid: {', '.join(PROFILES)}") from None


def _convert(name: str, raw: str, annotation: Any) -> Any:
    origin = typing.get_origin(annotation)
    if origin is tuple:
        inner = typing.get_args(annotation)[0]
        parts = [p for p in raw.strip("()[] ").split(",") if p.strip()]
        return tuple(_convert(name, p.strip(), inner) for p in parts)
    if annotation is bool:
        lowered = raw.lower()
        if lowered in ("true", "1", "yes", "on"):
            return True
        if lowered in ("false", "0", "no", "off"):
            return False
        raise ValueError(f"--set {name}={raw}: expected true or false")
    try:
        return annotation(raw)
    except ValueError:
        raise ValueError(f"--set {name}={raw}: expected {annotation.__name__}") from None


# What ``learner`` may say: ``auto`` is resolved per run (``rl.learners.resolve_learner``) into
# one of the others, which a run's record names.
LEARNERS = ("auto", "eager", "compiled", "jax")

_CHOICES = {
    "algo": ALGOS,
    "target_update": TARGET_UPDATES,
    "goal_selection_strategy": ("future", "final", "episode"),
    "dmf_branch_norm": BRANCH_NORMS,
    "dmf_critic_init": ("scratch", "primitive", "fused"),
    "dmf_head": ("scratch", "primitive", "exact"),
    "dmf_term_norm": TERM_NORMS,
    "tl_transfer": ("all", "actor", "critic"),
    "primitive_reward": ("sparse", "mgr"),
    "device": ("auto", "cpu", "cuda"),
    "learner": LEARNERS,
    "acting": ("torch", "numpy"),
}
_FIELD_NAMES = {f.name for f in dataclasses.fields(TrainConfig)}
_POSITIVE_INT = {"epoch_steps", "eval_episodes", "primitive_steps", "batch_size", "buffer_size",
                 "episodes_per_cycle", "updates_per_cycle", "n_sampled_goal", "torch_threads"}


# Beyond these a run is a typo, not an experiment (1e10 env steps is weeks of a GPU cluster).
MAX_ENV_STEPS = 10 ** 10
MAX_EVAL_EPISODES = 100_000
# Bytes of replay memory per stored transition (observation, next observation, goals, action,
# reward, MGR term, in float32, with slack for SB3's bookkeeping).
BYTES_PER_TRANSITION = 512


def _network_bytes(config: TrainConfig) -> int:
    """A lower bound on the memory the actor and critic need (weights, gradients, target copies
    and Adam's two moments: five float32 copies of each; a batch's activations, forward and
    backward): DMF's fused branches need more, but a net_arch this bound refuses could never
    train here. The inputs and outputs (tens of units) are left out."""
    widths = config.net_arch
    weights = sum(a * b for a, b in itertools.pairwise(widths)) + sum(widths)
    activations = config.batch_size * sum(widths)
    return 2 * 4 * (5 * weights + 4 * activations)


def _available_memory() -> int:

    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return 1 << 40


def validate(config: TrainConfig) -> TrainConfig:
    """Check value ranges and choices; raise ``ValueError`` naming the field."""
    for f in dataclasses.fields(TrainConfig):
        value = getattr(config, f.name)
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"{f.name}={value!r}: must be a finite number")
    for name, valid in _CHOICES.items():
        value = getattr(config, name)
        if value not in valid:
            raise ValueError(f"{name}={value!r}: valid: {', '.join(valid)}")
    for name in _POSITIVE_INT:
        if getattr(config, name) <= 0:
            raise ValueError(f"{name}={getattr(config, name)}: must be > 0")
    if not config.checkpoints or any(c <= 0 for c in config.checkpoints) or \
            list(config.checkpoints) != sorted(set(config.checkpoints)):
        raise ValueError(f"checkpoints={config.checkpoints}: need increasing positive labels")
    for name, steps in (("checkpoints x epoch_steps", config.checkpoints[-1] * config.epoch_steps),
                        ("primitive_steps", config.primitive_steps)):
        if steps > MAX_ENV_STEPS:
            raise ValueError(f"{name} = {steps} env steps: at most {MAX_ENV_STEPS:.0e}")
    if config.eval_episodes > MAX_EVAL_EPISODES:
        raise ValueError(f"eval_episodes={config.eval_episodes}: at most {MAX_EVAL_EPISODES}")
    if config.batch_size > config.buffer_size:
        raise ValueError(f"batch_size={config.batch_size}: at most buffer_size "
                         f"({config.buffer_size})")
    needed = config.buffer_size * BYTES_PER_TRANSITION
    if needed > 0.8 * _available_memory():
        raise ValueError(f"buffer_size={config.buffer_size}: its replay memory (~{needed / 2**30:.0f} "
                         f"GiB) exceeds this machine's {_available_memory() / 2**30:.0f} GiB")
    if any(w > 65536 for w in config.net_arch) or len(config.net_arch) > 16:
        raise ValueError(f"net_arch={config.net_arch}: at most 16 layers of 65536 units")
    if not config.net_arch or any(w <= 0 for w in config.net_arch):
        raise ValueError(f"net_arch={config.net_arch}: need positive layer widths")
    needed = _network_bytes(config)
    if needed > 0.8 * _available_memory():
        raise ValueError(f"net_arch={','.join(map(str, config.net_arch))} with batch_size="
                         f"{config.batch_size}: the networks need at least ~{needed / 2**30:.0f} "
                         f"GiB, more than this machine's {_available_memory() / 2**30:.0f} GiB")
    if not 0.0 <= config.random_eps <= 1.0:
        raise ValueError(f"random_eps={config.random_eps}: must be in [0, 1]")
    if not 0.0 < config.gamma < 1.0 or not 0.0 < config.tau <= 1.0:
        raise ValueError("gamma must be in (0, 1) and tau in (0, 1]")
    if config.primitive_steps < 4:
        raise ValueError(f"primitive_steps={config.primitive_steps}: at least 4 (four checkpoints)")
    for name in ("stop_success", "primitive_min_success"):
        if not 0.0 <= getattr(config, name) <= 1.0:
            raise ValueError(f"{name}={getattr(config, name)}: must be in [0, 1] (0: no rule)")
    if config.stop_from < 0:
        raise ValueError(f"stop_from={config.stop_from}: must be >= 0 (a checkpoint label)")
    if config.primitive_max_steps < 0:
        raise ValueError(f"primitive_max_steps={config.primitive_max_steps}: must be >= 0 "
                         "(0: primitive_steps exactly)")
    if 0 < config.primitive_max_steps < config.primitive_steps:
        raise ValueError(f"primitive_max_steps={config.primitive_max_steps}: below "
                         f"primitive_steps={config.primitive_steps}; the cap must be at least "
                         "the budget (0: primitive_steps exactly)")
    if config.primitive_max_steps > MAX_ENV_STEPS:
        raise ValueError(f"primitive_max_steps = {config.primitive_max_steps} env steps: at "
                         f"most {MAX_ENV_STEPS:.0e}")
    for item in config.primitive_set:
        key, _, value = item.partition("=")
        if not value or key.startswith("primitive_") or key not in _FIELD_NAMES:
            raise ValueError(f"primitive_set={item!r}: expected key=value with a config key "
                             "other than primitive_*")
    if config.acting == "numpy" and config.algo == "sac":
        raise ValueError("acting=numpy computes deterministic actors (algo ddpg or td3); SAC's "
                         "policy acts through its modules: use acting=torch")
    check_terms(config.dmf_terms)
    if config.dmf_head == "primitive" and "sum" not in config.dmf_terms:
        raise ValueError("dmf_head=primitive reads the fusion's sum term: keep sum in dmf_terms")
    if config.dmf_head == "exact" and "fc" not in config.dmf_terms:
        raise ValueError("dmf_head=exact passes the first branch through the fusion's fc term: "
                         "keep fc in dmf_terms")
    if config.dmf_head == "exact" and config.dmf_branch_norm != "own":
        raise ValueError("dmf_head=exact needs dmf_branch_norm=own: the first branch then reads "
                         "its input as its primitive did")
    if config.dmf_head == "exact" and config.dmf_term_norm != "none":
        raise ValueError("dmf_head=exact passes the first branch through unscaled: use "
                         "dmf_term_norm=none")
    if config.critic_warmup < 0:
        raise ValueError(f"critic_warmup={config.critic_warmup}: must be >= 0 (env steps)")
    if len(config.mgr_alpha) != 3:
        raise ValueError(f"mgr_alpha={config.mgr_alpha}: need 3 weights")
    for name in ("learning_rate", "mgr_mu", "obs_clip"):
        if getattr(config, name) <= 0:
            raise ValueError(f"{name}={getattr(config, name)}: must be > 0")
    for name in ("noise_std", "action_l2", "mgr_noise_std", "learning_starts"):
        if getattr(config, name) < 0:
            raise ValueError(f"{name}={getattr(config, name)}: must be >= 0")
    return config


def apply_overrides(config: TrainConfig, overrides: list[str] | dict[str, Any]) -> TrainConfig:
    """Apply ``key=value`` strings (or a dict of typed values) to a config and validate it."""
    hints = _field_types()
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    changes: dict[str, Any] = {}
    items = overrides.items() if isinstance(overrides, dict) else [
        _split(item) for item in overrides]
    for key, value in items:
        if key not in fields:
            raise ValueError(f"--set {key}: unknown key; valid: {', '.join(sorted(fields))}")
        annotation = hints[key]
        if isinstance(value, str):
            value = _convert(key, value, annotation)
        elif isinstance(value, list):
            value = tuple(value)
        changes[key] = value
    return validate(dataclasses.replace(config, **changes))


def _split(item: str) -> tuple[str, str]:
    if "=" not in item:
        raise ValueError(f"--set {item!r}: expected key=value")
    key, value = item.split("=", 1)
    return key.strip(), value.strip()


def read_config_file(path: str | Path) -> dict[str, Any]:
    """Overrides from a TOML or YAML file of ``key = value`` lines (the same keys as ``--set``)."""
    path = Path(path)
    if not path.exists():
        raise ValueError(f"config file {path} not found")
    try:
        data = load_table(path)
    except RecordError as exc:
        raise ValueError(f"config file {exc}") from None
    fields = {f.name for f in dataclasses.fields(TrainConfig)}
    for key in data:
        if key not in fields:
            raise ValueError(f"config file {path}: unknown key {key!r}; valid: "
                             f"{', '.join(sorted(fields))}")
    return {k: (str(v).lower() if isinstance(v, bool) else
                ",".join(map(str, v)) if isinstance(v, list) else str(v)) for k, v in data.items()}


def config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from its ``to_dict`` form (unknown keys are errors)."""
    return apply_overrides(TrainConfig(), {k: v for k, v in data.items()})


PROFILES.update(_builtin_profiles())
