"""The report from results folders built with known numbers: statistics, tables, verdicts, and
clear messages for empty, partial and mixed results."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from dmfbench.analysis.report import write_report
from dmfbench.analysis.results import ResultsError, load_results
from dmfbench.analysis.stats import mean_ci, stratified_iqm_ci
from dmfbench.analysis.tables import cell_statistics, table_latex
from dmfbench.analysis.verdicts import CONTRADICTED, NO_DATA, NOT_SUPPORTED, SUPPORTED
from dmfbench.cli import app
from dmfbench.experiments.rundir import RunFolder

TARGET_ENVS = ("env-1", "env-2", "env-3")

LABELS = (50, 100, 150, 200)


def make_run(root: Path, task: str, env: str, method: str, seed: int, success: list[float],
             profile: str = "quick", digest: str = "abc12345",
             config: dict | None = None, start: float | None = None) -> Path:
    """A run folder as dmfbench writes it, with the given success at each checkpoint (and at
    checkpoint 0, the policy before any update, when ``start`` is given)."""
    folder = root / f"{task}_{env}_{method}_s{seed}_{profile}_{digest}"
    folder.mkdir(parents=True)
    rows = ["label,env_steps,success_rate,sparse_return,mgr_return,eval_episodes"]
    if start is not None:
        rows.append(f"0,0,{start},{-50 * (1 - start)},{-20 * (1 - start)},20")
    rows += [f"{label},{label * 300},{s},{-50 * (1 - s)},{-20 * (1 - s)},20"
             for label, s in zip(LABELS, success)]
    (folder / "checkpoints.csv").write_text("\n".join(rows) + "\n")
    (folder / "config.json").write_text(json.dumps({
        "run_id": folder.name, "status": "done", "task": task, "env": env, "method": method,
        "seed": seed, "profile": profile, "config_digest": digest,
        "config": {"checkpoints": list(LABELS), **(config or {})}, "code_version": "test",
        "updated_at": "2026-01-01T00:00:00+00:00"}))
    RunFolder(folder).write_manifest()  # finished: dmfbench writes the manifest last
    return folder


def grid(root: Path, levels: dict[str, float], seeds: int = 3, noise: float = 0.02) -> None:
    """Every Table I cell for each method, success rising to ``levels[method]``."""
    rng = np.random.default_rng(0)
    for task in ("push", "slide"):
        for env in TARGET_ENVS:
            for method, level in levels.items():
                for seed in range(seeds):
                    curve = [level * f + rng.normal(0, noise) for f in (0.4, 0.7, 0.9, 1.0)]
                    make_run(root, task, env, method, seed, [float(np.clip(c, 0, 1))
                                                             for c in curve])


@pytest.mark.slow
def test_numbers_equal_a_direct_pandas_computation(tmp_path: Path) -> None:
    grid(tmp_path, {"ddpg-her": 0.4, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7, "dmf3-mgr": 0.8})
    write_report(tmp_path, tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "table.csv")
    frame = load_results(tmp_path).frame
    direct = frame.groupby(["task", "env", "method", "label"]).success_rate.mean().reset_index()
    merged = table.merge(direct, left_on=["task", "env", "method", "checkpoint"],
                         right_on=["task", "env", "method", "label"])
    assert len(merged) == 2 * 3 * 4 * 4
    np.testing.assert_allclose(merged["mean"], merged["success_rate"], atol=1e-5)  # 6 digits
    assert (merged.seeds == 3).all()
    assert (merged.ci_low <= merged["mean"] + 1e-12).all()
    assert (merged["mean"] <= merged.ci_high + 1e-12).all()
    assert set(table.env_steps) == {15000, 30000, 45000, 60000}
    versus = pd.read_csv(tmp_path / "out" / "paper_vs_measured.csv")
    assert len(versus) == 96 and versus.paper.notna().all()
    np.testing.assert_allclose(versus["difference"], versus["mean"] - versus["paper"], atol=1e-5)
    report = (tmp_path / "out" / "report.md").read_text()
    assert "profile `quick`" in report and "not comparable" in report
    for name in ("curves_success_rate.png", "curves_success_rate.svg", "aggregate_iqm.png",
                 "table.tex", "table.md"):
        assert (tmp_path / "out" / name).stat().st_size > 0
    # Every figure of the list is drawn and linked from report.md, in its section.
    from dmfbench.analysis.figures import FIGURES

    for figure in FIGURES:
        for suffix in ("png", "svg"):
            assert (tmp_path / "out" / f"{figure.stem}.{suffix}").stat().st_size > 0
        assert f"![{figure.alt}]({figure.stem}.png)" in report
    assert "![every seed at the last checkpoint](seeds_last.png)" in \
        report.split("## Curves", 1)[1]


@pytest.mark.slow
def test_same_results_same_report(tmp_path: Path) -> None:
    grid(tmp_path, {"ddpg-her": 0.4, "dmf3-mgr": 0.8}, seeds=2)
    write_report(tmp_path, tmp_path / "a", figures=False)
    write_report(tmp_path, tmp_path / "b", figures=False)
    for name in ("table.csv", "paper_vs_measured.csv", "report.md", "verdicts.json"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()


@pytest.mark.slow
def test_a_report_without_figures_is_the_same_report_less_its_figures(tmp_path: Path) -> None:
    from dmfbench.analysis.figures import FIGURES

    grid(tmp_path, {"ddpg-her": 0.4, "dmf3-mgr": 0.8}, seeds=2)
    write_report(tmp_path, tmp_path / "with")
    without = CliRunner().invoke(app, ["report", "-r", str(tmp_path), "-o",
                                       str(tmp_path / "without"), "--no-figures"])
    assert without.exit_code == 0, without.output
    drawn = {f"{figure.stem}.{suffix}" for figure in FIGURES for suffix in ("png", "svg")}
    with_files = {p.name for p in (tmp_path / "with").iterdir()}
    assert drawn <= with_files
    assert {p.name for p in (tmp_path / "without").iterdir()} == with_files - drawn
    for name in with_files - drawn - {"report.md"}:
        assert (tmp_path / "with" / name).read_bytes() == \
            (tmp_path / "without" / name).read_bytes(), name
    # report.md says where the figures would be, instead of linking files that are not there.
    lines = [ln for ln in (tmp_path / "with" / "report.md").read_text().splitlines() if ln]
    said = [ln for ln in (tmp_path / "without" / "report.md").read_text().splitlines() if ln]
    assert [ln for ln in lines if not ln.startswith("![")] == \
        [ln for ln in said if "not drawn" not in ln] and sum("not drawn" in ln for ln in said) == 2
    # Written over a report with figures, it leaves none of the old ones beside its tables.
    again = CliRunner().invoke(app, ["report", "-r", str(tmp_path), "-o", str(tmp_path / "with"),
                                     "--no-figures"])
    assert again.exit_code == 0, again.output
    assert not drawn & {p.name for p in (tmp_path / "with").iterdir()}
    # A folder where a figure would be: a one-line error, and nothing written beside it.
    (tmp_path / "blocked" / "seeds_last.svg").mkdir(parents=True)
    blocked = CliRunner().invoke(app, ["report", "-r", str(tmp_path), "-o",
                                       str(tmp_path / "blocked"), "--no-figures"])
    assert blocked.exit_code == 2 and "cannot remove the earlier report's figure" in \
        blocked.output.strip().splitlines()[-1], blocked.output
    assert [p.name for p in (tmp_path / "blocked").iterdir()] == ["seeds_last.svg"]


def test_a_curve_gets_its_band_from_three_seeds_and_the_caption_says_where_one_has_none(
        tmp_path: Path) -> None:
    import matplotlib

    from dmfbench.analysis.figures import plot_curves

    runs = tmp_path / "runs"
    for seed in range(3):
        make_run(runs, "push", "env-1", "ddpg-her", seed, [0.1, 0.2 + 0.1 * seed, 0.4, 0.5])
    for seed in range(2):
        make_run(runs, "push", "env-1", "dmf3-mgr", seed, [0.2, 0.4 - 0.2 * seed, 0.6, 0.7])

    def drawn() -> str:
        out = tmp_path / "out"
        out.mkdir(exist_ok=True)
        with matplotlib.rc_context({"svg.fonttype": "none"}):  # the caption as text
            plot_curves(load_results(runs).frame, out, "success_rate", "success rate", "cap")
        return (out / "curves_success_rate.svg").read_text()

    # The 2-seed arm's interval would be its mean +- 12.7 standard errors: no band, and the
    # caption says why; the 3-seed arm keeps its band.
    svg = drawn()
    assert svg.count('id="FillBetweenPolyCollection_') == 1
    assert "drawn from 3 seeds" in svg and "12.7 standard" in svg
    make_run(runs, "push", "env-1", "dmf3-mgr", 2, [0.2, 0.3, 0.6, 0.7])
    svg = drawn()
    assert svg.count('id="FillBetweenPolyCollection_') == 2
    assert "drawn from" not in svg


def test_ci_contains_mean_and_shrinks_with_more_seeds() -> None:
    rng = np.random.default_rng(1)
    widths = []
    for repeats in (1, 4, 33):
        values = np.tile([0.3, 0.5, 0.7], repeats)  # the same spread, more seeds
        mean, low, high = mean_ci(values)
        assert low <= mean <= high
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2]
    cells = [rng.normal(m, 0.05, size=10) for m in (0.2, 0.5, 0.8)]
    point, low, high = stratified_iqm_ci(cells)
    assert low <= point <= high
    assert np.isnan(mean_ci([0.3])[1])


def _status(tmp_path: Path, levels: dict[str, float], seeds: int = 3
            ) -> dict[tuple[str, str], str]:
    grid(tmp_path, levels, seeds=seeds, noise=0.0)
    report = write_report(tmp_path, tmp_path / "out", figures=False)
    return {(v.task, v.claim[:3]): v.status for v in report.verdicts}


EXPECTED_CLAIMS = {("push", c) for c in ("(1)", "(2)", "(3)", "(4)")} | {
    ("slide", c) for c in ("(1)", "(2)", "(3)")}


@pytest.mark.slow
def test_verdicts_supported(tmp_path: Path) -> None:
    # 5 seeds: claim (4) names one cell, where 3 seeds cannot reach p <= 0.05 (1/8 at best).
    status = _status(tmp_path, {"ddpg-her": 0.3, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7,
                                "dmf3-mgr": 0.8, "dmf2": 0.6, "dmf3": 0.65, "tl": 0.4}, seeds=5)
    assert set(status) == EXPECTED_CLAIMS
    assert set(status.values()) == {SUPPORTED}
    # 15 seed pairs are sampled, not enumerated: p reaches 1/10,001, written as such, never 0.
    mgr = next(line for line in (tmp_path / "out" / "verdicts.md").read_text().splitlines()
               if "(Push) (2)" in line)
    assert mgr.endswith("p < 0.001") and "p = 0.000" not in mgr


@pytest.mark.slow
def test_verdicts_in_short_name_the_weakest_comparison(tmp_path: Path) -> None:
    _status(tmp_path, {"ddpg-her": 0.3, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7, "dmf3-mgr": 0.8},
            seeds=3)
    lines = (tmp_path / "out" / "verdicts.md").read_text().splitlines()
    mgr = next(line for line in lines if "(Push) (2)" in line)
    assert mgr.startswith("- **supported** (Push) (2) MGR improves DDPG-HER")
    assert "1 of 1 comparisons hold at 0.05; the weakest, `ddpg-her-mgr` - `ddpg-her` " \
        "at the area under the curve: +0.1" in mgr
    fig5 = next(line for line in lines if "(Push) (4)" in line)
    assert fig5.startswith("- **not enough data**") and "dmf3 lacks env-1" in fig5
    # Tested but undecidable (one cell of three seeds): it says why, not a "weakest" comparison.
    for seed in range(3):
        for method, level in (("dmf3", 0.9), ("tl", 0.5)):  # ddpg-her's runs are the grid's
            make_run(tmp_path, "push", "env-1", method, seed, [level] * 4)
    write_report(tmp_path, tmp_path / "out", figures=False)
    fig5 = next(line for line in (tmp_path / "out" / "verdicts.md").read_text().splitlines()
                if "(Push) (4)" in line)
    assert fig5.startswith("- **not enough data**") and "cannot reach p <= 0.05" in fig5
    assert "(smallest p 0.125); need more seeds (5 seed pairs over the cells compared)" in fig5


@pytest.mark.slow
def test_verdicts_contradicted(tmp_path: Path) -> None:
    # Every claim reversed (seeds identical, so each reversal is as significant as 5 seeds allow).
    status = _status(tmp_path, {"ddpg-her": 0.6, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7,
                                "dmf3-mgr": 0.55, "dmf2": 0.2, "dmf3": 0.2, "tl": 0.4}, seeds=5)
    assert set(status) == EXPECTED_CLAIMS
    # Claim (4)'s four comparisons in one cell: 5 seeds reach p = 1/32 at best, above
    # 0.05 / 4, so its reversal is not shown; it stays not supported.
    assert {k: v for k, v in status.items() if k[1] != "(4)"} == {
        k: CONTRADICTED for k in EXPECTED_CLAIMS if k[1] != "(4)"}
    assert status[("push", "(4)")] == NOT_SUPPORTED
    lines = (tmp_path / "out" / "verdicts.md").read_text().splitlines()
    mgr = next(line for line in lines if "(Push) (2)" in line)
    assert mgr.startswith("- **contradicted** (Push) (2)")
    assert "the opposite holds, `ddpg-her` - `ddpg-her-mgr` at the area under the curve: +0.08" \
        in mgr and "p < 0.001 (<= 0.05)" in mgr


@pytest.mark.slow
def test_verdicts_not_enough_data(tmp_path: Path) -> None:
    status = _status(tmp_path, {"ddpg-her": 0.3, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7,
                                "dmf3-mgr": 0.8}, seeds=2)
    assert set(status.values()) == {NO_DATA}


def test_latex_table_has_the_papers_rows_and_columns(tmp_path: Path) -> None:
    grid(tmp_path, {"ddpg-her": 0.4, "ddpg-her-mgr": 0.5, "dmf2-mgr": 0.7, "dmf3-mgr": 0.8},
         seeds=1)
    cells = cell_statistics(load_results(tmp_path).frame)
    tex = table_latex(cells, ["ddpg-her", "ddpg-her-mgr", "dmf2-mgr", "dmf3-mgr"], list(LABELS))
    assert r"\toprule" in tex and r"\bottomrule" in tex and r"\midrule" in tex
    for title in ("DDPG-HER", "DDPG-HER + MGR", "DMF-2 + MGR", "DMF-3 + MGR", "Push", "Sliding"):
        assert title in tex
    body = [line for line in tex.splitlines() if "env-" in line]
    assert len(body) == 6
    assert all(line.count("&") == 1 + 16 for line in body)


@pytest.mark.slow
def test_empty_partial_and_mixed_results(tmp_path: Path) -> None:
    with pytest.raises(ResultsError, match="does not exist"):
        write_report(tmp_path / "nowhere")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ResultsError, match="no complete runs"):
        write_report(tmp_path / "empty")
    partial = tmp_path / "partial"
    good = make_run(partial, "push", "env-1", "ddpg-her", 0, [0.1, 0.2, 0.3, 0.4])
    broken = make_run(partial, "push", "env-1", "ddpg-her", 1, [0.1, 0.2, 0.3, 0.4])
    (broken / "checkpoints.csv").write_text("label,env_steps,succ")  # truncated
    corrupt = make_run(partial, "push", "env-1", "ddpg-her", 2, [0.1, 0.2, 0.3, 0.4])
    (corrupt / "config.json").write_text('{"status": "do')
    report = write_report(partial, tmp_path / "out")
    skipped = dict(report.skipped)
    assert set(skipped) == {broken.name, corrupt.name}
    assert "config.json has 14 bytes, the manifest says" in skipped[corrupt.name]
    assert good.name not in skipped
    make_run(partial, "push", "env-1", "ddpg-her", 5, [0.1] * 4, profile="paper")
    with pytest.raises(ResultsError, match="mix profiles paper, quick; choose one"):
        write_report(partial)
    assert write_report(partial, tmp_path / "p", profile="paper").profile == "paper"
    result = CliRunner().invoke(app, ["report", "--results", str(partial)])
    assert result.exit_code == 2 and "--profile" in result.output


def test_a_record_cannot_write_markup_into_the_report(tmp_path: Path) -> None:
    """A results folder can come from anyone: a config text value or a name with Markdown or HTML
    in it makes its run skipped, not a label, and the reason is written as literal text."""
    for seed in range(3):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [0.2] * 4)
    bad = make_run(tmp_path, "push", "env-1", "tl-mgr", 0, [0.5] * 4, digest="ffff0000",
                   config={"tl_source": "p1 | `x` <img src=y>"})
    env = make_run(tmp_path, "push", "env-1_<b>", "ddpg-her", 0, [0.5] * 4)
    report = write_report(tmp_path, tmp_path / "out")
    skipped = dict(report.skipped)
    assert "config.tl_source" in skipped[bad.name] and "may hold only" in skipped[bad.name]
    assert "env 'env-1_<b>' may hold only letters, digits, - and _" in skipped[env.name]
    for name in ("report.md", "table_beside_paper.md", "table_per_seed.md", "verdicts.md"):
        text = (tmp_path / "out" / name).read_text()
        assert "<img" not in text and "<b>" not in text and "`x`" not in text, name
    assert "&lt;img src=y&gt;" in (tmp_path / "out" / "report.md").read_text()


@pytest.mark.slow
def test_reproduce_end_to_end(tmp_path: Path) -> None:
    from .conftest import TINY

    args = ["reproduce", "--tasks", "push", "--envs", "env-1", "--methods",
            "ddpg-her,dmf2-mgr", "--out", str(tmp_path), "--workers", "2"]
    for item in TINY:
        args += ["--set", item]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "Table I" in result.output and "not enough data" in result.output
    assert "NOT comparable" in result.output
    assert (tmp_path / "report" / "smoke" / "report.md").is_file()
    again = CliRunner().invoke(app, args)
    # Both runs are complete, so their primitives are not even planned: two runs skipped.
    assert "0 done, 2 skipped" in again.output


@pytest.mark.slow
def test_ablations_share_a_report_labelled_by_what_differs(tmp_path: Path) -> None:
    for env in TARGET_ENVS:
        for seed in range(3):
            make_run(tmp_path, "push", env, "ddpg-her-mgr", seed, [0.1, 0.3, 0.5, 0.7])
            make_run(tmp_path, "push", env, "ddpg-her-mgr", seed, [0.5, 0.8, 0.9, 0.95],
                     digest="def67890", config={"action_l2": 1.0, "dmf_head": "primitive"})
            make_run(tmp_path, "push", env, "ddpg-her", seed, [0.0, 0.1, 0.1, 0.2])
    report = write_report(tmp_path, tmp_path / "out")
    table = pd.read_csv(tmp_path / "out" / "table.csv")
    # dmf_head is not read by a scratch method: it does not label the ablation.
    assert set(table.method) == {"ddpg-her", "ddpg-her-mgr", "ddpg-her-mgr [action_l2=1]"}
    ablation = table[table.method == "ddpg-her-mgr [action_l2=1]"]
    assert ablation["mean"].max() == pytest.approx(0.95)
    # The verdicts compare the profile's methods only.
    mgr = next(v for v in report.verdicts if v.claim.startswith("(2)"))
    assert mgr.tests[0].difference == pytest.approx(np.mean([0.1, 0.2, 0.4, 0.5]))
    # Every arm against scratch of its reward and against the method it varies.
    arms = pd.read_csv(tmp_path / "out" / "arms.csv")
    row = arms[(arms.env == "env-1") & (arms.arm == "ddpg-her-mgr [action_l2=1]")
               & (arms.checkpoint == 50)].iloc[0]
    assert row.seeds == 3 and row.success == pytest.approx(0.5)
    assert row.vs_scratch == "ddpg-her-mgr" and row.vs_method == "ddpg-her-mgr"
    assert row.vs_scratch_diff == pytest.approx(0.4) and row.vs_scratch_p == pytest.approx(0.125)
    sparse = arms[(arms.arm == "ddpg-her") & (arms.checkpoint == 200)].iloc[0]
    assert sparse.vs_scratch != sparse.vs_scratch  # it is the sparse reward's scratch arm: NaN
    assert set(arms.checkpoint) == {50, 200}
    text = (tmp_path / "out" / "report.md").read_text()
    assert "| ddpg-her-mgr [action_l2=1] | 50 | 3 | 0.50 [" in text and "p = 0.125" in text



@pytest.mark.slow
@pytest.mark.parametrize("seeds", [1, 3])
def test_csv_dtypes_are_stable(tmp_path: Path, seeds: int) -> None:
    grid(tmp_path, {"ddpg-her": 0.0, "ddpg-her-mgr": 0.0}, seeds=seeds, noise=0.0)
    write_report(tmp_path, tmp_path / "out", figures=False)
    table = pd.read_csv(tmp_path / "out" / "table.csv")
    for column in ("mean", "ci_low", "ci_high"):
        assert table[column].dtype == np.float64, column
    assert table["seeds"].dtype == np.int64 and table["env_steps"].dtype == np.int64
    versus = pd.read_csv(tmp_path / "out" / "paper_vs_measured.csv")  # pandas' defaults
    assert set(versus.paper_in_ci) <= {"yes", "no", "no interval"}
    assert pd.api.types.is_string_dtype(versus.paper_in_ci)  # whether or not any CI exists
    # Cells without runs have no budget; the others stay whole env steps (never "15000.0").
    budgets = [line.rsplit(",", 1)[1] for line in
               (tmp_path / "out" / "paper_vs_measured.csv").read_text().splitlines()[1:]]
    assert "" in budgets and all(b == "" or b.isdigit() for b in budgets)


@pytest.mark.slow
def test_a_users_target_variant_joins_the_table_not_the_claims(tmp_path: Path) -> None:
    from dmfbench.envs import get_variant, register_variant

    register_variant(dataclasses.replace(get_variant("push", "env-1"), name="test-extra"),
                     replace=True)
    grid(tmp_path, {"ddpg-her": 0.3, "ddpg-her-mgr": 0.5}, seeds=3, noise=0.0)
    for seed in range(3):
        make_run(tmp_path, "push", "test-extra", "ddpg-her", seed, [0.1] * 4)
    report = write_report(tmp_path, tmp_path / "out", figures=False)
    assert "| Push | test-extra |" in report.table_markdown
    mgr = next(v for v in report.verdicts if v.claim.startswith("(2)") and v.task == "push")
    assert mgr.status == SUPPORTED and mgr.cells == ["push/env-1", "push/env-2", "push/env-3"]


def test_the_long_table_shows_every_arm_beside_the_papers_value(tmp_path: Path) -> None:
    """One row per env and arm: Table I's methods always (an unmeasured one with its paper value
    and 0 seeds), any other arm measured there after them; mean over seeds, paper in brackets."""
    for seed, success in enumerate((0.2, 0.4)):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [success] * 4)
        make_run(tmp_path, "push", "env-1", "dmf3-mgr", seed, [0.9] * 4, digest="def45678",
                 config={"dmf_critic_init": "primitive"})
    write_report(tmp_path, tmp_path / "out", figures=False)
    lines = (tmp_path / "out" / "table_beside_paper.md").read_text().splitlines()
    assert lines[0] == ("| Push | arm | seeds | 50 (15k steps) | 100 (30k steps) | "
                        "150 (45k steps) | 200 (60k steps) |")
    rows = [line for line in lines if line.startswith("| env-1 |")]
    assert rows[0] == ("| env-1 | `ddpg-her` | 0 | – (0.141) | – (0.458) | – (0.597) "
                       "| – (0.667) |")
    assert rows[1] == ("| env-1 | `ddpg-her-mgr` | 2 | 0.30 (0.608) | 0.30 (0.783) "
                       "| 0.30 (0.844) | 0.30 (0.875) |")
    assert rows[4] == ("| env-1 | `dmf3-mgr [dmf_critic_init=primitive]` | 2 | 0.90 | 0.90 "
                       "| 0.90 | 0.90 |")
    assert [r.split("|")[2].strip() for r in rows] == [
        "`ddpg-her`", "`ddpg-her-mgr`", "`dmf2-mgr`", "`dmf3-mgr`",
        "`dmf3-mgr [dmf_critic_init=primitive]`"]
    assert any(line.startswith("| env-3 | `dmf3-mgr` | 0 | – (0.906)") for line in lines)
    assert not any("Sliding" in line for line in lines)  # no slide runs: no slide table


def test_the_per_seed_table_lists_each_seed_in_order(tmp_path: Path) -> None:
    for seed, success in enumerate((0.2, 0.4, 0.1)):
        make_run(tmp_path, "push", "env-2", "ddpg-her-mgr", seed, [success, 0.5, 0.6, 0.7])
    make_run(tmp_path, "push", "env-2", "dmf3-mgr", 1, [0.9] * 4, digest="def45678")
    write_report(tmp_path, tmp_path / "out", figures=False)
    lines = (tmp_path / "out" / "table_per_seed.md").read_text().splitlines()
    assert lines[0] == "**Push env-2**, seeds 0 / 1 / 2:"
    assert "| `ddpg-her-mgr` | 0.20 / 0.40 / 0.10 | 0.50 / 0.50 / 0.50 |" in lines[4]
    assert lines[5].startswith("| `dmf3-mgr` (seed 1) | 0.90 | 0.90 |")
    assert not any("env-1" in line for line in lines)  # cells with no runs are left out


@pytest.mark.slow
def test_an_arm_missing_seeds_is_compared_on_the_seeds_it_has(tmp_path: Path) -> None:
    """While a screen is under way an arm may have fewer seeds than scratch: it is paired on
    the seeds both have (one pair: no interval), and intervals stay within [-1, 1]."""
    for seed in range(3):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [0.0, 0.1, 0.1, 0.05 * seed])
    make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", 1, [0.9, 0.9, 0.9, 0.95],
             digest="def67890", config={"action_l2": 1.0})
    for seed in range(2):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [0.9, 0.9, 0.9, 1.0 - 0.1 * seed],
                 digest="abc00000", config={"gamma": 0.9})
    write_report(tmp_path, tmp_path / "out", figures=False)
    arms = pd.read_csv(tmp_path / "out" / "arms.csv").set_index(["arm", "checkpoint"])
    one = arms.loc[("ddpg-her-mgr [action_l2=1]", 200)]
    assert one.vs_scratch_seeds == 1 and one.vs_scratch_diff == pytest.approx(0.95 - 0.05)
    assert np.isnan(one.vs_scratch_low) and one.vs_scratch_p == pytest.approx(0.5)
    two = arms.loc[("ddpg-her-mgr [gamma=0.9]", 200)]
    assert two.vs_scratch_seeds == 2 and two.vs_scratch_diff == pytest.approx(0.925)
    assert -1.0 <= two.vs_scratch_low <= two.vs_scratch_high <= 1.0
    text = (tmp_path / "out" / "report.md").read_text()
    assert "one paired seed: no interval" in text and "(2 paired seeds)" in text


def test_one_config_per_cell_not_per_task(tmp_path: Path) -> None:
    """A run's config digest covers its variant, so one method's runs differ in digest from
    cell to cell and report together; two configs under one label in one cell are an error."""
    from dmfbench.analysis.results import ResultsError

    for env, digest in (("env-1", "aaaa0001"), ("env-2", "aaaa0002")):
        for seed in range(2):
            make_run(tmp_path, "push", env, "ddpg-her-mgr", seed, [0.1, 0.2, 0.3, 0.4],
                     digest=digest)
    write_report(tmp_path, tmp_path / "out", figures=False)
    assert "| Push | env-2 | 0.100 |" in (tmp_path / "out" / "table.md").read_text()
    make_run(tmp_path, "push", "env-2", "ddpg-her-mgr", 2, [0.1, 0.2, 0.3, 0.4], digest="bbbb0002")
    with pytest.raises(ResultsError, match=r"ddpg-her-mgr on push env-2 .*aaaa0002, bbbb0002"):
        write_report(tmp_path, tmp_path / "out2", figures=False)


def test_report_names_each_code_version_with_its_runs(tmp_path: Path) -> None:
    """A table should come from one training code: a mix is shown with each version's count."""
    for seed in range(2):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [0.1, 0.2, 0.3, 0.4])
    folder = make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", 2, [0.1, 0.2, 0.3, 0.4])
    record = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps({**record, "code_version": "other"}))
    RunFolder(folder).write_manifest()
    write_report(tmp_path, tmp_path / "out", figures=False)
    text = (tmp_path / "out" / "report.md").read_text()
    assert "- code versions: other (1 run), test (2 runs);" in text


def test_dmf_arms_are_compared_with_transfer_learning(tmp_path: Path) -> None:
    """Item 6's question per cell: DMF against scratch and against TL of the same reward."""
    for seed in range(3):
        make_run(tmp_path, "push", "env-1", "ddpg-her-mgr", seed, [0.0, 0.1, 0.2, 0.3])
        make_run(tmp_path, "push", "env-1", "tl-mgr", seed, [0.8, 0.8, 0.9, 0.9])
        make_run(tmp_path, "push", "env-1", "dmf3-mgr", seed, [0.1, 0.2, 0.3, 0.4 + 0.1 * seed])
    write_report(tmp_path, tmp_path / "out", figures=False)
    arms = pd.read_csv(tmp_path / "out" / "arms.csv").set_index(["arm", "checkpoint"])
    dmf = arms.loc[("dmf3-mgr", 200)]
    assert dmf.vs_transfer == "tl-mgr" and dmf.vs_transfer_seeds == 3
    assert dmf.vs_transfer_diff == pytest.approx(0.5 - 0.9) and dmf.vs_transfer_p == 1.0
    assert dmf.vs_scratch_diff == pytest.approx(0.5 - 0.3)
    assert arms.loc[("tl-mgr", 200)].vs_transfer != arms.loc[("tl-mgr", 200)].vs_transfer  # NaN
    assert "vs TL (DMF arms)" in (tmp_path / "out" / "report.md").read_text()


def test_table_columns_name_the_env_steps_behind_each_checkpoint() -> None:
    import pandas as pd

    from dmfbench.analysis.tables import checkpoint_titles

    frame = pd.DataFrame({"label": [50, 50, 100, 100, 150],
                          "env_steps": [25_000, 25_000, 50_000, 50_100, 1_000_000]})
    # One budget behind a checkpoint: named; two (runs of another epoch_steps): the label alone.
    assert checkpoint_titles(frame, [50, 100, 150]) == {50: "50 (25k steps)", 100: "100",
                                                         150: "150 (1M steps)"}
    from dmfbench.analysis.display import steps_text

    assert [steps_text(n) for n in (999, 12_345, 999_999, 2_500_000)] == ["999", "12.3k", "1M",
                                                                         "2.5M"]


def test_a_budget_of_many_checkpoints_is_said_in_one_line() -> None:
    """A pilot's forty checkpoints are named by their multiple and ends, not one by one; a
    budget whose steps are no multiple of the labels, or a short one, lists every checkpoint."""
    from dmfbench.analysis.results import Budget

    pilot = Budget(steps=((0, 0), *((k, 500 * k) for k in range(50, 2001, 50))),
                   eval_episodes=50)
    assert str(pilot) == ("checkpoint k is k x 500 env steps (40 checkpoints, 50 = 25,000 to "
                          "2000 = 1,000,000); 50 eval episodes")
    table = Budget(steps=((0, 0), (50, 25_000), (100, 50_000)), eval_episodes=50)
    assert str(table) == "env steps at checkpoint 0 = 0, 50 = 25,000, 100 = 50,000; 50 eval episodes"
    uneven = Budget(steps=tuple((k, 500 * k + (k == 80)) for k in range(10, 90, 10)),
                    eval_episodes=10)
    assert str(uneven).startswith("env steps at checkpoint 10 = 5,000, 20 = 10,000, ")


def test_a_p_value_below_0001_is_never_written_as_zero() -> None:
    from dmfbench.analysis.display import p_text

    assert [p_text(p) for p in (0.0125, 0.001, 0.0009999)] == ["p = 0.013", "p = 0.001",
                                                                 "p < 0.001"]
    assert [p_text(p, named=False) for p in (0.5, 1e-4)] == ["0.500", "< 0.001"]


def test_figure_panels_name_the_seeds_behind_them() -> None:
    """A curve panel says which seeds it draws, and how many an arm where arms differ (a table
    still being measured), so a one-seed curve is never read as the caption's three."""
    from dmfbench.analysis.display import seeds_text
    from dmfbench.analysis.figures import _panel_title

    assert [seeds_text(s) for s in ([0], [2, 0, 1], [0, 2, 5], [3, 4])] == [
        "seed 0", "seeds 0-2", "seeds 0, 2, 5", "seeds 3, 4"]
    rows = [("ddpg-her-mgr", s) for s in range(3)] + [("dmf3-mgr", 0)]
    panel = pd.DataFrame(rows, columns=["method", "seed"])
    assert _panel_title(panel, "slide", "env-1") == "Sliding env-1, seeds 0-2 (1-3 an arm)"
    assert _panel_title(panel[panel.method == "dmf3-mgr"], "push", "env-2") == "Push env-2, seed 0"


def test_compare_two_arms_written_as_on_the_command_line(tmp_path: Path) -> None:
    """`dmfbench compare`: an ablation label found from grid-style text, paired on common seeds,
    the JSON equal to the table's numbers; unknown arms are one-line errors listing those
    present."""
    for seed in range(3):
        make_run(tmp_path, "push", "env-1", "tl-mgr", seed, [0.8, 0.8, 0.9, 0.9])
        make_run(tmp_path, "push", "env-1", "dmf3-mgr", seed, [0.1, 0.2, 0.3, 0.4 + 0.1 * seed],
                 digest="b0000000", config={"dmf_critic_init": "primitive"})
    make_run(tmp_path, "push", "env-1", "tl-mgr", 3, [0.0, 0.0, 0.0, 0.0])  # unpaired: left out
    runner = CliRunner()
    result = runner.invoke(app, ["compare", "dmf3-mgr[dmf_critic_init=primitive]", "tl-mgr",
                                 "--results", str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    found = json.loads(result.output)
    assert found["arm"] == "dmf3-mgr [dmf_critic_init=primitive]"
    last = found["rows"][-1]
    assert (last["checkpoint"], last["seeds"], last["seed_list"]) == (200, 3, "0,1,2")
    assert last["diff"] == pytest.approx(0.5 - 0.9) and last["p"] == 1.0
    assert last["reference"] == pytest.approx(0.9) and last["low"] < last["diff"] < last["high"]
    table = runner.invoke(app, ["compare", "dmf3-mgr [dmf_critic_init=primitive]", "tl-mgr",
                                "--results", str(tmp_path)])
    assert table.exit_code == 0 and "-0.40 [" in table.output
    missing = runner.invoke(app, ["compare", "dmf3-mgr", "tl-mgr", "--results", str(tmp_path)])
    assert missing.exit_code != 0
    assert "no complete runs of 'dmf3-mgr'" in missing.output and "present: " in missing.output


def test_compare_an_arm_with_its_rerun_in_another_folder(tmp_path: Path) -> None:
    """`compare A A --reference-results B`: one arm against itself run elsewhere (a rerun on
    another CPU against shipped records), paired by seed, with the seeds that gave identical
    success counted and the rerun's mean set against the reference's 95% interval."""
    shipped, rerun = tmp_path / "shipped", tmp_path / "rerun"
    for seed in range(3):
        make_run(shipped, "push", "env-1", "tl-mgr", seed, [0.8, 0.9, 0.9, 0.9 + 0.02 * seed])
    make_run(rerun, "push", "env-1", "tl-mgr", 0, [0.8, 0.9, 0.9, 0.9])  # to the digit
    make_run(rerun, "push", "env-1", "tl-mgr", 1, [0.8, 0.9, 0.9, 0.5])
    make_run(rerun, "push", "env-1", "ddpg-her-mgr", 0, [0.0, 0.1, 0.5, 0.9])
    runner = CliRunner()
    result = runner.invoke(app, ["compare", "tl-mgr", "tl-mgr", "-r", str(rerun),
                                 "--reference-results", str(shipped), "--json"])
    assert result.exit_code == 0, result.output
    found = json.loads(result.output)
    assert found["reference_results"] == str(shipped)
    first, last = found["rows"][0], found["rows"][-1]
    assert (first["seeds"], first["identical"]) == (2, 2)  # seed 2 has no rerun: left out
    assert (last["seeds"], last["identical"], last["seed_list"]) == (2, 1, "0,1")
    assert last["arm"] == pytest.approx(0.7) and last["reference"] == pytest.approx(0.91)
    assert last["reference_low"] < 0.91 < last["reference_high"]
    table = runner.invoke(app, ["compare", "tl-mgr", "tl-mgr", "-r", str(rerun),
                                "--reference-results", str(shipped)], env={"COLUMNS": "250"})
    assert table.exit_code == 0, table.output
    assert "identical seeds" in table.output and "1 of 2" in table.output
    assert f"from {shipped}" in " ".join(table.output.split())
    last_row = next(line for line in table.output.splitlines() if "200 (" in line)
    # 0.70 lies inside [0.24, 1.00]: two seeds of 20 episodes each make a wide interval.
    assert last_row.rstrip(" │|").endswith("yes")
    # A shipped folder without the arm: the one-line error names that folder.
    missing = runner.invoke(app, ["compare", "ddpg-her-mgr", "ddpg-her-mgr", "-r", str(rerun),
                                  "--reference-results", str(shipped)])
    assert missing.exit_code != 0 and f"no complete runs of 'ddpg-her-mgr' in {shipped}" in \
        " ".join(missing.output.split())


def test_compare_pools_cells_as_the_verdicts_do(tmp_path: Path) -> None:
    """With two cells, `compare` adds a pooled row per checkpoint: the stratified test over both
    cells' paired seeds (2^-6 at most for six positive pairs, below one cell's floor of 2^-3)."""
    for env in ("env-1", "env-2"):
        for seed in range(3):
            make_run(tmp_path, "push", env, "ddpg-her-mgr", seed, [0.0, 0.1, 0.5, 0.9])
            make_run(tmp_path, "push", env, "tl-mgr", seed, [0.8 + 0.05 * seed, 0.9, 0.9, 0.9])
    result = CliRunner().invoke(app, ["compare", "tl-mgr", "ddpg-her-mgr", "--results",
                                      str(tmp_path), "--json"])
    assert result.exit_code == 0, result.output
    rows = pd.DataFrame(json.loads(result.output)["rows"])
    pooled = rows[rows.env == "pooled"].set_index("checkpoint")
    assert list(pooled.index) == [50, 100, 150, 200] and (pooled.cells == 2).all()
    first = pooled.loc[50]
    assert first.seeds == 6 and first["diff"] == pytest.approx(0.85)
    assert first.p == pytest.approx(2.0 ** -6) and first.low < 0.85 < first.high
    one_cell = rows[(rows.env == "env-1") & (rows.checkpoint == 50)].iloc[0]
    assert one_cell.p == pytest.approx(2.0 ** -3)
    assert pooled.loc[200]["diff"] == pytest.approx(0.0) and pooled.loc[200].p == 1.0
    table = CliRunner().invoke(app, ["compare", "tl-mgr", "ddpg-her-mgr", "--results",
                                     str(tmp_path)])
    assert "push pooled" in table.output and "0.016" in table.output


def test_compute_table_sums_recorded_wall_time_per_arm() -> None:
    """The report's Compute section: per arm the runs, env steps, hours (wall times summed) and
    a run's median rate, the primitives on a row of their own, CPUs as the records name them."""
    from dmfbench.analysis.compute import compute_markdown, compute_table

    def record(method: str, steps: int, wall: float, cpu: str | None = None) -> dict:
        return {"method": method, "profile": "quick", "config": {},
                "checkpoint_env_steps": {"50": steps // 2, "200": steps}, "wall_s": wall,
                **({"host": {"cpu": cpu}} if cpu else {})}

    runs = [record("dmf3-mgr", 1000, 10.0, "CPU A"), record("dmf3-mgr", 2000, 40.0),
            record("ddpg-her-mgr", 3000, 20.0, "CPU A")]
    table = compute_table(runs, [record("ddpg-her-mgr", 9000, 3600.0, "CPU B")]).set_index("arm")
    assert list(table.index) == ["ddpg-her-mgr", "dmf3-mgr", "primitives"]
    assert table.loc["dmf3-mgr", "runs"] == 2 and table.loc["dmf3-mgr", "env_steps"] == 3000
    assert table.loc["dmf3-mgr", "hours"] == pytest.approx(50 / 3600)
    assert table.loc["dmf3-mgr", "steps_per_s"] == pytest.approx(75.0)  # median of 100 and 50
    assert table.loc["dmf3-mgr", "cpus"] == "CPU A; not recorded"
    assert table.loc["primitives", "hours"] == pytest.approx(1.0)
    text = compute_markdown(table.reset_index())
    assert "| primitives | 1 | 9,000 | 1.00 | 2 | CPU B |" in text
    assert "In all 4 trainings, 15,000 env steps, 1.0 hours" in text
    # These records name no core: the table says what a model name alone cannot tell.
    assert not table.cores_named.any() and "model name alone" in text
    named = [{**record("ddpg-her", 100, 1.0),
              "host": {"cpu": "AMD EPYC", "cpu_id": "AuthenticAMD family 23 model 49"}}]
    assert "model name alone" not in compute_markdown(compute_table(named, []))


def test_checkpoint_0_is_shown_but_never_judged(tmp_path: Path) -> None:
    """Records with checkpoint 0 put it in Table I, the per-seed table and the jumpstart; the
    verdicts, arm comparisons and first/last table read the trained checkpoints alone."""
    plain, started = tmp_path / "plain", tmp_path / "started"
    for root, with_start in ((plain, False), (started, True)):
        for seed in range(3):
            for method, start, curve in (("ddpg-her-mgr", 0.02, [0.1, 0.5, 0.8, 0.9]),
                                         ("tl-mgr", 0.8, [0.9, 0.9, 0.95, 0.95])):
                make_run(root, "push", "env-1", method, seed, curve,
                         start=start + 0.02 * seed if with_start else None)
    write_report(plain, tmp_path / "r-plain", profile="quick", figures=False)
    write_report(started, tmp_path / "r-started", profile="quick", figures=False)
    per_seed = (tmp_path / "r-started" / "table_per_seed.md").read_text()
    assert "| arm | 0 (start) | 50 (15k steps) |" in per_seed
    assert "| `tl-mgr` | 0.80 / 0.82 / 0.84 | 0.90 / 0.90 / 0.90 |" in per_seed
    assert "0 (start)" in (tmp_path / "r-started" / "table.md").read_text()
    assert "0 (start)" not in (tmp_path / "r-plain" / "table.md").read_text()
    for name in ("verdicts.json", "arms.csv", "table_first_last.md"):
        assert (tmp_path / "r-started" / name).read_text() == \
            (tmp_path / "r-plain" / name).read_text(), name
    metrics = pd.read_csv(tmp_path / "r-started" / "transfer_metrics.csv")
    jump = metrics[metrics.arm == "tl-mgr"].jumpstart_diff.iloc[0]
    assert jump == pytest.approx(0.78)  # its start over scratch's start, seed by seed
    assert pd.read_csv(tmp_path / "r-plain" / "transfer_metrics.csv").jumpstart_diff.isna().all()


def test_every_label_a_report_prints_can_be_asked_for() -> None:
    """A report labels runs of `grid --primitives p2,p1,p3` with `primitives=p2,p1,p3`; `compare`
    takes that label back as written, and a malformed list is refused in one line."""
    from dmfbench.experiments.arms import ablation_label, arm_label
    from dmfbench.rl.config import get_profile

    config = get_profile("quick").to_dict() | {"dmf_critic_init": "primitive"}
    printed = ablation_label({"method": "dmf3-mgr", "profile": "quick", "config": config,
                              "identity": {"primitives": ["p2", "p1", "p3"]}})
    assert printed == "dmf3-mgr [dmf_critic_init=primitive, primitives=p2,p1,p3]"
    assert arm_label("dmf3-mgr[dmf_critic_init=primitive,primitives=p2,p1,p3]", "quick") == printed
    assert arm_label(printed, "quick") == printed
    assert arm_label("dmf3-mgr[dmf_critic_init=primitive]", "quick") == \
        "dmf3-mgr [dmf_critic_init=primitive]"
    with pytest.raises(ValueError, match="primitives=',p1'"):
        arm_label("dmf3-mgr[primitives=,p1]", "quick")
    # A legend names the primitive the arm takes its critic from: the first of those it fuses.
    from dmfbench.analysis.display import arm_title

    assert arm_title(printed) == "DMF-3 + MGR, critic from p2, primitives=p2,p1,p3"
    assert arm_title("dmf3-mgr [dmf_critic_init=primitive]") == "DMF-3 + MGR, critic from p1"


def test_table_one_shows_the_papers_cells_only_for_a_table_grid() -> None:
    """Results holding any of the paper's cells show every one of the tasks they hold (an empty
    cell is a gap to fill); results of other targets alone show only the cells they hold."""
    from dmfbench.analysis.tables import table_envs

    shift = pd.DataFrame({"task": ["push", "push"], "env": ["shift-lemon", "shift-ice"]})
    assert table_envs(shift) == {"push": ["shift-ice", "shift-lemon"]}
    table = pd.DataFrame({"task": ["push", "push"], "env": ["env-1", "shift-ice"]})
    assert table_envs(table) == {"push": ["env-1", "env-2", "env-3", "shift-ice"]}
    # A grid of one task (the sliding half's) leaves the other task out, not as gaps.
    slide = pd.DataFrame({"task": ["slide"], "env": ["env-1"]})
    assert table_envs(slide) == {"slide": ["env-1", "env-2", "env-3"]}
    both = pd.DataFrame({"task": ["slide", "push"], "env": ["env-1", "env-2"]})
    assert table_envs(both) == {"push": ["env-1", "env-2", "env-3"],
                                "slide": ["env-1", "env-2", "env-3"]}


def test_the_verdicts_table_gives_each_claim_and_task_its_status_and_seeds() -> None:
    """A row per claim, a column per task in the order judged, each cell the status and the
    seeds behind it (one count, or the fewest and most over the claim's cells); a claim not
    judged on a task is a dash, and the claim's text is escaped as Markdown."""
    from dmfbench.analysis.report import verdicts_table_markdown
    from dmfbench.analysis.verdicts import Verdict

    table = verdicts_table_markdown([
        Verdict("(1) DMF | above", "push", SUPPORTED, "", seeds_per_cell={"a": 3, "b": 3}),
        Verdict("(1) DMF | above", "slide", NO_DATA, "", seeds_per_cell={"a": 0, "b": 2}),
        Verdict("(2) MGR", "push", NOT_SUPPORTED, "", seeds_per_cell={"a": 1})])
    assert table.splitlines() == [
        "| claim | Push | Sliding |", "|---|---|---|",
        f"| (1) DMF \\| above | {SUPPORTED} (3 seeds) | {NO_DATA} (0-2 seeds) |",
        f"| (2) MGR | {NOT_SUPPORTED} (1 seed) | – |"]
    assert "No claim" in verdicts_table_markdown([])
