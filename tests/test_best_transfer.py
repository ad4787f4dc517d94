"""Fusion against TL from the best primitive: which TL is best, what each arm was told, and the
verdict rule, on shipped records and on frames built to sit on each side of the rule."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from dmfbench.analysis.best_transfer import (
    best_transfer,
    draws_on,
    fusion_against_best_transfer,
)
from dmfbench.analysis.report import write_report
from dmfbench.analysis.results import load_results, select
from dmfbench.analysis.verdicts import CONTRADICTED, NO_DATA, NO_DIFFERENCE, SUPPORTED

RESULTS = Path(__file__).resolve().parents[1] / "results"
FUSION = "dmf3-mgr [dmf_critic_init=fused]"
BEST = "tl-mgr [tl_source=p2]"


@pytest.mark.parametrize(("label", "primitive"), [
    ("tl-mgr", "p1"),
    ("tl-mgr [tl_source=p2]", "p2"),
    ("dmf3-mgr [dmf_critic_init=primitive]", "p1"),
    ("dmf3-mgr [dmf_critic_init=primitive, primitives=p2,p1,p3]", "p2"),
    ("dmf3-mgr [critic_warmup=12500, dmf_head=exact]", "p1"),
    ("dmf3-mgr [dmf_critic_init=fused]", ""),
    ("dmf3-mgr", ""),
    ("ddpg-her-mgr", ""),
])
def test_each_arm_names_the_primitive_it_takes_as_it_is(label: str, primitive: str) -> None:
    assert draws_on(label, "push", "quick") == primitive


def test_the_best_transfer_is_the_tl_arm_that_starts_highest_in_the_shipped_records() -> None:
    results = load_results(RESULTS / "fusion-vs-tl")
    best = best_transfer(results.start)
    # On shift-ice p1 starts at 0.24 and p2 at 0.84 (seed 0): TL from p2 is the best.
    assert best[("push", "shift-ice", "mgr")] == BEST
    # Partial TL (the actor alone) and scratch are never the best transfer.
    assert all(arm.startswith("tl-mgr") and "tl_transfer" not in arm for arm in best.values())


def _frame(arm_scores: dict[str, list[float]], starts: dict[str, float]
           ) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One cell, checkpoints 10 and 50, each arm's seeds scoring the given success at both."""
    rows, start = [], []
    for method, scores in arm_scores.items():
        for seed, score in enumerate(scores):
            base = {"task": "push", "env": "shift-x", "method": method, "seed": seed,
                    "profile": "quick", "eval_episodes": 50}
            rows += [{**base, "label": label, "success_rate": score} for label in (10, 50)]
            start.append({**base, "label": 0, "success_rate": starts[method]})
    return pd.DataFrame(rows), pd.DataFrame(start)


@pytest.mark.parametrize(("fusion", "best", "verdict"), [
    ([0.8, 0.9, 0.7, 0.85, 0.75], [0.4, 0.5, 0.3, 0.45, 0.35], SUPPORTED),
    ([0.4, 0.5, 0.3, 0.45, 0.35], [0.8, 0.9, 0.7, 0.85, 0.75], CONTRADICTED),
    ([0.02, 0.0, 0.04, 0.02, 0.0], [0.0, 0.02, 0.02, 0.04, 0.02], NO_DIFFERENCE),
    ([0.8, 0.9, 0.7], [0.4, 0.5, 0.3], NO_DATA),  # 3 pairs cannot reach p = 0.05
])
def test_the_verdict_follows_the_claims_rule(fusion: list[float], best: list[float],
                                             verdict: str) -> None:
    frame, start = _frame({FUSION: fusion, BEST: best, "tl-mgr": [0.1] * len(best)},
                          {FUSION: 0.0, BEST: 0.6, "tl-mgr": 0.1})
    table = fusion_against_best_transfer(frame, start)
    (row,) = table.itertuples(index=False)
    assert (row.arm, row.best_transfer, row.verdict) == (FUSION, BEST, verdict)
    assert row.seeds == len(fusion)


def test_no_comparison_where_a_cell_has_tl_from_one_primitive_only() -> None:
    frame, start = _frame({FUSION: [0.9] * 5, "tl-mgr": [0.1] * 5}, {FUSION: 0.0, "tl-mgr": 0.1})
    assert fusion_against_best_transfer(frame, start).empty


def test_the_report_judges_fusion_against_the_best_transfer(tmp_path: Path) -> None:
    report = write_report(RESULTS / "fusion-vs-tl", tmp_path / "report", profile="quick",
                          figures=False)
    text = (tmp_path / "report" / "fusion_vs_best_tl.md").read_text()
    assert "TL from the best primitive is `tl-mgr [tl_source=p2]`" in text
    assert "## Fusion against TL from the best primitive" in (
        tmp_path / "report" / "report.md").read_text()
    frame, _ = select(load_results(RESULTS / "fusion-vs-tl"), "quick")
    fusion_arms = {m for m in frame.method.unique() if m.startswith("dmf")}
    assert set(pd.read_csv(tmp_path / "report" / "fusion_vs_best_tl.csv").arm) == fusion_arms
    assert report.profile == "quick"
