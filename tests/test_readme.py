"""Every `dmfbench` command in the README's code blocks runs as written, on tiny budgets: a
command the README shows and the CLI rejects is a bug in one of them.

Budgets are shrunk (the `smoke` profile and tiny `--set` values instead of `quick`; `--dry-run`
for grids of many runs), paths point into a temporary folder, and the demo (minutes) and the
MuJoCo viewer (a window) are left to a person; everything else is the README's own line.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import TINY
from .test_render import HAVE_GL

README = Path(__file__).parent.parent / "README.md"
# Commands a test cannot run as they are: minutes of training or a GUI window.
LEFT_TO_A_PERSON = ("dmfbench demo",)
# Grids of many runs: their plan is checked, not trained.
PLANNED_ONLY = ("dmfbench grid", "dmfbench reproduce")


def readme_commands() -> list[str]:
    """The `dmfbench ...` commands of the README's bash blocks, comments dropped."""
    blocks = re.findall(r"```bash\n(.*?)```", README.read_text(), flags=re.S)
    commands = []
    for block in blocks:
        for line in block.splitlines():
            for part in line.split("&&"):
                part = part.split("  #")[0].strip()
                if part.startswith("dmfbench ") and not part.startswith(LEFT_TO_A_PERSON):
                    commands.append(part)
    return list(dict.fromkeys(commands))


def test_the_readme_shows_the_main_commands() -> None:
    shown = " ".join(readme_commands())
    for command in ("run", "grid", "report", "status", "reproduce", "export", "envs list",
                    "primitives train", "render", "methods list", "compare"):
        assert f"dmfbench {command}" in shown, command


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("readme")


def _as_test(command: str, workspace: Path) -> list[str]:
    args = shlex.split(command)[1:]
    results = str(workspace / "results")
    out: list[str] = []
    for i, arg in enumerate(args):
        if args[i - 1] in ("--profile", "-p") and arg == "quick" and i > 0:
            arg = "smoke"
        if arg == "results" and args[i - 1] in ("-o", "--results", "--out"):
            arg = results
        if arg.startswith("results/") and args[0] == "compare":
            arg = str(README.parent / arg)  # read-only: the shipped records themselves
        if arg.startswith("results/") and args[i - 1] == "--to":
            arg = str(workspace / arg)
        if args[i - 1] in ("-o", "--output") and arg.endswith((".png", ".gif")):
            arg = str(workspace / arg)
        out.append(arg)
    if "<run-folder>" in command:
        folder = next(p for p in (workspace / "results").iterdir() if p.name.startswith("push_"))
        out = [str(folder) if a == "results/<run-folder>" else a for a in out]
    trains = out[0] in ("run", "grid", "reproduce") or out[:2] == ["primitives", "train"]
    if trains:
        out += [x for item in TINY for x in ("--set", item)]
    if command.startswith(PLANNED_ONLY):
        out.append("--dry-run")
    if out[0] in ("run", "grid", "reproduce", "status", "report", "primitives", "export") \
            and not any(a in ("-o", "--results", "--out") for a in out) \
            and out[:2] not in (["export", "--results"],):
        out += ["--results", results]
    return out


def test_every_readme_command_runs(workspace: Path) -> None:
    """Each as its own process, as a user types it; training first, so that status, report,
    export and render find runs whatever the README's order."""
    import shutil

    shutil.copytree(README.parent / "envs_xml", workspace / "envs_xml",
                    ignore=shutil.ignore_patterns("fetch_assets"))
    ran = []
    commands = readme_commands()
    commands.sort(key=lambda c: not c.startswith(("dmfbench run", "dmfbench primitives train")))
    for command in commands:
        args = _as_test(command, workspace)
        if (args[0] == "render" or args[:2] == ["envs", "render"]) and not HAVE_GL:
            continue  # no OpenGL backend here (test_render says the same)
        result = subprocess.run([sys.executable, "-m", "dmfbench.cli", *args], cwd=workspace,
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, (f"{command}\n-> dmfbench {' '.join(args)}\n"
                                        f"{result.stdout[-2000:]}{result.stderr[-2000:]}")
        ran.append(command)
    assert len(ran) >= 15, ran


def _answer_tables() -> list[list[str]]:
    """The Markdown tables of the README's answer section, each a list of its lines."""
    section = README.read_text().split("## The answer so far", 1)[1].split("\n## ", 1)[0]
    tables: list[list[str]] = [[]]
    for line in section.splitlines():
        if line.startswith("|"):
            tables[-1].append(line)
        elif tables[-1]:
            tables.append([])
    return [t for t in tables if t]


def test_the_readmes_figures_are_the_shipped_records() -> None:
    """Every per-seed success the README's answer tables show is what the shipped records say
    (seeds in order, checkpoints in column order): the screen's arms (a table headed "arm") in
    `results/ablations/`, a Table I cell's (headed "push env-1") in `results/quick/`, so the README
    cannot go stale or round a number its own way."""
    from dmfbench.results import load_results

    tables = _answer_tables()
    heads = [t[0].strip("|").split("|")[0].strip() for t in tables]
    assert "arm" in heads and "push env-1" in heads, heads
    for head, lines in zip(heads, tables):
        folder = "ablations" if head == "arm" else "quick"
        frame = load_results(README.parent / "results" / folder).frame
        if head != "arm":
            task, env = head.split()
            frame = frame[(frame.task == task) & (frame.env == env)]
        labels = sorted(int(c) for c in frame.label.unique())
        rows = [line for line in lines if line.startswith("| `")]
        assert rows, f"the answer's table headed {head!r} has no arms"
        for line in rows:
            cells = [c.strip().strip("*") for c in line.strip("|").split("|")]
            arm = re.match(r"`([^`]+)`", cells[0]).group(1)  # type: ignore[union-attr]
            runs = frame[frame.method == arm].sort_values("seed")
            assert not runs.empty, f"README arm {arm!r} has no shipped records in {folder}"
            assert len(cells) == 1 + len(labels), f"{arm}: one column per checkpoint {labels}"
            for label, shown in zip(labels, cells[1:]):
                measured = " / ".join(f"{v:.2f}" for v in runs[runs.label == label].success_rate)
                assert shown.replace("*", "") == measured, (arm, label)
        if head != "arm":
            _check_paper_rows(lines, task, env, labels)


def _check_paper_rows(lines: list[str], task: str, env: str, labels: list[int]) -> None:
    """A cell's "the paper's Table I: A, B" row shows the paper's values for methods A and B
    (titles as the report writes them) at each checkpoint, as `dmfbench/data/` holds them."""
    from dmfbench.report import METHOD_TITLES, paper_table

    method_of = {title: method for method, title in METHOD_TITLES.items()}
    paper = paper_table().set_index(["task", "env", "method", "checkpoint"]).success_rate
    for line in lines:
        if not line.startswith("| the paper's Table I: "):
            continue
        cells = [c.strip() for c in line.strip("|").split("|")]
        methods = [method_of[t.strip()] for t in cells[0].split(":", 1)[1].split(",")]
        assert len(cells) == 1 + len(labels), line
        for label, shown in zip(labels, cells[1:]):
            expected = ", ".join(f"{paper[(task, env, m, label)]:.3f}" for m in methods)
            assert shown == expected, (task, env, label, shown, expected)
