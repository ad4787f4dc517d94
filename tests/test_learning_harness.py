"""The learning-curve harness (``benchmarks/learning.py``) on a tiny real budget."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest

from .conftest import TINY

HARNESS = Path(__file__).parent.parent / "benchmarks" / "learning.py"


def load_harness() -> ModuleType:
    """Import the script as a module (benchmarks/ is not a package)."""
    spec = importlib.util.spec_from_file_location("learning_harness", HARNESS)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # so --workers > 1 can pickle run_seed
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_curves_per_seed_resume_and_replot(tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    harness = load_harness()
    # The harness sets epoch_steps, checkpoints and eval_episodes itself; the rest keeps it tiny.
    tiny = [o for o in TINY if not o.startswith(("epoch_steps", "eval_episodes"))]
    args = ["--method", "ddpg-her", "--task", "push", "--env", "p1", "--seeds", "0", "1",
            "--steps", "200", "--every", "100", "--eval-episodes", "2", "--profile", "smoke",
            "--results", str(tmp_path / "results"), "--out", str(tmp_path / "out"),
            *(arg for item in tiny for arg in ("--set", item))]
    assert harness.main(args) == 0
    name = harness.output_name("ddpg-her", "push", "p1", tiny)
    assert name.startswith("ddpg-her_push_p1_primitive_steps-400_") and "net_arch-32-32" in name
    curves = pd.read_csv(tmp_path / "out" / f"{name}.csv")
    # One row per seed and checkpoint, at the env steps asked for.
    assert sorted(curves.seed.unique()) == [0, 1]
    # Checkpoint 0 (the initial policy) first.
    assert curves.groupby("seed").env_steps.apply(list).tolist() == [[0, 100, 200], [0, 100, 200]]
    assert curves.success_rate.between(0, 1).all()
    summary = (tmp_path / "out" / f"{name}_summary.md").read_text().splitlines()
    assert len(summary) == 2 + 2 and summary[2].startswith("| 0 |")
    assert "success @ 200 |" in summary[0]  # --steps is one of the marks
    assert (tmp_path / "out" / f"{name}.png").stat().st_size > 0

    # A second call resumes the finished runs (nothing retrained: same curves), and
    # --no-train plots what the folders hold, giving the same curves.
    assert harness.main(args) == 0
    again = pd.read_csv(tmp_path / "out" / f"{name}.csv")
    # (wall_s is stored to the millisecond, so a reread run differs below that.)
    pd.testing.assert_frame_equal(curves, again, check_exact=False, atol=1e-3)
    assert harness.main([*args, "--no-train"]) == 0
    pd.testing.assert_frame_equal(curves, pd.read_csv(tmp_path / "out" / f"{name}.csv"),
                                  check_exact=False, atol=1e-3)
    # A seed with no run folder is left out of the replot, and says so.
    capsys.readouterr()
    seeds_at = args.index("--seeds")
    with_missing = [*args[:seeds_at + 1], "0", "1", "5", *args[seeds_at + 3:], "--no-train"]
    assert harness.main(with_missing) == 0
    assert "[seed 5] no checkpoints in" in capsys.readouterr().err
    assert sorted(pd.read_csv(tmp_path / "out" / f"{name}.csv").seed.unique()) == [0, 1]


def test_summary_marks_first_threshold_crossing() -> None:
    harness = load_harness()
    curves = pd.DataFrame({"seed": [0, 0, 0, 1, 1, 1],
                           "env_steps": [100_000, 200_000, 250_000] * 2,
                           "success_rate": [0.1, 0.6, 0.4, 0.0, 0.2, 0.3]})
    rows = harness.summarise(curves, marks=(100_000, 250_000, 500_000)).splitlines()
    assert rows[2] == "| 0 | 0.10 | 0.40 | - | 200,000 | 0.40 @ 250,000 |"
    assert rows[3] == "| 1 | 0.00 | 0.30 | - | not reached | 0.30 @ 250,000 |"
