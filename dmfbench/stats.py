"""Statistics for the report: bootstrap confidence intervals (scipy), IQM with a stratified
bootstrap, and the probability of improvement.

``scipy.stats.bootstrap`` does the resampling. Passing one sample per cell makes its resampling
stratified: seeds are resampled within each task x env cell, as rliable does.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import stats

CONFIDENCE = 0.95
N_RESAMPLES = 2000
SEED = 0


def mean_ci(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """Mean and its percentile-bootstrap CI; the CI is (nan, nan) for fewer than 2 values."""
    data = np.asarray(values, dtype=float)
    mean = float(data.mean()) if data.size else float("nan")
    if data.size < 2:
        return mean, float("nan"), float("nan")
    if np.all(data == data[0]):
        return mean, mean, mean
    result = stats.bootstrap((data,), np.mean, confidence_level=confidence,
                             n_resamples=N_RESAMPLES, method="percentile",
                             random_state=np.random.default_rng(SEED))
    return mean, float(result.confidence_interval.low), float(result.confidence_interval.high)


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end)."""
    return float(stats.trim_mean(np.asarray(values, dtype=float).ravel(), 0.25))


def _pooled_iqm(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def stratified_iqm_ci(cells: Sequence[Sequence[float]],
                      confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """IQM over all (cell, seed) scores, with a bootstrap CI that resamples seeds within cells."""
    samples = [np.asarray(c, dtype=float) for c in cells if len(c)]
    if not samples:
        return float("nan"), float("nan"), float("nan")
    point = iqm(np.concatenate(samples))
    if min(s.size for s in samples) < 2:
        return point, float("nan"), float("nan")
    if all(np.all(s == samples[0][0]) for s in samples):
        return point, point, point
    result = stats.bootstrap(samples, _pooled_iqm, confidence_level=confidence,
                             n_resamples=N_RESAMPLES, method="percentile", vectorized=True,
                             random_state=np.random.default_rng(SEED))
    return point, float(result.confidence_interval.low), float(result.confidence_interval.high)


def probability_of_improvement(x_cells: Sequence[Sequence[float]],
                               y_cells: Sequence[Sequence[float]]) -> float:
    """P(X > Y) averaged over cells (ties count half): the Mann-Whitney statistic per cell."""
    per_cell = []
    for x, y in zip(x_cells, y_cells):
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        if x.size and y.size:
            greater = (x[:, None] > y[None, :]).mean()
            ties = (x[:, None] == y[None, :]).mean()
            per_cell.append(greater + 0.5 * ties)
    return float(np.mean(per_cell)) if per_cell else float("nan")
