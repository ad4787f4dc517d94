"""The variant registry: built-in variants plus those a user loads from a TOML or YAML file.

Every variant is registered with gymnasium as ``dmfbench/<Task>-<name>-v0`` (``max_episode_steps``
50), so ``gymnasium.make("dmfbench/Push-env-3-v0")`` works after ``import dmfbench``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
from gymnasium.envs.registration import EnvSpec

from dmfbench.envs.layout import validate_layout
from dmfbench.envs.spec import ROLES, TASKS, VariantError, VariantSpec, variant_from_dict
from dmfbench.envs.suite import builtin_variants
from dmfbench.envs.tasks import get_task
from dmfbench.safe_io import RecordError, load_table

ENTRY_POINT = "dmfbench.envs.fetch:VariantFetchEnv"

_VARIANTS: dict[tuple[str, str], VariantSpec] = {}


def register_variant(variant: VariantSpec, *, replace: bool = False) -> None:
    """Add a variant to the registry and to gymnasium's."""
    key = (variant.task, variant.name)
    if key in _VARIANTS and not replace and _VARIANTS[key] != variant:
        raise VariantError(f"variant {variant.name!r} of task {variant.task!r} already exists; "
                           "choose another name")
    _VARIANTS[key] = variant
    # The spec as gym.register builds it, set directly: gym.register scans the whole registry
    # for version clashes on every call (10,000 variants took 13 s), and an id of ours is
    # namespaced and versioned once, so it has none.
    gym.registry[variant.gym_id] = EnvSpec(
        id=variant.gym_id, entry_point=ENTRY_POINT, kwargs={"variant": variant},
        max_episode_steps=get_task(variant.task).max_episode_steps)


def register_builtin() -> None:
    """Register the built-in suite (idempotent)."""
    for variant in builtin_variants():
        register_variant(variant, replace=True)


def list_variants(task: str | None = None, role: str | None = None) -> list[VariantSpec]:
    """Registered variants, in registration order, optionally filtered by task and role."""
    if task is not None:
        get_task(task)
    if role is not None and role not in ROLES:
        raise ValueError(f"unknown role {role!r}; valid: {', '.join(ROLES)}")
    return [v for v in _VARIANTS.values()
            if (task is None or v.task == task) and (role is None or v.role == role)]


def suite_order(task: str, name: str) -> tuple[int, int, str]:
    """Sort key of a (task, variant) cell as the suite lists them: tasks in their order, each
    task's variants in registration order (primitives, the paper's targets, then the shift set
    by kind), a variant the registry lacks last, by name."""
    tasks = list(TASKS)
    names = [n for t, n in _VARIANTS if t == task]
    return (tasks.index(task) if task in tasks else len(tasks),
            names.index(name) if name in names else len(names), name)


def get_variant(task: str, name: str) -> VariantSpec:
    """The variant ``name`` of ``task``; a one-line error lists the valid names otherwise."""
    get_task(task)
    try:
        return _VARIANTS[(task, name)]
    except KeyError:
        valid = ", ".join(v.name for v in list_variants(task))
        raise ValueError(f"unknown env {name!r} for task {task!r}; valid: {valid}") from None


def primitives(task: str) -> list[VariantSpec]:
    """The primitive variants of a task, in the documented order DMF-N takes them (p1, p2, ...)."""
    return list_variants(task, role="primitive")


# A variants file is a few tables; anything larger is a mistake or an attack (a YAML alias bomb).
MAX_FILE_BYTES = 1 << 20


def _read_table(path: Path) -> dict[str, Any]:
    try:
        return load_table(path, MAX_FILE_BYTES)
    except RecordError as exc:
        raise VariantError(str(exc)) from None


def load_variants_file(path: str | Path) -> list[VariantSpec]:
    """Validate and register the variants of a TOML/YAML file (``[[variant]]`` tables)."""
    path = Path(path)
    if not path.exists():
        raise VariantError(f"{path}: variants file not found")
    data = _read_table(path)
    unknown = sorted(set(data) - {"variant"})
    if unknown:
        raise VariantError(f"{path}: unknown top-level key {unknown[0]!r}; valid: variant")
    entries = data.get("variant")
    if not isinstance(entries, list) or not entries:
        raise VariantError(f"{path}: 'variant' must be a non-empty list of tables")
    specs: list[VariantSpec] = []
    seen: set[tuple[str, str]] = set()
    builtin = {(v.task, v.name) for v in builtin_variants()}
    for i, entry in enumerate(entries):
        spec = variant_from_dict(entry, str(path), f"variant[{i}]")
        if (spec.task, spec.name) in seen:
            raise VariantError(f"{path}: variant[{i}].name: {spec.name!r} is defined twice for "
                               f"task {spec.task!r}; give each variant its own name")
        seen.add((spec.task, spec.name))
        if (spec.task, spec.name) in builtin:
            raise VariantError(f"{path}: variant {spec.name!r}.name: clashes with a built-in "
                               f"{spec.task} variant; choose another name")
        validate_layout(spec, get_task(spec.task), str(path))
        specs.append(spec)
    for spec in specs:
        register_variant(spec, replace=True)
    return specs


__all__ = ["TASKS", "get_variant", "list_variants", "load_variants_file", "primitives",
           "register_builtin", "register_variant"]
