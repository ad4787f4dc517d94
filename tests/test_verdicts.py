"""The verdicts are calibrated statistical tests: rarely "supported" when methods do not differ,
usually when they do; intervals from seeds; mixed budgets, missing cells, single seeds and flat
tables give their documented outcome."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from dmfbench.analysis.results import ResultsError, check_budgets
from dmfbench.analysis.simulate import (
    bimodal_coverage,
    coverage,
    simulated_frame,
    status_counts,
)
from dmfbench.analysis.stats import compare, mean_ci
from dmfbench.analysis.verdicts import (
    CONTRADICTED,
    NO_DATA,
    NO_DIFFERENCE,
    NOT_SUPPORTED,
    SUPPORTED,
    judge,
)
from dmfbench.experiments.rundir import RunFolder

from .test_report import make_run

TABLE = {"push": ["env-1", "env-2", "env-3"], "slide": ["env-1", "env-2", "env-3"]}
TRIALS = 100  # tables per case; two task verdicts each


def _rate(claim: str, levels: dict[str, float], seeds: int, trials: int = TRIALS,
          seed: int = 7) -> tuple[int, int]:
    """How often ``claim`` is judged supported: (supported, task verdicts)."""
    counts, total = status_counts(claim, levels, seeds, trials, seed)
    return counts[SUPPORTED], total


@pytest.mark.slow
@pytest.mark.parametrize(("claim", "levels", "seeds"), [
    ("(1)", {"ddpg-her": 0.5, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.5, "dmf3-mgr": 0.5}, 3),
    ("(2)", {"ddpg-her": 0.5, "ddpg-her-mgr": 0.5}, 3),
    ("(3)", {"dmf2-mgr": 0.6, "dmf3-mgr": 0.6}, 3),
    ("(4)", {"ddpg-her": 0.5, "tl": 0.5, "dmf3": 0.5}, 5),
    ("(B)", {"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.5}, 3),
])
def test_false_positive_rate_is_at_most_five_percent(claim: str, levels: dict[str, float],
                                                     seeds: int) -> None:
    counts, total = status_counts(claim, levels, seeds, TRIALS, 7)
    # The tests are exact, so the true rate is <= 0.05; the observed count must be consistent
    # with that (one-sided binomial test at 1%), and far from the old 162 of 400. The same holds
    # for calling the claim contradicted (Bonferroni over its comparisons).
    for status in (SUPPORTED, CONTRADICTED):
        hits = counts[status]
        assert sps.binomtest(hits, total, 0.05, alternative="greater").pvalue > 0.01, \
            (status, hits, total)
        assert hits / total <= 0.08, (status, hits, total)


@pytest.mark.slow
@pytest.mark.parametrize(("claim", "levels", "minimum"), [
    ("(1)", {"ddpg-her": 0.4, "ddpg-her-mgr": 0.4, "dmf2-mgr": 0.6, "dmf3-mgr": 0.6}, 0.5),
    ("(2)", {"ddpg-her": 0.4, "ddpg-her-mgr": 0.6}, 0.9),
    ("(3)", {"dmf2-mgr": 0.5, "dmf3-mgr": 0.7}, 0.9),
    # B's claim reads the first checkpoint, where the simulated curves are at 0.4 of their final
    # value: a 0.2 final difference is 0.08 there (docs/STATISTICS.md: supported in 0.90 of 500).
    ("(B)", {"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, "dmf3-mgr [dmf_critic_init=primitive]": 0.7},
     0.7),
])
def test_power_with_a_real_difference_at_five_seeds(claim: str, levels: dict[str, float],
                                                    minimum: float) -> None:
    hits, total = _rate(claim, levels, seeds=5, trials=30)
    assert hits / total >= minimum, (hits, total)


def test_a_reversed_claim_is_found_contradicted() -> None:
    # MGR 0.2 worse than sparse DDPG-HER at 5 seeds: claim (2) is shown false, not just unproven.
    counts, total = status_counts("(2)", {"ddpg-her": 0.6, "ddpg-her-mgr": 0.4}, 5, 30, 7)
    assert counts[CONTRADICTED] / total >= 0.9, (counts, total)


def test_interval_comes_from_seeds() -> None:
    # One cell, three seeds spread 0 to 0.9: the difference is uncertain, not [0.01, 0.01].
    a = {"env-1": {0: 0.0, 1: 0.45, 2: 0.91}}
    b = {"env-1": {0: 0.0, 1: 0.44, 2: 0.89}}
    assert compare(a, b).ci_high - compare(a, b).ci_low < 0.1  # paired: the seeds agree
    unpaired = compare(a, {"env-1": {3: 0.9, 4: 0.0, 5: 0.42}})
    assert unpaired.ci_high - unpaired.ci_low > 0.5
    _, low, high = mean_ci([0.0, 0.45, 0.9], episodes=50)
    assert high - low > 0.5
    # Seeds that agree still leave evaluation noise: never a zero-width interval.
    _, low, high = mean_ci([0.0, 0.0, 0.0], episodes=50)
    assert low == 0.0 and high > 0.02


def test_student_t_interval_covers_the_mean() -> None:
    rng = np.random.default_rng(3)
    interval = lambda values, episodes: mean_ci(values, episodes=episodes)  # noqa: E731
    for mean, spread in ((0.5, 0.1), (0.1, 0.05), (0.9, 0.05)):
        assert coverage(rng, interval, mean, spread, 3, 50, 400) >= 0.92
    # Bimodal seeds (take off or not) are the known weak spot at 3 seeds; at 5 it holds better.
    assert bimodal_coverage(rng, interval, 0.05, 0.9, 5, 50, 400) >= 0.85


def _frame(levels: dict[str, float], seeds: int = 3, tasks=None, **kwargs) -> pd.DataFrame:
    return simulated_frame(np.random.default_rng(0), levels, tasks or TABLE, seeds=seeds,
                           **kwargs)


def test_missing_cells_and_single_seeds_are_not_enough_data() -> None:
    levels = {"ddpg-her": 0.3, "ddpg-her-mgr": 0.6, "dmf2-mgr": 0.7, "dmf3-mgr": 0.8}
    one_cell = _frame(levels, tasks={"push": ["env-1"]})
    for verdict in judge(one_cell, {"push": TABLE["push"]}):
        assert verdict.status == NO_DATA
        assert "lacks env-2, env-3" in verdict.evidence or "tl" in verdict.evidence
    single = _frame(levels, seeds=1)
    statuses = {v.status for v in judge(single, TABLE)}
    assert statuses == {NO_DATA}
    assert "fewer than 3 seeds" in judge(single, TABLE)[0].evidence
    # Claim (4) with no DMF/TL runs at all: not enough data, never "not supported, 0 of 0".
    claim4 = [v for v in judge(_frame(levels), TABLE) if v.claim.startswith("(4)")]
    assert claim4 and claim4[0].status == NO_DATA and "dmf3 lacks env-1" in claim4[0].evidence


def test_claim_four_at_three_seeds_says_why_it_cannot_decide() -> None:
    frame = _frame({"ddpg-her": 0.2, "tl": 0.3, "dmf3": 0.9})
    claim4 = next(v for v in judge(frame, TABLE) if v.claim.startswith("(4)"))
    assert claim4.status == NO_DATA and "cannot reach p <= 0.05" in claim4.evidence


def test_a_seed_only_one_arm_has_changes_no_verdict() -> None:
    """Verdicts pair the seeds both arms ran. Tested unpaired when one arm had an extra seed,
    claim (4) was decidable while TL had four seeds and DMF three, then undecidable once DMF's
    fourth seed landed: more data must never take a verdict back."""
    frame = _frame({"ddpg-her": 0.2, "tl": 0.9, "dmf3": 0.05}, seeds=5)
    uneven = frame[(frame.method != "dmf3") | (frame.seed < 3)]  # dmf3 at seeds 0-2 alone
    claim4 = next(v for v in judge(uneven, TABLE) if v.claim.startswith("(4)"))
    assert claim4.status == NO_DATA and claim4.tests
    assert all(t.paired and t.pairs == 3 for t in claim4.tests)
    assert "3 seed pairs cannot reach p <= 0.05" in claim4.evidence


def test_flat_table_is_no_difference_measurable() -> None:
    frame = _frame({"ddpg-her": 0.0, "ddpg-her-mgr": 0.0, "dmf2-mgr": 0.0, "dmf3-mgr": 0.0},
                   spread=0.0, seed_effect=0.0)
    verdicts = [v for v in judge(frame, TABLE) if v.claim[:3] in ("(1)", "(2)", "(3)")]
    assert {v.status for v in verdicts} == {NO_DIFFERENCE}
    # A real reversal is evidence against the claim, not "no difference".
    worse = _frame({"ddpg-her": 0.6, "ddpg-her-mgr": 0.3})
    assert next(v for v in judge(worse, TABLE) if v.claim.startswith("(2)")).status \
        == CONTRADICTED


def test_contradicted_needs_the_opposite_significant_at_a_corrected_level() -> None:
    """*Contradicted* only where a reversed comparison is significant at 0.05 over the claim's
    number of comparisons; a claim that merely fails stays *not supported*."""
    worse = _frame({"ddpg-her": 0.6, "ddpg-her-mgr": 0.3})
    second = next(v for v in judge(worse, TABLE) if v.task == "push" and v.claim.startswith("(2)"))
    assert second.status == CONTRADICTED and second.opposite is not None
    assert (second.opposite.a, second.opposite.b, second.opposite.score) == \
        ("ddpg-her", "ddpg-her-mgr", "auc")
    assert second.opposite.difference > 0.2 and second.opposite_alpha == pytest.approx(0.05)
    assert "the opposite holds: ddpg-her - ddpg-her-mgr" in second.evidence
    # Claim (1) names 16 comparisons: its opposite must reach 0.05 / 16.
    levels = {"ddpg-her": 0.5, "ddpg-her-mgr": 0.8, "dmf2-mgr": 0.5, "dmf3-mgr": 0.5}
    first = next(v for v in judge(_frame(levels), TABLE) if v.claim.startswith("(1)"))
    assert first.status == CONTRADICTED and first.opposite_alpha == pytest.approx(0.05 / 16)
    assert first.opposite is not None and first.opposite.a == "ddpg-her-mgr"
    assert first.opposite.p_value <= 0.05 / 16
    # Equal methods: the claim fails, and so does its opposite.
    level = _frame({"ddpg-her": 0.5, "ddpg-her-mgr": 0.5})
    statuses = {v.status for v in judge(level, TABLE) if v.claim.startswith("(2)")}
    assert statuses <= {NOT_SUPPORTED, SUPPORTED}
    assert CONTRADICTED not in statuses


def test_a_floor_at_the_compared_checkpoint_is_no_difference_measurable() -> None:
    """Claim (3) compares DMF-3 with DMF-2 at the first checkpoint: both at the floor there is no
    difference this budget can measure, though both rise later (the push table's case)."""
    frame = _frame({"dmf2-mgr": 0.9, "dmf3-mgr": 0.9}, spread=0.0, seed_effect=0.0)
    first = frame.label.min()
    frame["success_rate"] = 0.9  # equal later: "at least as good at the last" holds
    frame.loc[frame.label == first, "success_rate"] = 0.04
    third = next(v for v in judge(frame, TABLE) if v.claim.startswith("(3)"))
    assert third.status == NO_DIFFERENCE, third.evidence
    assert "every score compared at or below 0.1" in third.evidence
    # Above the floor at the first checkpoint, the same shortfall is evidence against it (here
    # DMF-2 is significantly ahead: the opposite).
    frame.loc[(frame.label == first) & (frame.method == "dmf2-mgr"), "success_rate"] = 0.5
    third = next(v for v in judge(frame, TABLE) if v.claim.startswith("(3)"))
    assert third.status == CONTRADICTED, third.evidence


def test_claim_three_fails_when_its_last_checkpoint_half_measurably_fails() -> None:
    """Both at the floor at the first checkpoint, but at the last DMF-3's interval reaches below
    the non-inferiority margin: not supported (once labelled "no difference measurable"), and
    its evidence counts both comparisons, as verdicts.json lists them."""
    frame = _frame({"dmf2-mgr": 0.9, "dmf3-mgr": 0.85}, spread=0.1, seed_effect=0.0)
    first = frame.label.min()
    frame.loc[frame.label == first, "success_rate"] = 0.04
    third = next(v for v in judge(frame, TABLE) if v.claim.startswith("(3)"))
    assert third.status == NOT_SUPPORTED, third.evidence
    assert len(third.tests) == 2 and third.tests[1].kind == "non-inferiority"
    assert not third.tests[1].significant and third.tests[1].ci_low < -0.05
    assert third.evidence.startswith("0 of 2 comparisons hold"), third.evidence


def test_variant_b_is_judged_only_where_it_ran() -> None:
    paper_only = _frame({"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5})
    assert not [v for v in judge(paper_only, TABLE) if v.claim.startswith("(B)")]
    b = "dmf3-mgr [dmf_critic_init=primitive]"
    frame = _frame({"ddpg-her-mgr": 0.5, "dmf3-mgr": 0.5, b: 0.95}, spread=0.02)
    verdicts = {v.task: v for v in judge(frame, TABLE) if v.claim.startswith("(B)")}
    assert {t: v.status for t, v in verdicts.items()} == {"push": SUPPORTED, "slide": SUPPORTED}
    assert [(t.a, t.b, t.score) for t in verdicts["push"].tests] == [
        (b, "ddpg-her-mgr", "50"), (b, "dmf3-mgr", "50")]
    behind = _frame({"ddpg-her-mgr": 0.6, "dmf3-mgr": 0.5, b: 0.4})
    assert next(v for v in judge(behind, TABLE) if v.claim.startswith("(B)")).status \
        == CONTRADICTED


def test_mixed_budgets_are_refused_naming_methods_and_budgets(tmp_path: Path) -> None:
    from dmfbench.analysis.report import write_report

    for seed in range(3):
        make_run(tmp_path, "push", "env-1", "ddpg-her", seed, [0.1, 0.2, 0.3, 0.4])
        folder = make_run(tmp_path, "push", "env-1", "dmf3-mgr", seed, [0.5, 0.6, 0.7, 0.8])
        rows = (folder / "checkpoints.csv").read_text().replace(",20\n", ",100\n")
        (folder / "checkpoints.csv").write_text(rows)
        RunFolder(folder).write_manifest()  # as if trained with 100 evaluation episodes
    with pytest.raises(ResultsError) as error:
        write_report(tmp_path, tmp_path / "out", figures=False)
    message = str(error.value)
    assert "ddpg-her" in message and "dmf3-mgr" in message and "20 eval episodes" in message
    assert "100 eval episodes" in message and "\n" not in message
    assert not (tmp_path / "out" / "table.md").exists()


def test_one_methods_runs_of_different_budgets_are_refused() -> None:
    frame = _frame({"ddpg-her": 0.3})
    frame.loc[frame.seed == 1, "env_steps"] *= 2
    with pytest.raises(ResultsError, match="ddpg-her on push has runs of different budgets"):
        check_budgets(frame)


@pytest.mark.slow
def test_report_header_and_verdicts_json_carry_budgets_and_numbers(tmp_path: Path) -> None:
    from dmfbench.analysis.report import write_report

    for env in TABLE["push"]:
        for seed in range(3):
            make_run(tmp_path, "push", env, "ddpg-her", seed, [0.1, 0.2, 0.3, 0.4])
            make_run(tmp_path, "push", env, "ddpg-her-mgr", seed, [0.3, 0.5, 0.7, 0.9])
    write_report(tmp_path, tmp_path / "out", figures=False)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "budget of every method: env steps at checkpoint 50 = 15,000" in report
    assert "20 eval episodes" in report
    data = json.loads((tmp_path / "out" / "verdicts.json").read_text())
    assert data["profile"] == "quick"
    assert data["budgets"]["push/ddpg-her"]["eval_episodes"] == 20
    mgr = next(v for v in data["verdicts"] if v["claim"].startswith("(2)"))
    assert mgr["task"] == "push" and mgr["status"] == SUPPORTED
    test = mgr["tests"][0]
    assert test["a"] == "ddpg-her-mgr" and test["paired"] and test["pairs"] == 9
    assert test["p_value"] == pytest.approx(1 / 512)
