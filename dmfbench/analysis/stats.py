"""Statistics for the report, with the seed as the unit that varies.

- ``mean_ci``: the mean over seeds with a Student-t interval. For success rates the standard error
  is floored at the binomial standard error of all evaluation episodes pooled (Agresti-Coull), so
  seeds that agree (every seed at 0.00, say) never give a zero-width interval. Coverage measured by
  ``benchmarks/calibration.py`` (``docs/STATISTICS.md``).
- ``compare``: a one-sided test that method A scores above method B over several cells, with the
  seed as the unit and cells as strata: a sign-flip permutation test on seed-paired differences
  when both methods ran the same seeds in every cell (they then share primitives and evaluation
  states), a within-cell label permutation test otherwise. Both are exact under the null hypothesis
  that the two methods' scores are exchangeable, so the false-positive rate is at most ``ALPHA``.
  The difference also gets a stratified Student-t interval (Welch-Satterthwaite degrees of freedom).
- ``stratified_iqm_ci``: the IQM over cells and seeds with a stratified percentile bootstrap (seeds
  resampled within cells, as rliable does; rliable itself fails to import with pandas 3).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats

CONFIDENCE = 0.95
ALPHA = 0.05
N_RESAMPLES = 2000
# Sign patterns up to this many pairs are enumerated (an exact p-value); beyond, sampled.
EXACT_PAIRS = 13
N_PERMUTATIONS = 10000
SEED = 0


def _binomial_se(values: np.ndarray, episodes: int) -> float:
    """Standard error of a mean success rate from the pooled episodes (Agresti-Coull)."""
    trials = values.size * episodes
    p = (float(values.sum()) * episodes + 2.0) / (trials + 4.0)
    return float(np.sqrt(p * (1.0 - p) / trials))


def t_multiplier(values: int, confidence: float = CONFIDENCE) -> float:
    """How many standard errors the Student-t interval over ``values`` values spans either side
    of their mean (12.7 for 2 at 95%, 4.3 for 3)."""
    return float(stats.t.ppf(0.5 + confidence / 2, values - 1))


def mean_ci(values: ArrayLike, confidence: float = CONFIDENCE,
            episodes: int | None = None) -> tuple[float, float, float]:
    """Mean over seeds and its Student-t interval; (nan, nan) for fewer than 2 values.

    With ``episodes`` (success rates from that many evaluation episodes per seed) the standard
    error is at least the pooled binomial one and the interval is clipped to [0, 1]."""
    data = np.asarray(values, dtype=float)
    mean = float(data.mean()) if data.size else float("nan")
    if data.size < 2:
        return mean, float("nan"), float("nan")
    se = float(data.std(ddof=1) / np.sqrt(data.size))
    if episodes:
        se = max(se, _binomial_se(data, episodes))
    half = t_multiplier(data.size, confidence) * se
    low, high = mean - half, mean + half
    if episodes:
        low, high = max(low, 0.0), min(high, 1.0)
    return mean, low, high


@dataclass(frozen=True)
class Comparison:
    """Method A against method B over cells: A - B, its interval and a one-sided p-value."""

    difference: float
    ci_low: float
    ci_high: float
    p_value: float
    min_p_value: float  # the smallest p-value this design can give (seeds and cells)
    cells: int
    pairs: int  # seed-paired differences, or A and B scores in all when unpaired
    paired: bool

    def significant(self, alpha: float = ALPHA) -> bool:
        """Whether A > B at level ``alpha``."""
        return bool(self.p_value <= alpha)

    def decidable(self, alpha: float = ALPHA) -> bool:
        """Whether this design could reach ``alpha`` at all."""
        return bool(self.min_p_value <= alpha)


Cells = Mapping[str, Mapping[int, float]]  # cell (env) -> seed -> score


def _t_interval(means: list[float], se2: list[float], dofs: list[int],
                confidence: float) -> tuple[float, float]:
    """Stratified Student-t interval for the mean of per-cell estimates (equal cell weights):
    each cell gives its estimate, its squared standard error and its degrees of freedom."""
    k = len(means)
    terms = np.asarray(se2, dtype=float) / k ** 2
    centre = float(np.mean(means))
    var = float(terms.sum())
    dof_terms = [t ** 2 / d for t, d in zip(terms, dofs) if d > 0]
    if var <= 0 or not dof_terms:
        return centre, centre
    dof = var ** 2 / float(np.sum(dof_terms))  # Welch-Satterthwaite
    half = float(stats.t.ppf(0.5 + confidence / 2, dof)) * np.sqrt(var)
    return centre - half, centre + half


def _var(x: np.ndarray) -> float:
    return float(x.var(ddof=1)) if x.size > 1 else 0.0


def _paired(diffs: list[np.ndarray], rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Null distribution of the stratified mean under random sign flips, and the smallest
    p-value the design allows."""
    pairs = sum(d.size for d in diffs)
    if pairs <= EXACT_PAIRS:
        patterns = np.arange(2 ** pairs)[:, None] >> np.arange(pairs)[None, :]
        signs = 1.0 - 2.0 * (patterns & 1)
        min_p = 2.0 ** -pairs
    else:
        signs = rng.choice((1.0, -1.0), size=(N_PERMUTATIONS, pairs))
        min_p = 1.0 / (N_PERMUTATIONS + 1)
    parts, start = [], 0
    for d in diffs:
        parts.append(signs[:, start:start + d.size] * d)
        start += d.size
    return np.mean(np.stack([p.mean(axis=1) for p in parts]), axis=0), min_p


def _unpaired(xs: list[np.ndarray], ys: list[np.ndarray],
              rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """Null distribution of the stratified difference of means under label permutations within
    cells (sampled), and the smallest p-value the design allows."""
    parts = []
    splits = 1
    for x, y in zip(xs, ys):
        pooled = np.concatenate([x, y])
        shuffled = pooled[np.argsort(rng.random((N_PERMUTATIONS, pooled.size)), axis=1)]
        parts.append(shuffled[:, :x.size].mean(axis=1) - shuffled[:, x.size:].mean(axis=1))
        splits *= math.comb(pooled.size, x.size)
    return np.mean(np.stack(parts), axis=0), max(1.0 / splits, 1.0 / (N_PERMUTATIONS + 1))


def on_common_seeds(a: Cells, b: Cells) -> tuple[Cells, Cells]:
    """``a`` and ``b`` cut to the seeds both have in each cell, cells with none left out. The
    report compares arms on these (a paired test): a seed only one arm has run yet then changes
    neither the test nor whether it can decide, so more seeds never weaken a verdict."""
    common = {c: sorted(set(a[c]) & set(b[c])) for c in a if c in b}
    common = {c: seeds for c, seeds in common.items() if seeds}
    return ({c: {s: a[c][s] for s in seeds} for c, seeds in common.items()},
            {c: {s: b[c][s] for s in seeds} for c, seeds in common.items()})


def compare(a: Cells, b: Cells, confidence: float = CONFIDENCE,
            episodes: int | None = None) -> Comparison:
    """Test A > B over the cells both have (see the module docstring). With ``episodes`` the
    scores are success rates and each cell's standard error is at least their evaluation noise."""
    common = [c for c in a if c in b and len(a[c]) and len(b[c])]
    if not common:
        nan = float("nan")
        return Comparison(nan, nan, nan, 1.0, 1.0, 0, 0, False)
    paired = all(set(a[c]) == set(b[c]) for c in common)
    rng = np.random.default_rng(SEED)
    xs = [np.array([a[c][s] for s in sorted(a[c])], dtype=float) for c in common]
    ys = [np.array([b[c][s] for s in sorted(b[c])], dtype=float) for c in common]
    if paired:
        diffs = [x - y for x, y in zip(xs, ys)]
        null, min_p = _paired(diffs, rng)
        pairs = sum(d.size for d in diffs)
        se2 = [_var(d) / d.size for d in diffs]
        dofs = [d.size - 1 for d in diffs]
    else:
        null, min_p = _unpaired(xs, ys, rng)
        pairs = sum(x.size + y.size for x, y in zip(xs, ys))
        se2 = [_var(x) / x.size + _var(y) / y.size for x, y in zip(xs, ys)]
        dofs = [min(x.size, y.size) - 1 for x, y in zip(xs, ys)]
    if episodes:  # agreeing seeds: at least the evaluation noise of the two success rates
        se2 = [max(v, _binomial_se(x, episodes) ** 2 + _binomial_se(y, episodes) ** 2)
               for v, x, y in zip(se2, xs, ys)]
    means = [float(x.mean() - y.mean()) for x, y in zip(xs, ys)]
    observed = float(np.mean(means))
    exceed = int(np.sum(null >= observed - 1e-12))
    exact = paired and pairs <= EXACT_PAIRS
    p_value = exceed / null.size if exact else (exceed + 1) / (null.size + 1)
    low, high = _t_interval(means, se2, dofs, confidence)
    if episodes:  # a difference of two success rates lies in [-1, 1]; so does its interval
        low, high = max(low, -1.0), min(high, 1.0)
    return Comparison(observed, low, high, float(p_value), float(min_p), len(common), pairs,
                      paired)


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50% (25% trimmed from each end)."""
    return float(stats.trim_mean(np.asarray(values, dtype=float).ravel(), 0.25))


def _pooled_iqm(*samples: np.ndarray, axis: int = -1) -> np.ndarray:
    return stats.trim_mean(np.concatenate(samples, axis=axis), 0.25, axis=axis)


def stratified_iqm_ci(cells: Sequence[ArrayLike],
                      confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """IQM over all (cell, seed) scores, with a bootstrap CI that resamples seeds within cells."""
    samples = [s for s in (np.asarray(c, dtype=float) for c in cells) if s.size]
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


def probability_of_improvement(x_cells: Sequence[ArrayLike],
                               y_cells: Sequence[ArrayLike]) -> float:
    """P(X > Y) averaged over cells (ties count half): the Mann-Whitney statistic per cell."""
    per_cell = []
    for x_values, y_values in zip(x_cells, y_cells):
        x, y = np.asarray(x_values, dtype=float), np.asarray(y_values, dtype=float)
        if x.size and y.size:
            greater = (x[:, None] > y[None, :]).mean()
            ties = (x[:, None] == y[None, :]).mean()
            per_cell.append(greater + 0.5 * ties)
    return float(np.mean(per_cell)) if per_cell else float("nan")
