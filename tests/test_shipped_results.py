"""The committed results regenerate their committed report byte for byte (text files), and every
committed record verifies against its manifest."""

from __future__ import annotations

from pathlib import Path

import pytest

from dmfbench.report import write_report
from dmfbench.rundir import RunFolder

ROOT = Path(__file__).parent.parent / "results"
# Profiles whose records and report are committed (results/<profile>/, results/report/<profile>/).
SHIPPED = [p for p in ("quick", "paper") if (ROOT / p).is_dir() and (ROOT / "report" / p).is_dir()]
TEXT_FILES = ("table.md", "table.tex", "table.csv", "paper_vs_measured.csv",
              "paper_vs_measured.md", "verdicts.json", "report.md")


@pytest.mark.parametrize("profile", SHIPPED)
def test_committed_report_regenerates_byte_identical(profile: str, tmp_path: Path) -> None:
    records = ROOT / profile
    committed = ROOT / "report" / profile
    report = write_report(records, tmp_path, profile=profile)
    assert not report.skipped, report.skipped
    for name in TEXT_FILES:
        assert (tmp_path / name).read_text() == (committed / name).read_text(), name


@pytest.mark.parametrize("profile", SHIPPED)
def test_committed_records_verify(profile: str) -> None:
    folders = [p for p in (ROOT / profile).iterdir() if p.is_dir() and p.name != "primitives"]
    assert folders
    for folder in folders:
        assert RunFolder(folder).problems() == "", folder


PRIMITIVES = sorted(str(p.parent.relative_to(ROOT))
                    for p in ROOT.glob("*/primitives/*/*/*/manifest.json"))


@pytest.mark.parametrize("folder", PRIMITIVES)
def test_committed_primitives_verify_and_load(folder: str) -> None:
    """Shipped pretrained primitives are intact and load as DMF branches."""
    from dmfbench.training import primitive_weights

    path = ROOT / folder
    assert RunFolder(path).problems(need_model=True) == ""
    branch = primitive_weights(path)
    assert branch.weight.shape[1] == 28 and branch.obs_std.min() > 0
