"""Calibration of the report's statistics on simulated results (``dmfbench.analysis.simulate``): coverage
of the per-cell intervals, the verdicts' false-positive rate when methods do not differ, and their
power when they do. Writes ``docs/STATISTICS.md``.

    python benchmarks/calibration.py --trials 2000 --out docs/STATISTICS.md
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy import stats as sps

from dmfbench.analysis.simulate import bimodal_coverage, coverage, status_counts
from dmfbench.analysis.stats import mean_ci
from dmfbench.analysis.verdicts import CONTRADICTED, SUPPORTED


def percentile_bootstrap(values: np.ndarray, episodes: int) -> tuple[float, float, float]:
    """The interval the report used before: a percentile bootstrap over seeds."""
    if np.all(values == values[0]):
        return float(values[0]), float(values[0]), float(values[0])
    result = sps.bootstrap((values,), np.mean, n_resamples=2000, method="percentile",
                           random_state=np.random.default_rng(0))
    return (float(values.mean()), float(result.confidence_interval.low),
            float(result.confidence_interval.high))


def t_with_floor(values: np.ndarray, episodes: int) -> tuple[float, float, float]:
    return mean_ci(values, episodes=episodes)


def coverage_rows(trials: int) -> list[str]:
    rng = np.random.default_rng(0)
    lines = ["| true mean | seed spread (sd) | seeds | episodes | Student-t + floor (report) | "
             "percentile bootstrap (before) |", "|---|---|---|---|---|---|"]
    for mean, spread in ((0.05, 0.0), (0.1, 0.05), (0.5, 0.1), (0.5, 0.25), (0.9, 0.05),
                         (0.95, 0.02)):
        for seeds in (3, 5):
            t = coverage(rng, t_with_floor, mean, spread, seeds, 50, trials)
            b = coverage(rng, percentile_bootstrap, mean, spread, seeds, 50, trials)
            lines.append(f"| {mean} | {spread} | {seeds} | 50 | {t:.3f} | {b:.3f} |")
    for seeds in (3, 5):
        t = bimodal_coverage(rng, t_with_floor, 0.05, 0.9, seeds, 50, trials)
        b = bimodal_coverage(rng, percentile_bootstrap, 0.05, 0.9, seeds, 50, trials)
        lines.append(f"| 0.475 (each seed 0.05 or 0.9) | bimodal | {seeds} | 50 | {t:.3f} | "
                     f"{b:.3f} |")
    return lines


CASES = [
    # claim, levels, seeds, whether the methods differ
    ("(1)", {"ddpg-her": 0.5, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.5, "dmf3-mgr": 0.5}, 3, False),
    ("(2)", {"ddpg-her": 0.5, "ddpg-her-mgr": 0.5}, 3, False),
    ("(3)", {"dmf2-mgr": 0.6, "dmf3-mgr": 0.6}, 3, False),
    ("(4)", {"ddpg-her": 0.5, "tl": 0.5, "dmf3": 0.5}, 5, False),
    ("(1)", {"ddpg-her": 0.4, "ddpg-her-mgr": 0.4, "dmf2-mgr": 0.6, "dmf3-mgr": 0.6}, 5, True),
    ("(2)", {"ddpg-her": 0.4, "ddpg-her-mgr": 0.6}, 5, True),
    ("(3)", {"dmf2-mgr": 0.5, "dmf3-mgr": 0.7}, 5, True),
    ("(4)", {"ddpg-her": 0.4, "tl": 0.4, "dmf3": 0.6}, 5, True),
    ("(B)", {"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.5}, 3,
     False),
    ("(B)", {"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.7}, 3,
     True),
    ("(B)", {"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.7}, 5,
     True),
    # The claim reversed (the compared arm 0.2 worse): how often the verdict says contradicted.
    ("(1)", {"ddpg-her": 0.4, "ddpg-her-mgr": 0.6, "dmf2-mgr": 0.4, "dmf3-mgr": 0.4}, 5, "reversed"),
    ("(2)", {"ddpg-her": 0.6, "ddpg-her-mgr": 0.4}, 3, "reversed"),
    ("(2)", {"ddpg-her": 0.6, "ddpg-her-mgr": 0.4}, 5, "reversed"),
    ("(4)", {"ddpg-her": 0.4, "tl": 0.6, "dmf3": 0.4}, 5, "reversed"),
    ("(B)", {"ddpg-her-mgr": 0.7, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.5}, 3,
     "reversed"),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=2000)
    parser.add_argument("--out", default="docs/STATISTICS.md")
    args = parser.parse_args()
    start = time.time()
    lines = ["# Calibration of the report's statistics", "",
             f"Measured by `python benchmarks/calibration.py --trials {args.trials}` on simulated "
             "results (`dmfbench/analysis/simulate.py`: per-seed true success drawn from a Beta "
             "distribution, binomial evaluation episodes, a seed effect shared across methods).",
             "", "## Coverage of the per-cell 95% interval (mean over seeds)", "",
             f"Share of {args.trials} simulated cells whose interval covers the true mean.", "",
             *coverage_rows(args.trials), "",
             "## Verdicts: how often each says *supported* or *contradicted*", "",
             f"{args.trials // 4} simulated tables a row (push and slide, 3 target cells each, "
             "so twice as many task verdicts), 100 evaluation episodes, seed spread 0.1. "
             "Where the methods do not differ both rates are false-positive rates (nominal at "
             "most 0.05); where the claim's arm is 0.2 better at the last checkpoint, "
             "*supported* is the power; where it is 0.2 worse (reversed), *contradicted* is.",
             "", "| claim | methods (true final success) | seeds | methods differ | supported "
             "| rate | contradicted | rate |", "|---|---|---|---|---|---|---|---|"]
    for claim, levels, seeds, differ in CASES:
        counts, total = status_counts(claim, levels, seeds, args.trials // 4)
        hits, against = counts[SUPPORTED], counts[CONTRADICTED]
        shown = ", ".join(f"{m} {v}" for m, v in levels.items())
        how = differ if isinstance(differ, str) else ("yes" if differ else "no")
        lines.append(f"| {claim} | {shown} | {seeds} | {how} | {hits} / {total} | "
                     f"{hits / total:.3f} | {against} / {total} | {against / total:.3f} |")
    lines += ["", f"({time.time() - start:.0f} s.)", ""]
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
