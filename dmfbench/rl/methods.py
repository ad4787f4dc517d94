"""The methods of the paper's Table I and Figs. 5-6, by name.

A method is a reward (sparse or MGR) and an initialisation (from scratch, transfer learning from
one primitive, or deep model fusion of N primitives). ``dmfN`` and ``dmfN-mgr`` exist for any N >= 2
up to the number of primitives of the task.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

# The config sections (config.SECTIONS) every method reads, and those its initialisation adds;
# the algorithm's own sections come from config.ALGO_SECTIONS.
COMMON_SECTIONS = ("budget", "learner", "her", "mgr", "compute")
INIT_SECTIONS = {"scratch": (), "tl": ("primitives", "tl"), "dmf": ("primitives", "dmf")}


@dataclass(frozen=True)
class Method:
    """A parsed method name."""

    name: str
    reward: str
    init: str
    n_primitives: int = 0

    @property
    def uses_mgr(self) -> bool:
        """Whether training uses the MGR reward."""
        return self.reward == "mgr"

    @property
    def sections(self) -> tuple[str, ...]:
        """The config sections this method reads (besides its algorithm's)."""
        return COMMON_SECTIONS + INIT_SECTIONS[self.init]

    @property
    def title(self) -> str:
        """The method as the paper's tables name it: "DDPG-HER + MGR", "DMF-3", "TL"."""
        base = {"scratch": "DDPG-HER", "tl": "TL", "dmf": f"DMF-{self.n_primitives}"}[self.init]
        return f"{base} + MGR" if self.uses_mgr else base

    @property
    def description(self) -> str:
        """One line for ``dmfbench methods list``."""
        reward = "MGR reward (Eq. 4)" if self.uses_mgr else "sparse reward"
        if self.init == "scratch":
            return f"DDPG + HER from scratch, {reward}" + (
                "" if self.uses_mgr else " (the paper's TFS arm)")
        if self.init == "tl":
            return (f"transfer learning: actor and critic from one primitive (tl_source), "
                    f"fine-tuned, {reward}; --set tl_transfer=critic or actor transfers one part")
        return (f"deep model fusion of the first layers of {self.n_primitives} primitives "
                f"(Eq. 2), {reward}")


_FIXED = {
    "ddpg-her": Method("ddpg-her", "sparse", "scratch"),
    "ddpg-her-mgr": Method("ddpg-her-mgr", "mgr", "scratch"),
    "tl": Method("tl", "sparse", "tl", 1),
    "tl-mgr": Method("tl-mgr", "mgr", "tl", 1),
}
_DMF = re.compile(r"^dmf(\d+)(-mgr)?$")
# What ``methods list`` shows; dmfN[-mgr] for other N are accepted too.
LISTED = ("ddpg-her", "ddpg-her-mgr", "tl", "tl-mgr", "dmf2", "dmf3", "dmf2-mgr", "dmf3-mgr")
TABLE_METHODS = ("ddpg-her", "ddpg-her-mgr", "dmf2-mgr", "dmf3-mgr")
# The order reports list arms in: Table I's methods, then Figs. 5-6's, then any other by name.
REPORT_ORDER = (*TABLE_METHODS, "tl", "tl-mgr", "dmf2", "dmf3")


def method_title(name: str) -> str:
    """:attr:`Method.title` of a method name; a name that is no method is shown as written."""
    method = find_method(name)
    return method.title if method is not None else name


def parse_method(name: str) -> Method:
    """Parse a method name; errors name what was wrong and list the valid names.

    Names become Methods once, where they enter: ``RunSpec.parsed_method`` for a run (from the
    command line through ``make_spec``, or from a record through ``recorded_spec``), and
    :func:`find_method` where a record's name is only shown or grouped. Everything after those
    takes the Method."""
    if name in _FIXED:
        return _FIXED[name]
    match = _DMF.match(name)
    if not match:
        raise ValueError(f"unknown method {name!r}; valid: {', '.join(LISTED)} "
                         "(or dmfN / dmfN-mgr for N >= 2)")
    n = int(match.group(1))
    if n < 2:
        raise ValueError(f"method {name!r}: DMF fuses N >= 2 primitives")
    return Method(name, "mgr" if match.group(2) else "sparse", "dmf", n)


def find_method(name: object) -> Method | None:
    """The Method a name read from a record names, or None when it names none (a record from
    another version, or hand-edited): for showing and grouping, which must not fail on it."""
    try:
        return parse_method(str(name))
    except ValueError:
        return None


# The methods ``dmfbench methods list`` shows, and plain DDPG-HER (untrained donors).
LISTED_METHODS = tuple(parse_method(name) for name in LISTED)
DDPG_HER = _FIXED["ddpg-her"]


def listed_methods() -> list[Method]:
    """The methods ``dmfbench methods list`` shows."""
    return list(LISTED_METHODS)


def split_arms(text: str) -> list[str]:
    """``--methods``: commas separate arms, except inside an arm's ``[...]`` options."""
    arms, depth, current = [], 0, ""
    for char in text:
        depth += {"[": 1, "]": -1}.get(char, 0)
        if char == "," and depth == 0:
            arms.append(current.strip())
            current = ""
        else:
            current += char
    arms.append(current.strip())
    return [arm for arm in arms if arm]


def parse_arm(text: str) -> tuple[str, tuple[str, ...]]:
    """An arm of a grid: a method with its own ``--set`` options, written as a report labels it,
    e.g. ``dmf3-mgr [dmf_critic_init=primitive, dmf_terms=sum,fc]`` -> ``("dmf3-mgr",
    ("dmf_critic_init=primitive", "dmf_terms=sum,fc"))``. A part without ``=`` continues the
    previous option's list value."""
    name, bracket, rest = text.partition("[")
    name = name.strip()
    if not bracket:
        return name, ()
    if not rest.rstrip().endswith("]") or "[" in rest or rest.count("]") != 1:
        raise ValueError(f"method {text!r}: write options as METHOD[key=value, key=value]")
    options: list[str] = []
    for part in rest.rstrip()[:-1].split(","):
        part = part.strip()
        if not part:
            continue
        if "=" in part:
            options.append(part)
        elif options:
            options[-1] += f",{part}"
        else:
            raise ValueError(f"method {text!r}: option {part!r} is not key=value")
    return name, tuple(options)
