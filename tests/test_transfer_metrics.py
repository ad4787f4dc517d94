"""Taylor & Stone's transfer metrics on curves whose values are known by hand."""

from __future__ import annotations

import math

import pandas as pd
import pytest

from dmfbench.analysis.transfer_metrics import (
    area,
    time_to,
    time_to_threshold,
    time_to_threshold_markdown,
    transfer_metrics,
    transfer_metrics_markdown,
)


def _frame(curves: dict[tuple[str, int], list[float]], steps: list[int]) -> pd.DataFrame:
    rows = [{"task": "push", "env": "env-1", "method": method, "seed": seed, "env_steps": s,
             "success_rate": v, "eval_episodes": 50}
            for (method, seed), values in curves.items() for s, v in zip(steps, values)]
    return pd.DataFrame(rows)


def test_area_and_time_to_threshold() -> None:
    curve = pd.Series([0.0, 0.5, 1.0], index=[0, 10, 20])
    assert area(curve) == pytest.approx(0.5)  # trapezoids: (2.5 + 7.5) / 20
    assert area(pd.Series([0.3], index=[5])) == pytest.approx(0.3)
    assert time_to(curve, 0.5) == 10 and time_to(curve, 0.8) == 20
    assert math.isinf(time_to(curve.iloc[:2], 0.8))


def test_metrics_against_scratch_of_the_same_reward() -> None:
    steps = [0, 25_000, 50_000]
    curves = {("ddpg-her-mgr", s): [0.0, 0.2 + 0.1 * s, 0.6] for s in range(3)}
    curves |= {("tl-mgr", s): [0.8, 0.9, 0.9 + 0.02 * s] for s in range(3)}
    curves |= {("tl", s): [0.8, 0.8, 0.8] for s in range(3)}  # sparse: no ddpg-her to pair with
    metrics = transfer_metrics(_frame(curves, steps))
    assert list(metrics.arm) == ["tl-mgr"]
    row = metrics.iloc[0]
    assert row.scratch == "ddpg-her-mgr" and row.seeds == 3
    assert row.jumpstart_diff == pytest.approx(0.8)
    # areas: scratch seed s (0 + 2 * (0.2 + 0.1 s) + 0.6) / 4, TL (0.8 + 1.8 + 0.9 + 0.02 s) / 4
    scratch = sum((0.2 + 0.1 * s) * 2 + 0.6 for s in range(3)) / 12
    tl = sum(0.8 + 1.8 + 0.9 + 0.02 * s for s in range(3)) / 12
    assert row.scratch_area == pytest.approx(scratch) and row.area == pytest.approx(tl)
    assert row.ratio == pytest.approx(tl / scratch)
    assert row.ratio_low <= row.ratio <= row.ratio_high
    assert row.final_diff == pytest.approx(0.92 - 0.6)
    assert row.to50_arm_reached == 3 and row.to50_arm_median == 0
    assert row.to80_scratch_reached == 0 and math.isnan(row.to80_scratch_median)
    text = transfer_metrics_markdown(metrics)
    assert "| env-1 | tl-mgr (vs ddpg-her-mgr) | 3 | +0.80" in text and "0/3 |" in text


def test_without_checkpoint_0_no_jumpstart_is_claimed() -> None:
    steps = [25_000, 50_000]
    curves = {(m, s): [0.1 * s, 0.5] for m in ("ddpg-her", "dmf3") for s in range(2)}
    metrics = transfer_metrics(_frame(curves, steps))
    assert math.isnan(metrics.iloc[0].jumpstart_diff)
    assert "no checkpoint 0" in transfer_metrics_markdown(metrics)


def test_each_seeds_time_to_threshold_ignores_the_start_and_names_a_fall_back() -> None:
    """Checkpoint 0 (the start) never counts as reaching a threshold; a seed that reaches 0.8
    and falls back shows both; one that never reaches it says so."""
    steps = [0, 10_000, 20_000, 30_000]
    curves = {("ddpg-her-mgr", 0): [0.9, 0.4, 0.84, 0.5],
              ("ddpg-her-mgr", 1): [0.0, 0.1, 0.6, 0.7]}
    times = time_to_threshold(_frame(curves, steps))
    first, second = times.iloc[0], times.iloc[1]
    assert (first.to50, first.to80, first.best, first.best_steps) == (20_000, 20_000, 0.84, 20_000)
    assert (first.last, first.last_steps) == (0.5, 30_000)
    assert second.to50 == 20_000 and math.isinf(second.to80) and second.best == 0.7
    text = time_to_threshold_markdown(times)
    assert "| env-1 | ddpg-her-mgr | 1 | 20k | not within | 0.70 (30k) | 0.70 (30k) |" in text
