"""Arms: a method plus the options it runs with, named the one way every table and status names
them (``dmf3-mgr [dmf_critic_init=primitive]``)."""

from __future__ import annotations

from typing import Any

from dmfbench.rl.config import (
    ALGO_SECTIONS,
    PROFILES,
    TrainConfig,
    apply_overrides,
    get_profile,
    unread_fields,
)
from dmfbench.rl.methods import LISTED, find_method, parse_arm

# Where a run was computed, not what it computed: never part of its label.
_PLACEMENT_FIELDS = ("device", "torch_threads")


def ablation_label(record: dict[str, Any]) -> str:
    """The method, plus what its config changes from its profile (the fields it reads), e.g.
    ``dmf3-mgr [dmf_head=primitive]``: ablations of a method sit beside it in one report."""
    # A record is data (perhaps from a folder someone handed you): a field of the wrong type
    # gives a plainer label, never an exception.
    method = record.get("method")
    if not isinstance(method, str):
        return "?"
    profile = PROFILES.get(str(record.get("profile")))
    config = record.get("config", {})
    if profile is None or not isinstance(config, dict):
        return method
    algo = config.get("algo", "ddpg")
    parsed = find_method(method)
    if parsed is None:
        return method
    unused = set(unread_fields(parsed, algo if isinstance(algo, str) and algo in ALGO_SECTIONS
                                else "ddpg"))
    reference = profile.to_dict()
    known = set(TrainConfig.__dataclass_fields__)
    changes = [f"{k}={_show(v)}" for k, v in sorted(config.items())
               if k in known and k not in unused and k not in _PLACEMENT_FIELDS
               and k not in ("checkpoints",) and v != reference.get(k)]
    primitives = (record.get("identity") or {}).get("primitives") if isinstance(
        record.get("identity"), dict) else None
    if isinstance(primitives, list) and primitives:
        changes.append(f"primitives={','.join(map(str, primitives))}")
    return f"{method} [{', '.join(changes)}]" if changes else method


def arm_label(text: str, profile: str) -> str:
    """The label a report gives the runs of an arm written as on the command line, e.g.
    ``dmf3-mgr[dmf_critic_init=primitive]`` -> ``dmf3-mgr [dmf_critic_init=primitive]``: the
    options are applied to the profile and named as :func:`ablation_label` names a run's.
    ``primitives=p2,p1,p3``, which a report adds to the label of runs made with ``grid
    --primitives``, names those runs too, so that any label a report prints can be asked for."""
    name, options = parse_arm(text)
    if find_method(name) is None:
        raise ValueError(f"unknown method {name!r}; valid: {', '.join(LISTED)} "
                         "(or dmfN / dmfN-mgr for N >= 2)")
    pairs = [(key.strip(), value) for key, _, value in (o.partition("=") for o in options)]
    listed = [value for key, value in pairs if key == "primitives"]
    names = [n.strip() for n in listed[-1].split(",")] if listed else []
    if listed and not all(names):
        raise ValueError(f"primitives={listed[-1]!r}: expected names such as p2,p1,p3")
    config = apply_overrides(get_profile(profile),
                             [o for o, (key, _) in zip(options, pairs) if key != "primitives"])
    return ablation_label({"method": name, "profile": profile, "config": config.to_dict(),
                           "identity": {"primitives": names} if names else {}})


def _show(value: object) -> str:
    if isinstance(value, list):
        return ",".join(map(str, value))
    if isinstance(value, bool):
        return str(value).lower()
    return f"{value:g}" if isinstance(value, float) else str(value)
