"""The report: Table I regenerated beside the paper's (``tables``: in its layout, the long way
and seed by seed), the verdicts, the aggregate IQM, every arm against its references
(``comparisons``), the curves (``figures``) and the compute (``compute``), written into one
folder. Reads results only; the same results give the same report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from dmfbench.analysis.best_transfer import best_transfer_markdown, fusion_against_best_transfer
from dmfbench.analysis.comparisons import arm_comparisons, arms_markdown
from dmfbench.analysis.compute import compute_markdown, compute_table
from dmfbench.analysis.display import (
    fmt,
    md_text,
    method_order,
    p_text,
    paper_table,
    seeds_text,
)
from dmfbench.analysis.figures import FIGURES, FigureData, figure_links, remove_figures
from dmfbench.analysis.results import (
    ResultsError,
    load_results,
    method_budgets,
    primitive_records,
    select,
)
from dmfbench.analysis.stats import (
    ALPHA,
    probability_of_improvement,
    stratified_iqm_ci,
)
from dmfbench.analysis.tables import (
    beside_paper_markdown,
    cell_statistics,
    checkpoint_titles,
    claim_envs,
    compare_with_paper,
    first_last_markdown,
    per_seed_markdown,
    seeds_markdown,
    table_envs,
    table_latex,
    table_markdown,
)
from dmfbench.analysis.transfer_metrics import (
    THRESHOLDS,
    time_to_threshold,
    time_to_threshold_markdown,
    transfer_metrics,
    transfer_metrics_markdown,
)
from dmfbench.analysis.verdicts import (
    CONTRADICTED,
    NO_DATA,
    NO_DIFFERENCE,
    NON_INFERIORITY_MARGIN,
    NOT_SUPPORTED,
    SUPPORTED,
    Verdict,
    judge,
)
from dmfbench.envs import task_title
from dmfbench.experiments.provenance import cpu_label
from dmfbench.experiments.rundir import CONFIG, refuse_inside_run
from dmfbench.experiments.transfer import matrix_markdown
from dmfbench.rl.methods import TABLE_METHODS
from dmfbench.safe_io import atomic_write_text, make_dir


def _seed_scores(frame: pd.DataFrame, method: str, label: int | None = None,
                 value: str = "success_rate") -> dict[tuple[str, str], np.ndarray]:
    """Per cell, one score per seed: at checkpoint ``label``, or the mean over checkpoints."""
    rows = frame[frame.method == method]
    if label is not None:
        rows = rows[rows.label == label]
    scores = rows.groupby(["task", "env", "seed"])[value].mean().reset_index()
    return {(t, e): g[value].to_numpy() for (t, e), g in scores.groupby(["task", "env"])}


def aggregate(frame: pd.DataFrame, label: int) -> pd.DataFrame:
    """Per method: IQM of success over cells and seeds at ``label``, stratified bootstrap CI."""
    rows = []
    for method in method_order(sorted(frame.method.unique())):
        cells = _seed_scores(frame, method, label)
        point, low, high = stratified_iqm_ci(list(cells.values()))
        rows.append({"method": method, "cells": len(cells),
                     "seeds": int(min((len(v) for v in cells.values()), default=0)),
                     "iqm": point, "ci_low": low, "ci_high": high})
    return pd.DataFrame(rows)


def improvement_probabilities(frame: pd.DataFrame, label: int,
                              reference: str = "dmf3-mgr") -> pd.DataFrame:
    """P(``reference`` > other) at ``label``, averaged over the cells both have."""
    ref = _seed_scores(frame, reference, label)
    rows = []
    for method in method_order(sorted(frame.method.unique())):
        if method == reference or not ref:
            continue
        other = _seed_scores(frame, method, label)
        common = sorted(set(ref) & set(other))
        rows.append({"reference": reference, "method": method, "cells": len(common),
                     "probability": probability_of_improvement([ref[c] for c in common],
                                                               [other[c] for c in common])})
    return pd.DataFrame(rows)


@dataclass
class Report:
    """What ``write_report`` produced."""

    profile: str
    table_markdown: str  # Table I in the paper's layout
    beside_paper: str  # every arm of each cell, the paper's value in brackets
    verdicts: list[Verdict]
    files: list[Path]
    skipped: list[tuple[str, str]]


def _markdown_frame(frame: pd.DataFrame) -> str:
    cols = list(frame.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(
            fmt(v) if isinstance(v, float) else ("–" if v is None or v is pd.NA else str(v))
            for v in row)
            + " |")
    return "\n".join(lines) + "\n"


def _float_text(value: float) -> str:
    """6 significant digits that always read back as a float (``0.0``, never ``0``)."""
    text = f"{value:.6g}"
    return text if any(c in text for c in ".enai") else f"{text}.0"


def _verdict_line(v: Verdict) -> str:
    return f"- **{v.status}** ({task_title(v.task)}) — {v.claim}: {v.evidence}"


def verdicts_markdown(verdicts: list[Verdict]) -> str:
    """One short line a verdict: its status and, where it was tested, the weakest of its
    comparisons (the largest p: an intersection-union test stands or falls with it); where
    data are missing, what is missing. ``verdicts.json`` and report.md hold every number."""
    lines = []
    for v in verdicts:
        head = f"- **{v.status}** ({task_title(v.task)}) {v.claim}"
        if not v.tests or v.status == NO_DATA:  # what is missing, or why it cannot decide
            lines.append(f"{head}: {v.evidence}")
            continue
        # The weakest: a comparison that fails before any that holds, then the largest p.
        weakest = max(v.tests, key=lambda t: (not t.significant, t.p_value, -t.difference))
        won = sum(t.significant for t in v.tests)
        interval = (f" [{weakest.ci_low:+.2f}, {weakest.ci_high:+.2f}]"
                    if np.isfinite(weakest.ci_low) else "")
        judged = (f"non-inferior by the margin -{NON_INFERIORITY_MARGIN}: "
                  f"{'yes' if weakest.significant else 'no'}"
                  if weakest.kind == "non-inferiority" else p_text(weakest.p_value))
        text = (f"{won} of {len(v.tests)} comparisons hold at {v.alpha}; the weakest, "
                f"`{weakest.a}` - `{weakest.b}` at {weakest.where}: "
                f"{weakest.difference:+.2f}{interval}, {judged}")
        if v.status == NO_DIFFERENCE:
            text = f"every score compared at the floor or equal; {text}"
        if v.opposite is not None:  # contradicted: the reversed comparison that shows it
            o = v.opposite
            text += (f"; the opposite holds, `{o.a}` - `{o.b}` at {o.where}: {o.difference:+.2f} "
                     f"[{o.ci_low:+.2f}, {o.ci_high:+.2f}], "
                     f"{p_text(o.p_value)} (<= {v.opposite_alpha:.3g})")
        lines.append(f"{head}: {text}")
    return "\n".join(lines) + "\n"


def verdicts_table_markdown(verdicts: list[Verdict]) -> str:
    """The verdicts at a glance: a row per claim, a column per task, each cell its status and
    the seeds behind it (the fewest and most over the claim's cells); ``verdicts.md`` says why.
    A line saying so where nothing was judged (results without a cell of the paper's)."""
    if not verdicts:
        return "No claim of the paper's was judged: these results hold none of its cells.\n"
    tasks = list(dict.fromkeys(v.task for v in verdicts))
    claims = list(dict.fromkeys(v.claim for v in verdicts))
    by_cell = {(v.claim, v.task): v for v in verdicts}
    lines = ["| claim | " + " | ".join(task_title(t) for t in tasks) + " |",
             "|" + "---|" * (1 + len(tasks))]
    for claim in claims:
        cells = []
        for task in tasks:
            v = by_cell.get((claim, task))
            if v is None:
                cells.append("–")
                continue
            seeds = sorted(set(v.seeds_per_cell.values()))
            behind = ("" if not seeds else f" ({seeds[0]} seed{'s' * (seeds[0] != 1)})"
                      if len(seeds) == 1 else f" ({seeds[0]}-{seeds[-1]} seeds)")
            cells.append(f"{v.status}{behind}")
        lines.append(f"| {md_text(claim)} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _check_report_folder(out: Path) -> None:
    """A report is never written into a results folder or a run folder (``-o`` once named the
    folder ``report`` reads: an old command line must not scatter report files among runs)."""

    holds_runs = out.is_dir() and ((out / CONFIG).is_file() or (out / "primitives").is_dir()
                                   or any(out.glob(f"*/{CONFIG}")))
    if holds_runs:
        raise ValueError(f"-o {out}: holds runs, not a report; -o names the folder the report is "
                         f"written into (read a results folder with -r/--results {out})")
    refuse_inside_run(out, "-o")


def write_report(results_dir: Path, out_dir: Path | None = None,
                 profile: str | None = None, figures: bool = True) -> Report:
    """Write the report files for the runs under ``results_dir`` into ``out_dir``; without
    ``figures``, every file but the figures (drawing them is most of a report's time)."""
    if out_dir is not None:
        _check_report_folder(out_dir)  # before reading: a wrong -o costs nothing
    results = load_results(results_dir)
    frame, profile = select(results, profile)
    out = out_dir or results_dir / "report" / profile
    make_dir(out, results_dir)  # a `report` link planted in the results folder is refused
    if not figures:
        remove_figures(out)  # first: one that cannot go stops the report before it writes
    # Checkpoint 0 (the policy before any update) where the records have it: Table I, the
    # per-seed table, the curves and the transfer metrics (its jumpstart) show it; the
    # verdicts, the arm comparisons and the aggregates judge the trained checkpoints.
    start = results.start[results.start.run_id.isin(set(frame.run_id))]
    shown = pd.concat([start, frame], ignore_index=True) if not start.empty else frame
    cells = cell_statistics(shown)
    labels = sorted(int(c) for c in cells.checkpoint.unique())
    trained = [label for label in labels if label != 0]
    methods = [m for m in method_order(sorted(frame.method.unique()))]
    table_methods = [m for m in TABLE_METHODS if m in methods] or methods
    rows = table_envs(frame)
    budgets = method_budgets(frame)
    files: list[Path] = []

    def write(name: str, text: str) -> None:
        path = out / name
        atomic_write_text(path, text)
        files.append(path)

    titles = checkpoint_titles(shown, labels)
    trained_titles = {label: title for label, title in titles.items() if label != 0}
    md_table = table_markdown(cells, table_methods, labels, rows, titles)
    write("table.md", md_table)
    # The paper's checkpoints and the first trained one (where a jump-start shows) with the last.
    beside_paper = beside_paper_markdown(cells, rows, trained_titles)
    write("table_beside_paper.md", beside_paper)
    write("table_per_seed.md", per_seed_markdown(shown, rows, titles))
    write("table_first_last.md", first_last_markdown(cells, rows, trained_titles))
    write("table.tex", table_latex(cells, table_methods, labels, rows))
    write("table.csv", cells.to_csv(index=False, float_format=_float_text))
    comparison = compare_with_paper(cells)
    write("paper_vs_measured.csv", comparison.to_csv(index=False, float_format=_float_text))
    write("paper_vs_measured.md", _markdown_frame(comparison))
    arms = arm_comparisons(frame)
    write("arms.csv", arms.to_csv(index=False, float_format=_float_text))
    # Only where a cell has TL from two or more primitives (a study of fusion against the best).
    against_best = fusion_against_best_transfer(frame, start)
    if len(against_best):
        write("fusion_vs_best_tl.csv", against_best.to_csv(index=False, float_format=_float_text))
        write("fusion_vs_best_tl.md", best_transfer_markdown(against_best))
    metrics = transfer_metrics(shown)
    write("transfer_metrics.csv", metrics.to_csv(index=False, float_format=_float_text))
    metrics_md = transfer_metrics_markdown(metrics)
    write("transfer_metrics.md", metrics_md)
    times = time_to_threshold(shown)
    write("time_to_threshold.csv", times.to_csv(index=False, float_format=_float_text))
    write("time_to_threshold.md", time_to_threshold_markdown(times))
    budget_line = "; ".join(sorted({str(b) for b in budgets.values()}))
    caption = f"profile {profile}, {seeds_text([int(s) for s in frame.seed.unique()])}\n" \
        f"{budget_line}"
    # The first checkpoint shows a jump-start, the last where training ends.
    aggregates = {label: aggregate(frame, label) for label in dict.fromkeys((trained[0],
                                                                             trained[-1]))}
    agg = pd.concat([t.assign(checkpoint=label) for label, t in aggregates.items()],
                    ignore_index=True)[["checkpoint", "method", "cells", "seeds", "iqm", "ci_low",
                                        "ci_high"]]
    pooled = ", ".join(f"{task_title(t)} {e}" for t, e in sorted(set(zip(frame.task, frame.env))))
    figure_data = FigureData(shown, caption, paper_table(), aggregates, pooled)
    if figures:
        for figure in FIGURES:
            files += figure.draw(figure_data, out)
    poi = improvement_probabilities(frame, labels[-1])
    judged = judge(frame, claim_envs(frame))
    write("verdicts.md", verdicts_markdown(judged))
    write("verdicts_table.md", verdicts_table_markdown(judged))
    write("verdicts.json", json.dumps({
        "profile": profile,
        "budgets": {f"{t}/{m}": {"checkpoint_env_steps": dict(b.steps),
                                 "eval_episodes": b.eval_episodes}
                    for (t, m), b in sorted(budgets.items())},
        "verdicts": [v.to_dict() for v in judged]}, indent=2, default=str))

    records = [r for r in results.records.values() if r.get("profile") == profile]
    compute = compute_table(records, primitive_records(results_dir, profile))
    write("compute.md", compute_markdown(compute))
    transfer = matrix_markdown(results_dir)  # the zero-shot matrix of the runs' primitives
    if transfer is not None:
        write("transfer_matrix.md", transfer)
    seeds = sorted({int(s) for s in frame.seed.unique()})
    counts: dict[str, int] = {}
    for record in records:
        counts[str(record.get("code_version"))] = counts.get(str(record.get("code_version")), 0) + 1
    # One version is the protocol (a table from one training code); several are named with
    # their run counts, so a mix is seen at once.
    versions = sorted(counts) if len(counts) <= 1 else [
        f"{v} ({n} run{'s' if n != 1 else ''})" for v, n in sorted(counts.items())]
    dated = max((str(r.get("updated_at", "")) for r in records), default="")
    machines: dict[str, int] = {}
    for record in records:
        cpu = cpu_label(record.get("host"))
        machines[cpu or "not recorded"] = machines.get(cpu or "not recorded", 0) + 1
    distinct = sorted({str(b) for b in budgets.values()})
    header = [
        f"# dmfbench report: profile `{profile}`", "",
        f"- runs: {frame.run_id.nunique()} ({len(methods)} method{'s' if len(methods) != 1 else ''}); "
        f"seeds: {seeds}",
        *(f"- budget of every method: {distinct[0]}" if len(distinct) == 1 else
          "- budgets: " + "; ".join(f"{t} {m}: {b}" for (t, m), b in sorted(budgets.items())),),
        f"- code version{'s' if len(versions) > 1 else ''}: {', '.join(versions)}; "
        f"latest result: {dated}",
        "- machines (CPU, runs): " + "; ".join(
            f"{md_text(cpu)} ({n} run{'s' if n != 1 else ''})" for cpu, n in sorted(
                machines.items())) + (" (records made before runs recorded their CPU: "
                                      "docs/TABLE.md's run log names each grid's machine; "
                                      "float results differ between CPUs)"
                                      if "not recorded" in machines else
                                      " (float results differ between CPUs)"),
    ]
    if profile != "paper":
        header.append(f"- **These numbers come from the `{profile}` profile, a far smaller budget "
                      "than the paper's: they are not comparable with the paper's values.** "
                      "Run `dmfbench reproduce --profile paper --seeds 3` for the paper's budget.")
    if results.skipped:
        header.append(f"- skipped {len(results.skipped)} incomplete or corrupted runs: "
                      + "; ".join(md_text(f"{n} ({why})") for n, why in results.skipped))
    body = [
        "", "## Table I (measured success rate, mean over seeds)", "", md_table,
        "Seeds per cell:", "", seeds_markdown(cells, table_methods, rows),
        "95% Student-t intervals over seeds: `table.csv`; beside the paper's values: "
        "[paper_vs_measured.md](paper_vs_measured.md).", "",
        "Every arm of each cell, the mean over seeds with the paper's value in brackets "
        "(`table_beside_paper.md`; seed by seed: [table_per_seed.md](table_per_seed.md)):", "",
        beside_paper,
        "## Verdicts on the paper's claims (and on dmfbench's variant B, where it ran)", "",
        f"Each verdict is a one-sided permutation test per comparison (seed as the unit, cells "
        f"as strata), supported only when every comparison it needs is significant at "
        f"{judged[0].alpha if judged else 0.05} (false-positive rate at most that); statuses: "
        f"{SUPPORTED}, {CONTRADICTED} (the opposite of one comparison significant at "
        f"{judged[0].alpha if judged else 0.05} over the number of comparisons), "
        f"{NOT_SUPPORTED}, {NO_DIFFERENCE}, {NO_DATA}.", "",
        *[_verdict_line(v) for v in judged], "",
        "In short (`verdicts.md`):", "", verdicts_markdown(judged),
        f"## Aggregate (checkpoint{'s' if len(aggregates) > 1 else ''} "
        + " and ".join(map(str, aggregates)) + ")", "",
        _markdown_frame(agg),
        *figure_links("aggregate", figures),
        "Probability that DMF-3 + MGR improves on each method:", "",
        _markdown_frame(poi) if len(poi) else "(no dmf3-mgr runs)\n", "",
        "## Every arm against scratch, TL and the method it varies", "",
        "Success at the first and last checkpoints; differences of seed means with 95% "
        "intervals and one-sided permutation p-values (arm above the reference), as in "
        "`arms.csv`. One arm's p-value is one test: read many side by side as a screen, not as "
        "verdicts. In one cell with n paired seeds the smallest p-value is 2^-n (0.125 at 3 "
        "seeds, 0.031 at 5): there the interval says more.", "", arms_markdown(arms),
        *([] if not len(against_best) else [
            "## Fusion against TL from the best primitive", "",
            "In each cell with TL from two or more primitives, the TL arm that starts highest "
            "(its source primitive's zero-shot success) is TL from the best primitive; every "
            "fusion arm of the same reward against it on the area under the success curve "
            "(each seed's success averaged over the trained checkpoints), paired by seed, "
            f"one-sided sign-flip p either way, judged as the claims are (supported or "
            f"contradicted at p <= {ALPHA}; `fusion_vs_best_tl.csv`). An arm told a primitive "
            "other than the first had to be told which one is best.", "",
            best_transfer_markdown(against_best)]),
        # What each arm's start owes to its primitives' own skill on the target.
        *([] if transfer is None else ["## Transfer matrix", "", transfer]),
        "## Transfer metrics (Taylor & Stone 2009)", "",
        "Each arm against the from-scratch arm of its reward, seed by seed, over the "
        "checkpoints both have (`transfer_metrics.csv`): jumpstart (success at checkpoint 0, "
        "the policy before any update on the target, over scratch's), the area under the "
        "success curve (success averaged over that span), the transfer ratio (area over "
        "scratch's area, 95% bootstrap interval over paired seeds; it grows without bound as "
        "scratch's area nears 0), the final checkpoint's difference and how many seeds reach "
        f"each of {' and '.join(f'{t:g}' for t in THRESHOLDS)} success, and by when (median). "
        "Differences carry 95% intervals and one-sided permutation p (arm above scratch).", "",
        metrics_md,
        "Each seed's own time to those thresholds, its best and its last success, every arm "
        "(scratch too): `time_to_threshold.md`.", "",
        "## Curves", "", *figure_links("curves", figures),
        "## Compute", "", compute_markdown(compute),
    ]
    write("report.md", "\n".join(header + body))
    return Report(profile, md_table, beside_paper, judged, files, results.skipped)


__all__ = ["Report", "ResultsError", "Verdict", "write_report"]
