"""The committed results regenerate their committed report byte for byte (text files), and every
committed record verifies against its manifest."""

from __future__ import annotations

from pathlib import Path

import pytest

from dmfbench.analysis.report import write_report
from dmfbench.experiments.rundir import RunFolder

ROOT = Path(__file__).parent.parent / "results"
# The shipped results folders (results/<name>/, reported in results/report/<name>/) and the
# profile of their runs: a profile's table, the DMF screen's ablations, the compiled
# learner's learning check, the screen of the paper's DMF given a fair chance, fusion against
# transfer from the best primitive, the pilots (one budget a folder), and the sliding Table I
# at the slide profile's budget (its records land run by run).
SHIPPED = {"quick": "quick", "paper": "paper", "ablations": "quick", "learner-check": "quick",
           "fair-chance": "quick", "fusion-vs-tl": "quick", "shift-pilot": "quick",
           "shift-pilot-300k": "quick", "slide-pilot": "quick", "slide-screen": "quick",
           "slide": "slide"}
TEXT_FILES = ("table.md", "table.tex", "table.csv", "arms.csv", "paper_vs_measured.csv",
              "paper_vs_measured.md", "table_beside_paper.md", "table_per_seed.md",
              "table_first_last.md", "transfer_metrics.md", "transfer_metrics.csv",
              "time_to_threshold.md", "time_to_threshold.csv",
              "verdicts.json",
              "verdicts.md", "verdicts_table.md", "compute.md", "report.md")


def _run_folders(profile: str) -> list[Path]:
    root = ROOT / profile
    return [p for p in root.iterdir() if p.is_dir() and p.name not in ("primitives", "transfer")] \
        if root.is_dir() else []


@pytest.mark.slow
def test_committed_records_verify_and_regenerate_their_report(tmp_path: Path) -> None:
    """Every committed run record verifies, and each profile's records regenerate its committed
    report (the text files) byte for byte. Until a table is committed there is nothing to
    regenerate, and a report without records would be an error."""
    for name, profile in SHIPPED.items():
        folders = _run_folders(name)
        committed = ROOT / "report" / name
        assert committed.is_dir() == bool(folders), f"{name}: records and report go together"
        for folder in folders:
            assert RunFolder(folder).problems() == "", folder
        if not folders:
            continue
        report = write_report(ROOT / name, tmp_path / name, profile=profile)
        assert not report.skipped, report.skipped
        # The transfer matrix where the folder or the shipped library records one for the
        # folder's primitives (transfer/zero_shot.csv).
        extra = ("transfer_matrix.md",) if (tmp_path / name / "transfer_matrix.md").exists() or \
            (committed / "transfer_matrix.md").exists() else ()
        for text in (*TEXT_FILES, *extra):
            assert (tmp_path / name / text).read_text() == (committed / text).read_text(), text


PRIMITIVES = sorted(str(p.parent.relative_to(ROOT))
                    for p in ROOT.glob("*/primitives/*/*/*/manifest.json"))


@pytest.mark.parametrize("folder", PRIMITIVES)
def test_committed_primitives_verify_and_load(folder: str) -> None:
    """Shipped pretrained primitives are intact and load as DMF branches."""
    from dmfbench.rl.training import primitive_weights

    path = ROOT / folder
    assert RunFolder(path).problems(need_model=True) == ""
    branch = primitive_weights(path)
    assert branch.weight.shape[1] == 28 and branch.obs_std.min() > 0


@pytest.mark.parametrize("folder", PRIMITIVES)
def test_committed_primitives_are_where_the_code_looks_for_them(folder: str) -> None:
    """The library's content addresses do not drift: the current code finds each shipped
    primitive under the key it was trained under. One trained before the profile's competence
    rule is found under the recipe without it, and serves the rule exactly when it reached the
    rule's success (the rule would have stopped where it ended)."""
    import dataclasses
    import json

    from dmfbench.experiments.primitives import primitive_dir
    from dmfbench.rl.config import get_profile

    path = ROOT / folder
    record = json.loads((path / "config.json").read_text())
    profile = get_profile(record["profile"])
    root = ROOT / record["profile"]

    def found(config) -> bool:
        return primitive_dir(root, record["task"], record["env"], record["profile"],
                             record["seed"], config) == path

    if record["config"].get("stop_success", 0.0) > 0:  # trained under the competence rule
        assert found(profile)
        return
    assert found(dataclasses.replace(profile, primitive_min_success=0.0, primitive_max_steps=0))
    final = RunFolder(path).rows()[-1].success_rate
    assert found(profile) == (final >= profile.primitive_min_success)
