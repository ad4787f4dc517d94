"""The throughput benchmark (``benchmarks/throughput.py``) runs end to end on a tiny budget.

Only that it measures and reports, never how fast: timings belong to the benchmark on idle
cores, not to the tests."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).parent.parent / "benchmarks" / "throughput.py"


def _run(*args: str, script: Path = SCRIPT, tmp: Path | None = None
         ) -> subprocess.CompletedProcess[str]:
    """The benchmark as a user runs it; with ``tmp``, that folder is its temp dir (TMPDIR)."""
    env = None if tmp is None else {**os.environ, "TMPDIR": str(tmp)}
    if tmp is not None:
        tmp.mkdir()
    return subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                          timeout=600, cwd=SCRIPT.parent.parent, env=env)


@pytest.mark.slow
def test_one_method_is_timed_beside_plain_sb3_and_appended(tmp_path: Path) -> None:
    out = tmp_path / "perf.md"
    out.write_text("# earlier measurements\n")
    done = _run("--profile", "smoke", "--steps", "60", "--methods", "ddpg-her-mgr",
                "--append", str(out), tmp=tmp_path / "tmp")
    assert done.returncode == 0, done.stderr[-2000:]
    # Nothing of its own left in the temp dir (torch's kernel cache may be): no SB3 logger
    # folder, no scratch primitives.
    assert [p.name for p in (tmp_path / "tmp").iterdir() if "torch" not in p.name] == []
    text = out.read_text()
    assert text.startswith("# earlier measurements\n")  # appended, not overwritten
    assert "### smoke profile" in text and "CPU: " in text
    rows = {m.group(1).strip(): float(m.group(2))
            for m in re.finditer(r"^\| ([^|]+) \| (\d+) \|", text, flags=re.M)}
    # The peer, the method with the learner a run gets by default, and its eager reference.
    assert set(rows) >= {"plain SB3 DDPG+HER", "dmfbench ddpg-her-mgr (eager)",
                         "dmfbench ddpg-her-mgr, learner=eager", "limit (eager update)"}
    assert all(value > 0 for value in rows.values())
    assert "dmfbench ddpg-her," not in text and "dmf3-mgr" not in text  # only what was asked
    # No roofline for a method it does not cover, and no ratio to a path that did not run.
    assert "of roofline" not in text
    eager_row = next(line for line in text.splitlines()
                     if line.startswith("| dmfbench ddpg-her-mgr, learner=eager |"))
    assert eager_row.split(" | ")[5] == "–"


@pytest.mark.slow
def test_the_jax_learner_is_timed_with_its_roofline_row(tmp_path: Path) -> None:
    pytest.importorskip("jax", reason="learner=jax needs the jax extra")
    out = tmp_path / "perf.md"
    done = _run("--profile", "smoke", "--steps", "60", "--methods", "ddpg-her",
                "--learners", "jax", "--append", str(out), tmp=tmp_path / "tmp")
    assert done.returncode == 0, done.stderr[-2000:]
    # The roofline's process leaves nothing in the temp dir either (torch's cache may stay).
    assert [p.name for p in (tmp_path / "tmp").iterdir() if "torch" not in p.name] == []
    text = out.read_text()
    assert re.search(r"^\| dmfbench ddpg-her, learner=jax \| \d+ \|", text, flags=re.M)
    assert re.search(r"^\| ddpg-her \| jax \| 28 \| ", text, flags=re.M)  # its roofline row
    # Its GEMM speeds include XLA's, the backend the JAX learner computes with.
    assert re.search(r"GEMM 256x256x256: torch \d+ GFLOP/s, numpy \d+ GFLOP/s, xla \d+ GFLOP/s",
                     text)
    assert "learner=eager" not in text and "| eager |" not in text  # only what was asked


def test_an_unknown_method_is_refused_in_one_line() -> None:
    done = _run("--methods", "ddpg-her,td4")
    assert done.returncode == 2
    last = done.stderr.strip().splitlines()[-1]
    assert "--methods 'ddpg-her,td4'" in last and "ddpg-her, ddpg-her-mgr, dmf3-mgr" in last


INTERLEAVED = SCRIPT.parent / "interleaved.py"


@pytest.mark.slow
def test_interleaved_paths_take_turns_in_one_process(tmp_path: Path) -> None:
    out = tmp_path / "perf.md"
    done = _run("--profile", "smoke", "--rounds", "3", "--methods", "ddpg-her-mgr",
                "--set", "acting=numpy", "--append", str(out), script=INTERLEAVED)
    assert done.returncode == 0, done.stderr[-2000:]
    text = out.read_text()
    assert "interleaved" in text and "3 rounds" in text and "CPU: " in text
    assert "every dmfbench path with acting=numpy" in text
    rows = {m.group(1): (float(m.group(2)), float(m.group(3)))
            for m in re.finditer(r"^\| ([^|]+?) \| (\d+) \| ([\d.]+)x \|", text, flags=re.M)}
    assert list(rows) == ["plain SB3 DDPG+HER", "dmfbench ddpg-her-mgr (eager)",
                          "dmfbench ddpg-her-mgr, learner=eager"]
    assert rows["plain SB3 DDPG+HER"][1] == 1.0
    plain_rate = rows["plain SB3 DDPG+HER"][0]
    for rate, ratio in rows.values():  # the ratio is the rows' rates over plain SB3's
        assert rate > 0 and abs(ratio - rate / plain_rate) < 0.02 + 0.01 * ratio


STEP_PARTS = SCRIPT.parent / "step_parts.py"


@pytest.mark.parametrize("script, args, says", [
    (INTERLEAVED, ["--rounds", "1"], "need at least 2 rounds"),
    (INTERLEAVED, ["--methods", "sac"], "valid methods are ddpg-her, ddpg-her-mgr, dmf3-mgr"),
    (INTERLEAVED, ["--set", "acting"], "--set 'acting': expected KEY=VALUE"),
    (STEP_PARTS, ["--methods", "td4"], "valid methods are ddpg-her, ddpg-her-mgr, dmf3-mgr"),
    (STEP_PARTS, ["--steps", "0"], "--steps 0: at least 1"),
])
def test_benchmarks_refuse_bad_input_in_one_line(script: Path, args: list[str], says: str
                                                 ) -> None:
    done = _run(*args, script=script)
    assert done.returncode == 2 and says in done.stderr.strip().splitlines()[-1]


@pytest.mark.slow
def test_step_parts_account_for_the_whole_env_step(tmp_path: Path) -> None:
    out = tmp_path / "perf.md"
    done = _run("--profile", "smoke", "--steps", "200", "--methods", "ddpg-her-mgr",
                "--append", str(out), script=STEP_PARTS)
    assert done.returncode == 0, done.stderr[-2000:]
    text = out.read_text()
    total_ms = re.search(r"env steps/s, ([\d.]+) ms an env step", text)
    assert total_ms, text
    total = float(total_ms.group(1))
    rows = {m.group(1): (float(m.group(2)), m.group(3))
            for m in re.finditer(r"^\| ([^|]+?) \| ([\d.]+) \| \d+% \|\s*(\d*)\s*\|", text,
                                 flags=re.M)}
    assert len(rows) == 5 and "CPU: " in text
    # Every timed env step acts, steps the env and stores once; smoke's cycle is 2 episodes of
    # 50 env steps, so 200 steps train twice.
    assert rows["env step (vector env)"][1] == rows["acting (`actor_output`)"][1] == "200"
    assert rows["storing the transition (`add`)"][1] == "200"
    assert rows["training cycle (`train`)"][1] == "2"
    assert abs(sum(ms for ms, _ in rows.values()) - total) < 0.01 + 0.01 * total


VERSUS = SCRIPT.parent / "versus_commit.py"


@pytest.mark.slow
def test_a_commit_and_this_tree_take_turns_and_their_ratios_are_per_round(tmp_path: Path
                                                                           ) -> None:
    out = tmp_path / "perf.md"
    done = _run("--ref", "HEAD", "--method", "ddpg-her", "--profile", "smoke", "--steps", "100",
                "--rounds", "2", "--learners", "default,eager", "--append", str(out),
                script=VERSUS, tmp=tmp_path / "tmp")
    assert done.returncode == 0, done.stderr[-2000:]
    # Neither its worktree nor the paths' temp files are left (torch's kernel cache may be).
    assert [p.name for p in (tmp_path / "tmp").iterdir() if "torch" not in p.name] == []
    text = out.read_text()
    assert "HEAD against this tree" in text and "2 rounds" in text and "CPU: " in text
    rows = {m.group(1): ([float(v) for v in m.group(2).split(" / ")], float(m.group(3)))
            for m in re.finditer(r"^\| ([^|]+?) \| ([\d. /]+) \| ([\d.]+)x \|", text,
                                 flags=re.M)}
    assert list(rows) == ["plain SB3", "HEAD", "this tree, default", "this tree, eager"]
    assert rows["HEAD"][1] == 1.0  # the commit against itself
    for rates, _ in rows.values():
        assert len(rates) == 2 and all(rate > 0 for rate in rates)
    ref = rows["HEAD"][0]
    for rates, ratio in rows.values():  # the median of two per-round ratios is their mean
        expected = (rates[0] / ref[0] + rates[1] / ref[1]) / 2
        assert abs(ratio - expected) < 0.006


def test_an_unknown_commit_is_refused_in_one_line() -> None:
    done = _run("--ref", "no-such-commit-xyz", script=VERSUS)
    assert done.returncode == 2
    assert "--ref 'no-such-commit-xyz': not a commit" in done.stderr.strip().splitlines()[-1]


def test_scratch_primitives_are_removed_when_the_process_exits(tmp_path: Path) -> None:
    """The untrained primitives a DMF timing builds (``untrained_primitives(config, None, n)``)
    live in a temp folder of their own, gone with the process."""
    code = ("from dmfbench.rl.config import get_profile\n"
            "from dmfbench.rl.training import untrained_primitives\n"
            "folders = untrained_primitives(get_profile('smoke'), None, 2)\n"
            "assert all((f / 'model.safetensors').is_file() for f in folders), folders\n"
            "print(folders[0].parent)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300, env={**os.environ, "TMPDIR": str(tmp_path)})
    assert done.returncode == 0, done.stderr[-2000:]
    scratch = Path(done.stdout.strip().splitlines()[-1])
    assert scratch.parent == tmp_path and not scratch.exists()
    assert [p.name for p in tmp_path.iterdir() if "torch" not in p.name] == []
