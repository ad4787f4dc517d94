"""The paper's claims, each judged per task by a statistical test with a stated error rate.

Every claim is an intersection of one-sided comparisons "A scores above B" (``stats.compare``:
exact permutation tests with the seed as the unit and cells as strata), each on the seeds both
methods ran (``stats.on_common_seeds``), so that a seed only one of them has run yet changes
nothing and more seeds never take a verdict back. A claim is *supported*
only when every one of its comparisons is significant at ``ALPHA`` (an intersection-union test, so
the chance of calling a false claim supported stays at most ``ALPHA``, with no multiplicity
correction needed), plus the point conditions the claim states. Otherwise:

- *not enough data*: a cell the claim names lacks a method or has fewer than ``MIN_SEEDS`` seeds,
  or the design cannot reach ``ALPHA`` at all (3 seeds of one cell: the smallest exact p is 1/8);
- *no difference measurable*: the methods compared are all at the floor (success at most
  ``FLOOR``, what a policy that never moves the object scores) or all equal: the budget is too
  small to tell, which is no evidence against the paper;
- *contradicted*: the data show the opposite of one of the claim's comparisons (B above A,
  one-sided, significant at ``ALPHA`` divided by the claim's number of comparisons: Bonferroni,
  so the chance of calling a claim contradicted when the methods do not differ stays at most
  ``ALPHA``);
- *not supported*: the data could have shown the claim and did not, nor its opposite.

Claims (1)-(3) name every target cell of Table I for the task; claim (4), Fig. 5, names push
env-1. Claim (B) is dmfbench's, not the paper's: that its variant B (``VARIANT_B``) jump-starts
where the paper's DMF does not, judged by the same rule, for a task whose results hold B.
Scores per seed: success at a checkpoint, or the mean over the checkpoints (the area under the
success curve) where the claim is about learning speed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
import pandas as pd

from dmfbench.analysis.stats import ALPHA, Comparison, compare, on_common_seeds

MIN_SEEDS = 3
# A sign-flip test of n seed pairs reaches p = 2**-n at best: the pairs a comparison needs to be
# decidable at ALPHA (5 at 0.05), over however many cells it pools.
PAIRS_NEEDED = math.ceil(math.log2(1 / ALPHA))
FLOOR = 0.1
# Claim (3)'s "at least as good": DMF-3 may be at most this much below DMF-2 (the lower end of
# the 95% interval of the difference at the last checkpoint).
NON_INFERIORITY_MARGIN = 0.05
# Fig. 5's panel: the cells claim (4) names, per task.
FIG5_CELLS = {"push": ("env-1",)}
# dmfbench's variant B, as reports label the arm: the paper's DMF-3 + MGR with the first
# primitive's critic (the screen in docs/RESULTS.md found that the critic carries the transfer).
VARIANT_B = "dmf3-mgr [dmf_critic_init=primitive]"

SUPPORTED, NOT_SUPPORTED, NO_DATA = "supported", "not supported", "not enough data"
NO_DIFFERENCE, CONTRADICTED = "no difference measurable", "contradicted"


@dataclass(frozen=True)
class Test:
    """One comparison inside a verdict: A above B on ``score`` (a checkpoint or ``auc``)."""

    a: str
    b: str
    score: str
    difference: float
    ci_low: float
    ci_high: float
    p_value: float
    min_p_value: float
    cells: int
    pairs: int
    paired: bool
    significant: bool  # the comparison holds: p <= ALPHA, or, for non-inferiority, CI low above
    # "superiority" (A above B, p <= ALPHA) or "non-inferiority" (A at most
    # NON_INFERIORITY_MARGIN below B: the interval's lower end above -margin)
    kind: str = "superiority"

    @classmethod
    def of(cls, a: str, b: str, score: str, result: Comparison) -> Test:
        return cls(a, b, score, float(result.difference), float(result.ci_low),
                   float(result.ci_high), float(result.p_value), float(result.min_p_value),
                   result.cells, result.pairs, result.paired, result.significant())

    @classmethod
    def non_inferior(cls, a: str, b: str, score: str, result: Comparison) -> Test:
        """A no more than the margin below B (the 95% interval's lower end above -margin)."""
        return dataclasses.replace(cls.of(a, b, score, result), kind="non-inferiority",
                                   significant=bool(result.ci_low >= -NON_INFERIORITY_MARGIN))

    def __str__(self) -> str:
        text = (f"{self.a} - {self.b} ({self.score}) {self.difference:+.3f} "
                f"[{self.ci_low:+.3f}, {self.ci_high:+.3f}]")
        if self.kind == "non-inferiority":
            return (f"{text} non-inferiority: CI low {'above' if self.significant else 'below'} "
                    f"-{NON_INFERIORITY_MARGIN}")
        return f"{text} p={self.p_value:.4f}"

    @property
    def where(self) -> str:
        """The score compared, in words: ``checkpoint 50`` or ``the area under the curve``."""
        return "the area under the curve" if self.score == "auc" else f"checkpoint {self.score}"


@dataclass
class Verdict:
    """One of the paper's claims on one task, judged from the measured results."""

    claim: str
    task: str
    status: str
    evidence: str
    alpha: float = ALPHA
    tests: list[Test] = field(default_factory=list)
    cells: list[str] = field(default_factory=list)
    seeds_per_cell: dict[str, int] = field(default_factory=dict)
    # Where the claim is contradicted: the reversed comparison that shows it (B above A), and the
    # level it met (ALPHA over the claim's number of comparisons).
    opposite: Test | None = None
    opposite_alpha: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready, every number its own field."""
        return asdict(self)


Scores = dict[str, dict[int, float]]  # env -> seed -> score


class SeedScores:
    """Per task, method and env, one score per seed: success at a checkpoint, or the mean over
    the checkpoints (``label=None``). Built once from the long results table."""

    def __init__(self, frame: pd.DataFrame) -> None:
        self._scores: dict[tuple[str, str, int | None], Scores] = {}
        by_label = frame.groupby(["task", "method", "label", "env", "seed"])["success_rate"].mean()
        for (task, method, label, env, seed), value in by_label.items():
            self._put((str(task), str(method), int(label)), str(env), int(seed), float(value))
        auc = frame.groupby(["task", "method", "env", "seed"])["success_rate"].mean()
        for (task, method, env, seed), value in auc.items():
            self._put((str(task), str(method), None), str(env), int(seed), float(value))

    def _put(self, key: tuple[str, str, int | None], env: str, seed: int, value: float) -> None:
        self._scores.setdefault(key, {}).setdefault(env, {})[seed] = value

    def get(self, task: str, method: str, label: int | None = None) -> Scores:
        return self._scores.get((task, method, label), {})


def _missing(scores_of: SeedScores, task: str, envs: Sequence[str], methods: Sequence[str]
             ) -> list[str]:
    problems = []
    for method in methods:
        scores = scores_of.get(task, method)
        absent = [e for e in envs if e not in scores]
        few = [f"{e} ({len(scores[e])})" for e in envs if e in scores
               and len(scores[e]) < MIN_SEEDS]
        if absent:
            problems.append(f"{method} lacks {', '.join(absent)}")
        if few:
            problems.append(f"{method} has fewer than {MIN_SEEDS} seeds in {', '.join(few)}")
    return problems


def _flat(frame: pd.DataFrame, task: str, envs: Sequence[str], methods: Sequence[str],
          labels: set[int | None]) -> bool:
    """Every score the claim's comparisons read is at the floor, or all are equal. Only the
    checkpoints compared count (all of them for the area under the curve): a claim about the
    first checkpoint, where every method is still at the floor, cannot be told at this budget
    however far the methods rise later."""
    rows = frame[(frame.task == task) & frame.env.isin(envs) & frame.method.isin(methods)]
    if None not in labels:
        rows = rows[rows.label.isin(labels)]
    values = rows["success_rate"].to_numpy()
    return bool(values.size and (values.max() <= FLOOR or np.all(values == values[0])))


def _episodes(frame: pd.DataFrame) -> int | None:
    if "eval_episodes" not in frame or frame.empty:
        return None
    return int(frame["eval_episodes"].min())


def _subset(scores: Scores, envs: Sequence[str]) -> Scores:
    return {e: scores[e] for e in envs if e in scores}


def _compare(scores_of: SeedScores, task: str, a: str, b: str, label: int | None,
             envs: Sequence[str], episodes: int | None) -> Comparison:
    """``a`` above ``b`` at ``label`` (None: the AUC) over ``envs``, on the seeds both ran."""
    return compare(*on_common_seeds(_subset(scores_of.get(task, a, label), envs),
                                    _subset(scores_of.get(task, b, label), envs)),
                   episodes=episodes)


def _judge(claim: str, task: str, frame: pd.DataFrame, scores_of: SeedScores,
           envs: Sequence[str],
           methods: Sequence[str], pairs: Sequence[tuple[str, str, int | None]],
           extra: tuple[bool, str] | None = None) -> Verdict:
    """The intersection-union verdict over ``pairs`` (a, b, checkpoint or None for the AUC)."""
    seeds = {f"{m} {e}": len(scores_of.get(task, m).get(e, {})) for m in methods for e in envs}
    verdict = Verdict(claim, task, NO_DATA, "", cells=[f"{task}/{e}" for e in envs],
                      seeds_per_cell=seeds)
    problems = _missing(scores_of, task, envs, methods)
    if problems:
        verdict.evidence = "; ".join(problems)
        return verdict
    episodes = _episodes(frame)
    for a, b, label in pairs:
        result = _compare(scores_of, task, a, b, label, envs, episodes)
        verdict.tests.append(Test.of(a, b, "auc" if label is None else str(label), result))
    undecidable = [t for t in verdict.tests if t.min_p_value > ALPHA]
    if undecidable:
        t = undecidable[0]
        verdict.evidence = (f"{t.a} vs {t.b}: {t.cells} cell(s) and {t.pairs} seed pairs cannot "
                            f"reach p <= {ALPHA} (smallest p {t.min_p_value:.3f}); need more "
                            f"seeds ({PAIRS_NEEDED} seed pairs over the cells compared)")
        return verdict
    verdict.evidence = _tests_text(verdict.tests)
    point_ok, point_text = extra if extra is not None else (True, "")
    if point_text:
        verdict.evidence += f"; {point_text}"
    if all(t.significant for t in verdict.tests) and point_ok:
        verdict.status = SUPPORTED
    elif _flat(frame, task, envs, methods, {label for _, _, label in pairs}):
        verdict.status = NO_DIFFERENCE
        verdict.evidence = (f"every score compared at or below {FLOOR} success or all equal: "
                            "this budget cannot tell the methods apart; " + verdict.evidence)
    else:
        verdict.status = NOT_SUPPORTED
        _look_for_opposite(verdict, task, scores_of, envs, pairs, episodes)
    return verdict


def _tests_text(tests: Sequence[Test]) -> str:
    """How many of a verdict's comparisons hold, and each."""
    won = sum(t.significant for t in tests)
    return f"{won} of {len(tests)} comparisons hold at {ALPHA}: " + "; ".join(map(str, tests))


def _look_for_opposite(verdict: Verdict, task: str, scores_of: SeedScores, envs: Sequence[str],
                       pairs: Sequence[tuple[str, str, int | None]], episodes: int | None) -> None:
    """Mark ``verdict`` contradicted where a reversed comparison (B above A) is significant at
    ALPHA / len(pairs): the strongest such comparison is kept as the evidence."""
    level = ALPHA / len(pairs)
    reversed_tests = []
    for a, b, label in pairs:
        result = _compare(scores_of, task, b, a, label, envs, episodes)
        reversed_tests.append(Test.of(b, a, "auc" if label is None else str(label), result))
    strongest = min(reversed_tests, key=lambda t: (t.p_value, -t.difference))
    if strongest.p_value <= level and strongest.min_p_value <= level:
        verdict.status = CONTRADICTED
        verdict.opposite = replace(strongest, significant=True)  # at ``level``, not ALPHA
        verdict.opposite_alpha = level
        verdict.evidence += (f"; the opposite holds: {strongest.a} - {strongest.b} at "
                             f"{strongest.where} "
                             f"{strongest.difference:+.3f} [{strongest.ci_low:+.3f}, "
                             f"{strongest.ci_high:+.3f}] p={strongest.p_value:.4f} <= "
                             f"{ALPHA}/{len(pairs)}")


def _add_non_inferiority(verdict: Verdict, frame: pd.DataFrame, scores_of: SeedScores,
                         task: str, envs: Sequence[str], methods: Sequence[str],
                         last: int) -> None:
    """Claim (3)'s second half, "at least as good at the last checkpoint": DMF-3 no more than
    the margin below DMF-2 there. The claim holds when both halves do; a failed half that the
    scores can measure (not all at the floor) makes it not supported, whatever the first half's
    scores allow."""
    a, b = methods[1], methods[0]
    first = verdict.tests[0]
    test = Test.non_inferior(a, b, str(last), _compare(scores_of, task, a, b, last, envs,
                                                       _episodes(frame)))
    verdict.tests.append(test)
    verdict.evidence = _tests_text(verdict.tests)
    last_flat = _flat(frame, task, envs, methods, {last})
    # A claim contradicted on its first half stays so: the opposite is shown.
    if first.significant and test.significant:
        verdict.status = SUPPORTED
    elif not test.significant and not last_flat and verdict.status != CONTRADICTED:
        verdict.status = NOT_SUPPORTED
    elif verdict.status == NO_DIFFERENCE:
        verdict.evidence = (f"every score compared at or below {FLOOR} success or all equal at "
                            f"checkpoint {first.score}: this budget cannot tell the first half; "
                            f"{verdict.evidence}")
    elif verdict.status != CONTRADICTED:
        verdict.status = NOT_SUPPORTED


def _every_cell_positive(frame: pd.DataFrame, task: str, envs: Sequence[str],
                         pairs: Sequence[tuple[str, str]], labels: Sequence[int]
                         ) -> tuple[bool, str]:
    means = frame[frame.task == task].groupby(["method", "env", "label"])["success_rate"].mean()
    total, won = 0, 0
    for a, b in pairs:
        for env in envs:
            for label in labels:
                total += 1
                won += int(means.get((a, env, label), np.nan) > means.get((b, env, label), np.nan))
    return won == total, f"mean higher in {won} of {total} cell-checkpoints"


def judge(frame: pd.DataFrame, table_envs: Mapping[str, Sequence[str]]) -> list[Verdict]:
    """Claims (1)-(4) for every task of ``table_envs`` (task -> the target envs of Table I)."""
    labels = sorted(int(c) for c in frame.label.unique()) if len(frame) else []
    scores_of = SeedScores(frame)
    out = []
    for task, envs in table_envs.items():
        envs = list(envs)
        dmf_mgr, scratch = ("dmf2-mgr", "dmf3-mgr"), ("ddpg-her", "ddpg-her-mgr")
        pairs = [(d, s) for d in dmf_mgr for s in scratch]
        out.append(_judge(
            "(1) DMF+MGR (DMF-2 and DMF-3) is above DDPG-HER and DDPG-HER+MGR at every "
            "checkpoint in every cell", task, frame, scores_of, envs, (*scratch, *dmf_mgr),
            [(d, s, label) for d, s in pairs for label in labels],
            _every_cell_positive(frame, task, envs, pairs, labels) if labels else None))
        out.append(_judge("(2) MGR improves DDPG-HER (area under the success curve)", task,
                          frame, scores_of, envs, scratch, [("ddpg-her-mgr", "ddpg-her", None)]))
        third = _judge("(3) DMF-3 is ahead of DMF-2 at the first checkpoint and at least as good "
                       "at the last", task, frame, scores_of, envs, dmf_mgr,
                       [("dmf3-mgr", "dmf2-mgr", labels[0] if labels else None)])
        if third.status != NO_DATA and labels:
            _add_non_inferiority(third, frame, scores_of, task, envs, dmf_mgr, labels[-1])
        out.append(third)
        fig5 = FIG5_CELLS.get(task)
        if fig5:
            present = [m for m in ("dmf2", "dmf3") if m in set(frame[frame.task == task].method)]
            dmf = present or ["dmf3"]
            out.append(_judge(
                "(4) DMF learns faster than transfer learning and training from scratch "
                "(Fig. 5: area under the success curve)", task, frame, scores_of, fig5,
                (*dmf, "tl", "ddpg-her"),
                [(d, b, None) for d in dmf for b in ("tl", "ddpg-her")]))
        # Judged only where the results hold B: a table of the paper's methods gets their claims.
        if labels and VARIANT_B in set(frame[frame.task == task].method):
            first = labels[0]
            versus = [(VARIANT_B, "ddpg-her-mgr"), (VARIANT_B, "dmf3-mgr")]
            out.append(_judge(
                "(B) dmfbench's variant B, DMF-3 + MGR with the first primitive's critic "
                "(not the paper's claim), jump-starts: above DDPG-HER + MGR and the paper's "
                "DMF-3 + MGR at the first checkpoint in every cell", task, frame, scores_of, envs,
                (VARIANT_B, "ddpg-her-mgr", "dmf3-mgr"), [(a, b, first) for a, b in versus],
                _every_cell_positive(frame, task, envs, versus, [first])))
    return out
