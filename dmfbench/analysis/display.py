"""How results are named and written: the paper's method and task titles, the order of arms,
numbers and env steps as text, and the paper's Table I as data. Shared by the report, the arm
comparisons, the figures and the command line."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pandas as pd

from dmfbench.rl.methods import REPORT_ORDER, method_title

# What an arm's options mean, in the words a legend or the demo's table uses; an option not
# listed here is shown as it is written.
OPTION_TITLES = {"dmf_critic_init=primitive": "critic from p1",
                 "dmf_critic_init=fused": "critic fused",
                 "dmf_head=primitive": "upper layers from p1",
                 "dmf_freeze_branches=true": "branches frozen",
                 "dmf_branch_norm=target": "run's normaliser",
                 "dmf_terms=sum": "sum term alone", "dmf_terms=product": "product term alone",
                 "dmf_terms=fc": "FC term alone",
                 "tl_transfer=critic": "critic only", "tl_transfer=actor": "actor only"}


def arm_title(arm: str) -> str:
    """An arm as a reader names it: ``dmf3-mgr [dmf_critic_init=primitive]`` is "DMF-3 + MGR,
    critic from p1"; an unknown method or option is shown as written. With ``primitives=p2,...``
    (runs of ``grid --primitives``) what the arm takes from "p1" it takes from the first listed."""
    method, _, rest = arm.partition(" [")
    # Options are joined by ", " (a value's own commas have no space: dmf_terms=sum,fc).
    options = [o.replace(" ", "") for o in rest.rstrip("]").split(", ") if o.strip()] if rest else []
    first = next((o.partition("=")[2].split(",")[0] for o in options
                  if o.startswith("primitives=")), "p1")
    words = [OPTION_TITLES.get(o, o).replace("from p1", f"from {first}") for o in options]
    return ", ".join([method_title(method), *words])


def paper_table() -> pd.DataFrame:
    """The project's copy of the paper's Table I (task, env, method, checkpoint, success_rate)."""
    with resources.files("dmfbench.data").joinpath("paper_table1.csv").open() as handle:
        return pd.read_csv(handle)


def method_order(methods: list[str]) -> list[str]:
    """Arms in :data:`methods.REPORT_ORDER`, then any other arm (an ablation) by name."""
    known = [m for m in REPORT_ORDER if m in methods]
    return known + sorted(m for m in methods if m not in known)


def fmt(value: float | None, digits: int = 3) -> str:
    """A number to ``digits`` decimals; a dash where there is none."""
    return "–" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def p_text(p: float, named: bool = True) -> str:
    """A p-value as text: "p = 0.012", or "p < 0.001" below that (a sampled permutation test
    reaches 1/10,001, which three decimals would print as a p of zero); unnamed, for a table's
    p column: "0.012", "< 0.001"."""
    if p < 0.001:
        return "p < 0.001" if named else "< 0.001"
    return f"p = {p:.3f}" if named else f"{p:.3f}"


def md_text(text: str) -> str:
    """Free text (a folder name, a reason a run was skipped) as literal Markdown: its
    punctuation escaped and HTML's brackets as entities, so none of it acts as markup."""
    entities = {"<": "&lt;", ">": "&gt;", "&": "&amp;"}
    return "".join(entities.get(c, "\\" + c if c in "\\`*_[]|#!~" else c) for c in text)


def seeds_text(seeds: list[int]) -> str:
    """Seeds in short: [0] -> seed 0, [0, 1, 2] -> seeds 0-2, [0, 2, 5] -> seeds 0, 2, 5."""
    seeds = sorted(set(seeds))
    if len(seeds) == 1:
        return f"seed {seeds[0]}"
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}-{seeds[-1]}"
    return "seeds " + ", ".join(map(str, seeds))


def steps_text(steps: int) -> str:
    """Env steps in short, to 3 digits: 25000 -> 25k, 1000000 -> 1M, 12345 -> 12.3k."""
    units = ("", "k", "M", "G")
    for power in range(len(units) - 1, 0, -1):
        if steps >= 1000 ** power:
            text = f"{steps / 1000 ** power:.3g}"
            if "e" in text and power + 1 < len(units):  # 999,999 rounds to 1000k: 1M
                return f"{steps / 1000 ** (power + 1):.3g}{units[power + 1]}"
            return text + units[power]
    return str(steps)


__all__ = ["OPTION_TITLES", "arm_title", "fmt", "md_text", "method_order",
           "p_text", "paper_table", "seeds_text", "steps_text"]
