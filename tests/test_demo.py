"""The demo trains its arms from shipped primitives and prints them side by side with a line on
what they show (here on the smoke budget, with the test session's primitive library standing in
for the shipped one), from a relative results folder as its default is."""

from __future__ import annotations

from pathlib import Path

import pytest

from dmfbench.cli.demo import ARMS, Arm, conclusion, plan, table
from dmfbench.cli.demo import arms as demo_arms
from dmfbench.experiments.backends import LocalBackend
from dmfbench.experiments.grid import run_grid
from dmfbench.experiments.rundir import RunFolder

from .conftest import TINY


@pytest.mark.slow
def test_demo_from_shipped_primitives_into_a_relative_folder(
        library: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    out = Path("results/demo")  # relative, as the command's default
    jobs = plan(out, source=library, profile="smoke", overrides=[*TINY, "checkpoints=1,2"])
    assert sum(j.copy_from is not None for j in jobs) == 3  # p1-p3 found, none to train
    result = demo_arms(run_grid(jobs, LocalBackend(2), retries=0))
    assert [a.outcome for a in result] == ["done"] * len(ARMS)
    # Each run's record is where the grid looks for it, not nested under its own folder.
    assert all(RunFolder(a.folder).is_complete() for a in result)
    assert not list(tmp_path.glob("results/demo/*/results"))
    text = table(result)
    # Titles a reader understands (here with the tiny budget's options after them).
    assert "| DMF-3 + MGR, " in text and "critic from p1" in text and "critic only" in text
    assert "dmf_critic_init" not in text and "tl_transfer" not in text
    assert text.count("\n") == 2 + len(ARMS)
    assert conclusion(result).startswith("At ")
    # The primitives were copied, not retrained: the library's files, byte for byte.
    copied = sorted(out.glob("primitives/push/*/*/model.safetensors"))
    assert len(copied) == 3
    for path in copied:
        assert path.read_bytes() == (library / path.relative_to(out)).read_bytes()


def test_demo_without_shipped_primitives_says_how_to_get_them(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="dmfbench primitives train"):
        plan(tmp_path / "demo", source=tmp_path / "nothing", profile="smoke",
             overrides=[*TINY, "checkpoints=1,2"])


def _arm(tmp_path: Path, title: str, success: float, critic: bool) -> Arm:
    """An arm whose one checkpoint row says ``success`` (a real checkpoints.csv)."""
    folder = tmp_path / title.replace(" ", "_")
    folder.mkdir()
    (folder / "checkpoints.csv").write_text(
        "label,env_steps,success_rate,sparse_return,mgr_return,eval_episodes\n"
        f"10,5000,{success},-40.0,-10.0,50\n")
    return Arm(title, folder, "done", critic)


def test_the_conclusion_is_computed_from_the_numbers(tmp_path: Path) -> None:
    """The line names which arms start near TL and which near scratch, and says the high ones
    carry p1's critic only when they do; with no separation it says so."""
    arms = [_arm(tmp_path, "scratch", 0.02, False), _arm(tmp_path, "paper DMF", 0.04, False),
            _arm(tmp_path, "DMF critic", 0.88, True), _arm(tmp_path, "TL", 0.94, True)]
    line = conclusion(arms)
    assert "1 of 2 arms start near TL from p1 (0.94): DMF critic (0.88)" in line
    assert "near scratch from scratch (0.02): paper DMF (0.04)" in line
    assert "exactly those that carry p1's critic" in line
    flat = [_arm(tmp_path, "s2", 0.10, False), _arm(tmp_path, "d2", 0.12, True),
            _arm(tmp_path, "t2", 0.20, True)]
    assert "have not separated" in conclusion(flat)
