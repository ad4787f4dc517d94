"""The primitive library: content-addressed models trained on a task's primitive variants.

A primitive lives in ``<results>/primitives/<task>/<variant>/<key>/`` with ``model.safetensors``,
``model.json``, ``config.json`` and ``checkpoints.csv``. The key hashes the task, variant, profile,
seed and the parts of the config that shape a primitive (so DMF- or TL-only options do not force a
retrain). DMF-N takes the first N primitives of the task in the suite's order (p1, p2, ...), or
those named with ``--primitives``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dmfbench.envs import get_variant
from dmfbench.experiments.jobs import read_progress
from dmfbench.experiments.rundir import MANIFEST, MODEL_FILES, RECORD_FILES, RunFolder
from dmfbench.experiments.spec import RunSpec
from dmfbench.rl.config import TrainConfig, apply_overrides, fields_in, get_profile
from dmfbench.safe_io import copy_file, results_folder, typed

# Options that only matter for the run that *uses* primitives, not for training one: the run's
# budget, TL's and DMF's options, the primitives' own budget and recipe (applied by
# primitive_config), the run's learner, acting and critic warm-up. primitive_reward stays: it
# is the primitive's own method.
_USER_ONLY_FIELDS = (*fields_in("budget", "tl", "dmf"), "primitive_steps", "primitive_set",
                     "primitive_min_success", "primitive_max_steps",
                     # How the run's own updates and actions are computed (equal up to
                     # rounding), not what its primitives learn: they train with the defaults.
                     "learner", "acting",
                     # A remedy for a transferred actor meeting a fresh critic: the run's, not
                     # the primitives' (a primitive learns from scratch; to warm one up anyway,
                     # put critic_warmup=N in primitive_set).
                     "critic_warmup")
# A primitive is evaluated at this many evenly spaced checkpoints up to ``primitive_steps`` (its
# learning curve), and at as many more of the same spacing as the competence rule allows.
PRIMITIVE_CHECKPOINTS = 4


def primitive_config(config: TrainConfig, profile: str) -> TrainConfig:
    """The config a primitive is trained with: the run's, with the primitives' own recipe
    (``primitive_set``) and budget (``primitive_steps`` env steps, at 4 checkpoints, then on to
    ``primitive_max_steps`` until ``primitive_min_success`` is reached), whatever the run's own
    ``epoch_steps``, ``checkpoints`` and ``eval_episodes``. A primitive is evaluated on the
    profile's ``eval_episodes`` (the competence rule reads them, so they shape its training):
    a run that evaluates itself on fewer or more episodes uses the same primitives; to change
    the primitives' own, put ``eval_episodes=N`` in ``primitive_set``."""

    defaults = TrainConfig()
    reset: dict[str, Any] = {name: getattr(defaults, name) for name in _USER_ONLY_FIELDS}
    epoch = config.primitive_steps // PRIMITIVE_CHECKPOINTS
    last = PRIMITIVE_CHECKPOINTS
    if config.primitive_min_success > 0:
        last = max(last, config.primitive_max_steps // epoch)
        reset["stop_success"] = config.primitive_min_success
        reset["stop_from"] = PRIMITIVE_CHECKPOINTS
    reset["checkpoints"] = tuple(range(1, last + 1))
    reset["epoch_steps"] = epoch
    reset["eval_episodes"] = get_profile(profile).eval_episodes
    base = dataclasses.replace(config, **reset)
    return apply_overrides(base, list(config.primitive_set)) if config.primitive_set else base


def primitive_key(task: str, variant: str, profile: str, seed: int, config: TrainConfig) -> str:
    """Content address of a primitive: task, variant (its full spec), profile, seed, recipe."""
    payload = json.dumps({"task": task, "variant": variant, "profile": profile, "seed": seed,
                          "variant_spec": get_variant(task, variant).to_dict(),
                          "config": primitive_config(config, profile).identity_dict()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:12]


def primitive_spec(task: str, variant: str, profile: str, seed: int,
                   config: TrainConfig) -> RunSpec:
    """The run that trains one primitive."""
    method = "ddpg-her-mgr" if config.primitive_reward == "mgr" else "ddpg-her"
    return RunSpec(method, task, variant, seed, profile,
                   primitive_config(config, profile)).frozen()


def library_folder(results: Path, task: str, variant: str, profile: str, seed: int,
                   recipe: TrainConfig) -> Path:
    """The folder of the primitive of exactly ``recipe`` (no competence-rule reuse)."""
    key = primitive_key(task, variant, profile, seed, recipe)
    return results / "primitives" / task / variant / key


def primitive_recipe(results: Path, task: str, variant: str, profile: str, seed: int,
                     config: TrainConfig) -> TrainConfig:
    """The config whose primitive a run uses: ``config`` itself, or, under the competence rule,
    ``config`` without it when the library holds a primitive trained without it that reached
    ``primitive_min_success`` at ``primitive_steps``: the rule would train the same run and stop
    at the same checkpoint, so that one is used as it is rather than trained again."""
    if config.primitive_min_success <= 0 or is_complete(
            library_folder(results, task, variant, profile, seed, config)):
        return config
    plain = dataclasses.replace(config, primitive_min_success=0.0, primitive_max_steps=0)
    folder = library_folder(results, task, variant, profile, seed, plain)
    rows = RunFolder(folder).rows() if is_complete(folder) else []
    if rows and rows[-1].label == PRIMITIVE_CHECKPOINTS and \
            rows[-1].success_rate >= config.primitive_min_success:
        return plain
    return config


def primitive_dir(results: Path, task: str, variant: str, profile: str, seed: int,
                  config: TrainConfig) -> Path:
    """Where the primitive a run with ``config`` uses is (or will be) stored."""
    recipe = primitive_recipe(results, task, variant, profile, seed, config)
    return library_folder(results, task, variant, profile, seed, recipe)


def shipped_library() -> Path | None:
    """The primitive library a checkout ships (``results/quick``: the push and slide primitives
    behind the measured table), or None where there is none (an installed wheel)."""
    folder = Path(__file__).resolve().parents[2] / "results" / "quick"  # the checkout
    return folder if (folder / "primitives").is_dir() else None


def libraries(results: Path, named: Sequence[Path] = ()) -> list[Path]:
    """Where a run under ``results`` may copy a complete primitive from instead of training it:
    the ``named`` folders (``--primitives-from``) in order, then the shipped library; never
    ``results`` itself."""
    shipped = shipped_library()
    found = [*named, *([shipped] if shipped else [])]
    for folder in named:
        if not (folder / "primitives").is_dir():
            raise ValueError(f"--primitives-from {folder}: no primitive library there (expected "
                             f"{folder / 'primitives'}/<task>/<variant>/<key>/)")
    return [f for f in dict.fromkeys(found) if f.resolve() != results.resolve()]


def copy_primitive(source: Path, destination: Path) -> Path:
    """Copy a complete primitive (its records, weights and manifest, nothing else: no snapshot,
    logs or lock) into ``destination``, where it verifies as it did in ``source``."""

    if destination.is_symlink():
        raise ValueError(f"{destination} is a link; dmfbench never writes through a link "
                         "inside a results folder (remove it)")
    destination.mkdir(parents=True, exist_ok=True)
    for name in (*RECORD_FILES, *MODEL_FILES, MANIFEST):  # the manifest last: it seals the copy
        if (source / name).is_file():
            copy_file(source / name, destination / name)
    return destination


def is_complete(folder: Path) -> bool:
    """A primitive folder that finished and verifies against its manifest, weights included."""
    return RunFolder(folder).is_complete(need_model=True)


def list_library(results: Path) -> list[dict[str, Any]]:
    """Every primitive stored under ``results`` with its task, variant, seed, profile, state. A
    library can come from anyone: a record that cannot be read, or whose fields have the wrong
    types, lists its primitive as corrupt (or its fields as unknown), never aborts the list."""
    results_folder(results)
    rows = []
    for meta in sorted((results / "primitives").glob("*/*/*/config.json")):
        if ".corrupt-" in meta.parent.name:
            continue
        folder = RunFolder(meta.parent)
        try:
            record = folder.read_record()
        except ValueError:
            record = {"status": "corrupt"}
        state = folder.state() or typed(record.get("status"), str) or "incomplete"
        success = folder.rows()[-1].success_rate if state == "done" else None
        recorded = record.get("checkpoint_env_steps")
        final = [v for v in (recorded.values() if isinstance(recorded, dict) else ())
                 if typed(v, int) is not None]
        steps = final[-1] if final else 0
        if state != "done":
            steps = max(steps, (read_progress(meta.parent) or {}).get("env_steps", 0))
        config = record.get("config")
        until = typed(config.get("stop_success"), float) if isinstance(config, dict) else None
        until = until or None
        rows.append({"task": meta.parts[-4], "variant": meta.parts[-3], "key": meta.parts[-2],
                     "seed": typed(record.get("seed"), int),
                     "profile": typed(record.get("profile"), str),
                     "status": state, "final_success": success,
                     # The competence rule it was trained under (None: a fixed budget), and,
                     # done under it, whether it got there or its step cap ended it short.
                     "until_success": until,
                     "competent": None if until is None or success is None else success >= until,
                     "env_steps": steps, "path": str(meta.parent)})
    return sorted(rows, key=lambda r: (r["task"], r["variant"], str(r["profile"]), str(r["seed"])))

